"""executor_node: turns each /push_command into an arm trajectory and answers on /push_result.

For every command it validates the message, plans the push for one Baxter arm with
push_sim.kinematics (waypoints, IK, FK check, timing from the joint velocity limits; in the
planar world, parameter ``world:=planar``, for the gantry pusher of push_sim.gantry, whose joints
are the tip's coordinates, with the same waypoints, checks and timing), sends the
joint trajectory to ``/sim/execute_trajectory`` (the same trajectory a real Baxter's controller
would get), waits until the box has settled, and publishes a PushResult whose poses are
``/box/pose`` messages: the latest before the push and the one published when the box had
settled. It never dies on bad input: it logs, answers with a status, and keeps serving.

* Malformed command (non-finite value, zero direction, a face outside 0..4, contact outside
  [0, 1], push_length <= 0 or > max_push_length, a direction more than 85 deg off the named
  face's inward normal: push_common.commands.check_command): STATUS_INVALID_COMMAND, nothing
  moves. A non-unit direction is normalised and the result's message says so. A command with
  face FACE_IMPLIED (0) pushes the face its direction implies (the message's first convention).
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
import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from push_common.commands import check_command, command_action
from push_common.geometry import yaw_from_quaternion
from push_common.ros_params import changes, declare, read, replace_from
from push_common.runtime import run_node, stop_worker
from push_common.settings import setting, settings_of
from push_common.world_config import SurfaceConfig, WorldChoice, WorldConfig, world_config
from push_interfaces.msg import PushCommand, PushResult
from push_interfaces.srv import ExecuteTrajectory
from push_sim import gantry
from push_sim.kinematics import (
    STATUS_OUT_OF_WORKSPACE,
    BaxterKinematics,
    KinematicsConfig,
    PlanningError,
    PushPlanConfig,
    Workspace,
    plan_push,
)
from push_sim.node_params import declare_parts, refuse, refuse_fixed

QOS_RELIABLE = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
NAN3 = [float("nan")] * 3
# /box/pose messages kept to find the one published when a push had settled.
RECENT_POSES = 200


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass(frozen=True)
class ExecutorSettings:
    """executor_node's own parameters; the push's are PushPlanConfig's, the arm's
    KinematicsConfig's (GantryConfig's in the planar world), the envelope Workspace's
    (``workspace_x`` ...), and the box, table and pusher WorldConfig's."""

    max_push_length: float = setting(0.3, "Longest push accepted (m).", lo=0.001, hi=1.0)
    settle_time: float = setting(2.0, "Longest simulated time the box may take to settle after "
                                      "a push (s).", lo=0.0, hi=30.0)
    execution_timeout: float = setting(120.0, "Wall-clock seconds to wait for the arm to finish "
                                              "a push.", lo=1.0, hi=3600.0)
    pose_timeout: float = setting(5.0, "Wall-clock seconds to wait for /box/pose and "
                                       "/joint_states.", lo=0.1, hi=60.0)


# The world's settings the executor plans with; the table's extent sets the gantry's limits.
WORLD_SETTINGS = ("box_size", "table_height", "table_center", "table_size")
# Read once, at start-up (the kinematics are built from them); the rest may change at run time.
STARTUP = ("world", "arm", "table_center", "table_size", "pusher_radius", "pusher_length",
           "pusher_mass")


@dataclass(frozen=True)
class _Config:
    """Everything a push is planned and run with, swapped whole on a parameter change."""

    node: ExecutorSettings
    world: WorldConfig
    plan: PushPlanConfig
    kinematics: object          # KinematicsConfig or gantry.GantryConfig
    workspace: Workspace        # as given (right arm); mirrored for the left arm when used


class ExecutorNode(Node):
    """The push executor (module docstring)."""

    def __init__(self):
        super().__init__("executor_node")
        self._lock = threading.Lock()
        self.world_name = declare(self, WorldChoice).world
        defaults = world_config(self.world_name)
        skip = [f.name for f, _ in settings_of(WorldConfig) if f.name not in WORLD_SETTINGS]
        # The table's surface is the simulator's business: the executor plans on a bare table.
        bare = replace(defaults, surface=SurfaceConfig(),
                       pusher=declare(self, defaults.pusher, prefix="pusher_"))
        world = declare_parts(self, bare, skip=skip)
        if self.world_name == "planar":
            table = world.table_rectangle
            limits = gantry.joint_limits(table.x, table.y, world.table_height)
            workspace = Workspace(limits["pusher_x"], limits["pusher_y"], limits["pusher_z"])
            # The gantry is no arm: it moves between pushes as fast as its axes allow.
            plan, kin = replace(PushPlanConfig(), **gantry.PLAN_SPEEDS), gantry.GantryConfig()
        else:
            workspace, plan, kin = Workspace(), PushPlanConfig(), KinematicsConfig()
        self._kin_class = type(kin)
        self._cfg = cfg = _Config(node=declare(self, ExecutorSettings), world=world,
                                  plan=declare(self, plan), kinematics=declare(self, kin),
                                  workspace=declare(self, workspace, prefix="workspace_"))
        self._fixed = [n for n in STARTUP if self.has_parameter(n)]
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if self.world_name == "planar":
            self.arm = gantry.ARM
            self.kinematics = gantry.GantryKinematics(limits, world.pusher, cfg.kinematics)
        else:
            self.arm = cfg.kinematics.arm
            self.kinematics = BaxterKinematics(cfg.kinematics, world.pusher)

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
        """A change is checked whole (every config it touches rebuilt and validated) before any
        of it is applied; STARTUP parameters are refused."""
        changed = changes(params)
        refusal = refuse_fixed(changed, self._fixed)
        if refusal is not None:
            return refusal
        cfg = self._cfg
        try:
            new = _Config(node=read(self, ExecutorSettings, changed),
                          world=replace_from(cfg.world, changed),
                          plan=read(self, PushPlanConfig, changed),
                          kinematics=read(self, self._kin_class, changed),
                          workspace=read(self, Workspace, changed, prefix="workspace_"))
        except (TypeError, ValueError) as exc:
            return refuse(str(exc))
        with self._lock:
            self._cfg = new
            self.kinematics.config = new.kinematics
        return SetParametersResult(successful=True)

    def _workspace(self, cfg: _Config) -> Workspace:
        """The envelope of the pushing arm: as given for the right arm, mirrored for the left."""
        return cfg.workspace.mirrored() if self.arm == "left" else cfg.workspace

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
                max_len = self._cfg.node.max_push_length
                half = self._cfg.world.half_extents
            why, note = check_command(cmd, max_len, half_extents=half)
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
        except Exception as exc:  # noqa: BLE001 - never die on a message
            self.get_logger().error(f"failed to handle push command {cmd.id}: {exc!r}")

    def _run_push(self, cmd: PushCommand, note: str, sent_ns: int) -> None:
        before = list(NAN3)
        try:
            result = self._execute_push(cmd, note, sent_ns)
        except Exception as exc:  # noqa: BLE001 - any failure is answered as a PushResult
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
            cfg = self._cfg
        plan_cfg, ws = cfg.plan, self._workspace(cfg)
        box_size, table_height = cfg.world.box_size, cfg.world.table_height
        settle, timeout = cfg.node.settle_time, cfg.node.execution_timeout
        pose_timeout = cfg.node.pose_timeout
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
        action = command_action(cmd, (box_size[0] / 2.0, box_size[1] / 2.0))
        try:
            traj = plan_push(self.kinematics, before, action, q_start, box_size,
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
        stop_worker(self._worker, self._pose_cond, timeout=2.0)
        self.kinematics.close()


def main(args=None):
    # Callbacks are short; more threads cost CPU while idle (README).
    return run_node(ExecutorNode, "executor_node", num_threads=1, args=args)


if __name__ == "__main__":
    main()
