"""mppi_node: pushes the box to a goal with MPPI (the paper's Algorithm 1), replanning after
every push.

Subscribes ``/box/pose`` (PoseStamped), ``/goal_pose`` (PoseStamped), ``/planner/waypoints``
(nav_msgs/Path, latched) and ``/push_result``; publishes ``/push_command``, ``/planner/status``
(latched) and ``/planner/rollouts`` (MarkerArray). Predictions come from ``/forward_model/predict``
(model_server) unless ``model_path`` names a model file to load in-process.

The planning loop runs in its own thread and blocks on service answers and push results; the
executor spins the subscriptions and clients in the main thread. See msg_docs/graph.md.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from push_planner.node_main import spin
from push_models.base import set_torch_threads
from push_interfaces.msg import PlannerStatus, PushCommand, PushResult
from push_planner.mppi import MPPI, GammaSchedule, MPPIConfig
from push_planner.ros_conversions import pose_to_state, rollout_markers
from push_planner.service_model import ModelUnavailable, ServiceForwardModel
from push_sim.geometry import wrap_angle

NAN3 = [math.nan] * 3


@dataclass
class GoalTask:
    """One goal and the waypoints to pass on the way."""

    goal: np.ndarray
    waypoints: list = field(default_factory=list)  # [3] arrays, the goal not included
    index: int = 0  # next waypoint
    pushes: int = 0
    attempts: int = 0
    done: bool = False
    started: bool = False
    generation: int = 0
    received: float = 0.0  # time.monotonic() when the goal arrived


def _float_range(lo, hi):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


def _int_range(lo, hi):
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


class MPPINode(Node):
    """The uncertainty-averse push planner as a ROS 2 node."""

    def __init__(self):
        super().__init__("mppi_node")
        d = MPPIConfig()
        self._declare("q_diag", list(d.q_diag), "Diagonal of Q, the state cost weights for "
                      "(x, y, theta); each >= 0. Paper Exp. 2: [1.5, 1.5, 0.01].")
        self._declare("r_diag", list(d.r_diag), "Diagonal of R, the action cost weights for "
                      "(direction_x, direction_y, contact); each >= 0.")
        self._declare("gamma", d.gamma, "Weight of the predicted uncertainty sigma-hat (m) in the "
                      "running cost, 1/m.", floats=(0.0, 1e6))
        self._declare("gamma_pushes", -1, "Apply gamma for the first this many pushes of a goal, "
                      "then 0 (paper Exp. 3: 150). -1: always.", ints=(-1, 1000000))
        self._declare("horizon", d.horizon, "T: actions per rollout.", ints=(1, 100))
        self._declare("num_samples", d.num_samples, "N: sampled rollouts per iteration.",
                      ints=(1, 100000))
        self._declare("decay_steps", d.decay_steps, "L: each control step runs L + 1 iterations "
                      "with exploration decay.", ints=(0, 1000))
        self._declare("temperature", d.temperature, "The paper's h (see temperature_mode).",
                      floats=(1e-6, 1e6))
        self._declare("temperature_mode", d.temperature_mode, "'normalised': weights exp(-h (S - "
                      "S_min) / (S_max - S_min)); 'softmax': exp(-S / h).")
        self._declare("rho", d.rho, "Exploration scale rho: perturbations eta eps / (sqrt(rho) "
                      "sqrt(dt)).", floats=(1e-6, 1e6))
        self._declare("dt", d.dt, "Delta t of the perturbation formula, s.", floats=(1e-6, 1e3))
        self._declare("eta_init", d.eta_init, "Initial exploration eta of each control step.",
                      floats=(1e-6, 1e3))
        self._declare("eta_decay", d.eta_decay, "Factor applied to eta after each iteration.",
                      floats=(1e-6, 1.0))
        self._declare("seed", 0, "Seed of the planner's random generator.", ints=(0, 2**31 - 1))
        self._declare("contact_mode", d.contact_mode, "'free': the contact point is planned; "
                      "'centre': every push passes through the box centre (the paper's "
                      "simulation; for models trained on such pushes).")
        self._declare("box_half_extents", list(d.box_half_extents), "(a, b) of the box, m, for "
                      "contact_mode 'centre'.")
        self._declare("model_path", "", "Model file to load in-process; empty: ask the "
                      "PredictPush service.")
        self._declare("predict_service", "/forward_model/predict", "PredictPush service name.")
        self._declare("model_timeout", 5.0, "Seconds to wait for one prediction answer.",
                      floats=(0.01, 600.0))
        self._declare("push_length", 0.05, "Push length sent with every command, m (the model's "
                      "training push length).", floats=(0.001, 0.5))
        self._declare("position_tolerance", 0.02, "Goal reached when the position error is "
                      "below this, m.", floats=(0.0, 10.0))
        self._declare("angle_tolerance", 0.2, "... and the orientation error below this, rad.",
                      floats=(0.0, math.pi))
        self._declare("waypoint_tolerance", 0.04, "A waypoint counts as passed within this "
                      "distance, m.", floats=(0.0, 10.0))
        self._declare("push_budget", 30, "Most pushes for one goal.", ints=(1, 100000))
        self._declare("result_timeout", 60.0, "Seconds to wait for /push_result after a push.",
                      floats=(0.1, 3600.0))
        self._declare("busy_backoff", 0.3, "Seconds to wait before replanning after the executor "
                      "refused a push as busy (another planner's push is running).",
                      floats=(0.0, 60.0))
        self._declare("replan_distance", 0.005, "If the box moved more than this (m) while a "
                      "push was being planned (reset, knocked), the plan is dropped and made again "
                      "from where the box is.", floats=(0.0, 1.0))
        self._declare("replan_angle", 0.05, "The same for the box's turn (rad).",
                      floats=(0.0, 3.2))
        self._declare("workspace", [0.40, 1.10, -0.80, 0.40], "Goals outside [x_min, x_max, "
                      "y_min, y_max] (world, m) are refused.")
        self._declare("wait_for_waypoints", 0.0, "After a new goal, wait up to this many seconds "
                      "for /planner/waypoints that end at the goal (path_optimizer_node) before "
                      "the first push; 0: do not wait.", floats=(0.0, 3600.0))
        self._declare("publish_rollouts", True, "Publish /planner/rollouts markers.")
        self._declare("max_rollout_markers", 60, "Most sampled rollouts drawn.", ints=(1, 10000))

        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pose: Optional[np.ndarray] = None
        self._pose_stamp = None
        self._pose_count = 0  # /box/pose messages received
        self._goals_received = 0  # /goal_pose messages, numbered in the status messages
        self._fresh_after = 0  # plan only once _pose_count exceeds this (see _on_result)
        self._bad_poses = 0
        self._task: Optional[GoalTask] = None
        self._generation = 0
        self._waypoints: list = []
        self._results: dict[int, PushResult] = {}
        self._next_id = int(time.time() * 1000) % (2**40) * 1000  # unique across restarts
        self._stop = threading.Event()
        self._config_dirty = True
        self._status = PlannerStatus(phase=PlannerStatus.PHASE_IDLE, goal=NAN3, target=NAN3,
                                     waypoint_index=-1)

        self._cb = ReentrantCallbackGroup()
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self._cmd_pub = self.create_publisher(PushCommand, "/push_command", 10)
        self._status_pub = self.create_publisher(PlannerStatus, "/planner/status", latched)
        self._marker_pub = self.create_publisher(MarkerArray, "/planner/rollouts", 1)
        self.create_subscription(PoseStamped, "/box/pose", self._on_pose, 10,
                                 callback_group=self._cb)
        self.create_subscription(PoseStamped, "/goal_pose", self._on_goal, 10,
                                 callback_group=self._cb)
        self.create_subscription(Path, "/planner/waypoints", self._on_waypoints, latched,
                                 callback_group=self._cb)
        self.create_subscription(PushResult, "/push_result", self._on_result, 10,
                                 callback_group=self._cb)

        self._model = None
        self._model_error = ""
        self._service_model = ServiceForwardModel(
            self, self.get_parameter("predict_service").value,
            timeout=self.get_parameter("model_timeout").value,
            callback_group=MutuallyExclusiveCallbackGroup())
        self._load_in_process_model(self.get_parameter("model_path").value)
        self._mppi: Optional[MPPI] = None
        self._rebuild_mppi()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._publish_status()
        self._thread = threading.Thread(target=self._loop, name="mppi_loop", daemon=True)
        self._thread.start()
        self.get_logger().info("mppi_node ready: send a goal on /goal_pose")

    # --- parameters -----------------------------------------------------------------------
    def _declare(self, name, default, description, floats=None, ints=None):
        desc = ParameterDescriptor(description=description)
        if floats is not None:
            desc.floating_point_range = _float_range(*floats)
        if ints is not None:
            desc.integer_range = _int_range(*ints)
        self.declare_parameter(name, default, desc)

    def _p(self, name):
        return self.get_parameter(name).value

    def _config_from(self, values: dict) -> MPPIConfig:
        return MPPIConfig(
            q_diag=tuple(values["q_diag"]), r_diag=tuple(values["r_diag"]),
            gamma=float(values["gamma"]), horizon=int(values["horizon"]),
            num_samples=int(values["num_samples"]), decay_steps=int(values["decay_steps"]),
            temperature=float(values["temperature"]),
            temperature_mode=str(values["temperature_mode"]), rho=float(values["rho"]),
            dt=float(values["dt"]), eta_init=float(values["eta_init"]),
            eta_decay=float(values["eta_decay"]), seed=int(values["seed"]),
            contact_mode=str(values["contact_mode"]),
            box_half_extents=tuple(values["box_half_extents"]))

    _CONFIG_PARAMS = ("q_diag", "r_diag", "gamma", "horizon", "num_samples", "decay_steps",
                      "temperature", "temperature_mode", "rho", "dt", "eta_init", "eta_decay",
                      "seed", "contact_mode", "box_half_extents")

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = {n: self._p(n) for n in self._CONFIG_PARAMS}
        for p in params:
            if p.name in values:
                values[p.name] = p.value
            if p.name == "workspace":
                w = list(p.value) if p.value is not None else []
                if len(w) != 4 or not all(math.isfinite(v) for v in w) or w[0] >= w[1] \
                        or w[2] >= w[3]:
                    return SetParametersResult(
                        successful=False, reason=f"workspace must be [x_min, x_max, y_min, y_max] "
                                                 f"with min < max, got {w}")
            if p.name == "model_path" and p.value:
                try:
                    self._load_in_process_model(p.value, raise_errors=True)
                except Exception as exc:  # noqa: BLE001
                    return SetParametersResult(successful=False,
                                               reason=f"cannot load {p.value}: {exc}")
            if p.name == "model_path" and not p.value:
                self._model = None  # back to the service
        try:
            self._config_from(values)
        except (TypeError, ValueError) as exc:
            reason = f"refused: {exc}"
            self.get_logger().warning(reason)
            return SetParametersResult(successful=False, reason=reason)
        with self._lock:
            self._config_dirty = True  # the loop rebuilds MPPI before its next step
        return SetParametersResult(successful=True)

    def _load_in_process_model(self, path: str, raise_errors: bool = False) -> None:
        if not path:
            self._model = None
            return
        try:
            from push_models.model_server import load_forward_model
            self._model = load_forward_model(path)
            self.get_logger().info(f"planning with in-process model {path}")
        except Exception as exc:  # noqa: BLE001
            self._model = None
            self._model_error = f"cannot load model_path '{path}': {exc}"
            self.get_logger().error(self._model_error)
            if raise_errors:
                raise

    def _rebuild_mppi(self) -> None:
        config = self._config_from({n: self._p(n) for n in self._CONFIG_PARAMS})
        gp = int(self._p("gamma_pushes"))
        schedule = GammaSchedule(gamma=config.gamma, pushes=None if gp < 0 else gp)
        model = self._model if self._model is not None else self._service_model
        pushes = 0 if self._mppi is None else self._mppi.push_count
        self._mppi = MPPI(model, config, gamma_schedule=schedule)
        self._mppi.push_count = pushes
        self._config_dirty = False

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
            if self._pose_count > self._fresh_after:
                self._pose = state
                self._pose_stamp = msg.header.stamp
            self._wake.notify_all()

    def _on_goal(self, msg: PoseStamped) -> None:
        self._goals_received += 1
        k = self._goals_received
        goal = pose_to_state(msg.pose)
        x_min, x_max, y_min, y_max = self._p("workspace")
        if goal is None:
            self._refuse_goal(f"goal #{k} refused: non-finite values or a zero quaternion")
            return
        if not (x_min <= goal[0] <= x_max and y_min <= goal[1] <= y_max):
            self._refuse_goal(f"goal #{k} refused: ({goal[0]:.3f}, {goal[1]:.3f}) lies outside "
                              f"the workspace x [{x_min}, {x_max}], y [{y_min}, {y_max}]")
            return
        with self._lock:
            self._generation += 1
            self._task = GoalTask(goal=goal, waypoints=self._waypoints_for(goal, self._waypoints),
                                  generation=self._generation, received=time.monotonic())
            self._wake.notify_all()
        self.get_logger().info(f"new goal x={goal[0]:.3f} y={goal[1]:.3f} "
                               f"theta={goal[2]:.3f} with {len(self._waypoints)} waypoints")
        self._set_status(PlannerStatus.PHASE_PLANNING,
                         f"goal #{k} accepted: x={goal[0]:.3f} y={goal[1]:.3f} "
                         f"theta={goal[2]:.3f}", goal=[float(v) for v in goal])

    def _refuse_goal(self, reason: str) -> None:
        self.get_logger().warning(reason)
        self._set_status(PlannerStatus.PHASE_REFUSED_GOAL, reason)

    def _on_waypoints(self, msg: Path) -> None:
        points = []
        for ps in msg.poses:
            s = pose_to_state(ps.pose)
            if s is None:
                self.get_logger().warning("ignored a waypoint path with non-finite poses")
                return
            points.append(s)
        x_min, x_max, y_min, y_max = self._p("workspace")
        outside = [i for i, q in enumerate(points)
                   if not (x_min <= q[0] <= x_max and y_min <= q[1] <= y_max)]
        if outside:
            q = points[outside[0]]
            reason = (f"waypoints refused: waypoint {outside[0]} of {len(points)} "
                      f"({q[0]:.3f}, {q[1]:.3f}) lies outside the workspace x [{x_min}, "
                      f"{x_max}], y [{y_min}, {y_max}]; not followed")
            self.get_logger().warning(reason)
            with self._lock:
                phase = self._status.phase
            self._set_status(phase, reason)
            return
        with self._lock:
            self._waypoints = points
            task = self._task
            if task is not None and not task.done:
                task.waypoints = self._waypoints_for(task.goal, points)
                task.index = 0
                self._wake.notify_all()
        self.get_logger().info(f"received {len(points)} waypoints")

    @staticmethod
    def _waypoints_for(goal: np.ndarray, points: list) -> list:
        """The waypoints of a path that ends at ``goal`` (within 1 mm), the goal left out; a
        path that ends elsewhere belongs to another goal and is not followed."""
        if not points or float(np.hypot(*(points[-1][:2] - goal[:2]))) > 1e-3:
            return []
        return [p for p in points[:-1]]

    def _on_result(self, msg: PushResult) -> None:
        with self._lock:
            self._results[int(msg.command.id)] = msg
            if msg.success and all(math.isfinite(v) for v in msg.pose_after):
                # The executor measured this pose after the box settled. /box/pose messages
                # already in flight may be older, so the next two are skipped; the loop plans
                # from pose_after until fresher poses arrive (a reset, say).
                self._pose = np.array(msg.pose_after, dtype=float)
                self._fresh_after = self._pose_count + 2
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

    def goal_cost(self, state: np.ndarray, goal: np.ndarray) -> float:
        q = np.asarray(self._p("q_diag"), float)
        e = state - goal
        e[2] = wrap_angle(e[2])
        return float(np.sum(q * e * e))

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

    def _loop_once(self) -> None:
        if not self._wait(lambda: self._task is not None and not self._task.done, 0.5):
            return
        self._wait(lambda: self._pose_count > self._fresh_after, 0.5)
        with self._lock:
            task = self._task
            pose = None if self._pose is None else self._pose.copy()
            dirty = self._config_dirty
        if dirty:
            self._rebuild_mppi()
        if not task.started:  # same seed, same episode
            self._mppi.reset(seed=int(self._p("seed")))
            task.started = True
        if pose is None:
            self._set_status(PlannerStatus.PHASE_WAITING_FOR_POSE, "no /box/pose yet")
            self._wait(lambda: self._pose is not None, 1.0)
            return
        goal = task.goal
        cost = self.goal_cost(pose, goal)
        target, index = self._current_target(task, pose)
        pos_err, ang_err = _pose_gap(pose, goal)
        common = dict(goal=goal.tolist(), target=target.tolist(), waypoint_index=index,
                      pushes=task.pushes, cost=cost)
        if index < 0 and pos_err <= self._p("position_tolerance") \
                and ang_err <= self._p("angle_tolerance"):
            task.done = True
            self._set_status(PlannerStatus.PHASE_REACHED,
                             f"goal reached in {task.pushes} pushes: position error "
                             f"{pos_err:.4f} m, angle error {ang_err:.3f} rad", **common)
            self.get_logger().info(self._status.message)
            return
        if task.attempts >= int(self._p("push_budget")):
            task.done = True
            self._set_status(PlannerStatus.PHASE_BUDGET_EXHAUSTED,
                             f"push budget of {task.attempts} used up; position error "
                             f"{pos_err:.4f} m, angle error {ang_err:.3f} rad", **common)
            self.get_logger().info(self._status.message)
            return
        wait_wp = float(self._p("wait_for_waypoints"))
        if not task.waypoints and task.attempts == 0 and wait_wp > 0 \
                and time.monotonic() - task.received < wait_wp:
            self._set_status(PlannerStatus.PHASE_PLANNING,
                             "waiting for /planner/waypoints for this goal", **common)
            self._wait(lambda: bool(task.waypoints) or self._task is not task, 0.5)
            return
        if self._model is None and not self._service_model.available():
            self._set_status(PlannerStatus.PHASE_WAITING_FOR_MODEL,
                             f"waiting for {self._service_model.service_name}", **common)
            self._service_model.available(wait=1.0)
            return

        if self._status.phase != PlannerStatus.PHASE_WAITING_FOR_MODEL:
            # While the model is away, trying it again is still waiting: the phase changes
            # when a prediction succeeds (to pushing).
            self._set_status(PlannerStatus.PHASE_PLANNING, "", **common)
        t0 = time.perf_counter()
        try:
            action = self._mppi.step(pose, target)
            sigma = self._mppi.chosen_uncertainty()
        except ModelUnavailable as exc:
            self._mppi.retract_push()
            self._set_status(PlannerStatus.PHASE_WAITING_FOR_MODEL, str(exc), **common)
            self.get_logger().warning(f"model unavailable: {exc}", throttle_duration_sec=5.0)
            self._wait(lambda: self._stop.is_set(), 1.0)
            return
        plan_time = time.perf_counter() - t0
        with self._lock:
            now = None if self._pose is None else self._pose.copy()
        if now is not None:
            moved, turned = _pose_gap(now, pose)
            if moved > self._p("replan_distance") or turned > self._p("replan_angle"):
                # Planned from a pose the box has left: do not send it; plan again.
                self._mppi.retract_push()
                self.get_logger().info(f"the box moved {moved:.3f} m, {turned:.3f} rad while "
                                       "the push was planned; planning again from where it is")
                return
        if self._p("publish_rollouts"):
            self._publish_rollouts(pose)
        with self._lock:
            if self._task is not task:  # a new goal arrived while planning
                return

        command_id = self._next_id
        self._next_id += 1
        cmd = PushCommand(id=command_id, direction_x=float(action[0]),
                          direction_y=float(action[1]), contact=float(action[2]),
                          push_length=float(self._p("push_length")))
        cmd.header.stamp = self.get_clock().now().to_msg()
        cmd.header.frame_id = "box"
        task.attempts += 1
        self._set_status(PlannerStatus.PHASE_PUSHING,
                         f"push {task.attempts}: direction ({action[0]:.3f}, {action[1]:.3f}), "
                         f"contact {action[2]:.3f}, planned in {plan_time * 1e3:.1f} ms",
                         last_uncertainty=float(sigma), **common)
        self._cmd_pub.publish(cmd)
        self._wait(lambda: command_id in self._results or self._task is not task,
                   float(self._p("result_timeout")))
        with self._lock:
            result = self._results.pop(command_id, None)
            self._results.clear()
        if result is None:
            if self._task is task:
                self._set_status(PlannerStatus.PHASE_PLANNING,
                                 f"no /push_result for push id {command_id} within "
                                 f"{self._p('result_timeout'):.1f} s; replanning", **common)
                self.get_logger().warning(self._status.message)
                self._wait(lambda: False, 0.5)
            return
        if result.success:
            task.pushes += 1
            self._mppi.clear_excluded_actions()
        else:
            self.get_logger().warning(f"push {command_id} failed ({result.status}): "
                                      f"{result.message}; replanning without that action")
            if result.status != PushResult.STATUS_BUSY:
                self._mppi.exclude_action(action)
            else:  # another push is running (a second planner, say): let it finish first
                self._wait(lambda: self._task is not task, float(self._p("busy_backoff")))

    def _current_target(self, task: GoalTask, pose: np.ndarray):
        tol = float(self._p("waypoint_tolerance"))
        while task.index < len(task.waypoints):
            wp = task.waypoints[task.index]
            if float(np.hypot(*(pose[:2] - wp[:2]))) > tol:
                return wp, task.index
            task.index += 1
        return task.goal, -1

    def _publish_rollouts(self, pose: np.ndarray) -> None:
        try:
            rollouts = self._mppi.last_rollouts
            costs = self._mppi.last_costs
            uncertainty = self._mppi.last_uncertainty
            msg = rollout_markers(rollouts, costs, uncertainty, stamp=self.get_clock().now()
                                  .to_msg(), max_rollouts=int(self._p("max_rollout_markers")))
            self._marker_pub.publish(msg)
        except Exception as exc:  # noqa: BLE001 - visualisation must not stop planning
            self.get_logger().warning(f"could not publish rollouts: {exc}",
                                      throttle_duration_sec=10.0)

    def shutdown(self) -> None:
        self._stop.set()
        with self._lock:
            self._wake.notify_all()
        self._thread.join(timeout=5.0)


def _pose_gap(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Distance (m) and absolute wrapped angle (rad) between two poses (x, y, theta)."""
    return float(np.hypot(*(a[:2] - b[:2]))), abs(float(wrap_angle(a[2] - b[2])))


def main(args=None):
    set_torch_threads()
    rclpy.init(args=args)
    node = MPPINode()
    spin(node, num_threads=1)  # every callback is short: one thread is enough
