"""Run planning episodes on a live graph (ROS glue for the demo, the experiments and the tests).

An :class:`EpisodeClient` resets the box with ``/sim/reset_box``, sets parameters of the model
server and the planner, sends a goal to mppi_node's ``/push_box`` action and records what happens
until the action's result: every push result, the planner's sampled rollouts before every push,
its status messages and the action's feedback. Every wait has a timeout.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Optional, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path as PathMsg
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionClient
from visualization_msgs.msg import MarkerArray

from push_common.qos import LATCHED
from push_common.runtime import BackgroundNode, in_spin_thread
from push_interfaces.action import PushBox
from push_interfaces.msg import PlannerStatus, PushResult
from push_interfaces.srv import ResetBox
from push_planner.config import mppi_preset
from push_planner.goal_tracker import goal_cost
from push_planner.ros_conversions import pose_to_state, state_to_pose_stamped

FINAL_PHASES = (PlannerStatus.PHASE_REACHED, PlannerStatus.PHASE_BUDGET_EXHAUSTED,
                PlannerStatus.PHASE_FAILED, PlannerStatus.PHASE_REFUSED_GOAL,
                PlannerStatus.PHASE_CANCELLED)
#: Episode.final_phase of each PushBox outcome (PlannerStatus phases, as the records keep them).
OUTCOME_PHASES = {PushBox.Result.OUTCOME_REACHED: PlannerStatus.PHASE_REACHED,
                  PushBox.Result.OUTCOME_BUDGET_EXHAUSTED: PlannerStatus.PHASE_BUDGET_EXHAUSTED,
                  PushBox.Result.OUTCOME_LOST_BOX: PlannerStatus.PHASE_FAILED,
                  PushBox.Result.OUTCOME_FAILED: PlannerStatus.PHASE_FAILED,
                  PushBox.Result.OUTCOME_CANCELLED: PlannerStatus.PHASE_CANCELLED,
                  PushBox.Result.OUTCOME_PREEMPTED: "preempted"}
#: The outcome of a goal the server rejected.
REJECTED = "rejected"


@lru_cache(maxsize=None)
def table_q() -> tuple:
    """Q of the paper's Table I cost: the Experiment 2 planner's (config/table1.yaml)."""
    return mppi_preset("table1").q_diag


def weighted_cost(state, goal, q: Optional[Sequence[float]] = None) -> float:
    """The paper's Table I cost: (x - g)^T Q (x - g), orientation error wrapped; Q defaults to
    :func:`table_q`."""
    return goal_cost(state, np.asarray(goal, float), table_q() if q is None else q)


#: PushResult statuses after which the box may have moved: the push ran (to its end or not).
#: Every other status is a refusal before the pusher touched the box.
EXECUTED = (PushResult.STATUS_SUCCESS, PushResult.STATUS_BOX_OFF_TABLE,
            PushResult.STATUS_EXECUTION_FAILED)
STATUS_NAMES = {v: k[len("STATUS_"):].lower() for k, v in vars(PushResult).items()
                if k.startswith("STATUS_") and isinstance(v, int)}


def executed_results(results: Sequence[PushResult]) -> list:
    """The results of ``results`` whose push ran (EXECUTED), in order."""
    return [r for r in results if r.status in EXECUTED]


def episode_poses(start, results: Sequence[PushResult]) -> np.ndarray:
    """[K + 1, 3]: ``start`` and the pose after every executed push, whatever its status (a
    push that lost the box or failed half-way still moved it)."""
    return np.array([np.asarray(start, float)]
                    + [np.array(r.pose_after, float) for r in executed_results(results)])


def push_record(result: PushResult, half_extents, predicted_uncertainty=None,
                predicted_pose=None) -> dict:
    """One push as a JSON-ready dict: its id, status (name and code), message, the command's
    fields and its action [s, alpha, L], the poses before and after and, when known, the
    planner's prediction: the box pose after the push (``predicted_pose``, the model's mean)
    and its sigma-hat (``predicted_uncertainty``, m)."""
    from push_common.commands import check_command, command_action
    c = result.command
    rec = {"id": int(c.id), "status": STATUS_NAMES.get(result.status, str(result.status)),
           "status_code": int(result.status), "success": bool(result.success),
           "executed": result.status in EXECUTED, "message": result.message,
           "command": {"face": int(c.face), "contact": float(c.contact),
                       "direction": [float(c.direction_x), float(c.direction_y)],
                       "push_length": float(c.push_length)},
           "pose_before": [float(v) for v in result.pose_before],
           "pose_after": [float(v) for v in result.pose_after]}
    why, _ = check_command(c, half_extents=tuple(half_extents))
    if why is None:
        rec["action"] = [float(v) for v in command_action(c, half_extents)]
    else:                       # a command the executor refused as malformed
        rec["action"], rec["action_error"] = None, why
    if predicted_uncertainty is not None:
        rec["predicted_uncertainty"] = float(predicted_uncertainty)
    if predicted_pose is not None and np.all(np.isfinite(predicted_pose)):
        rec["predicted_pose"] = [float(v) for v in predicted_pose]
    return rec


@dataclass
class Episode:
    """What one goal run produced."""

    start: np.ndarray
    goal: np.ndarray
    poses: np.ndarray                  # [K + 1, 3] start and after each executed push
    results: list = field(default_factory=list)    # PushResult per push (all, failed too)
    rollouts: list = field(default_factory=list)   # [N, T + 1, 3] before each push
    uncertainty: list = field(default_factory=list)  # predicted sigma-hat per push sent
    predictions: list = field(default_factory=list)  # predicted pose [3] per push sent
    plan_times: list = field(default_factory=list)   # seconds each push took to plan
    final_phase: str = ""
    message: str = ""
    wall_time: float = 0.0
    outcome: str = ""                  # PushBox.Result.outcome, or REJECTED
    feedback: list = field(default_factory=list)     # PushBox.Feedback messages

    @property
    def pushes(self) -> int:
        """Pushes that succeeded."""
        return sum(1 for r in self.results if r.success)

    @property
    def executed(self) -> list:
        """The results whose push ran (EXECUTED), in order: one per pose after the first."""
        return executed_results(self.results)

    @property
    def lost(self) -> bool:
        """Whether a push of this episode sent the box off the table or into a hole (both
        STATUS_BOX_OFF_TABLE)."""
        return any(r.status == PushResult.STATUS_BOX_OFF_TABLE for r in self.results)

    @property
    def final_pose(self) -> np.ndarray:
        """The box's pose after the last executed push (the start if none ran)."""
        return self.poses[-1]

    def push_records(self, half_extents) -> list:
        """Every push answered, as :func:`push_record` dicts, with the planner's prediction
        (pose and sigma-hat) of the push sent in the same order (its ``pushing`` status)."""
        return [push_record(r, half_extents,
                            self.uncertainty[i] if i < len(self.uncertainty) else None,
                            self.predictions[i] if i < len(self.predictions) else None)
                for i, r in enumerate(self.results)]

    @property
    def attempts(self) -> int:
        """Push commands answered, refused ones included."""
        return len(self.results)

    def cost(self, q: Optional[Sequence[float]] = None) -> tuple[float, float]:
        return weighted_cost(self.poses[0], self.goal, q), weighted_cost(self.poses[-1],
                                                                         self.goal, q)

    @property
    def reached(self) -> bool:
        return self.final_phase == PlannerStatus.PHASE_REACHED


def _param(name: str, value) -> Parameter:
    if isinstance(value, bool):
        v = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, int):
        v = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    elif isinstance(value, float):
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    elif isinstance(value, str):
        v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    elif all(isinstance(x, (int, float)) for x in value):
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                           double_array_value=[float(x) for x in value])
    else:
        raise TypeError(f"unsupported parameter value for {name}: {value!r}")
    return Parameter(name=name, value=v)


def push_lines(budget: int, say: Callable[[str], None], indent: str = "          "):
    """An ``on_push`` for :meth:`EpisodeClient.run`: one line per push (push k of the budget,
    the goal cost before it, its predicted sigma-hat, the planning time)."""
    def report(m: PlannerStatus) -> None:
        say(f"{indent}push {m.pushes}/{budget}: cost {m.cost:.4f}, predicted sigma-hat "
            f"{m.last_uncertainty * 1e3:.1f} mm, planned in {m.plan_time * 1e3:.0f} ms")
    return report


class EpisodeClient(BackgroundNode):
    """A client node in its own context, spun in a background thread. Use as a context manager."""

    def __init__(self, name: str = "episode_client"):
        super().__init__(name)
        self._lock = threading.Condition()
        self._pose: Optional[np.ndarray] = None
        self._status: list[PlannerStatus] = []
        self._results: list[PushResult] = []
        self._rollouts: list = []
        self._waypoints: Optional[np.ndarray] = None
        n = self.node
        n.create_subscription(PoseStamped, "/box/pose", self._on_pose, 10)
        self._status_sub = n.create_subscription(PlannerStatus, "/planner/status",
                                                 self._on_status, LATCHED)
        self._result_sub = n.create_subscription(PushResult, "/push_result", self._on_result, 10)
        n.create_subscription(MarkerArray, "/planner/rollouts", self._on_rollouts, 10)
        n.create_subscription(PathMsg, "/planner/waypoints", self._on_waypoints, LATCHED)
        self.goal_pub = n.create_publisher(PoseStamped, "/goal_pose", 10)
        self.action = ActionClient(n, PushBox, "/push_box")
        self.reset_client = n.create_client(ResetBox, "/sim/reset_box")
        self._param_clients: dict = {}

    # --- callbacks ------------------------------------------------------------------------
    def _on_pose(self, msg):
        s = pose_to_state(msg.pose)
        if s is not None:
            with self._lock:
                self._pose = s
                self._lock.notify_all()

    def _on_status(self, msg):
        with self._lock:
            self._status.append(msg)
            self._lock.notify_all()

    def _on_result(self, msg):
        with self._lock:
            self._results.append(msg)
            self._lock.notify_all()

    def _on_rollouts(self, msg: MarkerArray):
        lines = [m for m in msg.markers if m.ns == "rollouts"]
        if not lines:
            return
        arr = np.array([[[p.x, p.y, 0.0] for p in m.points] for m in lines])
        with self._lock:
            self._rollouts.append(arr)

    def _on_waypoints(self, msg):
        pts = [pose_to_state(p.pose) for p in msg.poses]
        with self._lock:
            self._waypoints = np.array([p for p in pts if p is not None])
            self._lock.notify_all()

    # --- waiting --------------------------------------------------------------------------
    def wait(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._lock:
            while not predicate():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._lock.wait(min(remaining, 0.1))
            return True

    def status_seen(self, predicate, timeout: float) -> bool:
        """Whether a /planner/status message for which ``predicate`` holds arrives (or has)."""
        return self.wait(lambda: any(predicate(m) for m in self._status), timeout)

    def pose(self, timeout: float = 10.0) -> np.ndarray:
        if not self.wait(lambda: self._pose is not None, timeout):
            raise TimeoutError(f"no /box/pose within {timeout} s")
        with self._lock:
            return self._pose.copy()

    def waypoints(self, count_after: Optional[np.ndarray] = None, timeout: float = 60.0):
        """The latest /planner/waypoints (waits for one different from ``count_after``)."""
        def fresh():
            return self._waypoints is not None and (
                count_after is None or self._waypoints.shape != count_after.shape
                or not np.allclose(self._waypoints, count_after))
        if not self.wait(fresh, timeout):
            raise TimeoutError(f"no new /planner/waypoints within {timeout} s")
        with self._lock:
            return self._waypoints.copy()

    # --- services -------------------------------------------------------------------------
    def _call(self, client, request, timeout: float):
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {client.srv_name} not available within {timeout} s")
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            raise TimeoutError(f"no answer from {client.srv_name} within {timeout} s")
        return future.result()

    def reset_box(self, pose: Sequence[float], timeout: float = 30.0,
                  seed: Optional[int] = None) -> np.ndarray:
        """Put the box at ``pose``; with ``seed`` also start the simulated world again from it
        (push_interfaces/srv/ResetBox: generator, noise and robot)."""
        r = self._call(self.reset_client, ResetBox.Request(
            pose=[float(v) for v in pose], seed=-1 if seed is None else int(seed)), timeout)
        if not r.success:
            raise RuntimeError(f"reset_box refused: {r.message}")
        # Wait until /box/pose shows the new pose.
        target = np.asarray(pose, float)
        self.wait(lambda: self._pose is not None and np.hypot(*(self._pose[:2] - target[:2]))
                  < 0.01, 10.0)
        return np.array(r.pose)

    def set_parameters(self, node_name: str, timeout: float = 60.0, **params) -> None:
        """Set parameters of ``node_name``; raises RuntimeError with the node's reason."""
        client = self._param_clients.get(node_name)
        if client is None:
            client = self._param_clients[node_name] = self.node.create_client(
                SetParameters, f"/{node_name.strip('/')}/set_parameters")
        req = SetParameters.Request(parameters=[_param(k, v) for k, v in params.items()])
        result = self._call(client, req, timeout)
        for (k, _), r in zip(params.items(), result.results):
            if not r.successful:
                raise RuntimeError(f"{node_name} refused {k}: {r.reason}")

    # --- an episode -----------------------------------------------------------------------
    def planner_listening(self, planner: str = "mppi_node") -> bool:
        """Whether node ``planner`` subscribes to /goal_pose and our publisher has matched every
        subscriber (another subscriber, such as path_optimizer_node, is not enough)."""
        infos = self.node.get_subscriptions_info_by_topic("/goal_pose")
        return (any(i.node_name == planner for i in infos)
                and self.goal_pub.get_subscription_count() >= len(infos))

    def hearing(self, sub, topic: str, node_name: str) -> bool:
        """Whether node ``node_name`` publishes ``topic`` and our subscription ``sub`` has
        matched every publisher of it (results a publisher sends before it matched are lost)."""
        infos = self.node.get_publishers_info_by_topic(topic)
        return (any(i.node_name == node_name for i in infos)
                and sub.get_publisher_count() >= len(infos))

    def run(self, start: Sequence[float], goal: Sequence[float], timeout: float = 600.0,
            reset: bool = True, planner: str = "mppi_node",
            also_listening: Sequence[str] = (), executor: Optional[str] = "executor_node",
            on_push: Optional[Callable[[PlannerStatus], None]] = None,
            world_seed: Optional[int] = None, via: str = "action", **goal_fields) -> Episode:
        """Reset the box to ``start`` (unless ``reset`` is false; with ``world_seed`` the
        simulated world starts again from that seed, so that the episode depends on it alone),
        send ``goal`` to the ``/push_box`` action once its server is up, every node of
        ``also_listening`` listens (path_optimizer_node: the goal then asks it for waypoints,
        ``plan_waypoints``) and we hear ``planner``'s /planner/status and ``executor``'s
        /push_result (None: no check), and record until the action's result. ``on_push`` is
        called with every ``pushing`` status of the episode as it arrives (progress lines);
        ``goal_fields`` are PushBox goal fields (push_budget, tolerances, waypoints).
        ``via="topic"`` sends the goal on /goal_pose instead (as RViz does; the node's own
        settings, no goal fields) and records until the planner's final status for it."""
        if via not in ("action", "topic"):
            raise ValueError(f"via must be 'action' or 'topic', not {via!r}")
        if via == "topic" and goal_fields:
            raise ValueError(f"a /goal_pose goal takes no goal fields: {sorted(goal_fields)}")
        goal = np.asarray(goal, float)
        # the pose the simulator settled the box at (the latest /box/pose may be older)
        start_pose = self.reset_box(start, seed=world_seed) if reset else self.pose()
        if via == "topic":
            for name in (planner, *also_listening):
                if not self.wait(lambda node=name: self.planner_listening(node), 60.0):
                    raise TimeoutError(f"{name} does not subscribe to /goal_pose")
        elif not self.action.wait_for_server(timeout_sec=60.0):
            raise TimeoutError(f"no /push_box action server within 60 s (is {planner} running?)")
        for name in also_listening if via == "action" else ():
            if not self.wait(lambda node=name: self.listening(node, "/planner/path_request"),
                             60.0):
                raise TimeoutError(f"{name} does not subscribe to /planner/path_request "
                                   "(is it running?)")
        heard = [(self._status_sub, "/planner/status", planner)]
        if executor is not None:
            heard.append((self._result_sub, "/push_result", executor))
        for sub, topic, name in heard:
            if not self.wait(lambda s=sub, t=topic, n=name: self.hearing(s, t, n), 60.0):
                raise TimeoutError(f"our {topic} subscription did not match {name}'s publisher "
                                   "within 60 s")
        with self._lock:
            n_status, n_results, n_roll = len(self._status), len(self._results), len(
                self._rollouts)
        t0 = time.monotonic()
        feedback: list = []
        if via == "topic":
            final = self._goal_on_topic(goal, timeout, on_push, n_status)
            outcome_name, message = final.phase, final.message
            sent = final.pushes
        else:
            request = push_box_goal(goal, self.node.get_clock().now().to_msg(),
                                    plan_waypoints="path_optimizer_node" in also_listening,
                                    **goal_fields)
            outcome = self.send(request, timeout, feedback=feedback.append,
                                on_status=on_push, n_status=n_status)
            if outcome is None:
                outcome_name, message, sent = REJECTED, "/push_box rejected the goal", 0
            else:
                outcome_name, message, sent = (outcome.outcome, outcome.message,
                                               outcome.pushes_sent)
        # The results of the pushes sent travel on /push_result, beside the action's answer:
        # wait for all of them (each push sent is answered).
        self.wait(lambda: len(self._results) - n_results >= sent, 10.0)
        with self._lock:
            results = list(self._results[n_results:])
            rollouts = list(self._rollouts[n_roll:])
            statuses = list(self._status[n_status:])
        pushing = [m for m in statuses if m.phase == PlannerStatus.PHASE_PUSHING]
        return Episode(start=start_pose, goal=goal, poses=episode_poses(start_pose, results),
                       results=results,
                       rollouts=rollouts, uncertainty=[m.last_uncertainty for m in pushing],
                       predictions=[list(m.predicted_pose) for m in pushing],
                       plan_times=[m.plan_time for m in pushing],
                       final_phase=(outcome_name if via == "topic" else OUTCOME_PHASES.get(
                           outcome_name, PlannerStatus.PHASE_REFUSED_GOAL)),
                       message=message, wall_time=time.monotonic() - t0,
                       outcome=outcome_name, feedback=feedback)

    def _goal_on_topic(self, goal: np.ndarray, timeout: float, on_push, n_status: int):
        """Publish ``goal`` on /goal_pose; the planner's final PlannerStatus for it."""
        self.goal_pub.publish(state_to_pose_stamped(goal, self.node.get_clock().now().to_msg()))

        def final(m):
            return m.phase in FINAL_PHASES and (
                m.phase == PlannerStatus.PHASE_REFUSED_GOAL
                or all(abs(a - b) <= 1e-9 for a, b in zip(m.goal, goal)))
        deadline = time.monotonic() + timeout
        seen = n_status
        while True:
            fresh, seen = self._next_statuses(seen, deadline, on_push)
            for m in fresh:
                if final(m):
                    return m
            if time.monotonic() >= deadline:
                raise TimeoutError(f"the /goal_pose goal {goal.tolist()} did not finish "
                                   f"within {timeout} s")

    def listening(self, node_name: str, topic: str) -> bool:
        """Whether node ``node_name`` subscribes to ``topic``."""
        return any(i.node_name == node_name
                   for i in self.node.get_subscriptions_info_by_topic(topic))

    def send(self, request, timeout: float, feedback: Optional[Callable] = None,
             on_status: Optional[Callable[[PlannerStatus], None]] = None,
             n_status: Optional[int] = None):
        """Send a PushBox goal and wait for its result (None when rejected); ``feedback`` gets
        every feedback message, ``on_status`` every ``pushing`` /planner/status from
        ``n_status`` on (default: from now). TimeoutError when no result comes in ``timeout``.
        """
        with self._lock:
            seen = len(self._status) if n_status is None else n_status
        accepted = threading.Event()
        # from the spin thread: rclpy#1123 (push_common.runtime.in_spin_thread)
        sent = in_spin_thread(self.node, self.action.send_goal_async, request,
                              feedback_callback=None if feedback is None else (
                                  lambda m: feedback(m.feedback)))
        sent.add_done_callback(lambda _f: accepted.set())
        if not accepted.wait(30.0):
            raise TimeoutError("/push_box did not answer the goal within 30 s")
        handle = sent.result()
        if not handle.accepted:
            return None
        done = threading.Event()
        result = in_spin_thread(self.node, handle.get_result_async)
        result.add_done_callback(lambda _f: (done.set(), self._poke()))
        deadline = time.monotonic() + timeout
        while not done.is_set():
            _, seen = self._next_statuses(seen, deadline, on_status, done.is_set)
            if not done.is_set() and time.monotonic() >= deadline:
                in_spin_thread(self.node, handle.cancel_goal_async)
                raise TimeoutError(f"the /push_box goal did not finish within {timeout} s "
                                   "(cancelled)")
        return result.result().result

    def _next_statuses(self, seen: int, deadline: float,
                       on_push: Optional[Callable[[PlannerStatus], None]] = None,
                       ready: Callable[[], bool] = lambda: False) -> tuple[list, int]:
        """Wait (a second at most, and not past ``deadline``) for /planner/status messages after
        the first ``seen``, or for ``ready()``; hand each new ``pushing`` status to ``on_push``.
        Returns (the new messages, the new count)."""
        self.wait(lambda: ready() or len(self._status) > seen,
                  max(0.0, min(1.0, deadline - time.monotonic())))
        with self._lock:
            fresh, seen = self._status[seen:], len(self._status)
        if on_push is not None:
            for m in fresh:
                if m.phase == PlannerStatus.PHASE_PUSHING:
                    on_push(m)
        return fresh, seen

    def _poke(self) -> None:
        with self._lock:
            self._lock.notify_all()


def push_box_goal(goal: Sequence[float], stamp, waypoints: Sequence[Sequence[float]] = (),
                  plan_waypoints: bool = False, push_budget: int = 0,
                  position_tolerance: float = 0.0, angle_tolerance: float = 0.0):
    """A PushBox goal to ``goal`` [x, y, theta] (frame "world"); 0: the node's setting."""
    return PushBox.Goal(target=state_to_pose_stamped(goal, stamp),
                        waypoints=[state_to_pose_stamped(w, stamp) for w in waypoints],
                        plan_waypoints=bool(plan_waypoints), push_budget=int(push_budget),
                        position_tolerance=float(position_tolerance),
                        angle_tolerance=float(angle_tolerance))
