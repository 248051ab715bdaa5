"""mppi_node: pushes the box to a goal with MPPI (the paper's Algorithm 1), replanning after
every push.

Goals arrive on the ``/push_box`` action (push_interfaces/action/PushBox: target, waypoints or
"plan them", push budget and tolerances; feedback as it goes, a result with the outcome; cancel
stops after the push in flight; a new goal preempts the running one) or on ``/goal_pose``
(PoseStamped, RViz's 2D Goal Pose tool: the same path with the node's settings). Subscribes
``/box/pose`` (PoseStamped), ``/planner/waypoints`` (nav_msgs/Path, latched) and
``/push_result``; publishes ``/push_command``, ``/planner/status`` (latched, for dashboards),
``/planner/path_request`` (latched: the target of a goal that asks path_optimizer_node for
waypoints) and ``/planner/rollouts`` (MarkerArray). Predictions come from model_server's model:
by default mirrored in-process (``model_source: mirror``: the file announced on
``/forward_model/info`` is loaded here and swapped before the next push when a new one is
announced; ``/forward_model/predict`` answers until the first has loaded), or through
``/forward_model/predict`` for every call (``model_source: service``), unless ``model_path`` names
a model file to load in-process. No push is sent while no executor is matched
(``waiting_for_executor``, push_common.graph), so the nodes may start in any order.

After a push the next one is planned from the result's ``pose_after`` (the pose the box settled
at) or a ``/box/pose`` stamped no earlier than the result (its stamp is the settled pose's):
poses published while the box still moved may arrive after the result (a simulator that runs
faster than real time sends many; the subscription keeps 10), and planning from one of them
made the same seeds give different episodes on a loaded machine. A source whose poses stay
stamped before its results (clocks apart) is taken again after ``STALE_POSE_GRACE`` s.

The node converts messages; what to do with a goal is decided by
:class:`push_planner.goal_tracker.GoalTracker`. Its parameters are every field of MPPIConfig,
``gamma_pushes`` (GammaSchedule.pushes) and MPPINodeSettings (push_planner.config), declared from
their metadata; a parameter change is validated whole (configs and model file) before any of it
is applied. The planning loop runs in its own thread and blocks on service answers and push
results; the executor spins the subscriptions and clients in the main thread. See
msg_docs/graph.md.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.time import Time
from visualization_msgs.msg import MarkerArray

from push_common.commands import fill_command
from push_common.geometry import FACE_NAMES
from push_common.graph import executor_missing
from push_common.qos import LATCHED
from push_common.ros_params import changes, declare, read
from push_common.runtime import run_node, stop_worker
from push_interfaces.action import PushBox
from push_interfaces.msg import PlannerStatus, PushCommand, PushResult
from push_models.base import set_torch_threads
from push_planner import goal_tracker as gt
from push_planner.config import GammaSchedule, MPPIConfig, MPPINodeSettings, grown_hazards
from push_planner.mppi import MPPI
from push_planner.ros_conversions import pose_to_state, rollout_markers, state_to_pose_stamped
from push_planner.service_model import (
    ModelMirror,
    ModelUnavailable,
    in_process_model,
    model_sources,
)

NAN3 = [math.nan] * 3
#: GammaSchedule's fields are declared with this prefix (``gamma_pushes``); its gamma is
#: MPPIConfig's ``gamma``.
GAMMA_PREFIX = "gamma_"
_ENDS_GOAL = {gt.REACHED: PlannerStatus.PHASE_REACHED,
              gt.BUDGET_EXHAUSTED: PlannerStatus.PHASE_BUDGET_EXHAUSTED}
R = PushBox.Result
#: The frame of every PushBox pose.
WORLD_FRAME = "world"
#: Wall-clock seconds after a push result during which /box/pose messages stamped before the
#: result's (settled) stamp are taken as in flight from the push and skipped (module docstring).
STALE_POSE_GRACE = 2.0


@dataclass
class GoalRecord:
    """One goal the node took, from the action (``handle``) or from /goal_pose (None), and how
    it ended: ``outcome`` is set once (a PushBox.Result OUTCOME_ value), and an action goal's
    execute callback is scheduled then (MPPINode._end)."""

    task: Optional[gt.GoalTask]  # None: the goal was refused
    handle: object = None
    number: int = 0
    cancel: bool = False
    outcome: str = ""
    message: str = ""


def mark_executing(handle) -> bool:
    """Move an accepted goal to EXECUTING without running the execute callback yet (rclpy's
    ServerGoalHandle.execute() does both); False where this rclpy has no such state update."""
    update = getattr(handle, "_update_state", None)
    if update is None or not handle.is_active:
        return False
    update(_rclpy.GoalEvent.EXECUTE)
    return True


def goal_options(request) -> tuple[Optional[np.ndarray], gt.GoalOptions, str]:
    """(target state, GoalOptions, '' or why the frames are wrong) of a PushBox goal."""
    frames = [request.target.header.frame_id] + [w.header.frame_id for w in request.waypoints]
    bad = [f for f in frames if f != WORLD_FRAME]
    why = (f"frame '{bad[0]}' is not '{WORLD_FRAME}'" if bad else "")
    options = gt.GoalOptions(
        waypoints=tuple(pose_to_state(w.pose) for w in request.waypoints),
        plan_waypoints=bool(request.plan_waypoints), push_budget=int(request.push_budget),
        position_tolerance=float(request.position_tolerance),
        angle_tolerance=float(request.angle_tolerance))
    return pose_to_state(request.target.pose), options, why


def declare_parameters(node) -> None:
    """Declare every parameter of mppi_node on ``node`` (from the configs' metadata)."""
    declare(node, MPPINodeSettings)
    declare(node, MPPIConfig)
    declare(node, GammaSchedule, prefix=GAMMA_PREFIX, skip=("gamma",))


def read_parameters(node, changed: Optional[dict] = None):
    """(MPPINodeSettings, MPPIConfig, GammaSchedule) of ``node``'s parameters with ``changed``
    applied; ValueError/TypeError naming the first bad one."""
    settings = read(node, MPPINodeSettings, changed)
    config = read(node, MPPIConfig, changed)
    pushes = read(node, GammaSchedule, changed, prefix=GAMMA_PREFIX, skip=("gamma",)).pushes
    return settings, config, GammaSchedule(gamma=config.gamma, pushes=pushes)


class MPPINode(Node):
    """The uncertainty-averse push planner as a ROS 2 node."""

    def __init__(self):
        super().__init__("mppi_node")
        declare_parameters(self)
        settings, config, schedule = read_parameters(self)

        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._settings = settings
        self._tracker = gt.GoalTracker(settings, config.q_diag)
        self._pose: Optional[np.ndarray] = None
        self._pose_count = 0  # /box/pose messages received
        self._fresh_after = 0  # for results without a stamp: plan once _pose_count exceeds it
        self._settled_ns = 0   # the last result's stamp: older poses are skipped (docstring)
        self._awaiting_fresh = False
        self._result_time = 0.0
        self._bad_poses = 0
        self._results: dict[int, PushResult] = {}
        self._next_id = int(time.time() * 1000) % (2**40) * 1000  # unique across restarts
        self._stop = threading.Event()
        self._status = PlannerStatus(phase=PlannerStatus.PHASE_IDLE, goal=NAN3, target=NAN3,
                                     waypoint_index=-1, predicted_pose=NAN3)

        self._cb = ReentrantCallbackGroup()
        self._goal: Optional[GoalRecord] = None  # the goal being pursued (or the last one)
        self._cmd_pub = self.create_publisher(PushCommand, "/push_command", 10)
        self._path_request_pub = self.create_publisher(PoseStamped, "/planner/path_request",
                                                       LATCHED)
        self._status_pub = self.create_publisher(PlannerStatus, "/planner/status", LATCHED)
        self._marker_pub = self.create_publisher(MarkerArray, "/planner/rollouts", 1)
        self.create_subscription(PoseStamped, "/box/pose", self._on_pose, 10,
                                 callback_group=self._cb)
        self.create_subscription(PoseStamped, "/goal_pose", self._on_goal, 10,
                                 callback_group=self._cb)
        self.create_subscription(Path, "/planner/waypoints", self._on_waypoints, LATCHED,
                                 callback_group=self._cb)
        self._result_sub = self.create_subscription(PushResult, "/push_result", self._on_result,
                                                    10, callback_group=self._cb)

        self._service_model, self._model = model_sources(self, settings,
                                                          MutuallyExclusiveCallbackGroup())
        self._service_model.stop = self._stop  # a call in flight ends with the node
        self._mirror = ModelMirror(self, settings.model_info_topic, self._cb)
        self._file_loads = 1 if self._model is not None else 0
        self._log_model()
        # What the loop applies before its next step: a new config (and schedule), a new model.
        self._config = config
        self._pending: Optional[tuple[MPPIConfig, GammaSchedule]] = None
        self._model_changed = False
        self._mppi = MPPI(self._planning_model(), config, gamma_schedule=schedule,
                          device=settings.device)
        self._log_device()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._status.model = self._model_label()
        self._publish_status()
        self._thread = threading.Thread(target=self._loop, name="mppi_loop", daemon=True)
        self._thread.start()
        self._action = ActionServer(
            self, PushBox, "/push_box", execute_callback=self._finish,
            goal_callback=self._on_action_goal, handle_accepted_callback=self._on_accepted,
            cancel_callback=self._on_cancel, callback_group=ReentrantCallbackGroup())
        self.get_logger().info("mppi_node ready: send a goal to the /push_box action "
                               "(or a pose on /goal_pose)")

    # --- parameters -----------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate the whole change (every config, and the model file if model_path is in
        it) and only then apply it: a refused change leaves the node as it was."""
        changed = changes(params)
        try:
            settings, config, schedule = read_parameters(self, changed)
        except (TypeError, ValueError) as exc:
            return self._refuse(f"refused: {exc}")
        model = self._model
        if "model_path" in changed:
            try:
                model = in_process_model(settings.model_path)
            except Exception as exc:  # noqa: BLE001 - any loading error refuses the change
                return self._refuse(f"cannot load {settings.model_path}: {exc}")
        with self._lock:
            self._settings = settings
            self._tracker.settings = settings
            self._tracker.q_diag = config.q_diag
            self._service_model.timeout = settings.model_timeout
            self._pending = (config, schedule)
            if "model_path" in changed or "model_source" in changed:
                self._model, self._model_changed = model, True
                self._file_loads += model is not None and "model_path" in changed
        if "model_path" in changed:
            self._log_model()
        return SetParametersResult(successful=True)

    def _log_device(self) -> None:
        """Where planning computes: a CUDA request without a GPU falls back and says so."""
        if self._mppi.device_note:
            self.get_logger().warning(f"device: {self._mppi.device_note}")
        self.get_logger().info(f"planning on {self._mppi.device}")
        self._log_model_note()

    def _log_model_note(self) -> None:
        if self._mppi.model_note:
            self.get_logger().info(self._mppi.model_note)

    def _refuse(self, reason: str) -> SetParametersResult:
        self.get_logger().warning(reason)
        return SetParametersResult(successful=False, reason=reason)

    def _log_model(self) -> None:
        if self._model is not None:
            self.get_logger().info(f"planning with in-process model {self._settings.model_path}")

    def _planning_model(self):
        """The file's model, else the mirrored one (model_source mirror), else the service."""
        if self._model is not None:
            return self._model
        if self._settings.model_source == "mirror" and self._mirror.model is not None:
            return self._mirror.model
        return self._service_model

    def _model_label(self) -> str:
        """PlannerStatus.model: what plans the next push."""
        model = self._planning_model()
        if model is self._model:
            return f"file {self._settings.model_path} v{self._file_loads}"
        if model is self._mirror.model:
            return f"mirror {self._mirror.describe()}"
        return f"service {self._service_model.service_name}: {self._service_model.model_name}"

    def _follow_mirror(self) -> None:
        """Between steps: adopt a model that model_server announced since the last step."""
        changed, message = self._mirror.poll()
        if message and not changed:  # refused (the last good model stays) or nothing served
            self.get_logger().error(message)
            self._set_status(self._status.phase, message)
        elif message:
            self.get_logger().info(message)
        if changed and self._model is None and self._settings.model_source == "mirror":
            self._mppi.set_model(self._mirror.model)
            self._log_model_note()
            with self._lock:
                self._status.model = self._model_label()
            self._publish_status()

    def _apply_parameters(self) -> None:
        """Between steps: adopt an accepted config with MPPI.set_config (the warm start and the
        push count are kept); a new model needs a new MPPI, which keeps the push count."""
        with self._lock:
            pending, self._pending = self._pending, None
            model_changed, self._model_changed = self._model_changed, False
        if pending is None:
            return
        config, schedule = pending
        self._config = config
        if model_changed:
            self._mppi.set_model(self._planning_model())
            self._log_model_note()
            with self._lock:
                self._status.model = self._model_label()
        self._mppi.set_config(config)
        self._mppi.gamma_schedule = schedule

    # --- subscriptions --------------------------------------------------------------------
    def _on_pose(self, msg: PoseStamped) -> None:
        state = pose_to_state(msg.pose)
        if state is None:
            self._bad_poses += 1
            self.get_logger().warning(f"ignored non-finite box pose ({self._bad_poses} so far)",
                                      throttle_duration_sec=5.0)
            return
        with self._lock:
            self._pose_count += 1
            if self._awaiting_fresh:
                if self._settled_ns > 0:
                    fresh = Time.from_msg(msg.header.stamp).nanoseconds >= self._settled_ns
                else:
                    fresh = self._pose_count > self._fresh_after
                if not fresh and time.monotonic() - self._result_time > STALE_POSE_GRACE:
                    fresh = True
                    self.get_logger().warning(
                        f"/box/pose still stamped before the last push result "
                        f"{STALE_POSE_GRACE:g} s after it (clocks apart?): taking it",
                        throttle_duration_sec=30.0)
                if not fresh:
                    return
                self._awaiting_fresh = False
            self._pose = state
            self._wake.notify_all()

    def _on_goal(self, msg: PoseStamped) -> None:
        """/goal_pose: a goal with the node's settings, taken as an action goal is."""
        self._take_goal(pose_to_state(msg.pose), None, None)

    def _take_goal(self, goal: Optional[np.ndarray], options: Optional[gt.GoalOptions],
                   handle) -> GoalRecord:
        """Offer a goal to the tracker; an accepted one preempts the goal being pursued. The
        record of a refused goal has ended (outcome failed) with the reason."""
        with self._lock:
            accepted, message = self._tracker.offer_goal(goal, time.monotonic(), options)
            # a refused goal has no task (the tracker's is still the running goal's)
            record = GoalRecord(task=self._tracker.task if accepted else None, handle=handle,
                                number=self._tracker.goals_received)
            previous = None
            if accepted:
                previous, self._goal = self._goal, record
                waypoints = len(record.task.waypoints)
                self._wake.notify_all()
        if not accepted:
            self.get_logger().warning(message)
            self._set_status(PlannerStatus.PHASE_REFUSED_GOAL, message)
            self._end(record, R.OUTCOME_FAILED, message)
            return record
        if previous is not None:
            self._end(previous, R.OUTCOME_PREEMPTED,
                      f"goal #{previous.number} preempted by goal #{record.number}")
        self.get_logger().info(f"goal #{record.number} accepted: x={goal[0]:.3f} "
                               f"y={goal[1]:.3f} theta={goal[2]:.3f}, {waypoints} waypoints"
                               + (" (asking path_optimizer_node for them)"
                                  if record.task.waypoint_wait else ""))
        if options is not None and record.task.waypoint_wait:
            self._path_request_pub.publish(
                state_to_pose_stamped(goal, self.get_clock().now().to_msg()))
        self._set_status(PlannerStatus.PHASE_PLANNING, message, goal=[float(v) for v in goal],
                         pushes=0, predicted_pose=NAN3)
        return record

    def _end(self, record: GoalRecord, outcome: str, message: str) -> None:
        """End ``record`` (once: a later call changes nothing); an action goal's result goes
        out from the executor's thread."""
        with self._lock:
            if record.outcome:
                return
            record.outcome, record.message = outcome, message
            if record.task is not None:
                record.task.done = True
        if record.handle is not None and hasattr(record.handle, "deferred"):
            self._schedule_finish(record.handle)

    # --- the /push_box action -----------------------------------------------------------------
    def _on_action_goal(self, request) -> GoalResponse:
        """Reject at once a goal that cannot be pursued, with the reason on /planner/status."""
        goal, options, why = goal_options(request)
        if not why:
            with self._lock:
                why = self._tracker.refusal(goal, options) or ""
        if why:
            message = f"/push_box goal rejected: {why}"
            self.get_logger().warning(message)
            self._set_status(PlannerStatus.PHASE_REFUSED_GOAL, message)
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_accepted(self, handle) -> None:
        """Take the goal; the planning loop pursues it and ``_end`` finishes it.

        The goal is EXECUTING from here on, but rclpy's execute callback (``_finish``) is only
        scheduled once the goal has ended: a callback that waited for the end would hold the
        single-threaded executor (and an awaited future makes rclpy's executor spin busily)."""
        goal, options, _ = goal_options(handle.request)
        handle.finish_scheduled = False
        handle.deferred = mark_executing(handle)
        # _finish runs in this thread, so after handle.record is set, even when the goal has
        # ended before this returns (refused, or ended at once by the planning loop)
        handle.record = self._take_goal(goal, options, handle)

    def _schedule_finish(self, handle) -> None:
        """Run ``_finish`` in the executor, once (thread-safe: any thread may call it)."""
        with self._lock:
            if handle.finish_scheduled:
                return
            handle.finish_scheduled = True
        if handle.deferred:
            self._action.notify_execute(handle, self._finish)
        else:  # rclpy without the state update: the goal was only accepted until now
            handle.execute(self._finish)

    def _on_cancel(self, handle) -> CancelResponse:
        """Cancel: the push in flight ends first (never mid-stroke), then the goal ends."""
        record = getattr(handle, "record", None)
        with self._lock:
            if record is None or record.outcome:
                return CancelResponse.REJECT
            record.cancel = True
            self._wake.notify_all()
        self.get_logger().info(f"cancel requested for goal #{record.number}")
        return CancelResponse.ACCEPT

    def _finish(self, handle) -> PushBox.Result:
        """The action's execute callback, run once the goal has ended: its terminal state and
        result."""
        record = handle.record
        result = self._result(record)
        if record.outcome == R.OUTCOME_REACHED:
            handle.succeed()
        elif record.outcome == R.OUTCOME_CANCELLED and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        self.get_logger().info(f"goal #{record.number} ended: {record.outcome}: "
                               f"{record.message}")
        return result

    def _result(self, record: GoalRecord) -> PushBox.Result:
        with self._lock:
            pose = None if self._pose is None else self._pose.copy()
        task = record.task
        result = PushBox.Result(outcome=record.outcome, message=record.message)
        if task is not None:
            result.pushes_sent, result.pushes_succeeded = task.attempts, task.pushes
        if pose is not None and task is not None:
            result.final_pose = [float(v) for v in pose]
            result.position_error, result.yaw_error = gt.pose_gap(pose, task.goal)
        else:
            result.final_pose = NAN3
            result.position_error = result.yaw_error = math.nan
        return result

    def _feedback(self) -> None:
        """Feedback for the action goal being pursued, from the status just published."""
        with self._lock:
            record, st = self._goal, self._status
            if record is None or record.handle is None or record.outcome:
                return
            pose = None if self._pose is None else self._pose.copy()
            fb = PushBox.Feedback(phase=st.phase, pushes_sent=record.task.attempts,
                                  cost=float(st.cost),
                                  last_uncertainty=(float(st.last_uncertainty)
                                                    if record.task.attempts else math.nan),
                                  waypoint_index=int(st.waypoint_index), model=st.model)
        if pose is None:
            fb.pose, fb.distance_to_go, fb.yaw_to_go = NAN3, math.nan, math.nan
        else:
            fb.pose = [float(v) for v in pose]
            fb.distance_to_go, fb.yaw_to_go = gt.pose_gap(pose, record.task.goal)
        try:
            record.handle.publish_feedback(fb)
        except Exception as exc:  # noqa: BLE001 - a goal that ended meanwhile: nothing to say
            self.get_logger().debug(f"feedback not sent: {exc}")

    def _on_waypoints(self, msg: Path) -> None:
        points = []
        for ps in msg.poses:
            s = pose_to_state(ps.pose)
            if s is None:
                self.get_logger().warning("ignored a waypoint path with non-finite poses")
                return
            points.append(s)
        with self._lock:
            cfg = self._config
            points, dropped = gt.waypoints_clear_of(
                points, grown_hazards(cfg.hazards, cfg.hazard_margin))
            reason = self._tracker.offer_waypoints(points)
            phase = self._status.phase
            if reason is None:
                self._wake.notify_all()
        if reason is not None:
            self.get_logger().warning(reason)
            self._set_status(phase, reason)
            return
        self.get_logger().info(f"received {len(points)} waypoints"
                               + (f" ({dropped} inside a hazard dropped)" if dropped else ""))

    def _on_result(self, msg: PushResult) -> None:
        with self._lock:
            self._results[int(msg.command.id)] = msg
            if msg.success and all(math.isfinite(v) for v in msg.pose_after):
                # The executor measured this pose after the box settled. /box/pose messages
                # still in flight from the push are older: those stamped before the result (or,
                # for a result without a stamp, the next two) are skipped; the loop plans from
                # pose_after until a fresh pose arrives (module docstring).
                self._pose = np.array(msg.pose_after, dtype=float)
                self._settled_ns = Time.from_msg(msg.header.stamp).nanoseconds
                self._fresh_after = self._pose_count + 2
                self._awaiting_fresh = True
                self._result_time = time.monotonic()
            self._wake.notify_all()

    # --- status ---------------------------------------------------------------------------
    def _set_status(self, phase: str, message: str = "", **fields) -> None:
        with self._lock:
            self._status.phase = phase
            self._status.message = message
            for k, v in fields.items():
                setattr(self._status, k, v)
        self._publish_status()

    def _publish_status(self) -> None:
        with self._lock:
            self._status.header.stamp = self.get_clock().now().to_msg()
            self._status.header.frame_id = "world"
            msg = self._status
            self._status_pub.publish(msg)
        self._feedback()

    # --- the planning loop ------------------------------------------------------------------
    def _wait(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._lock:
            while not predicate():
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stop.is_set():
                    return predicate()
                self._wake.wait(min(remaining, 0.2))
            return True

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._loop_once()
            except Exception as exc:  # noqa: BLE001 - the loop must survive anything
                self.get_logger().error(f"planning loop error: {type(exc).__name__}: {exc}")
                self._set_status(PlannerStatus.PHASE_FAILED, f"internal error: {exc}")
                time.sleep(0.5)

    def _cancelled(self, task: gt.GoalTask) -> bool:
        """End ``task``'s goal if its cancel was requested (between pushes); True if so."""
        with self._lock:
            record = self._goal
            if record is None or record.task is not task or not record.cancel:
                return False
        message = f"cancelled after {task.attempts} pushes"
        self._set_status(PlannerStatus.PHASE_CANCELLED, f"goal #{record.number} {message}")
        self.get_logger().info(f"goal #{record.number} {message}")
        self._end(record, R.OUTCOME_CANCELLED, message)
        return True

    def _end_task(self, task: gt.GoalTask, outcome: str, message: str) -> None:
        """End the record of ``task`` (the tracker already marked the task done)."""
        with self._lock:
            record = self._goal
        if record is not None and record.task is task:
            self._end(record, outcome, message)

    def _loop_once(self) -> None:
        tracker = self._tracker
        self._follow_mirror()  # while idle too: the first push does not wait for the load
        if not self._wait(lambda: tracker.active, 0.5):
            return
        with self._lock:
            task = tracker.task
        if self._cancelled(task):
            return
        self._wait(lambda: not self._awaiting_fresh, 0.5)
        self._apply_parameters()
        self._follow_mirror()
        with self._lock:
            task = tracker.task
            pose = None if self._pose is None else self._pose.copy()
            first = tracker.start(task)
            settings = self._settings
        if first:  # same seed, same episode
            seed = self._config.seed
            self._mppi.reset(seed=0 if seed is None else seed)
        if pose is None:
            self._set_status(PlannerStatus.PHASE_WAITING_FOR_POSE, "no /box/pose yet")
            self._wait(lambda: self._pose is not None, 1.0)
            return
        with self._lock:
            decision = tracker.decide(task, pose, time.monotonic())
        common = decision.status_fields()
        if decision.kind in _ENDS_GOAL:
            self._set_status(_ENDS_GOAL[decision.kind], decision.message, **common)
            self.get_logger().info(decision.message)
            self._end_task(task, decision.kind, decision.message)
            return
        if decision.kind == gt.WAIT_FOR_WAYPOINTS:
            self._set_status(PlannerStatus.PHASE_PLANNING,
                             "waiting for /planner/waypoints for this goal", **common)
            self._wait(lambda: bool(task.waypoints) or tracker.task is not task, 0.5)
            return
        if (self._planning_model() is self._service_model
                and not self._service_model.available()):
            self._set_status(PlannerStatus.PHASE_WAITING_FOR_MODEL,
                             f"waiting for {self._service_model.service_name}", **common)
            self._service_model.available(wait=1.0)
            return
        missing = executor_missing(self, self._cmd_pub, self._result_sub)
        if missing:
            if self._status.phase != PlannerStatus.PHASE_WAITING_FOR_EXECUTOR:
                self.get_logger().info(f"waiting for {missing} before the next push")
            self._set_status(PlannerStatus.PHASE_WAITING_FOR_EXECUTOR, f"waiting for {missing}",
                             **common)
            self._wait(lambda: tracker.task is not task
                       or (self._goal is not None and self._goal.cancel), 0.2)
            return
        self._push(task, pose, decision.target, common, settings)

    def _push(self, task: gt.GoalTask, pose: np.ndarray, target: np.ndarray, common: dict,
              settings: MPPINodeSettings) -> None:
        """Plan one push from ``pose`` towards ``target``, send it and wait for its result."""
        if self._status.phase != PlannerStatus.PHASE_WAITING_FOR_MODEL:
            # While the model is away, trying it again is still waiting: the phase changes
            # when a prediction succeeds (to pushing).
            self._set_status(PlannerStatus.PHASE_PLANNING, "", **common)
        t0 = time.perf_counter()
        try:
            action = self._mppi.step(pose, target)
            predicted, sigma = self._mppi.chosen_prediction()
            model_label = self._model_label()  # after the step: the service's answer names it
        except ModelUnavailable as exc:
            self._mppi.retract_push()
            self._set_status(PlannerStatus.PHASE_WAITING_FOR_MODEL, str(exc), **common)
            self.get_logger().warning(f"model unavailable: {exc}", throttle_duration_sec=5.0)
            self._wait(lambda: self._stop.is_set(), 1.0)
            return
        plan_time = time.perf_counter() - t0
        with self._lock:
            now = None if self._pose is None else self._pose.copy()
        moved = None if now is None else self._tracker.moved_while_planning(pose, now)
        if moved is not None:
            # Planned from a pose the box has left: do not send it; plan again.
            self._mppi.retract_push()
            self.get_logger().info(f"the box moved {moved[0]:.3f} m, {moved[1]:.3f} rad while "
                                   "the push was planned; planning again from where it is")
            return
        if settings.publish_rollouts:
            self._publish_rollouts(settings.max_rollout_markers)
        with self._lock:
            if self._tracker.task is not task:  # a new goal arrived while planning
                return
            cancel = self._goal is not None and self._goal.cancel
        if cancel:  # not sent: the goal ends before its next push
            self._mppi.retract_push()
            return

        command_id = self._next_id
        self._next_id += 1
        cmd = fill_command(PushCommand(id=command_id), action)
        cmd.header.stamp = self.get_clock().now().to_msg()
        cmd.header.frame_id = "box"
        number = self._tracker.push_sent(task)
        self._set_status(PlannerStatus.PHASE_PUSHING,
                         f"push {number}: face {FACE_NAMES[cmd.face - 1]} at contact "
                         f"{cmd.contact:.3f}, {math.degrees(action[1]):.0f} deg off its normal, "
                         f"{100 * action[2]:.1f} cm, planned in {plan_time * 1e3:.1f} ms",
                         last_uncertainty=float(sigma), model=model_label,
                         predicted_pose=[float(v) for v in predicted],
                         plan_time=float(plan_time), **dict(common, pushes=number))
        self._cmd_pub.publish(cmd)
        self._wait(lambda: command_id in self._results or self._tracker.task is not task,
                   settings.result_timeout)
        with self._lock:
            result = self._results.pop(command_id, None)
            self._results.clear()
        if result is None:
            if self._tracker.task is task:
                self._set_status(PlannerStatus.PHASE_PLANNING,
                                 f"no /push_result for push id {command_id} within "
                                 f"{settings.result_timeout:.1f} s; replanning", **common)
                self.get_logger().warning(self._status.message)
                self._wait(lambda: False, 0.5)
            return
        with self._lock:
            outcome = self._tracker.push_finished(
                task, result.success, busy=result.status == PushResult.STATUS_BUSY,
                lost=result.status == PushResult.STATUS_BOX_OFF_TABLE)
        if outcome == gt.CLEAR_EXCLUSIONS:
            self._mppi.clear_excluded_actions()
            return
        if outcome == gt.BOX_LOST:
            message = (f"the box was lost on push {number}: {result.message}; the goal is "
                       "given up (reset the box for the next one)")
            self._set_status(PlannerStatus.PHASE_FAILED, message, **common)
            self.get_logger().error(message)
            self._end_task(task, R.OUTCOME_LOST_BOX, message)
            return
        self.get_logger().warning(f"push {command_id} failed ({result.status}): "
                                  f"{result.message}; replanning without that action")
        if outcome == gt.EXCLUDE_ACTION:
            self._mppi.exclude_action(action)
        else:  # another push is running (a second planner, say): let it finish first
            self._wait(lambda: self._tracker.task is not task, settings.busy_backoff)

    def _publish_rollouts(self, max_rollouts: int) -> None:
        try:
            msg = rollout_markers(self._mppi.last_rollouts, self._mppi.last_costs,
                                  self._mppi.last_uncertainty,
                                  stamp=self.get_clock().now().to_msg(), max_rollouts=max_rollouts)
            self._marker_pub.publish(msg)
        except Exception as exc:  # noqa: BLE001 - visualisation must not stop planning
            self.get_logger().warning(f"could not publish rollouts: {exc}",
                                      throttle_duration_sec=10.0)

    def shutdown(self) -> None:
        stop_worker(self._thread, self._wake, self._stop)
        with self._lock:
            record = self._goal
        if record is not None:
            self._end(record, R.OUTCOME_FAILED, "mppi_node is shutting down")


def main(args=None):
    set_torch_threads()
    # Every callback is short, the action's too (see _on_accepted): one thread. (rclpy's
    # MultiThreadedExecutor, which a blocking execute callback would need, made the control
    # step 1.3-4x slower through the graph, and the service's round trips 5x: measured with
    # bench/bench_graph_planning.py.)
    return run_node(MPPINode, "mppi_node", num_threads=1, args=args)
