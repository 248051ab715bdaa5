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
line from (-0.35, 0) to (0.35, 0) crosses; a friction patch (0.9) over y 0.28 .. 0.44. The planar
hazard world (``surface=PLANAR_HAZARD_SURFACE``) adds a hole in the table top in the zone's
lower half (PLANAR_HAZARD_HOLE): a box whose centre comes over it is lost. The planar unseen
world (``surface=PLANAR_UNSEEN_SURFACE``) is the planar world whose training data leave out
the zone (an UnseenRegion over it): a model trained there has never seen a push in it.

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
from dataclasses import dataclass, field, replace
from typing import Optional

from push_common.settings import check_settings, setting

Interval = tuple[float, float]


def check_config(obj):
    """:func:`push_common.settings.check_settings` with the class named in the message
    (``PusherSpec.radius must be > 0, got 0.0``); returns ``obj``."""
    try:
        return check_settings(obj)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{type(obj).__name__}.{exc}") from None


def _check_interval(name: str, value, strict: bool = True) -> None:
    """Cross-field check of a (low, high) pair already checked entry by entry."""
    if len(value) != 2 or not (value[0] < value[1] if strict else value[0] <= value[1]):
        raise ValueError(f"{name} must be (low, high) with low {'<' if strict else '<='} high, "
                         f"got {value!r}")


@dataclass(frozen=True)
class PusherSpec:
    """Geometry of the pusher rod fixed to each gripper (metres, kilograms)."""

    radius: float = setting(0.01, "Radius of the pusher rod (m).", lo=0.0, lo_open=True)
    length: float = setting(0.08, "Length of the pusher rod below the gripper (m).", lo=0.0,
                            lo_open=True)
    mass: float = setting(0.05, "Mass of the pusher rod (kg).", lo=0.0, lo_open=True)

    def __post_init__(self):
        check_config(self)


@dataclass(frozen=True)
class Rectangle:
    """An axis-aligned rectangle on the table, world frame (m): ``x`` and ``y`` are
    (low, high) with low < high. A value (a region of the table), not a setting: it has no
    default and no ROS parameter of its own; the configs that hold one declare how it is set."""

    x: Interval
    y: Interval

    def __post_init__(self):
        for axis in ("x", "y"):
            value = getattr(self, axis)
            try:
                value = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"Rectangle.{axis} must be two numbers, got {value!r}") from None
            if not all(math.isfinite(v) for v in value):
                raise ValueError(f"Rectangle.{axis} must be finite, got {value!r}")
            _check_interval(f"Rectangle.{axis}", value)
            object.__setattr__(self, axis, value)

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

    The unpredictable zones (SurfaceConfig.zones) redraw their tiles' friction for every push
    while ``enabled``.
    """

    enabled: bool = setting(
        True, "The one switch of the per-push randomness; false gives a deterministic world "
              "(same commands, same poses): the unpredictable zones keep their layout friction "
              "and nothing is drawn.")
    friction_jitter: float = setting(
        0.05, "Relative standard deviation s of a per-push factor 1 + N(0, s^2), clipped to "
              "[1 - 3s, 1 + 3s], applied to the whole table's friction and, independently, to "
              "the pusher-box friction.", lo=0.0, hi=0.33)
    contact_noise: float = setting(
        0.001, "Standard deviation (m) of a per-push planar offset of the whole robot relative "
               "to the table (per axis, clipped at 3 sigma): an unmodelled calibration error, so "
               "the pusher meets the box a few millimetres away from the commanded contact.",
        lo=0.0, hi=0.02)

    def __post_init__(self):
        check_config(self)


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
    friction: Interval = setting((0.02, 1.5), "(low, high) of the per-push log-uniform friction "
                                              "of the zone's cells.", lo=0.0, lo_open=True)
    cell_size: float = setting(0.08, "Edge of a cell drawn as one (m).", lo=0.0, lo_open=True)

    def __post_init__(self):
        check_config(self)
        _check_interval("UnpredictableZone.friction", self.friction, strict=False)


@dataclass(frozen=True)
class FrictionPatch:
    """A deterministic, position-dependent feature: every tile whose centre lies in ``region``
    has friction ``friction`` (for example a rubber mat on the table). A box lying across the
    patch's edge turns towards the side of higher friction when pushed, the same way every
    time."""

    region: Rectangle
    friction: float = setting(0.9, "Box-table friction of the patch's tiles.", lo=0.0,
                              lo_open=True)

    def __post_init__(self):
        check_config(self)


@dataclass(frozen=True)
class Hole:
    """A hole in the table top (a bin sunk into it, say): the table has no top over ``region``,
    so a box whose centre comes over it tips in and falls to the floor, and is lost
    (PushResult.STATUS_BOX_OFF_TABLE). A hazard: the planner may know where it is
    (MPPIConfig.hazards), but not where a push that goes wrong sends the box."""

    region: Rectangle


@dataclass(frozen=True)
class UnseenRegion:
    """A region of the table the training data leave out: a transition whose box has a foot
    pad in ``region`` before or after its push is not trained on (push_planner.runs.aversion.
    leave_out_unseen, which says how many it set aside). The world itself is unchanged there;
    it behaves as the zones and patches under the region make it. Where the world differs
    there from the rest, a model is confidently wrong in it unless its epistemic uncertainty
    says otherwise."""

    region: Rectangle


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

    ``holes`` (Hole) cut the table top away; the simulator builds the top from slabs around them.

    ``zones`` (UnpredictableZone) must not overlap one another or a patch; ``patches``
    (FrictionPatch) must not overlap one another; ``holes`` (Hole) must not overlap one another
    and may lie in a zone or a patch. ``unseen`` (UnseenRegion) does not change the physics: it
    names where the training data leave pushes out, and may lie over anything.
    """

    tile_size: float = setting(0.04, "Edge of a friction tile of the table top (m); tiles are "
                                     "aligned with the world origin.", lo=0.005, hi=0.5)
    tile_friction: Interval = setting(
        (0.36, 0.44), "(low, high) of the tiles' box-table friction outside zones and patches, "
                      "drawn log-uniformly once from layout_seed.", lo=0.0, lo_open=True)
    layout_seed: int = setting(0, "Seed of the tile layout (the same table for every world "
                                  "seed).", lo=0, hi=2**31 - 1)
    zones: tuple = ()
    patches: tuple = ()
    holes: tuple = ()
    unseen: tuple = ()

    def __post_init__(self):
        check_config(self)
        _check_interval("SurfaceConfig.tile_friction", self.tile_friction, strict=False)
        for kind, items, cls in (("zones", self.zones, UnpredictableZone),
                                 ("patches", self.patches, FrictionPatch),
                                 ("holes", self.holes, Hole),
                                 ("unseen", self.unseen, UnseenRegion)):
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
        # A hole may lie in a zone or a patch (the table around it keeps their friction).
        for i, a in enumerate(self.holes):
            for j, b in enumerate(self.holes[i + 1:], i + 1):
                if a.region.overlaps(b.region):
                    raise ValueError(f"hole {i} {a.region} overlaps hole {j} {b.region}: holes "
                                     f"must not overlap")

    def check_on_table(self, table: Rectangle) -> None:
        """ValueError if a zone, patch or hole does not lie entirely on ``table``."""
        for kind, items in (("zone", self.zones), ("patch", self.patches), ("hole", self.holes),
                            ("unseen region", self.unseen)):
            for k, item in enumerate(items):
                if not table.contains_rectangle(item.region):
                    raise ValueError(f"{kind} {k} {item.region} is not on the table {table}")


def table_slabs(table: Rectangle, holes) -> list:
    """Rectangles that tile ``table`` less the rectangles ``holes`` (on the table, not
    overlapping): the grid of every hole's edges, cells outside the holes, merged along x in
    each row of the grid. ``[table]`` without holes."""
    holes = [h for h in holes]
    if not holes:
        return [table]
    xs = sorted({*table.x, *(v for h in holes for v in h.x)})
    ys = sorted({*table.y, *(v for h in holes for v in h.y)})
    slabs = []
    for y0, y1 in zip(ys, ys[1:]):
        run = None
        for x0, x1 in zip(xs, xs[1:]):
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            if any(h.contains(cx, cy) for h in holes):
                if run is not None:
                    slabs.append(Rectangle(run, (y0, y1)))
                run = None
            else:
                run = (run[0], x1) if run is not None else (x0, x1)
        if run is not None:
            slabs.append(Rectangle(run, (y0, y1)))
    return slabs


WORLD_NAMES = ("baxter", "planar")

BAXTER_SURFACE = SurfaceConfig(
    zones=(UnpredictableZone(Rectangle((0.64, 0.80), (-0.36, -0.16))),),
    patches=(FrictionPatch(Rectangle((0.44, 0.60), (-0.60, -0.44)), 0.9),))
PLANAR_SURFACE = SurfaceConfig(
    zones=(UnpredictableZone(Rectangle((-0.16, 0.16), (-0.16, 0.16))),),
    patches=(FrictionPatch(Rectangle((-0.40, 0.40), (0.28, 0.44)), 0.9),))
#: The planar hazard world's hole (``world_config("planar", surface=PLANAR_HAZARD_SURFACE)``):
#: a bin 16 x 7 cm in the lower half of the unpredictable zone, its upper edge 7 cm below the
#: zone's middle line: the straight lines of the crossing pairs (y within 6.4 cm of the middle)
#: pass 0.6-13 cm above it, inside the zone, where a push that goes astray can take the box
#: in; the way round above the zone keeps 25 cm from it.
PLANAR_HAZARD_HOLE = Rectangle((-0.08, 0.08), (-0.14, -0.07))
PLANAR_HAZARD_SURFACE = replace(PLANAR_SURFACE, holes=(Hole(PLANAR_HAZARD_HOLE),))
#: The planar unseen world (``world_config("planar", surface=PLANAR_UNSEEN_SURFACE)``): the
#: training data leave out the unpredictable zone, so a model there has never seen the one
#: place where the world differs (its friction redrawn per push), and the crossing pairs'
#: straight lines run through it.
PLANAR_UNSEEN_SURFACE = replace(PLANAR_SURFACE, unseen=tuple(
    UnseenRegion(z.region) for z in PLANAR_SURFACE.zones))


# Joint positions (rad) the arms start in (found with push_sim.kinematics, yaw -90 deg): the right
# arm holds the pusher tip 0.15 m above the table at (0.62, -0.25), above the box start; the left
# arm holds its tip at (0.45, 0.45, 0.10), 0.30 m above the table's left corner, out of the way.
RIGHT_HOME = (0.4396, -1.0256, 0.4897, 1.8601, -0.3402, 0.8196, -1.2520)
LEFT_HOME = (0.1056, -1.6223, -0.4984, 2.1524, -0.0286, 1.0346, 1.9785)


@dataclass(frozen=True)
class WorldChoice:
    """The ``world`` parameter of sim_node, executor_node and collector_node (they must agree)."""

    world: str = setting("baxter", "Which simulated world: 'baxter' (Baxter pushing with its "
                                   "right arm over a 0.8 x 1.2 m table) or 'planar' (a free "
                                   "pusher on a gantry over a 1.2 x 1.0 m table); the defaults "
                                   "of the world's settings come from it (msg_docs/worlds.md).",
                         choices=WORLD_NAMES)


# The parts of each world that are not plain settings (WorldConfig's None: the named world's).
_BOX_WORKSPACE = {"baxter": Rectangle((0.55, 0.72), (-0.50, 0.00)),
                  "planar": Rectangle((-0.45, 0.45), (-0.35, 0.35))}
_SURFACE = {"baxter": BAXTER_SURFACE, "planar": PLANAR_SURFACE}
# The settings in which the planar world differs from WorldConfig's defaults (Baxter's).
_PLANAR = dict(name="planar", table_height=0.0, table_center=(0.0, 0.0), table_size=(1.2, 1.0),
               floor_height=-0.75, initial_box_pose=(-0.35, 0.0, 0.0))


@dataclass(frozen=True)
class WorldConfig:
    """Every fixed number of the simulated world (module docstring: frames and layout).

    The plain numbers are settings (their description and range in the field); the parts are:

    Attributes:
        box_workspace: documented region of box centres with (nearly) every push reachable;
            None: the named world's.
        pusher: the rod fixed to the grippers (push_sim.baxter_model).
        noise: the per-push randomness (NoiseConfig).
        surface: the table's friction tiles, unpredictable zones and patches (SurfaceConfig);
            None: the named world's (BAXTER_SURFACE or PLANAR_SURFACE).
    """

    table_height: float = setting(-0.20, "z of the table top in the world frame (m).", lo=-1.5,
                                  hi=1.0)
    table_center: tuple[float, float] = setting((0.75, -0.20), "Centre [x, y] of the table top "
                                                               "in the world frame (m).")
    table_size: tuple[float, float] = setting((0.80, 1.20), "Extent [x, y] of the table top (m).",
                                              lo=0.0, lo_open=True)
    table_thickness: float = setting(0.04, "Thickness of the table slab (m); the table has no "
                                           "legs (it is static).", lo=0.0, lo_open=True)
    floor_height: float = setting(-0.93, "z of the floor (m); below the table slab.")
    box_size: tuple[float, float, float] = setting(
        (0.16, 0.10, 0.08), "Box size [x, y, z] (m); x is along the box frame's x axis.", lo=0.0,
        lo_open=True)
    box_mass: float = setting(0.4, "Mass of the box (kg).", lo=0.0, lo_open=True)
    box_table_friction: float = setting(0.4, "Nominal Coulomb friction coefficient between box "
                                             "and table.", lo=0.0, lo_open=True)
    pusher_box_friction: float = setting(0.3, "Coulomb friction coefficient between the pusher "
                                              "and the box.", lo=0.0, lo_open=True)
    initial_box_pose: tuple[float, float, float] = setting(
        (0.60, -0.25, 0.0), "Where the box starts: [x (m), y (m), theta (rad)] in the world "
                            "frame; it must lie fully on the table.")
    box_workspace: Optional[Rectangle] = None
    time_step: float = setting(1.0 / 240.0, "Physics time step (s); the simulation advances only "
                                            "by whole steps.", lo=0.0, lo_open=True)
    solver_iterations: int = setting(50, "Bullet constraint solver iterations per step.", lo=1)
    motor_force_scale: float = setting(
        4.0, "Joint motors may use this multiple of the URDF effort limit. The real Baxter "
             "compensates gravity in its controller; pybullet's position motors have no "
             "feed-forward, so they need head room to hold the 20 kg arm against gravity.",
        lo=0.0, lo_open=True)
    pusher: PusherSpec = field(default_factory=PusherSpec)
    right_home: tuple[float, ...] = setting(RIGHT_HOME, "Start joint positions of the right arm "
                                                        "(s0 s1 e0 e1 w0 w1 w2, rad).")
    left_home: tuple[float, ...] = setting(LEFT_HOME, "Start joint positions of the left arm "
                                                      "(s0 s1 e0 e1 w0 w1 w2, rad).")
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    name: str = setting("baxter", "Which world: 'baxter' (Baxter pushing with its right arm) or "
                                  "'planar' (a free pusher on a gantry, no arm); see "
                                  "world_config().", choices=WORLD_NAMES)
    surface: Optional[SurfaceConfig] = None
    pad_grid: tuple[int, int] = setting((4, 3), "Foot pads under the box (along x, along y), "
                                                "whole numbers; each takes the friction of the "
                                                "tile under its centre.", lo=1, hi=8)

    def __post_init__(self):
        if self.name not in WORLD_NAMES:
            raise ValueError(f"unknown world {self.name!r}; the worlds are {list(WORLD_NAMES)}")
        check_config(self)
        if any(n != int(n) for n in self.pad_grid):
            raise ValueError(f"pad_grid must be two integers in [1, 8], got {self.pad_grid!r}")
        object.__setattr__(self, "pad_grid", tuple(int(n) for n in self.pad_grid))
        if self.box_workspace is None:
            object.__setattr__(self, "box_workspace", _BOX_WORKSPACE[self.name])
        if self.surface is None:
            object.__setattr__(self, "surface", _SURFACE[self.name])
        for part, cls in (("box_workspace", Rectangle), ("pusher", PusherSpec),
                          ("noise", NoiseConfig), ("surface", SurfaceConfig)):
            if not isinstance(getattr(self, part), cls):
                raise TypeError(f"{part} must be a {cls.__name__}, got "
                                f"{type(getattr(self, part)).__name__}")
        self.surface.check_on_table(self.table_rectangle)
        if not self.floor_height < self.table_height - self.table_thickness:
            raise ValueError("the floor must lie below the table slab")

    @property
    def half_extents(self) -> tuple[float, float]:
        """(a, b) = half of box_size x and y, as push_common.geometry expects."""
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
    values = dict(_PLANAR) if name == "planar" else {}
    values.update(overrides)
    return WorldConfig(**values)


@dataclass(frozen=True)
class PushPlanConfig:
    """Shape and timing of a push (see push_sim.kinematics.plan_push)."""

    standoff: float = setting(0.02, "The pusher starts this far (m) before the contact point, "
                                    "along the push direction.", lo=0.0, hi=0.1)
    push_height: Optional[float] = setting(
        None, "Height of the pusher tip above the table on the stroke (m); none: the box's "
              "mid-height.", kind="float", none_as=0.0, lo=0.0, lo_open=True)
    clearance: float = setting(0.05, "Transit height of the pusher tip above the box top (m).",
                               lo=0.01, hi=0.3)
    cartesian_step: float = setting(0.01, "Largest spacing (m) of waypoints on the descend, "
                                          "push, retract and lift.", lo=0.0, lo_open=True)
    transit_step: float = setting(0.03, "Largest spacing (m) of waypoints on the transit above "
                                        "the table.", lo=0.0, lo_open=True)
    push_speed: float = setting(0.05, "Pusher tip speed along the stroke (m/s; quasi-static "
                                      "pushing).", lo=0.005, hi=0.5)
    vertical_speed: float = setting(0.10, "Pusher tip speed going down to and up from the push "
                                          "height (m/s).", lo=0.01, hi=2.0)
    transit_speed: float = setting(0.20, "Pusher tip speed on the transit above the table "
                                         "between pushes (m/s).", lo=0.01, hi=2.0)
    velocity_scale: float = setting(0.5, "Safety factor: joints move at most this fraction of "
                                         "their URDF velocity limit.", lo=0.05, hi=1.0)
    min_segment_time: float = setting(0.02, "Shortest time between two waypoints (s).", lo=0.0,
                                      lo_open=True)

    def __post_init__(self):
        check_config(self)
