"""Typed defaults of the simulated push world (pure: no pybullet, no rclpy).

One place for the numbers that the simulator (push_sim.world), the executor (push_sim.executor_node,
push_sim.kinematics) and the physics forward model (push_models.physics) must agree on.

Frames and units (REP-103): the world frame ``world`` is Baxter's ``base`` frame, x forward,
y to the robot's left, z up; metres, radians, kilograms, seconds.

Layout (defaults)::

    floor            z = -0.93       (Baxter's base is about 0.93 m above the floor)
    table top        z = -0.20       (a 0.73 m table), centre (0.75, -0.20), 0.80 m x 1.20 m,
                                     so x 0.35 .. 1.15 and y -0.80 .. 0.40
    box start        (0.60, -0.25, 0), in the box workspace x 0.55 .. 0.72, y -0.50 .. 0.00
    friction tiles   4 cm, layout friction log-uniform 0.36 .. 0.44 (seeded by layout_seed)
    unpredictable    table area x 0.64 .. 0.80, y -0.36 .. -0.16 (16 x 20 cm, more than a box
    zone             footprint): the friction of its 8 cm cells redrawn for every push from
                     log-uniform 0.02 .. 1.5. The straight path of Experiments 3 and 4 (x = 0.66,
                     y -0.45 .. -0.05) crosses it; box centres at x <= 0.56 keep the box clear of
                     it (the way around)
    friction patch   x 0.44 .. 0.60, y -0.60 .. -0.44: friction 0.9 (a rubber mat), so a box
                     lying across its edge turns

The planar world (``world_config("planar")``, Experiments 1, 3 and 4 as in the paper's own
simulation): no Baxter; a free pusher on a Cartesian gantry (joints pusher_x, pusher_y,
pusher_z: the tip's world position) over a 1.2 x 1.0 m table centred at the origin, top at
z = 0; the unpredictable zone x, y -0.16 .. 0.16 (32 x 32 cm) in the middle, which the straight
line from (-0.35, 0) to (0.35, 0) crosses; a friction patch (0.9) over y 0.28 .. 0.44.

Box workspace: the region of box centres from which the right arm, starting from its home pose,
reaches the four face-centre pushes (push length 0.05 m) at every box yaw tried (0, 45, 90,
-45 deg): measured on a 5 cm grid with push_sim.kinematics (``python bench/bench_sim.py --reach``
prints the map: all 16 pushes feasible for x 0.55 .. 0.70 over y -0.55 .. 0.05 and for x = 0.75
over y -0.45 .. -0.10; at x = 0.80 only 50-94 %). Beyond x = 0.75 Baxter's reach with the pusher
rod pointing down ends, as on the real robot; below x = 0.55 pushes towards the robot leave the
Cartesian workspace (x >= 0.40).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from push_sim.baxter_model import PusherSpec

Interval = tuple[float, float]


def _check_interval(name: str, value: Interval) -> None:
    if len(value) != 2 or not all(math.isfinite(v) for v in value) or not value[0] < value[1]:
        raise ValueError(f"{name} must be (low, high) with low < high, got {value!r}")


@dataclass(frozen=True)
class Rectangle:
    """An axis-aligned rectangle on the table, world frame (m)."""

    x: Interval
    y: Interval

    def __post_init__(self):
        _check_interval("Rectangle.x", self.x)
        _check_interval("Rectangle.y", self.y)

    def contains(self, x: float, y: float) -> bool:
        return self.x[0] <= x <= self.x[1] and self.y[0] <= y <= self.y[1]

    def overlaps(self, other: "Rectangle") -> bool:
        """True if the two rectangles share area (touching edges do not count)."""
        return (self.x[0] < other.x[1] and other.x[0] < self.x[1]
                and self.y[0] < other.y[1] and other.y[0] < self.y[1])

    def contains_rectangle(self, other: "Rectangle") -> bool:
        return (self.x[0] <= other.x[0] and other.x[1] <= self.x[1]
                and self.y[0] <= other.y[0] and other.y[1] <= self.y[1])

    def __str__(self) -> str:
        return (f"(x {self.x[0]:.3f}..{self.x[1]:.3f}, y {self.y[0]:.3f}..{self.y[1]:.3f})")


@dataclass(frozen=True)
class NoiseConfig:
    """Per-push randomness of the simulated world (all of it off when ``enabled`` is False).

    Attributes:
        enabled: the one switch; False gives a deterministic world (same commands, same poses):
            the unpredictable zones keep their layout friction and nothing is drawn.
        friction_jitter: relative standard deviation of a per-push factor (1 + N(0, s^2)),
            clipped to [1 - 3s, 1 + 3s], applied to the whole table's friction and,
            independently, to the pusher-box friction.
        contact_noise: standard deviation (m) of a per-push planar offset of the whole robot
            relative to the table (per axis, clipped at 3 sigma): an unmodelled calibration
            error, so the pusher meets the box a few millimetres away from the commanded contact.

    The unpredictable zones (SurfaceConfig.zones) redraw their tiles' friction for every push
    while ``enabled``.
    """

    enabled: bool = True
    friction_jitter: float = 0.05
    contact_noise: float = 0.001

    def __post_init__(self):
        if not 0.0 <= self.friction_jitter < 1.0 / 3.0:
            raise ValueError(f"friction_jitter must be in [0, 1/3), got {self.friction_jitter!r}")
        if not 0.0 <= self.contact_noise <= 0.02:
            raise ValueError(f"contact_noise must be in [0, 0.02] m, got {self.contact_noise!r}")


def _check_friction_range(name: str, value: Interval) -> None:
    if len(value) != 2 or not all(math.isfinite(v) and v > 0.0 for v in value) \
            or not value[0] <= value[1]:
        raise ValueError(f"{name} must be (low, high) with 0 < low <= high, got {value!r}")


@dataclass(frozen=True)
class UnpredictableZone:
    """A region of the table where the same push from the same pose gives different outcomes.

    For every push, each cell of ``cell_size`` (a square of whole tiles, on the same grid) whose
    centre lies in ``region`` gets a new friction coefficient drawn log-uniformly from
    ``friction``, independently of the other cells: the friction under each part of the box is
    unknown and changes from push to push, so the box turns by different amounts every time.
    Cells a little smaller than the box leave its footprint on a few unrelated frictions, so
    the push is uneven under the box; tiles much smaller than the box average out under it.
    """

    region: Rectangle
    friction: Interval = (0.02, 1.5)
    cell_size: float = 0.08

    def __post_init__(self):
        _check_friction_range("UnpredictableZone.friction", self.friction)
        if not (math.isfinite(self.cell_size) and self.cell_size > 0.0):
            raise ValueError(f"UnpredictableZone.cell_size must be > 0, got {self.cell_size!r}")


@dataclass(frozen=True)
class FrictionPatch:
    """A deterministic, position-dependent feature: every tile whose centre lies in ``region``
    has friction ``friction`` (for example a rubber mat on the table). A box lying across the
    patch's edge turns towards the side of higher friction when pushed, the same way every
    time."""

    region: Rectangle
    friction: float

    def __post_init__(self):
        if not (math.isfinite(self.friction) and self.friction > 0.0):
            raise ValueError(f"FrictionPatch.friction must be finite and > 0, got "
                             f"{self.friction!r}")


@dataclass(frozen=True)
class SurfaceConfig:
    """Friction of the table top, tile by tile (push_sim.surface.TableSurface).

    The table is divided into square tiles of ``tile_size`` on a grid aligned with the world
    origin (tile (i, j) covers x in [i, i + 1) * tile_size, y in [j, j + 1) * tile_size). Each
    tile has its own box-table friction coefficient, drawn once, log-uniformly from
    ``tile_friction`` with the seed ``layout_seed`` (the same table for every world seed, so data
    of several simulated robots comes from one world); ``patches`` then set theirs, and
    ``zones`` redraw theirs for every push. The box touches the table through a grid of foot
    pads (WorldConfig.pad_grid), and each pad takes the friction of the tile under its centre at
    every physics step, so the friction under each part of the box changes during a push.

    Attributes:
        tile_size: edge of a tile (m).
        tile_friction: (low, high) of the layout friction outside zones and patches.
        layout_seed: seed of the layout draw.
        zones: unpredictable zones (UnpredictableZone), not overlapping one another or a patch.
        patches: deterministic friction patches (FrictionPatch), not overlapping one another.
    """

    tile_size: float = 0.04
    tile_friction: Interval = (0.36, 0.44)
    layout_seed: int = 0
    zones: tuple = ()
    patches: tuple = ()

    def __post_init__(self):
        if not (math.isfinite(self.tile_size) and 0.005 <= self.tile_size <= 0.5):
            raise ValueError(f"SurfaceConfig.tile_size must be in [0.005, 0.5] m, got "
                             f"{self.tile_size!r}")
        _check_friction_range("SurfaceConfig.tile_friction", self.tile_friction)
        if not 0 <= int(self.layout_seed) < 2**31:
            raise ValueError(f"SurfaceConfig.layout_seed must be in [0, 2^31), got "
                             f"{self.layout_seed!r}")
        for kind, items, cls in (("zones", self.zones, UnpredictableZone),
                                 ("patches", self.patches, FrictionPatch)):
            if not all(isinstance(z, cls) for z in items):
                raise TypeError(f"SurfaceConfig.{kind} must hold {cls.__name__} objects, got "
                                f"{[type(z).__name__ for z in items]}")
        regions = [("zone", k, z.region) for k, z in enumerate(self.zones)] + \
                  [("patch", k, p.region) for k, p in enumerate(self.patches)]
        for i, (ka, na, ra) in enumerate(regions):
            for kb, nb, rb in regions[i + 1:]:
                if ra.overlaps(rb):
                    raise ValueError(f"{ka} {na} {ra} overlaps {kb} {nb} {rb}: zones and patches "
                                     f"must not overlap")

    def check_on_table(self, table: Rectangle) -> None:
        """ValueError if a zone or patch does not lie entirely on ``table``."""
        for kind, items in (("zone", self.zones), ("patch", self.patches)):
            for k, item in enumerate(items):
                if not table.contains_rectangle(item.region):
                    raise ValueError(f"{kind} {k} {item.region} is not on the table {table}")


WORLD_NAMES = ("baxter", "planar")

BAXTER_SURFACE = SurfaceConfig(
    zones=(UnpredictableZone(Rectangle((0.64, 0.80), (-0.36, -0.16))),),
    patches=(FrictionPatch(Rectangle((0.44, 0.60), (-0.60, -0.44)), 0.9),))
PLANAR_SURFACE = SurfaceConfig(
    zones=(UnpredictableZone(Rectangle((-0.16, 0.16), (-0.16, 0.16))),),
    patches=(FrictionPatch(Rectangle((-0.40, 0.40), (0.28, 0.44)), 0.9),))


# Joint positions (rad) the arms start in (found with push_sim.kinematics, yaw -90 deg): the right
# arm holds the pusher tip 0.15 m above the table at (0.62, -0.25), above the box start; the left
# arm holds its tip at (0.45, 0.45, 0.10), 0.30 m above the table's left corner, out of the way.
RIGHT_HOME = (0.4396, -1.0256, 0.4897, 1.8601, -0.3402, 0.8196, -1.2520)
LEFT_HOME = (0.1056, -1.6223, -0.4984, 2.1524, -0.0286, 1.0346, 1.9785)


@dataclass(frozen=True)
class WorldConfig:
    """Every fixed number of the simulated world (module docstring: frames and layout).

    Attributes:
        table_height: z of the table top (m).
        table_center: (x, y) of the table top's centre (m).
        table_size: (x, y) extent of the table top (m).
        table_thickness: of the table slab (m); the table has no legs (it is static).
        floor_height: z of the floor (m).
        box_size: (size_x, size_y, size_z) of the box (m); size_x is along the box frame's x.
        box_mass: kg.
        box_table_friction: nominal Coulomb friction coefficient between box and table.
        pusher_box_friction: Coulomb friction coefficient between the pusher and the box.
        initial_box_pose: [x, y, theta] where the box starts (world frame).
        box_workspace: documented region of box centres with (nearly) every push reachable.
        time_step: physics time step (s); the simulation advances only by whole steps.
        solver_iterations: Bullet constraint solver iterations per step.
        motor_force_scale: joint motors may use this multiple of the URDF effort limit. The real
            Baxter compensates gravity in its controller; pybullet's position motors have no
            feed-forward, so they need head room to hold the 20 kg arm against gravity.
        pusher: the rod fixed to the grippers (push_sim.baxter_model).
        right_home, left_home: start joint positions of the arms (s0 s1 e0 e1 w0 w1 w2).
        noise: the per-push randomness (NoiseConfig).
        name: which world: "baxter" (Baxter pushing with its right arm) or "planar" (a free
            pusher on a gantry, no arm); see :func:`world_config`.
        surface: the table's friction tiles, unpredictable zones and patches (SurfaceConfig).
        pad_grid: (along x, along y) foot pads under the box; each takes the friction of the
            tile under its centre.
    """

    table_height: float = -0.20
    table_center: tuple[float, float] = (0.75, -0.20)
    table_size: tuple[float, float] = (0.80, 1.20)
    table_thickness: float = 0.04
    floor_height: float = -0.93
    box_size: tuple[float, float, float] = (0.16, 0.10, 0.08)
    box_mass: float = 0.4
    box_table_friction: float = 0.4
    pusher_box_friction: float = 0.3
    initial_box_pose: tuple[float, float, float] = (0.60, -0.25, 0.0)
    box_workspace: Rectangle = field(default_factory=lambda: Rectangle((0.55, 0.72), (-0.50, 0.00)))
    time_step: float = 1.0 / 240.0
    solver_iterations: int = 50
    motor_force_scale: float = 4.0
    pusher: PusherSpec = field(default_factory=PusherSpec)
    right_home: tuple[float, ...] = RIGHT_HOME
    left_home: tuple[float, ...] = LEFT_HOME
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    name: str = "baxter"
    surface: SurfaceConfig = field(default_factory=lambda: BAXTER_SURFACE)
    pad_grid: tuple[int, int] = (4, 3)

    def __post_init__(self):
        if self.name not in WORLD_NAMES:
            raise ValueError(f"unknown world {self.name!r}; the worlds are {list(WORLD_NAMES)}")
        if not isinstance(self.surface, SurfaceConfig):
            raise TypeError(f"surface must be a SurfaceConfig, got {type(self.surface).__name__}")
        self.surface.check_on_table(self.table_rectangle)
        if len(self.pad_grid) != 2 or not all(isinstance(n, int) and 1 <= n <= 8
                                              for n in self.pad_grid):
            raise ValueError(f"pad_grid must be two integers in [1, 8], got {self.pad_grid!r}")
        positive = ("table_thickness", "box_mass", "box_table_friction", "pusher_box_friction",
                    "time_step", "motor_force_scale")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"WorldConfig.{name} must be finite and > 0, got {value!r}")
        if len(self.box_size) != 3 or not all(s > 0.0 for s in self.box_size):
            raise ValueError(f"box_size must be three positive lengths, got {self.box_size!r}")
        if len(self.table_size) != 2 or not all(s > 0.0 for s in self.table_size):
            raise ValueError(f"table_size must be two positive lengths, got {self.table_size!r}")
        if not self.floor_height < self.table_height - self.table_thickness:
            raise ValueError("the floor must lie below the table slab")
        if self.solver_iterations < 1:
            raise ValueError(f"solver_iterations must be >= 1, got {self.solver_iterations}")
        if len(self.right_home) != 7 or len(self.left_home) != 7:
            raise ValueError("right_home and left_home need 7 joint positions each")
        if len(self.initial_box_pose) != 3:
            raise ValueError(f"initial_box_pose must be [x, y, theta], got "
                             f"{self.initial_box_pose!r}")

    @property
    def half_extents(self) -> tuple[float, float]:
        """(a, b) = half of box_size x and y, as push_sim.geometry expects."""
        return (self.box_size[0] / 2.0, self.box_size[1] / 2.0)

    @property
    def table_rectangle(self) -> Rectangle:
        cx, cy = self.table_center
        sx, sy = self.table_size
        return Rectangle((cx - sx / 2, cx + sx / 2), (cy - sy / 2, cy + sy / 2))


def world_config(name: str = "baxter", **overrides) -> WorldConfig:
    """The WorldConfig of the world called ``name`` ("baxter" or "planar"), with ``overrides``
    (WorldConfig fields) applied. ValueError names an unknown world or a bad value."""
    if name not in WORLD_NAMES:
        raise ValueError(f"unknown world {name!r}; the worlds are {list(WORLD_NAMES)}")
    if name == "baxter":
        return WorldConfig(**overrides)
    values = dict(name="planar", table_height=0.0, table_center=(0.0, 0.0),
                  table_size=(1.2, 1.0), floor_height=-0.75,
                  initial_box_pose=(-0.35, 0.0, 0.0),
                  box_workspace=Rectangle((-0.45, 0.45), (-0.35, 0.35)),
                  surface=PLANAR_SURFACE)
    values.update(overrides)
    return WorldConfig(**values)
