"""mppi_node's goal state machine (pure: no rclpy, no messages).

One goal at a time, with the waypoints to pass on the way (a path from path_optimizer_node that
ends at the goal). Before every push the node asks :meth:`GoalTracker.decide` what to do from
the box's pose: the goal is reached, the push budget is used up, it should wait for waypoints,
or it should push towards a target (the next waypoint not yet passed, else the goal). After a
push it tells the tracker how the push ended (:meth:`GoalTracker.push_finished`), which says
whether the failed action is to be excluded or the planner should back off.

The rules' numbers (tolerances, push budget, waypoint wait, workspace, replan thresholds) are
those of :class:`push_planner.config.MPPINodeSettings`; the goal cost uses the planner's Q.
Times are the caller's monotonic clock, so the class is tested without waiting.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from push_common.geometry import wrap_angle
from push_planner.config import MPPINodeSettings, in_workspace
from push_planner.path_optimizer import in_rectangles

# What decide() says the planner does next.
REACHED = "reached"
BUDGET_EXHAUSTED = "budget_exhausted"
WAIT_FOR_WAYPOINTS = "wait_for_waypoints"
PUSH = "push"

# How a finished push changes what the planner may send next.
CLEAR_EXCLUSIONS = "clear_exclusions"   # it moved the box: excluded actions may work again
EXCLUDE_ACTION = "exclude_action"       # it failed: do not send that action again
BACK_OFF = "back_off"                   # another push was running: wait, then replan
BOX_LOST = "box_lost"                   # the box left the table: the goal is given up

# A waypoint path belongs to a goal when it ends within this distance of it (m).
PATH_END_TOLERANCE = 1e-3
# How long a PushBox goal that asks for planned waypoints waits for them when the node's
# wait_for_waypoints is 0 (s).
PLANNED_PATH_WAIT = 30.0


def _either(value, default):
    """A goal's own setting, else the node's."""
    return default if value is None else value


@dataclass(frozen=True)
class GoalOptions:
    """What a PushBox goal sets besides its target (0: the node's setting): waypoints
    ([3] arrays, None for one that could not be read), whether to plan them with
    path_optimizer_node, the push budget and the tolerances."""

    waypoints: tuple = ()
    plan_waypoints: bool = False
    push_budget: int = 0
    position_tolerance: float = 0.0
    angle_tolerance: float = 0.0


@dataclass
class GoalTask:
    """One goal and the waypoints to pass on the way."""

    goal: np.ndarray
    received: float                                # caller's clock when the goal arrived
    waypoints: list = field(default_factory=list)  # [3] arrays, the goal not included
    index: int = 0                                 # next waypoint
    pushes: int = 0                                # pushes that succeeded
    attempts: int = 0                              # pushes sent
    done: bool = False
    started: bool = False                          # the planner was reset for it
    # Per-goal settings (a PushBox goal's); None: the node's MPPINodeSettings.
    push_budget: Optional[int] = None
    position_tolerance: Optional[float] = None
    angle_tolerance: Optional[float] = None
    waypoint_wait: Optional[float] = None          # s to wait for planned waypoints
    follow_planned: bool = True                    # take paths from /planner/waypoints


@dataclass(frozen=True)
class Decision:
    """What to do from one pose: ``kind`` (REACHED, BUDGET_EXHAUSTED, WAIT_FOR_WAYPOINTS or
    PUSH), why (``message``, for REACHED and BUDGET_EXHAUSTED), the target to push towards and
    its waypoint index (-1: the goal), and the goal cost of the pose."""

    kind: str
    target: np.ndarray
    index: int
    cost: float
    pushes: int
    goal: np.ndarray
    message: str = ""

    def status_fields(self) -> dict:
        """The PlannerStatus fields every status of this decision carries."""
        return dict(goal=self.goal.tolist(), target=self.target.tolist(),
                    waypoint_index=self.index, pushes=self.pushes, cost=self.cost)


def pose_gap(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Distance (m) and absolute wrapped angle (rad) between two poses (x, y, theta)."""
    return float(np.hypot(*(a[:2] - b[:2]))), abs(float(wrap_angle(a[2] - b[2])))


def goal_cost(state: np.ndarray, goal: np.ndarray, q_diag: Sequence[float]) -> float:
    """(x - x_goal)^T Q (x - x_goal) with Q = diag(q_diag), the angle error wrapped."""
    e = np.asarray(state, float) - goal
    e[2] = wrap_angle(e[2])
    return float(np.sum(np.asarray(q_diag, float) * e * e))


def waypoints_for(goal: np.ndarray, points: list) -> list:
    """The waypoints of a path that ends at ``goal`` (within 1 mm), the goal left out; a path
    that ends elsewhere belongs to another goal and is not followed."""
    if not points or float(np.hypot(*(points[-1][:2] - goal[:2]))) > PATH_END_TOLERANCE:
        return []
    return list(points[:-1])


def waypoints_clear_of(points: list, rectangles) -> tuple[list, int]:
    """(the path without its waypoints inside ``rectangles`` [(x0, x1, y0, y1), ...], how many
    were dropped): a waypoint in a hazard is one the planner will not push the box onto (its
    hazard cost), and waiting to pass it would use up the goal's pushes. The last pose (the goal)
    is always kept."""
    if not rectangles or len(points) < 2:
        return list(points), 0
    inside = in_rectangles(np.array([p[:2] for p in points[:-1]], float), rectangles)
    kept = [p for p, bad in zip(points[:-1], inside) if not bad]
    return kept + [points[-1]], len(points) - 1 - len(kept)


class GoalTracker:
    """The goals, waypoints and pushes of one mppi_node (see the module docstring).

    Not thread-safe: the node calls it under its own lock.
    """

    def __init__(self, settings: Optional[MPPINodeSettings] = None,
                 q_diag: Sequence[float] = (1.5, 1.5, 0.01)):
        self.settings = settings or MPPINodeSettings()
        self.q_diag = tuple(q_diag)
        self.task: Optional[GoalTask] = None
        self.goals_received = 0        # numbers the goals in the status messages
        self._waypoints: list = []     # the last accepted path, goal included

    @property
    def active(self) -> bool:
        """A goal is being pursued."""
        return self.task is not None and not self.task.done

    # --- inputs -----------------------------------------------------------------------------
    def offer_goal(self, goal: Optional[np.ndarray], now: float,
                   options: Optional["GoalOptions"] = None) -> tuple[bool, str]:
        """A goal arrived (None: it had non-finite values or a zero quaternion), with a PushBox
        goal's ``options`` (None: a /goal_pose goal, the node's settings). Returns (accepted,
        the status message, which starts with "goal #k "). An accepted goal replaces the
        current one."""
        self.goals_received += 1
        k = self.goals_received
        why = self.refusal(goal, options)
        if why is not None:
            return False, f"goal #{k} refused: {why}"
        goal = np.asarray(goal, float)
        task = GoalTask(goal=goal, received=now)
        if options is None:
            task.waypoints = waypoints_for(goal, self._waypoints)
        else:
            task.push_budget = options.push_budget or None
            task.position_tolerance = options.position_tolerance or None
            task.angle_tolerance = options.angle_tolerance or None
            if options.waypoints:
                task.waypoints = [np.asarray(w, float) for w in options.waypoints]
                task.follow_planned, task.waypoint_wait = False, 0.0
            elif options.plan_waypoints:
                task.waypoint_wait = self.settings.wait_for_waypoints or PLANNED_PATH_WAIT
            else:
                task.follow_planned, task.waypoint_wait = False, 0.0
        self.task = task
        return True, (f"goal #{k} accepted: x={goal[0]:.3f} y={goal[1]:.3f} "
                      f"theta={goal[2]:.3f}")

    def refusal(self, goal: Optional[np.ndarray],
                options: Optional["GoalOptions"] = None) -> Optional[str]:
        """Why ``goal`` (with ``options``) cannot be taken, None when it can."""
        if goal is None or not np.all(np.isfinite(goal)):
            return "non-finite values or a zero quaternion"
        if not in_workspace(self.settings.workspace, goal[0], goal[1]):
            return (f"({goal[0]:.3f}, {goal[1]:.3f}) lies outside the workspace "
                    f"{self._workspace_text()}")
        if options is None:
            return None
        if options.push_budget < 0:
            return f"push_budget {options.push_budget} is negative (0: the node's)"
        for name in ("position_tolerance", "angle_tolerance"):
            v = getattr(options, name)
            if not math.isfinite(v) or v < 0:
                return f"{name} {v} must be finite and not negative (0: the node's)"
        for i, w in enumerate(options.waypoints):
            if w is None or not np.all(np.isfinite(w)):
                return f"waypoint {i} has non-finite values or a zero quaternion"
            if not in_workspace(self.settings.workspace, w[0], w[1]):
                return (f"waypoint {i} of {len(options.waypoints)} ({w[0]:.3f}, {w[1]:.3f}) "
                        f"lies outside the workspace {self._workspace_text()}")
        return None

    def offer_waypoints(self, points: list) -> Optional[str]:
        """A waypoint path arrived (its last pose is the goal it belongs to). Returns None when
        it is taken (the current goal follows it from its first waypoint, if it ends there), or
        why it is refused."""
        w = self.settings.workspace
        outside = [i for i, q in enumerate(points) if not in_workspace(w, q[0], q[1])]
        if outside:
            q = points[outside[0]]
            return (f"waypoints refused: waypoint {outside[0]} of {len(points)} "
                    f"({q[0]:.3f}, {q[1]:.3f}) lies outside the workspace "
                    f"{self._workspace_text()}; not followed")
        self._waypoints = list(points)
        task = self.task
        if task is not None and not task.done and task.follow_planned:
            task.waypoints = waypoints_for(task.goal, self._waypoints)
            task.index = 0
        return None

    def _workspace_text(self) -> str:
        x_min, x_max, y_min, y_max = self.settings.workspace
        return f"x [{x_min}, {x_max}], y [{y_min}, {y_max}]"

    # --- decisions --------------------------------------------------------------------------
    @staticmethod
    def start(task: GoalTask) -> bool:
        """True once per goal: the first time the planner works on it (reset the planner)."""
        if task.started:
            return False
        task.started = True
        return True

    def decide(self, task: GoalTask, pose: np.ndarray, now: float) -> Decision:
        """What the planner does from ``pose`` for ``task`` (the goal it took from
        :attr:`task`). A REACHED or BUDGET_EXHAUSTED decision ends the goal."""
        s = self.settings
        target, index = self._current_target(task, pose)
        pos_err, ang_err = pose_gap(pose, task.goal)
        gaps = f"position error {pos_err:.4f} m, angle error {ang_err:.3f} rad"

        def decision(kind: str, message: str = "") -> Decision:
            return Decision(kind, target, index, goal_cost(pose, task.goal, self.q_diag),
                            task.pushes, task.goal, message)

        position_tolerance = _either(task.position_tolerance, s.position_tolerance)
        angle_tolerance = _either(task.angle_tolerance, s.angle_tolerance)
        if index < 0 and pos_err <= position_tolerance and ang_err <= angle_tolerance:
            task.done = True
            return decision(REACHED, f"goal reached in {task.pushes} pushes: {gaps}")
        if task.attempts >= _either(task.push_budget, s.push_budget):
            task.done = True
            return decision(BUDGET_EXHAUSTED, f"push budget of {task.attempts} used up; {gaps}")
        wait = _either(task.waypoint_wait, s.wait_for_waypoints)
        if (not task.waypoints and task.attempts == 0 and wait > 0
                and now - task.received < wait):
            return decision(WAIT_FOR_WAYPOINTS)
        return decision(PUSH)

    def _current_target(self, task: GoalTask, pose: np.ndarray) -> tuple[np.ndarray, int]:
        """The waypoint to push towards and its index, else the goal with index -1.

        A waypoint is passed (and skipped for good) when the box is within waypoint_tolerance
        of it, or beyond it along the path: ahead of it in the direction of the next waypoint
        (the goal after the last). A box that went past a waypoint wide of it is not dragged
        back to it. The target is the first waypoint not passed that lies at least
        waypoint_lookahead from the box (0: the first not passed); when none does, the goal.
        With a look-ahead, aiming past a waypoint passes it: the waypoints before the target
        (every one, when the target is the goal) are skipped for good. Left unpassed, one the
        box had come within the look-ahead of became the target again as soon as the box was
        the look-ahead away from it (measured: an Algorithm 2 path that dipped 6 cm below the
        start held the box 8-14 cm from it, pushed back and forth, for 60 pushes; 2-6 of 60
        episodes of each Algorithm 2 planner in the studies).
        Once the box is nearer the goal than waypoint_lookahead, every waypoint is passed and
        the target is the goal: a path that zig-zags at its end (Algorithm 2's noise) leaves
        waypoints behind the box unpassed, and one of them 14 cm back would otherwise become
        the target each time the box came near the goal (measured: the main job's Algorithm
        2 run pushed the box round 3-6 cm from its goal for 36 pushes).
        """
        lookahead = self.settings.waypoint_lookahead
        if lookahead > 0.0 and float(np.hypot(*(task.goal[:2] - pose[:2]))) < lookahead:
            task.index = len(task.waypoints)
            return task.goal, -1
        while task.index < len(task.waypoints):
            wp = task.waypoints[task.index]
            nxt = (task.waypoints[task.index + 1] if task.index + 1 < len(task.waypoints)
                   else task.goal)
            off = pose[:2] - wp[:2]
            beyond = float(np.dot(off, nxt[:2] - wp[:2])) > 0.0
            if float(np.hypot(*off)) > self.settings.waypoint_tolerance and not beyond:
                break
            task.index += 1
        for i in range(task.index, len(task.waypoints)):
            wp = task.waypoints[i]
            if float(np.hypot(*(wp[:2] - pose[:2]))) >= lookahead:
                task.index = i
                return wp, i
        task.index = len(task.waypoints)
        return task.goal, -1

    def moved_while_planning(self, planned_from: np.ndarray,
                             now: np.ndarray) -> Optional[tuple[float, float]]:
        """(distance, turn) when the box left the pose a push was planned from by more than the
        replan thresholds (the push is then dropped and planned again), else None."""
        moved, turned = pose_gap(now, planned_from)
        if moved > self.settings.replan_distance or turned > self.settings.replan_angle:
            return moved, turned
        return None

    # --- pushes -----------------------------------------------------------------------------
    @staticmethod
    def push_sent(task: GoalTask) -> int:
        """Count a push sent for ``task``; returns its number (1-based)."""
        task.attempts += 1
        return task.attempts

    @staticmethod
    def push_finished(task: GoalTask, success: bool, busy: bool = False,
                      lost: bool = False) -> str:
        """Count how a push of ``task`` ended; returns CLEAR_EXCLUSIONS (it succeeded),
        BOX_LOST (the box left the table: the task is done, no push can bring it back),
        BACK_OFF (refused as busy: another push was running) or EXCLUDE_ACTION (any other
        failure: do not send that action again)."""
        if success:
            task.pushes += 1
            return CLEAR_EXCLUSIONS
        if lost:
            task.done = True
            return BOX_LOST
        return BACK_OFF if busy else EXCLUDE_ACTION
