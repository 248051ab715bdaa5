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
    rough patch      box centre in x 0.64 .. 0.72, y -0.30 .. -0.20 (noise on only): the far
                     half of the workspace's middle, so that a straight path from y = -0.45 to
                     y = -0.05 at x = 0.68 crosses it and one at x = 0.58 passes beside it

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


@dataclass(frozen=True)
class NoiseConfig:
    """Inherent, real uncertainty of the simulated pushes (all of it off when ``enabled`` is False).

    Attributes:
        enabled: the one switch; False gives a deterministic world (same commands, same poses).
        rough_patch: where the table is rough (box centre inside the rectangle at the start of a
            push). There, for each push, each of the box's four foot pads gets its own friction
            coefficient drawn uniformly from ``rough_friction``: the friction under the box is
            uneven and changes from push to push, so even a centred push rotates the box by an
            amount that is different every time. Outside the patch all pads have the nominal
            box-table friction.
        rough_friction: (low, high) of the pads' box-table friction in the patch (unitless).
        friction_jitter: relative standard deviation of a per-push factor (1 + N(0, s^2)),
            clipped to [1 - 3s, 1 + 3s], applied to every pad's friction and, independently, to
            the pusher-box friction, everywhere on the table.
        contact_noise: standard deviation (m) of a per-push planar offset of the whole robot
            relative to the table (per axis, clipped at 3 sigma): an unmodelled calibration
            error, so the pusher meets the box a few millimetres away from the commanded contact.
    """

    enabled: bool = True
    rough_patch: Rectangle = field(default_factory=lambda: Rectangle((0.64, 0.72), (-0.30, -0.20)))
    rough_friction: Interval = (0.1, 1.0)
    friction_jitter: float = 0.05
    contact_noise: float = 0.001

    def __post_init__(self):
        _check_interval("NoiseConfig.rough_friction", self.rough_friction)
        if self.rough_friction[0] <= 0.0:
            raise ValueError(f"rough_friction must be > 0, got {self.rough_friction!r}")
        if not 0.0 <= self.friction_jitter < 1.0 / 3.0:
            raise ValueError(f"friction_jitter must be in [0, 1/3), got {self.friction_jitter!r}")
        if not 0.0 <= self.contact_noise <= 0.02:
            raise ValueError(f"contact_noise must be in [0, 0.02] m, got {self.contact_noise!r}")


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
        noise: the inherent uncertainty (NoiseConfig).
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

    def __post_init__(self):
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
