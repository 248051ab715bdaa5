"""Random-push data collection: what to push next and when to reset the box (pure, seeded).

The paper's data collection: the robot applies random pushes to the box and periodically puts it
back to a start location. :class:`CollectionPlan` decides, and ``collector_node`` carries it out
over ``/push_command``, ``/push_result`` and ``/sim/reset_box``.

* **Push** (a general point push, push_common.geometry: ``[s, alpha, L]``): the perimeter
  coordinate s uniform in [0, 4) (each face equally often, the contact uniform along it), the
  angle alpha uniform in [-max_push_angle, max_push_angle] (or, with ``through_centre``, the
  angle whose push line passes through the box centre, so that the nominal box does not turn,
  as in the paper's simulation), the length L uniform in ``push_length_range``; drawn again
  until feasible (rejection sampling, so the accepted pushes stay uniform over the feasible
  set). Feasible: the box centre moved by L along the push direction (an upper bound of where
  it goes) stays inside ``workspace`` shrunk by ``margin`` and outside every ``avoid`` region.
* **Reset** (``/sim/reset_box``): to a pose drawn uniformly in ``start_region`` (or, with
  ``cover_evenly``, anywhere in ``workspace``), yaw uniform in ``theta_range``, never with the
  centre in an ``avoid`` region and always with the box entirely on ``table``. When: at the start,
  every ``reset_every`` successful pushes, when the box left ``workspace`` or entered an ``avoid``
  region, when a push failed for reach (IK or out of the arm's workspace), fell off the table or
  could not be executed, and when no feasible push exists.

Protocols (:func:`protocol_config`, collector_node's ``protocol``):

* ``start_region`` (the default): resets every ``reset_every`` pushes to a pose anywhere in the
  box workspace, any yaw.
* ``even``: the same with ``cover_evenly`` (reset poses over the whole workspace, grown by 5 cm).
* ``paper``: the paper's data collection (its video: random pushes, and every so often the box
  is put back at one start location): resets every ``reset_every`` pushes to within 1 cm of the
  world's initial box pose, at its yaw, so that the data thins out with distance from there.

Regions are (x_min, x_max, y_min, y_max) in metres, world frame. Defaults come from
push_common.world_config.WorldConfig (box workspace, table, box size) of the chosen world.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from push_common.geometry import MAX_PUSH_ANGLE, centre_angle, push_direction, wrap_angle
from push_common.region import Region, check_region
from push_common.settings import setting
from push_common.status import (  # noqa: F401 (the collector's codes)
    STATUS_BOX_OFF_TABLE,
    STATUS_BUSY,
    STATUS_DUPLICATE,
    STATUS_EXECUTION_FAILED,
    STATUS_IK_FAILED,
    STATUS_NAMES,
    STATUS_OUT_OF_WORKSPACE,
    STATUS_SUCCESS,
    status_name,
)
from push_common.world_config import WorldConfig, check_config

_WORLD = WorldConfig()
# Failures after which the box is put back, and the reset reason they give.
RESET_AFTER = {STATUS_IK_FAILED: "reach", STATUS_OUT_OF_WORKSPACE: "reach",
               STATUS_BOX_OFF_TABLE: "box_off_table", STATUS_EXECUTION_FAILED: "execution_failed"}


def _rect(r) -> Region:
    return (r.x[0], r.x[1], r.y[0], r.y[1])


def _grow(r: Region, d: float) -> Region:
    return (r[0] - d, r[1] + d, r[2] - d, r[3] + d)


def inside(r: Region, x: float, y: float, margin: float = 0.0) -> bool:
    return r[0] + margin <= x <= r[1] - margin and r[2] + margin <= y <= r[3] - margin


def regions_from_flat(values: Sequence[float]) -> list[Region]:
    """[x0, x1, y0, y1, x0, x1, ...] (a ROS double array) -> regions; ValueError if malformed."""
    values = list(values)
    if len(values) % 4:
        raise ValueError(f"avoid regions need 4 numbers each (x_min, x_max, y_min, y_max), got "
                         f"{len(values)} numbers")
    return [check_region(values[4 * i:4 * i + 4], f"avoid region {i}")
            for i in range(len(values) // 4)]


@dataclass
class CollectionConfig:
    """Settings of a random-push collection (``collector_node`` declares each as a parameter of
    the same name; ``avoid`` is its ``avoid_regions``). Regions are [x_min, x_max, y_min, y_max]
    (m, world frame)."""

    pushes: int = setting(300, "Successful pushes to collect.", lo=1, hi=10**7)
    push_length_range: tuple = setting((0.01, 0.07), "[shortest, longest] pusher travel after "
                                       "contact (m), drawn uniformly; equal values: a fixed "
                                       "length.", lo=0.001, hi=0.5)
    max_push_angle: float = setting(math.radians(70.0), "Largest angle of a push from the face's "
                                    "inward normal (rad), drawn uniformly in [-it, it].",
                                    lo=0.0, hi=MAX_PUSH_ANGLE)
    reset_every: int = setting(10, "Put the box back after this many successful pushes (0: only "
                                   "when needed).", lo=0, hi=10**6)
    start_region: Region = setting(_rect(_WORLD.box_workspace), "Where reset poses are drawn "
                                                                "(box centre).")
    workspace: Region = setting(_grow(_rect(_WORLD.box_workspace), 0.05),
                                "Where the box may be; leaving it triggers a reset.")
    table: Region = setting(_rect(_WORLD.table_rectangle), "The table top; a reset pose keeps "
                                                           "the whole box on it.")
    cover_evenly: bool = setting(False, "Draw reset poses uniformly over the workspace instead "
                                        "of the start region.")
    avoid: list = field(default_factory=list)  # regions where no push starts or ends (lesions)
    theta_range: tuple = setting((-math.pi, math.pi), "[low, high] of the reset yaw (rad).")
    box_size: tuple = setting((_WORLD.box_size[0], _WORLD.box_size[1]),
                              "[size_x, size_y] of the box (m).", lo=0.0, lo_open=True)
    margin: float = setting(0.0, "Metres a push's predicted end keeps from the workspace edge.",
                            lo=0.0, hi=0.49)
    max_tries: int = setting(200, "Angle samples before a state counts as having no feasible "
                                  "push.", lo=1)
    through_centre: bool = setting(False, "Every push's line passes through the box centre (the "
                                          "angle follows from the contact point; see "
                                          "push_common.geometry.centre_angle), so that the "
                                          "nominal box does not turn.")

    def validate(self) -> None:
        """Check every setting, then the regions and the reset poses; raise ValueError naming
        the bad value."""
        check_config(self)
        lo, hi = self.push_length_range
        if not lo <= hi:
            raise ValueError(f"push_length_range must be [shortest, longest] with shortest <= "
                             f"longest, got {self.push_length_range}")
        for name in ("start_region", "workspace", "table"):
            setattr(self, name, check_region(getattr(self, name), name))
        self.avoid = [check_region(r, "avoid region") for r in self.avoid]
        if not self.theta_range[0] <= self.theta_range[1]:
            raise ValueError(f"theta_range must be (low, high) with low <= high, "
                             f"got {self.theta_range}")
        name = "workspace" if self.cover_evenly else "start_region"
        region = self.workspace if self.cover_evenly else self.start_region
        probe = np.random.default_rng(0)
        if not any(self._reset_ok(self._draw_pose(probe, region)) for _ in range(2000)):
            raise ValueError(f"no reset pose possible: {name} {region} lies outside the table "
                             f"{self.table} or inside the avoided regions {self.avoid}")

    def _draw_pose(self, rng: np.random.Generator, region: Region) -> np.ndarray:
        return np.array([rng.uniform(region[0], region[1]), rng.uniform(region[2], region[3]),
                         wrap_angle(rng.uniform(*self.theta_range))])

    def _reset_ok(self, pose: np.ndarray) -> bool:
        if any(inside(r, pose[0], pose[1]) for r in self.avoid):
            return False
        a, b = self.box_size[0] / 2, self.box_size[1] / 2
        c, s = math.cos(pose[2]), math.sin(pose[2])
        corners = [(pose[0] + c * x - s * y, pose[1] + s * x + c * y)
                   for x, y in ((a, b), (-a, b), (-a, -b), (a, -b))]
        return all(inside(self.table, x, y, 0.005) for x, y in corners)


@dataclass
class CollectionStats:
    """Counts of a collection run."""

    successes: int = 0
    commands: int = 0
    failures: Counter = field(default_factory=Counter)   # status name -> count
    resets: Counter = field(default_factory=Counter)     # reason -> count
    consecutive_failures: int = 0

    def line(self, target: int, elapsed_s: float) -> str:
        """One progress line: pushes done of ``target``, failures, resets, rate and ETA."""
        rate = 60.0 * self.successes / elapsed_s if elapsed_s > 0 else 0.0
        fails = ", ".join(f"{k} {v}" for k, v in sorted(self.failures.items())) or "none"
        resets = ", ".join(f"{k} {v}" for k, v in sorted(self.resets.items())) or "none"
        left = max(target - self.successes, 0)
        eta = (f", ETA {format_duration(60.0 * left / rate)}" if rate > 0 and left else "")
        return (f"pushes {self.successes}/{target} ok of {self.commands} sent; failures: "
                f"{fails}; resets: {resets}; {rate:.1f} successful pushes/min{eta}")


def format_duration(seconds: float) -> str:
    """``m:ss`` (``h:mm:ss`` from an hour on)."""
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class CollectionPlan:
    """The collection's decisions, seeded: same seed and same results give the same commands.

    Args:
        config: a validated :class:`CollectionConfig`.
        rng: numpy Generator (``numpy.random.default_rng(seed)``).
    """

    def __init__(self, config: CollectionConfig, rng: np.random.Generator):
        config.validate()
        self.cfg = config
        self.rng = rng
        self.stats = CollectionStats()
        self.since_reset = 0

    @property
    def done(self) -> bool:
        return self.stats.successes >= self.cfg.pushes

    # -- resets --------------------------------------------------------------------------------
    def reset_pose(self) -> np.ndarray:
        """[3] a reset pose [x, y, theta] (world frame) satisfying the config."""
        region = self.cfg.workspace if self.cfg.cover_evenly else self.cfg.start_region
        for _ in range(10000):
            pose = self.cfg._draw_pose(self.rng, region)
            if self.cfg._reset_ok(pose):
                return pose
        raise RuntimeError(f"no reset pose found in {region} after 10000 draws")

    def reset_done(self, reason: str) -> None:
        self.stats.resets[reason] += 1
        self.since_reset = 0

    def reset_reason(self, pose: Sequence[float]) -> Optional[str]:
        """Why the box must be put back before the next push from ``pose`` (None: it need not)."""
        x, y = float(pose[0]), float(pose[1])
        if not all(math.isfinite(float(v)) for v in pose):
            return "unknown_pose"
        if not inside(self.cfg.workspace, x, y):
            return "left_workspace"
        if any(inside(r, x, y) for r in self.cfg.avoid):
            return "in_avoided_region"
        if self.cfg.reset_every and self.since_reset >= self.cfg.reset_every:
            return "scheduled"
        return None

    # -- pushes --------------------------------------------------------------------------------
    @property
    def half_extents(self) -> tuple[float, float]:
        return (self.cfg.box_size[0] / 2.0, self.cfg.box_size[1] / 2.0)

    def feasible(self, pose: Sequence[float], direction: Sequence[float], length: float) -> bool:
        """Whether pushing from ``pose`` along box-frame unit ``direction`` [2] for ``length``
        metres may be chosen."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        dx, dy = c * direction[0] - s * direction[1], s * direction[0] + c * direction[1]
        ex, ey = pose[0] + length * dx, pose[1] + length * dy
        if not inside(self.cfg.workspace, ex, ey, self.cfg.margin):
            return False
        return not any(inside(r, ex, ey) for r in self.cfg.avoid)

    def next_action(self, pose: Sequence[float]) -> Optional[np.ndarray]:
        """[3] (s, alpha, L) in the box frame (push_common.geometry), or None if none is
        feasible."""
        lo, hi = self.cfg.push_length_range
        for _ in range(self.cfg.max_tries):
            s = self.rng.uniform(0.0, 4.0)
            alpha = self.rng.uniform(-self.cfg.max_push_angle, self.cfg.max_push_angle)
            length = self.rng.uniform(lo, hi) if hi > lo else lo
            if self.cfg.through_centre:
                alpha = float(centre_angle([s], self.half_extents)[0])
            face = min(int(s), 3)
            direction = push_direction([face], [alpha])[0]
            if self.feasible(pose, direction, length):
                return np.array([s, alpha, length])
        return None

    def record_result(self, success: bool, status: int) -> Optional[str]:
        """Count a PushResult; returns the reason to reset the box now (None: no reset needed)."""
        if success:
            self.stats.successes += 1
            self.stats.consecutive_failures = 0
            self.since_reset += 1
            return None
        self.stats.failures[status_name(status)] += 1
        self.stats.consecutive_failures += 1
        return RESET_AFTER.get(int(status))

    def record_timeout(self) -> str:
        """No result arrived in time; the box is put back (its pose is unknown)."""
        self.stats.failures["timeout"] += 1
        self.stats.consecutive_failures += 1
        return "timeout"


PROTOCOLS = ("start_region", "even", "paper")


def protocol_config(protocol: str, world: WorldConfig = _WORLD, **overrides) -> CollectionConfig:
    """A CollectionConfig for ``protocol`` (module docstring) in ``world``; ``overrides`` win.
    ValueError for an unknown protocol."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; the protocols are {list(PROTOCOLS)}")
    values = dict(start_region=_rect(world.box_workspace),
                  workspace=_grow(_rect(world.box_workspace), 0.05),
                  table=_rect(world.table_rectangle),
                  box_size=(world.box_size[0], world.box_size[1]))
    if protocol == "even":
        values["cover_evenly"] = True
    elif protocol == "paper":
        x, y, theta = world.initial_box_pose
        values["start_region"] = (x - 0.01, x + 0.01, y - 0.01, y + 0.01)
        values["theta_range"] = (float(theta), float(theta))
    values.update(overrides)
    return CollectionConfig(**values)
