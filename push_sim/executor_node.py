"""executor_node: turns each /push_command into an arm trajectory and answers on /push_result.

For every command it validates the message, plans the push for one Baxter arm with
push_sim.kinematics (waypoints, IK, FK check, timing from the joint velocity limits; in the
planar world, parameter ``world:=planar``, for the gantry pusher of push_sim.gantry, whose joints
are the tip's coordinates, with the same waypoints, checks and timing), sends the
joint trajectory to ``/sim/execute_trajectory`` (the same trajectory a real Baxter's controller
would get), waits until the box has settled, and publishes a PushResult whose poses are
``/box/pose`` messages: the latest before the push and the one published when the box had
settled. It never dies on bad input: it logs, answers with a status, and keeps serving.

* Malformed command (non-finite value, zero direction, contact outside [0, 1], push_length <= 0
  or > max_push_length): STATUS_INVALID_COMMAND, nothing moves. A non-unit direction is
  normalised and the result's message says so.
* pose_before is the first /box/pose published after the command was (by the messages' source
  timestamps: publishers on one machine, or clocks in sync), so that a command sent right after
  /sim/reset_box sees the reset pose; q_start the first /joint_states stamped no earlier than it.
  pose_after is the /box/pose the simulator published when the box had settled.
* A command while a push runs: STATUS_BUSY (not queued). The id of the running or the last
  executed push again (id != 0): STATUS_DUPLICATE.
* A waypoint outside the Cartesian workspace: STATUS_OUT_OF_WORKSPACE; no IK solution within
  tolerance: STATUS_IK_FAILED. The box is not touched; the message names the waypoint and by how
  much it failed.
* The box left the table: STATUS_BOX_OFF_TABLE. No box pose, no joint state, no simulator or
  a timeout: STATUS_EXECUTION_FAILED.

QoS: /push_command and /push_result reliable, volatile, keep last 10 (commands and results must
not be lost; no late joiner needs old ones); /box/pose and /joint_states subscribed reliable,
keep last 10 (the sim publishes them reliable; the executor needs the exact settled message).
"""
from __future__ import annotations

import math
import threading
from collections import deque
import time
from dataclasses import replace
from typing import Optional

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import (FloatingPointRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from push_planner.node_main import construct, spin
from push_interfaces.msg import PushCommand, PushResult
from push_interfaces.srv import ExecuteTrajectory
from push_sim import baxter_model, gantry
from push_sim.config import WORLD_NAMES, world_config
from push_sim.kinematics import (STATUS_OUT_OF_WORKSPACE, BaxterKinematics, KinematicsConfig,
                                 PlanningError, PushPlanConfig, Workspace, plan_push)
from push_sim.world import yaw_from_quaternion

QOS_RELIABLE = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
NAN3 = [float("nan")] * 3
# /box/pose messages kept to find the one published when a push had settled.
RECENT_POSES = 200


def _range(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=lo, to_value=hi)]


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def validate_command(msg: PushCommand, max_push_length: float) -> tuple[Optional[str], str]:
    """(reason it is refused or None, note for the result message)."""
    values = {"direction_x": msg.direction_x, "direction_y": msg.direction_y,
              "contact": msg.contact, "push_length": msg.push_length}
    bad = [k for k, v in values.items() if not math.isfinite(v)]
    if bad:
        return f"non-finite {', '.join(f'{k}={values[k]!r}' for k in bad)}", ""
    norm = math.hypot(msg.direction_x, msg.direction_y)
    if norm < 1e-9:
        return (f"zero push direction ({msg.direction_x!r}, {msg.direction_y!r})", "")
    if not 0.0 <= msg.contact <= 1.0:
        return f"contact {msg.contact!r} is outside [0, 1]", ""
    if not msg.push_length > 0.0:
        return f"push_length {msg.push_length!r} m must be > 0", ""
    if msg.push_length > max_push_length:
        return (f"push_length {msg.push_length:.3f} m exceeds max_push_length "
                f"{max_push_length:.3f} m", "")
    note = f"direction normalised from length {norm:.3f}" if abs(norm - 1.0) > 1e-6 else ""
    return None, note


class ExecutorNode(Node):
    """The push executor (module docstring)."""

    def __init__(self):
        super().__init__("executor_node")
        self._lock = threading.Lock()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        d = self.declare_parameter
        d("world", "baxter", ParameterDescriptor(
            description=f"Which world's robot pushes: one of {list(WORLD_NAMES)} ('baxter': IK "
                        "on Baxter's arm; 'planar': the gantry pusher). It must match sim_node's.",
            read_only=True))
        self.world_name = self.get_parameter("world").value
        if self.world_name not in WORLD_NAMES:
            raise ValueError(f"unknown world {self.world_name!r}; the worlds are "
                             f"{list(WORLD_NAMES)}")
        world = world_config(self.world_name)
        plan = PushPlanConfig()
        kin = KinematicsConfig()
        if self.world_name == "planar":
            table = world.table_rectangle
            limits = gantry.joint_limits(table.x, table.y, world.table_height)
            ws = Workspace(limits["pusher_x"], limits["pusher_y"], limits["pusher_z"])
            # The gantry is no arm: it moves between pushes as fast as its axes allow.
            plan = replace(plan, **gantry.PLAN_SPEEDS)
        else:
            ws = Workspace()
        d("arm", "right", ParameterDescriptor(
            description="Which arm pushes: 'right' or 'left' (the workspace is mirrored about "
                        "y = 0 for the left arm).", read_only=True))
        d("box_size", list(world.box_size), ParameterDescriptor(
            description="Box size [x, y, z] in metres (x along the box frame's x axis).",
            type=ParameterType.PARAMETER_DOUBLE_ARRAY))
        d("table_height", world.table_height, ParameterDescriptor(
            description="z of the table top in the world frame, m.",
            floating_point_range=_range(-1.5, 1.0)))
        d("standoff", plan.standoff, ParameterDescriptor(
            description="The pusher starts this far before the contact point, m.",
            floating_point_range=_range(0.0, 0.1)))
        d("clearance", plan.clearance, ParameterDescriptor(
            description="Transit height of the pusher tip above the box top, m.",
            floating_point_range=_range(0.01, 0.3)))
        d("push_speed", plan.push_speed, ParameterDescriptor(
            description="Pusher speed along the stroke, m/s.",
            floating_point_range=_range(0.005, 0.5)))
        d("transit_speed", plan.transit_speed, ParameterDescriptor(
            description="Pusher speed on the transit above the table between pushes, m/s.",
            floating_point_range=_range(0.01, 2.0)))
        d("vertical_speed", plan.vertical_speed, ParameterDescriptor(
            description="Pusher speed going down to and up from the push height, m/s.",
            floating_point_range=_range(0.01, 2.0)))
        d("velocity_scale", plan.velocity_scale, ParameterDescriptor(
            description="Safety factor: joints move at most this fraction of their URDF velocity "
                        "limit.", floating_point_range=_range(0.05, 1.0)))
        d("position_tolerance", kin.position_tolerance, ParameterDescriptor(
            description="Largest accepted FK position error of an IK solution, m.",
            floating_point_range=_range(0.0005, 0.05)))
        d("workspace_x", list(ws.x), ParameterDescriptor(
            description="Cartesian safety envelope of the pusher tip: [x_min, x_max], m (right "
                        "arm; mirrored for the left).", type=ParameterType.PARAMETER_DOUBLE_ARRAY))
        d("workspace_y", list(ws.y), ParameterDescriptor(
            description="[y_min, y_max] of the envelope, m.",
            type=ParameterType.PARAMETER_DOUBLE_ARRAY))
        d("workspace_z", list(ws.z), ParameterDescriptor(
            description="[z_min, z_max] of the envelope, m.",
            type=ParameterType.PARAMETER_DOUBLE_ARRAY))
        d("max_push_length", 0.3, ParameterDescriptor(
            description="Longest push accepted, m.", floating_point_range=_range(0.001, 1.0)))
        d("settle_time", 2.0, ParameterDescriptor(
            description="Longest simulated time the box may take to settle after a push, s.",
            floating_point_range=_range(0.0, 30.0)))
        d("execution_timeout", 120.0, ParameterDescriptor(
            description="Wall-clock seconds to wait for the arm to finish a push.",
            floating_point_range=_range(1.0, 3600.0)))
        d("pose_timeout", 5.0, ParameterDescriptor(
            description="Wall-clock seconds to wait for /box/pose and /joint_states.",
            floating_point_range=_range(0.1, 60.0)))
        self._apply_config()
        if self.world_name == "planar":
            self.arm = gantry.ARM
            self.kinematics = gantry.GantryKinematics(limits, world.pusher)
            self.kinematics.config = replace(self.kinematics.config,
                                             position_tolerance=self.position_tolerance)
        else:
            self.arm = self.get_parameter("arm").value
            self.kinematics = BaxterKinematics(replace(kin, arm=self.arm), world.pusher)

        self._latest_pose: Optional[PoseStamped] = None
        # (message, source timestamp in ns of the publisher's wall clock), in arrival order.
        self._recent_poses: deque = deque(maxlen=RECENT_POSES)
        self._recent_joints: deque = deque(maxlen=RECENT_POSES)
        self._pose_cond = threading.Condition()
        self._busy = False
        self._running_id: Optional[int] = None
        self._last_id: Optional[int] = None
        self._worker: Optional[threading.Thread] = None
        self._shutting_down = False

        commands = MutuallyExclusiveCallbackGroup()
        sensors = MutuallyExclusiveCallbackGroup()  # never blocked: a push runs in its own thread
        self._client_group = ReentrantCallbackGroup()
        self.create_subscription(PushCommand, "/push_command", self._on_command, QOS_RELIABLE,
                                 callback_group=commands)
        self.create_subscription(PoseStamped, "/box/pose", self._on_pose, QOS_RELIABLE,
                                 callback_group=sensors)
        self.create_subscription(JointState, "/joint_states", self._on_joints, QOS_RELIABLE,
                                 callback_group=sensors)
        self._result_pub = self.create_publisher(PushResult, "/push_result", QOS_RELIABLE)
        self._execute = self.create_client(ExecuteTrajectory, "/sim/execute_trajectory",
                                           callback_group=self._client_group)
        self.get_logger().info(f"executing pushes with the {self.arm} arm")

    # --- parameters -----------------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "arm" and p.value not in baxter_model.ARMS + (gantry.ARM,):
                return SetParametersResult(
                    successful=False,
                    reason=f"arm must be one of {baxter_model.ARMS} (Baxter; the planar world's "
                           f"gantry ignores it), got {p.value!r}")
            if p.name == "box_size":
                v = list(p.value or [])
                if len(v) != 3 or not all(math.isfinite(x) and x > 0.0 for x in v):
                    return SetParametersResult(
                        successful=False, reason=f"box_size must be 3 positive lengths, got {v}")
            if p.name.startswith("workspace_"):
                v = list(p.value or [])
                if len(v) != 2 or not all(math.isfinite(x) for x in v) or not v[0] < v[1]:
                    return SetParametersResult(
                        successful=False,
                        reason=f"{p.name} must be [min, max] with min < max, got {v}")
        if hasattr(self, "plan_config"):
            try:
                self._apply_config({p.name: p.value for p in params})
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_config(self, override: Optional[dict] = None) -> None:
        override = override or {}

        def g(name):
            return override[name] if name in override else self.get_parameter(name).value

        ws = Workspace(tuple(g("workspace_x")), tuple(g("workspace_y")), tuple(g("workspace_z")))
        arm = g("arm")
        plan = PushPlanConfig(standoff=float(g("standoff")), clearance=float(g("clearance")),
                              push_speed=float(g("push_speed")),
                              transit_speed=float(g("transit_speed")),
                              vertical_speed=float(g("vertical_speed")),
                              velocity_scale=float(g("velocity_scale")))
        with self._lock:
            self.plan_config = plan
            self.workspace = ws.mirrored() if arm == "left" and \
                getattr(self, "world_name", "baxter") == "baxter" else ws
            self.box_size = tuple(float(v) for v in g("box_size"))
            self.table_height = float(g("table_height"))
            self.max_push_length = float(g("max_push_length"))
            self.settle_time = float(g("settle_time"))
            self.execution_timeout = float(g("execution_timeout"))
            self.pose_timeout = float(g("pose_timeout"))
            self.position_tolerance = float(g("position_tolerance"))
        if hasattr(self, "kinematics"):
            self.kinematics.config = replace(self.kinematics.config,
                                             position_tolerance=self.position_tolerance)

    # --- inputs ---------------------------------------------------------------------------------
    def _on_pose(self, msg: PoseStamped, info: dict) -> None:
        with self._pose_cond:
            self._latest_pose = msg
            self._recent_poses.append((msg, int(info.get("source_timestamp", 0))))
            self._pose_cond.notify_all()

    def _on_joints(self, msg: JointState, info: dict) -> None:
        with self._pose_cond:
            self._recent_joints.append((msg, int(info.get("source_timestamp", 0))))
            self._pose_cond.notify_all()

    @staticmethod
    def _first(messages, predicate):
        return next((m for m, ts in messages if predicate(m, ts)), None)

    @staticmethod
    def _pose_of(msg: Optional[PoseStamped]) -> list[float]:
        if msg is None:
            return list(NAN3)
        p, q = msg.pose.position, msg.pose.orientation
        return [p.x, p.y, yaw_from_quaternion((q.x, q.y, q.z, q.w))]

    def _wait_for(self, predicate, timeout: float):
        deadline = time.monotonic() + timeout
        with self._pose_cond:
            while True:
                value = predicate()
                if value is not None:
                    return value
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._shutting_down:
                    return None
                self._pose_cond.wait(min(remaining, 0.1))

    # --- commands -------------------------------------------------------------------------------
    def _result(self, cmd: PushCommand, status: int, message: str, before, after,
                stamp=None) -> PushResult:
        res = PushResult()
        res.header.frame_id = "world"
        res.header.stamp = stamp if stamp is not None else self.get_clock().now().to_msg()
        res.command = cmd
        res.pose_before = [float(v) for v in before]
        res.pose_after = [float(v) for v in after]
        res.status = status
        res.success = status == PushResult.STATUS_SUCCESS
        res.message = message
        return res

    def _refuse(self, cmd: PushCommand, status: int, message: str) -> None:
        with self._pose_cond:
            pose = self._pose_of(self._latest_pose)
        self._result_pub.publish(self._result(cmd, status, message, pose, pose))
        self.get_logger().warning(f"push {cmd.id} refused: {message}")

    def _on_command(self, cmd: PushCommand, info: dict) -> None:
        sent_ns = int(info.get("source_timestamp", 0))
        try:
            with self._lock:
                max_len = self.max_push_length
            why, note = validate_command(cmd, max_len)
            if why:
                self._refuse(cmd, PushResult.STATUS_INVALID_COMMAND, f"invalid command: {why}")
                return
            with self._lock:
                if cmd.id != 0 and cmd.id in (self._running_id, self._last_id):
                    duplicate = True
                else:
                    duplicate = False
                    busy = self._busy
                    if not busy:
                        self._busy = True
                        self._running_id = cmd.id
            if duplicate:
                self._refuse(cmd, PushResult.STATUS_DUPLICATE,
                             f"duplicate: push {cmd.id} was already received; not executed again")
                return
            if busy:
                self._refuse(cmd, PushResult.STATUS_BUSY,
                             f"busy: push {self._running_id} is still running; not queued")
                return
            self._worker = threading.Thread(target=self._run_push, args=(cmd, note, sent_ns),
                                            name=f"push-{cmd.id}", daemon=True)
            self._worker.start()
        except Exception as exc:  # never die on a message
            self.get_logger().error(f"failed to handle push command {cmd.id}: {exc!r}")

    def _run_push(self, cmd: PushCommand, note: str, sent_ns: int) -> None:
        before = list(NAN3)
        try:
            result = self._execute_push(cmd, note, sent_ns)
        except Exception as exc:
            self.get_logger().error(f"push {cmd.id} failed: {exc!r}")
            with self._pose_cond:
                before = self._pose_of(self._latest_pose)
            result = self._result(cmd, PushResult.STATUS_EXECUTION_FAILED,
                                  f"execution failed: {exc}", before, before)
        with self._lock:
            self._busy = False
            self._running_id = None
            self._last_id = cmd.id if cmd.id != 0 else self._last_id
        if not self._shutting_down:
            self._result_pub.publish(result)
        if result.success:
            self.get_logger().info(f"push {cmd.id}: status {result.status}: {result.message}")
        else:
            self.get_logger().warning(f"push {cmd.id}: status {result.status}: {result.message}")

    def _execute_push(self, cmd: PushCommand, note: str, sent_ns: int) -> PushResult:
        with self._lock:
            plan_cfg, ws = self.plan_config, self.workspace
            box_size, table_height = self.box_size, self.table_height
            settle, timeout = self.settle_time, self.execution_timeout
            pose_timeout = self.pose_timeout
        # The first pose PUBLISHED after the command was (source timestamps, one wall clock), not
        # an older one still in the queue: a command sent right after a /sim/reset_box must see
        # the box where the reset put it. Arrival order cannot tell (two topics, two writers).
        notes = []
        pose_msg = self._wait_for(
            lambda: self._first(self._recent_poses, lambda m, ts: ts > sent_ns), pose_timeout)
        if pose_msg is None and self._latest_pose is not None:
            pose_msg = self._latest_pose
            notes.append("no /box/pose published after the command arrived (clocks apart?); "
                         "used the latest")
        if pose_msg is None:
            return self._result(cmd, PushResult.STATUS_EXECUTION_FAILED,
                                f"no /box/pose received within {pose_timeout:.1f} s", NAN3, NAN3)
        before = self._pose_of(pose_msg)
        names = self.kinematics.joint_names
        # The joint state of the same moment as the pose (the sim stamps both alike).
        pose_ns = stamp_ns(pose_msg.header.stamp)
        joints = self._wait_for(
            lambda: self._first(self._recent_joints,
                                lambda m, ts: stamp_ns(m.header.stamp) >= pose_ns
                                and set(names) <= set(m.name)), pose_timeout)
        if joints is None:
            return self._result(cmd, PushResult.STATUS_EXECUTION_FAILED,
                                f"no /joint_states with the {self.arm} arm's joints within "
                                f"{pose_timeout:.1f} s", before, before)
        index = {n: i for i, n in enumerate(joints.name)}
        q_start = np.array([joints.position[index[n]] for n in names])
        action = [cmd.direction_x, cmd.direction_y, cmd.contact]
        try:
            traj = plan_push(self.kinematics, before, action, cmd.push_length, q_start, box_size,
                             table_height, plan_cfg, ws)
        except PlanningError as exc:
            status = (PushResult.STATUS_OUT_OF_WORKSPACE if exc.status == STATUS_OUT_OF_WORKSPACE
                      else PushResult.STATUS_IK_FAILED)
            kind = ("outside workspace" if status == PushResult.STATUS_OUT_OF_WORKSPACE
                    else "IK failed")
            return self._result(cmd, status, f"{kind}: {exc}; box not touched", before, before)
        except ValueError as exc:
            return self._result(cmd, PushResult.STATUS_INVALID_COMMAND, f"invalid command: {exc}",
                                before, before)
        if not self._execute.wait_for_service(timeout_sec=pose_timeout):
            return self._result(cmd, PushResult.STATUS_EXECUTION_FAILED,
                                "service /sim/execute_trajectory is not available; box not touched",
                                before, before)
        request = ExecuteTrajectory.Request()
        request.trajectory = self._to_msg(traj)
        request.settle_time = settle
        future = self._execute.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        deadline = time.monotonic() + timeout
        while not done.wait(0.1) and not self._shutting_down and time.monotonic() < deadline:
            pass
        if self._shutting_down and not done.is_set():
            future.cancel()
            return self._result(cmd, PushResult.STATUS_EXECUTION_FAILED,
                                "executor shutting down while the arm moved", before, before)
        if not done.is_set():
            future.cancel()
            return self._result(cmd, PushResult.STATUS_EXECUTION_FAILED,
                                f"the arm did not finish within {timeout:.0f} s", before, before)
        response = future.result()
        if response is None or not response.success:
            why = response.message if response is not None else "no response"
            return self._result(cmd, PushResult.STATUS_EXECUTION_FAILED,
                                f"trajectory not executed: {why}", before, before)
        settled_ns = stamp_ns(response.settled_stamp)
        # The first /box/pose stamped at or after the moment the box had settled (the sim
        # publishes one exactly then), not whatever is latest when this thread wakes up.
        after_msg = self._wait_for(
            lambda: self._first(self._recent_poses,
                                lambda m, ts: stamp_ns(m.header.stamp) >= settled_ns), pose_timeout)
        if after_msg is None:
            after = [float(v) for v in response.box_pose]
            stamp = response.settled_stamp
            notes.append("the settled /box/pose did not arrive; pose_after from the simulator")
        else:
            after = self._pose_of(after_msg)
            stamp = after_msg.header.stamp
        if note:
            notes.insert(0, note)
        notes.append(f"{len(traj.times)} waypoints, {traj.duration:.2f} s, gripper yaw "
                     f"{math.degrees(traj.yaw):.0f} deg")
        if not response.settled:
            notes.append("box still moving when settle_time ran out")
        if not response.box_on_table:
            return self._result(cmd, PushResult.STATUS_BOX_OFF_TABLE,
                                "; ".join(["the box fell off the table"] + notes), before, after,
                                stamp)
        return self._result(cmd, PushResult.STATUS_SUCCESS, "; ".join(notes), before, after, stamp)

    @staticmethod
    def _to_msg(traj) -> JointTrajectory:
        msg = JointTrajectory()
        msg.joint_names = list(traj.joint_names)
        for t, q in zip(traj.times, traj.positions):
            point = JointTrajectoryPoint()
            point.positions = [float(v) for v in q]
            sec, nanosec = divmod(int(round(float(t) * 1e9)), 1_000_000_000)
            point.time_from_start = Duration(sec=sec, nanosec=nanosec)
            msg.points.append(point)
        return msg

    def shutdown(self) -> None:
        self._shutting_down = True
        with self._pose_cond:
            self._pose_cond.notify_all()
        if self._worker is not None and self._worker.is_alive():
            self._worker.join(timeout=2.0)
        self.kinematics.close()


def main(args=None):
    rclpy.init(args=args)
    node = construct(ExecutorNode, "executor_node")
    if node is None:
        return 2
    spin(node, num_threads=1)  # callbacks are short; idle: 14 % of a core, 92 % with 3 threads


if __name__ == "__main__":
    main()
