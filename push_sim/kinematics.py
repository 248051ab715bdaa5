"""Baxter arm kinematics and push trajectories, independent of the simulator (no rclpy, no physics).

pybullet serves here only as a kinematics library: :class:`BaxterKinematics` loads the robot model
(push_sim.baxter_model: the installed baxter.urdf plus the pusher rod) into its OWN DIRECT client,
never steps it, and answers inverse and forward kinematics. Inputs and outputs are plain arrays:
Cartesian points in the world frame (= Baxter's ``base`` frame) and joint vectors in the order of
:attr:`BaxterKinematics.joint_names`, so a real Baxter's joint trajectory controller would get the
same trajectory as the simulator.

The controlled point is the end of the pusher rod (``<arm>_pusher_tip``), kept pointing straight
down (rod axis along -z). IK is pybullet's null-space ``calculateInverseKinematics`` (joint limits,
rest pose) followed by damped-least-squares refinement rounds from that solution, seeded from the
previous waypoint; every solution is then checked with forward kinematics: a tip position error
above ``position_tolerance`` (1 cm), a tilt above ``orientation_tolerance`` (0.1 rad), a joint
outside its limits or a jump above ``max_joint_step`` between neighbouring waypoints is a failure.

Shapes: points [3] or [P, 3] (m, world frame), joint vectors [J] or [P, J] (rad), J = 7.
"""
from __future__ import annotations

import logging
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from push_common.geometry import MAX_PUSH_ANGLE, push_stroke
from push_common.quiet import quiet_c
from push_common.settings import setting
from push_common.world_config import PusherSpec, PushPlanConfig, check_config
from push_sim import baxter_model

with quiet_c():  # pybullet's start-up banner goes to the log, not the terminal
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

_LOG = logging.getLogger(__name__)

STATUS_IK_FAILED = "ik_failed"
STATUS_OUT_OF_WORKSPACE = "out_of_workspace"

# Baxter's "neutral" arm pose (rad), the null-space rest pose of the IK.
NEUTRAL = {
    "right": (0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0),
    "left": (0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0),
}


class PlanningError(ValueError):
    """A push cannot be planned. ``status`` is STATUS_IK_FAILED or STATUS_OUT_OF_WORKSPACE;
    ``waypoint`` (index), ``label`` and ``error`` (m or rad, by how much) say where and why."""

    def __init__(self, message: str, status: str, waypoint: Optional[int] = None,
                 label: str = "", error: float = float("nan")):
        super().__init__(message)
        self.status = status
        self.waypoint = waypoint
        self.label = label
        self.error = error


def check_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, names: Sequence[str],
                 unit: str, status: str, waypoint: Optional[int] = None, label: str = "") -> None:
    """PlanningError(``status``) naming the first joint of ``q`` [J] outside [lower, upper]
    (1e-9 slack) and by how much (``unit``: rad or m)."""
    bad = (q < lower - 1e-9) | (q > upper + 1e-9)
    if np.any(bad):
        k = int(np.argmax(bad))
        err = float(max(lower[k] - q[k], q[k] - upper[k]))
        raise PlanningError(f"{names[k]} = {q[k]:.3f} {unit} is outside [{lower[k]:.3f}, "
                            f"{upper[k]:.3f}] by {err:.3f} {unit}", status, waypoint, label, err)


def close_bullet(client: BulletClient, tmp: tempfile.TemporaryDirectory) -> None:
    """Disconnect a pybullet client (already gone is fine) and delete its temporary files."""
    try:
        client.disconnect()
    except pybullet.error:
        pass
    tmp.cleanup()


@dataclass(frozen=True)
class Workspace:
    """Cartesian safety envelope of the pusher tip: an axis-aligned box in the world frame (m).

    The default covers the tabletop in front of the right arm from 1 cm above the default table
    up to 0.30 m; every waypoint outside it is refused before any IK is tried.
    """

    x: tuple[float, float] = setting((0.40, 0.90), "[x_min, x_max] of the pusher tip's safety "
                                                   "envelope (m, world; right arm, mirrored for "
                                                   "the left).")
    y: tuple[float, float] = setting((-0.75, 0.25), "[y_min, y_max] of the envelope (m).")
    z: tuple[float, float] = setting((-0.19, 0.30), "[z_min, z_max] of the envelope (m).")

    def __post_init__(self):
        check_config(self)
        for axis in "xyz":
            lo, hi = getattr(self, axis)
            if not lo < hi:
                raise ValueError(f"Workspace.{axis} must be (low, high) with low < high, got "
                                 f"{(lo, hi)}")

    def violation(self, point: Sequence[float]) -> Optional[str]:
        """None if ``point`` [3] is inside, else which bound it crosses and by how much."""
        for i, axis in enumerate("xyz"):
            lo, hi = getattr(self, axis)
            v = float(point[i])
            if v < lo:
                return f"{axis} = {v:.3f} < {lo:.3f} by {lo - v:.3f} m"
            if v > hi:
                return f"{axis} = {v:.3f} > {hi:.3f} by {v - hi:.3f} m"
        return None

    def distance_outside(self, point: Sequence[float]) -> float:
        """How far (m) ``point`` lies outside the envelope (0 inside)."""
        lo = np.array([self.x[0], self.y[0], self.z[0]])
        hi = np.array([self.x[1], self.y[1], self.z[1]])
        p = np.asarray(point, dtype=float)
        return float(np.linalg.norm(np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)))

    def mirrored(self) -> "Workspace":
        """The envelope mirrored about y = 0 (for the left arm)."""
        return Workspace(self.x, (-self.y[1], -self.y[0]), self.z)


@dataclass(frozen=True)
class KinematicsConfig:
    """IK settings and the tolerances of the forward-kinematics check."""

    arm: str = setting("right", "Which arm pushes: 'right' or 'left' (the workspace is mirrored "
                                "about y = 0 for the left arm).", choices=baxter_model.ARMS)
    position_tolerance: float = setting(0.01, "Largest accepted tip position error (m) of an IK "
                                              "solution (the FK check).", lo=0.0005, hi=0.05)
    orientation_tolerance: float = setting(0.1, "Largest accepted tilt of the pusher from "
                                                "vertical (rad).", lo=0.0, lo_open=True)
    residual: float = setting(1e-4, "IK refinement stops once the tip is this close (m).",
                              lo=0.0, lo_open=True)
    null_space_iterations: int = setting(100, "Iterations of the null-space IK call.", lo=1)
    refine_rounds: int = setting(10, "Damped-least-squares refinement calls at most.", lo=0)
    max_joint_step: float = setting(0.5, "Largest joint change (rad) between neighbouring "
                                         "Cartesian waypoints; more means the solver jumped to "
                                         "another branch.", lo=0.0, lo_open=True)
    yaw_candidates: tuple[float, ...] = setting(
        (-math.pi / 2, math.pi, math.pi / 2, 0.0),
        "Gripper yaws (rad, about world z) tried in order for a whole push; the pusher rod is "
        "round, so the yaw is free, but one push keeps one yaw.")

    def __post_init__(self):
        check_config(self)


@dataclass
class Waypoint:
    """A Cartesian target of the pusher tip: ``label`` is the phase (lift, transit, approach,
    descend, push, retract); ``position`` [3] world frame, m."""

    label: str
    position: np.ndarray


@dataclass
class JointTrajectory:
    """A timed joint trajectory of one arm.

    Attributes:
        joint_names: J names. times: [P] s from start (strictly increasing, > 0).
        positions: [P, J] rad. labels: P waypoint labels. tip_points: [P, 3] commanded tip
        positions (m). yaw: the gripper yaw used (rad).
    """

    joint_names: list[str]
    times: np.ndarray
    positions: np.ndarray
    labels: list[str]
    tip_points: np.ndarray
    yaw: float

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if len(self.times) else 0.0


def _segment(label: str, a, b, step: float, include_start: bool = False) -> list[Waypoint]:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = max(1, int(math.ceil(np.linalg.norm(b - a) / step - 1e-9)))
    first = 0 if include_start else 1
    return [Waypoint(label, a + (b - a) * k / n) for k in range(first, n + 1)]


class BaxterKinematics:
    """IK and FK of one Baxter arm in a private pybullet DIRECT client (module docstring)."""

    def __init__(self, config: KinematicsConfig = KinematicsConfig(),
                 pusher: PusherSpec = PusherSpec()):
        self.config = config
        self.pusher = pusher
        self._tmp = tempfile.TemporaryDirectory(prefix="push_sim_kin_")
        urdf = baxter_model.prepare_urdf(Path(self._tmp.name), pusher)
        with quiet_c():  # connecting prints argv[0]=
            self.client = BulletClient(connection_mode=pybullet.DIRECT)
        c = self.client
        with quiet_c():  # the importer's warnings (no inertial data for link ...) to the log
            self.robot = c.loadURDF(str(urdf), useFixedBase=True,
                                    flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        joints, links, movable = {}, {}, []
        for j in range(c.getNumJoints(self.robot)):
            info = c.getJointInfo(self.robot, j)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
            if info[2] != pybullet.JOINT_FIXED:
                movable.append(j)
        self.joint_names = baxter_model.arm_joint_names(config.arm)
        self._arm = [joints[n] for n in self.joint_names]
        self._tip = links[baxter_model.pusher_tip_link(config.arm)]
        self._dof_index = [movable.index(j) for j in self._arm]
        info = [c.getJointInfo(self.robot, j) for j in self._arm]
        self.lower = np.array([i[8] for i in info])
        self.upper = np.array([i[9] for i in info])
        self.velocity = np.array([i[11] for i in info])
        self.rest = np.array(NEUTRAL[config.arm])
        lower, upper, ranges, rest = [], [], [], []
        for j in movable:
            i = c.getJointInfo(self.robot, j)
            if j in self._arm:
                k = self._arm.index(j)
                lower.append(self.lower[k]), upper.append(self.upper[k])
                ranges.append(self.upper[k] - self.lower[k]), rest.append(self.rest[k])
            else:
                lower.append(i[8]), upper.append(i[9])
                ranges.append(max(i[9] - i[8], 1e-3)), rest.append(0.0)
        self._null_space = dict(lowerLimits=lower, upperLimits=upper, jointRanges=ranges,
                                restPoses=rest)

    def close(self) -> None:
        close_bullet(self.client, self._tmp)

    # --- forward kinematics -------------------------------------------------------------------
    def _set(self, q) -> None:
        for j, v in zip(self._arm, q):
            self.client.resetJointState(self.robot, j, float(v), 0.0)

    def fk(self, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Pusher tip position [3] (m) and orientation [3, 3] (world frame) at joints ``q`` [J]."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (len(self._arm),) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be {len(self._arm)} finite joint positions, got {q.tolist()}")
        self._set(q)
        state = self.client.getLinkState(self.robot, self._tip, computeForwardKinematics=True)
        rot = np.array(self.client.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.array(state[4]), rot

    @staticmethod
    def tilt(rot: np.ndarray) -> float:
        """Angle (rad) between the pusher axis (tip frame +z) and straight down."""
        return float(math.acos(float(np.clip(-rot[2, 2], -1.0, 1.0))))

    def verify(self, q: Sequence[float], position: Sequence[float]) -> tuple[float, float]:
        """Check a solution with FK; returns (position error m, tilt rad).

        Raises PlanningError(STATUS_IK_FAILED) when the position error exceeds
        ``position_tolerance``, the tilt ``orientation_tolerance``, or a joint is out of limits.
        """
        q = np.asarray(q, dtype=float)
        target = np.asarray(position, dtype=float)
        check_limits(q, self.lower, self.upper, self.joint_names, "rad", STATUS_IK_FAILED)
        pos, rot = self.fk(q)
        err = float(np.linalg.norm(pos - target))
        tilt = self.tilt(rot)
        tol = self.config
        if err > tol.position_tolerance:
            raise PlanningError(f"FK position error {err:.4f} m > tolerance "
                                f"{tol.position_tolerance:.4f} m (reached "
                                f"{np.round(pos, 3).tolist()})", STATUS_IK_FAILED, error=err)
        if tilt > tol.orientation_tolerance:
            raise PlanningError(f"pusher tilted {tilt:.3f} rad > tolerance "
                                f"{tol.orientation_tolerance:.3f} rad", STATUS_IK_FAILED,
                                error=tilt)
        return err, tilt

    # --- inverse kinematics -------------------------------------------------------------------
    def ik(self, position: Sequence[float], yaw: float,
           seed: Optional[Sequence[float]] = None) -> np.ndarray:
        """Joints [J] that put the tip at ``position`` [3], pointing down with gripper ``yaw``.

        Raises PlanningError(STATUS_IK_FAILED) with the remaining error when FK verification fails.
        """
        target = [float(v) for v in position]
        if len(target) != 3 or not all(math.isfinite(v) for v in target):
            raise ValueError(f"position must be 3 finite numbers, got {position!r}")
        c, cfg = self.client, self.config
        orn = c.getQuaternionFromEuler([math.pi, 0.0, float(yaw)])
        self._set(self.rest if seed is None else seed)
        sol = c.calculateInverseKinematics(self.robot, self._tip, target, orn,
                                           maxNumIterations=cfg.null_space_iterations,
                                           residualThreshold=cfg.residual * 0.1,
                                           **self._null_space)
        q = np.array([sol[i] for i in self._dof_index])
        for _ in range(cfg.refine_rounds):
            self._set(q)
            pos = np.array(c.getLinkState(self.robot, self._tip, computeForwardKinematics=True)[4])
            if np.linalg.norm(pos - target) < cfg.residual:
                break
            sol = c.calculateInverseKinematics(self.robot, self._tip, target, orn,
                                               maxNumIterations=100, residualThreshold=1e-6)
            q = np.array([sol[i] for i in self._dof_index])
        # Refinement ignores limits: clip, then let the FK check judge the clipped solution.
        q = np.clip(q, self.lower, self.upper)
        self.verify(q, target)
        return q

    def solve_path(self, waypoints: Sequence[Waypoint], yaw: float,
                   seed: Sequence[float]) -> np.ndarray:
        """IK for each waypoint in turn, seeded from the previous solution: [P, J].

        Raises PlanningError naming the first waypoint that fails and by how much.
        """
        q_prev = np.asarray(seed, dtype=float)
        out = []
        for k, wp in enumerate(waypoints):
            try:
                q = self.ik(wp.position, yaw, q_prev)
            except PlanningError as exc:
                raise PlanningError(f"waypoint {k} ({wp.label}) at "
                                    f"{np.round(wp.position, 3).tolist()}: {exc}",
                                    STATUS_IK_FAILED, k, wp.label, exc.error) from None
            jump = float(np.max(np.abs(q - q_prev)))
            if k > 0 and jump > self.config.max_joint_step:
                raise PlanningError(f"waypoint {k} ({wp.label}) at "
                                    f"{np.round(wp.position, 3).tolist()}: joint jump {jump:.3f}"
                                    f" rad > {self.config.max_joint_step:.3f} rad from the "
                                    "previous waypoint", STATUS_IK_FAILED, k, wp.label, jump)
            out.append(q)
            q_prev = q
        return np.array(out).reshape(len(waypoints), len(self._arm))


def push_waypoints(pose_before: Sequence[float], action: Sequence[float],
                   tip_start: Sequence[float], box_size: Sequence[float], table_height: float,
                   config: PushPlanConfig = PushPlanConfig(), pusher_radius: float = 0.01,
                   tip_start_reachable: bool = True) -> list[Waypoint]:
    """Cartesian tip waypoints of one push (world frame).

    The tip lifts vertically to the transit height (box top + clearance) if it is lower, moves
    straight at that height to above the pre-contact point (or, when its start lies outside the
    workspace, ``tip_start_reachable=False``, goes there in one joint-space move: label
    'approach'), descends to the push height, pushes along the direction (from the stroke's
    start through its touch to its end: push_common.geometry.push_stroke, the rod's axis one
    radius outside the face, so that its surface touches the face at the contact point) and
    retracts vertically to the transit height.

    Args:
        pose_before: [3] box pose. action: [3] (s, alpha, L) (push_common.geometry).
        tip_start: [3] where the tip is now.
    """
    pose = np.asarray(pose_before, dtype=float).reshape(1, 3)
    act = np.asarray(action, dtype=float).reshape(1, 3)
    half = (box_size[0] / 2.0, box_size[1] / 2.0)
    stroke = push_stroke(pose, act, half, pusher_radius, config.standoff)
    start_xy = stroke["start"][0]
    end_xy = stroke["end"][0]
    z_push = table_height + (config.push_height if config.push_height is not None
                             else box_size[2] / 2.0)
    z_transit = table_height + box_size[2] + config.clearance
    above_start = np.array([start_xy[0], start_xy[1], z_transit])
    bottom_start = np.array([start_xy[0], start_xy[1], z_push])
    bottom_end = np.array([end_xy[0], end_xy[1], z_push])
    above_end = np.array([end_xy[0], end_xy[1], z_transit])
    tip = np.asarray(tip_start, dtype=float)
    waypoints: list[Waypoint] = []
    if not tip_start_reachable:
        waypoints.append(Waypoint("approach", above_start))
    else:
        if tip[2] < z_transit - 1e-3:
            lifted = np.array([tip[0], tip[1], z_transit])
            waypoints += _segment("lift", tip, lifted, config.cartesian_step)
            tip = lifted
        waypoints += _segment("transit", tip, above_start, config.transit_step)
    waypoints += _segment("descend", above_start, bottom_start, config.cartesian_step)
    waypoints += _segment("push", bottom_start, bottom_end, config.cartesian_step)
    waypoints += _segment("retract", bottom_end, above_end, config.cartesian_step)
    return waypoints


def time_trajectory(positions: np.ndarray, tips: np.ndarray, labels: Sequence[str],
                    q_start: np.ndarray, tip_start: np.ndarray, velocity_limits: np.ndarray,
                    config: PushPlanConfig = PushPlanConfig()) -> np.ndarray:
    """Times from start [P] (s) of the waypoints [P, J]: every segment lasts long enough for each
    joint to stay within ``velocity_scale`` x its limit and for the tip to keep its phase's speed.
    """
    speeds = {"push": config.push_speed, "descend": config.vertical_speed,
              "retract": config.vertical_speed, "lift": config.vertical_speed,
              "transit": config.transit_speed}
    q_prev, tip_prev = np.asarray(q_start, float), np.asarray(tip_start, float)
    vmax = np.asarray(velocity_limits, float) * config.velocity_scale
    t, times = 0.0, []
    for q, tip, label in zip(positions, tips, labels):
        dt = float(np.max(np.abs(q - q_prev) / vmax))
        if label in speeds:
            dt = max(dt, float(np.linalg.norm(tip - tip_prev)) / speeds[label])
        t += max(dt, config.min_segment_time)
        times.append(t)
        q_prev, tip_prev = q, tip
    return np.array(times)


def plan_push(kin: BaxterKinematics, pose_before: Sequence[float], action: Sequence[float],
              q_start: Sequence[float], box_size: Sequence[float],
              table_height: float, config: PushPlanConfig = PushPlanConfig(),
              workspace: Workspace = Workspace()) -> JointTrajectory:
    """Plan one push: waypoints (push_waypoints), workspace check, IK with FK check, timing.

    Args:
        kin: the arm's kinematics. pose_before: [3] box pose. action: [3] (s, alpha, L)
            (push_common.geometry): |alpha| <= MAX_PUSH_ANGLE, L > 0.
        q_start: [J] the arm's joints now.
    Returns:
        JointTrajectory starting after q_start.
    Raises:
        ValueError for a malformed push; PlanningError (a ValueError) when a waypoint lies
        outside ``workspace`` or has no IK solution, naming the waypoint and by how much.
    """
    act = np.asarray(action, dtype=float).reshape(-1)
    pose = np.asarray(pose_before, dtype=float).reshape(-1)
    if act.shape != (3,) or pose.shape != (3,):
        raise ValueError(f"pose_before and action must have 3 values, got {pose.tolist()}, "
                         f"{act.tolist()}")
    if not (np.all(np.isfinite(act)) and np.all(np.isfinite(pose))):
        raise ValueError("pose_before and action must be finite")
    if abs(act[1]) > MAX_PUSH_ANGLE + 1e-9:
        raise ValueError(f"push angle {math.degrees(act[1]):.1f} deg is more than "
                         f"{math.degrees(MAX_PUSH_ANGLE):.0f} deg off the face's normal")
    if not act[2] > 0.0:
        raise ValueError(f"push_length must be > 0 m, got {act[2]!r}")
    q_start = np.asarray(q_start, dtype=float)
    tip_start, _ = kin.fk(q_start)
    waypoints = push_waypoints(pose, act, tip_start, box_size, table_height,
                               config, kin.pusher.radius,
                               tip_start_reachable=workspace.violation(tip_start) is None)
    for k, wp in enumerate(waypoints):
        why = workspace.violation(wp.position)
        if why:
            raise PlanningError(f"waypoint {k} ({wp.label}) at "
                                f"{np.round(wp.position, 3).tolist()} is outside the workspace: "
                                f"{why}", STATUS_OUT_OF_WORKSPACE, k, wp.label,
                                workspace.distance_outside(wp.position))
    failures: list[PlanningError] = []
    for yaw in kin.config.yaw_candidates:
        try:
            q = kin.solve_path(waypoints, yaw, q_start)
        except PlanningError as exc:
            failures.append((yaw, exc))
            continue
        tips = np.array([wp.position for wp in waypoints])
        labels = [wp.label for wp in waypoints]
        times = time_trajectory(q, tips, labels, q_start, tip_start, kin.velocity, config)
        return JointTrajectory(list(kin.joint_names), times, q, labels, tips, float(yaw))
    yaw, best = max(failures, key=lambda f: (f[1].waypoint or 0, -f[1].error))
    yaws = ", ".join(f"{math.degrees(y):.0f}" for y in kin.config.yaw_candidates)
    raise PlanningError(f"no IK solution: {best} (best of gripper yaws {yaws} deg: "
                        f"{math.degrees(yaw):.0f} deg got furthest)",
                        STATUS_IK_FAILED, best.waypoint, best.label, best.error)
