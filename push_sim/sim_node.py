"""sim_node: owns the simulated push world (push_sim.world.PushWorld), steps it and serves it.

Parameter ``world`` picks the world: ``baxter`` (Baxter pushing with its right arm, the default)
or ``planar`` (a free pusher on a gantry over a larger table, the paper's own simulation; joints
``pusher_x``, ``pusher_y``, ``pusher_z``). Both sit behind the same topics and services.

A physics thread is the only thread that touches the world. It steps the world, publishes
``/clock``, ``/box/pose`` and ``/joint_states`` on the simulated clock, and runs the jobs that
the service callbacks hand it (execute a trajectory, reset the box); the service callbacks run in
a MultiThreadedExecutor and wait for their job, so stepping and publishing go on during a call.

Time: while a trajectory runs the world steps at ``real_time_factor`` (0 = as fast as possible);
while idle it steps at ``idle_real_time_factor`` (default 1: the clock flows like a real robot's;
0 = paused: the world does not step between calls, the clock stops, and the unchanged box pose
and joint states are re-sent at pose_rate of wall-clock time). Every stamp is simulated time
(steps x 1/240 s). While idle, once the box and the arms are at rest (PushWorld.quiescent), the
world sleeps: the clock goes on but the physics is not stepped until the next call. Idle time
depends on the wall clock; sleeping keeps it from changing what the next push does, so the same
seed and the same calls give the same poses in every run.

Graph (msg_docs/graph.md has the whole system):

=========================  ===========================  ========================================
name                       type                         QoS
=========================  ===========================  ========================================
/clock  (pub)              rosgraph_msgs/Clock          reliable, volatile, keep last 1
/box/pose  (pub)           geometry_msgs/PoseStamped    reliable, volatile, keep last 10
/joint_states  (pub)       sensor_msgs/JointState       reliable, volatile, keep last 10
/sim/box_on_table  (pub)   std_msgs/Bool                reliable, transient local, keep last 1
/box/info  (pub)           push_interfaces/BoxInfo      reliable, transient local, keep last 1
/robot_description (pub)   std_msgs/String (URDF)       reliable, transient local, keep last 1
/sim/markers  (pub)        visualization_msgs/MarkerArray  reliable, transient local, keep last 1
/tf  (pub)                 tf2_msgs/TFMessage           world -> box and every robot link, when
                                                        tf2_msgs is importable (a ROS install)
/planner/status  (sub)     push_interfaces/PlannerStatus  goal and sigma-hat for the markers
/sim/execute_trajectory    push_interfaces/ExecuteTrajectory (service)
/sim/reset_box             push_interfaces/ResetBox (service)
=========================  ===========================  ========================================
"""
from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Optional

import numpy as np
import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from visualization_msgs.msg import MarkerArray

from push_common.qos import LATCHED
from push_common.ros_params import changes, declare, declare_list, read, read_list
from push_common.runtime import run_node
from push_common.settings import Meta, setting
from push_common.world_config import (
    FrictionPatch,
    Hole,
    Rectangle,
    SurfaceConfig,
    UnpredictableZone,
    WorldChoice,
    world_config,
)
from push_interfaces.msg import BoxInfo, PlannerStatus
from push_interfaces.srv import ExecuteTrajectory, ResetBox
from push_sim import visuals
from push_sim.node_params import declare_parts, refuse, refuse_fixed, startup_only
from push_sim.world import PushWorld

WORLD_FRAME = "world"
MAX_SETTLE_TIME = 30.0      # s of simulated time an ExecuteTrajectory call may ask for
# Longest simulated time a call waits for the world to come to rest before it starts (s).
MAX_PRE_SETTLE = 2.0
# While paced, the physics thread never falls further behind the wall clock than this (s).
MAX_LAG = 0.5

QOS_CLOCK = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
QOS_STREAM = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


def time_msg(nanoseconds: int) -> TimeMsg:
    return TimeMsg(sec=int(nanoseconds // 1_000_000_000), nanosec=int(nanoseconds % 1_000_000_000))


@dataclass
class _Job:
    """Work for the physics thread; ``run`` gets the node and returns the response."""

    run: Callable[[], object]
    done: threading.Event = field(default_factory=threading.Event)
    result: object = None
    error: Optional[BaseException] = None


@dataclass(frozen=True)
class SimSettings:
    """sim_node's own parameters; the world's are WorldConfig's (and its parts')."""

    real_time_factor: float = setting(0.0, "Speed of simulated time relative to the wall clock "
                                           "while a trajectory runs: 1 = real time, 0 = as fast "
                                           "as possible.", lo=0.0, hi=100.0)
    idle_real_time_factor: float = setting(1.0, "The same while no trajectory runs (the box "
                                                "rests, the clock flows); 0 = paused between "
                                                "calls (the clock stops).", lo=0.0, hi=100.0)
    seed: int = setting(0, "Seed of the world's random generator (the only randomness).", lo=0,
                        hi=2**31 - 1)
    noise: bool = setting(True, "Per-push randomness on (NoiseConfig.enabled: unpredictable zones "
                                "redrawn, friction jitter, contact noise); false = deterministic "
                                "world.")
    gui: bool = setting(False, "Open pybullet's GUI instead of running headless (DIRECT).")
    pose_rate: float = setting(50.0, "Rate of /box/pose and /joint_states in simulated time "
                                     "(Hz); faster than real time, at most this in wall time "
                                     "too.", lo=1.0, hi=240.0)
    clock_rate: float = setting(100.0, "Rate of /clock in simulated time (Hz).", lo=1.0, hi=240.0)
    marker_rate: float = setting(5.0, "Rate of /sim/markers (the scene, the box and the goal) "
                                      "and of /tf in wall time (Hz, for viewers); 0: neither, "
                                      "and no /robot_description.", lo=0.0, hi=240.0)


# What may change while the node runs; every other parameter is read once, at start-up.
RUN_TIME = ("real_time_factor", "idle_real_time_factor", "pose_rate", "clock_rate")
# The table's zones, patches and holes as flat lists (4, 5 and 4 numbers per item).
ZONES = Meta(doc="Unpredictable zones, 4 numbers each [x_min, x_max, y_min, y_max, ...] (m, "
                 "world, on the table, not overlapping): their tiles' friction is redrawn for "
                 "every push; [] for none.", kind="floats")
PATCHES = Meta(doc="Deterministic friction patches, 5 numbers each [x_min, x_max, y_min, y_max, "
                   "friction, ...] (m, world; friction > 0); [] for none.", kind="floats")
HOLES = Meta(doc="Holes in the table top, 4 numbers each [x_min, x_max, y_min, y_max, ...] (m, "
                 "world, on the table, overlapping no zone, patch or other hole): a box whose "
                 "centre comes over one falls in and is lost; [] for none.", kind="floats")


def _flat_surface(surface: SurfaceConfig) -> tuple[list, list, list]:
    return ([v for z in surface.zones for v in (*z.region.x, *z.region.y)],
            [v for p in surface.patches for v in (*p.region.x, *p.region.y, p.friction)],
            [v for h in surface.holes for v in (*h.region.x, *h.region.y)])


class SimNode(Node):
    """The simulator node (module docstring)."""

    def __init__(self):
        super().__init__("sim_node")
        self._lock = threading.Lock()
        name = declare(self, WorldChoice).world
        defaults = world_config(name)
        self.settings = declare(self, SimSettings)
        # ValueError (the node does not start, main says why) for a zone off the table,
        # overlapping zones, a friction range that is not positive, an initial pose off the
        # table, ...
        noise = replace(declare(self, defaults.noise, skip=("enabled",)),
                        enabled=self.settings.noise)
        pusher = declare(self, defaults.pusher, prefix="pusher_")
        surface = self._declare_surface(defaults.surface)
        # The table's settings first (on a bare table), then the surface checked on that table.
        bare = replace(defaults, noise=noise, pusher=pusher, surface=SurfaceConfig())
        config = replace(declare_parts(self, bare, skip=("name",)), surface=surface)
        self._fixed = startup_only(self, RUN_TIME)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.world = PushWorld(config, seed=self.settings.seed, gui=self.settings.gui)

        self._clock_pub = self.create_publisher(Clock, "/clock", QOS_CLOCK)
        self._pose_pub = self.create_publisher(PoseStamped, "/box/pose", QOS_STREAM)
        self._joint_pub = self.create_publisher(JointState, "/joint_states", QOS_STREAM)
        self._on_table_pub = self.create_publisher(Bool, "/sim/box_on_table", LATCHED)
        self._info_pub = self.create_publisher(BoxInfo, "/box/info", LATCHED)
        self._info_pub.publish(self._box_info())
        self._init_visuals()
        group = ReentrantCallbackGroup()
        self.create_service(ExecuteTrajectory, "/sim/execute_trajectory", self._on_execute,
                            callback_group=group)
        self.create_service(ResetBox, "/sim/reset_box", self._on_reset, callback_group=group)

        self._jobs: "queue.Queue[_Job]" = queue.Queue()
        self._slept = 0          # idle steps taken while the world slept (no physics)
        self._asleep = False
        self._busy = False
        self._running = True
        self._next_pose = 0.0
        self._next_clock = 0.0
        self._wall_pose = self._wall_clock = 0.0  # monotonic time before which none is sent
        self._box_on_table: Optional[bool] = None
        self._pace_reset()
        # Come to rest before the first message (publishing nothing meanwhile): every pose
        # published outside a call is then a rest pose, whenever a reader samples it.
        for _ in range(int(MAX_PRE_SETTLE / self.world.config.time_step)):
            if self.world.quiescent():
                break
            self.world.step()
        self._publish(force=True)
        self._thread = threading.Thread(target=self._physics_loop, name="physics", daemon=True)
        self._thread.start()
        what = "Baxter, table and box" if name == "baxter" else "gantry pusher, table and box"
        s = self.settings
        self.get_logger().info(
            f"simulating {what} (seed {self.world.seed}, noise "
            f"{'on' if s.noise else 'off'}, real_time_factor {s.real_time_factor:g}, idle "
            f"{s.idle_real_time_factor:g}); box at {np.round(self.world.box_pose(), 3).tolist()}")

    def _declare_surface(self, surface: SurfaceConfig) -> SurfaceConfig:
        """The table's friction layout (SurfaceConfig) from its parameters: its settings, the
        zones, patches and holes as flat lists, and the zones' settings as zone_friction and
        zone_cell_size. ValueError naming the bad one."""
        tiles = declare(self, surface, skip=("zones", "patches", "holes"))
        zones, patches, holes = _flat_surface(surface)
        declare_list(self, "zones", zones, ZONES)
        declare_list(self, "patches", patches, PATCHES)
        declare_list(self, "holes", holes, HOLES)
        # The zones' shared settings (zone_friction, zone_cell_size), on a stand-in region.
        template = surface.zones[0] if surface.zones else UnpredictableZone(Rectangle((0, 1),
                                                                                      (0, 1)))
        template = declare_parts(self, template, prefix="zone_")
        zones, patches = read_list(self, "zones", ZONES), read_list(self, "patches", PATCHES)
        holes = read_list(self, "holes", HOLES)
        if len(zones) % 4:
            raise ValueError(f"zones needs 4 numbers per zone, got {len(zones)}")
        if len(holes) % 4:
            raise ValueError(f"holes needs 4 numbers per hole, got {len(holes)}")
        if len(patches) % 5:
            raise ValueError(f"patches needs 5 numbers per patch, got {len(patches)}")
        return replace(
            tiles,
            zones=tuple(replace(template, region=Rectangle(zones[k:k + 2], zones[k + 2:k + 4]))
                        for k in range(0, len(zones), 4)),
            patches=tuple(FrictionPatch(Rectangle(patches[k:k + 2], patches[k + 2:k + 4]),
                                        patches[k + 4]) for k in range(0, len(patches), 5)),
            holes=tuple(Hole(Rectangle(holes[k:k + 2], holes[k + 2:k + 4]))
                        for k in range(0, len(holes), 4)))

    # --- parameters -----------------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        """Only RUN_TIME parameters change while the node runs; the change is checked whole
        before any of it is applied."""
        changed = changes(params)
        refusal = refuse_fixed(changed, self._fixed)
        if refusal is not None:
            return refusal
        try:
            settings = read(self, SimSettings, changed)
        except (TypeError, ValueError) as exc:
            return refuse(str(exc))
        with self._lock:
            self.settings = settings
            self._pace_reset()
        return SetParametersResult(successful=True)

    # --- publishing -----------------------------------------------------------------------------
    def _ticks(self) -> int:
        """Simulated time in steps: the world's physics steps plus the steps it slept."""
        return self.world.steps + self._slept

    def _now(self) -> float:
        return self._ticks() * self.world.config.time_step

    def _stamp_ns(self) -> int:
        return int(round(self._ticks() * self.world.config.time_step * 1e9))

    def _publish(self, force: bool = False) -> Optional[TimeMsg]:
        """Publish what is due at the current simulated time; returns the pose stamp if sent.

        Each stream is sent when it is due in simulated time and, faster than real time
        (real_time_factor 0 or above 1), no more often than its rate in wall time as well: a
        reader cannot use more, and publishing every simulated period slowed the physics of a
        push through the nodes by about a third (bench/bench_sim.py). ``force`` sends all."""
        t = self._now()
        wall = time.monotonic()
        stamp = None
        eps = 1e-9
        clock_period = 1.0 / self.settings.clock_rate
        pose_period = 1.0 / self.settings.pose_rate
        if force or (t + eps >= self._next_clock and wall >= self._wall_clock):
            stamp = time_msg(self._stamp_ns())
            self._clock_pub.publish(Clock(clock=stamp))
            self._next_clock = max(self._next_clock + clock_period, t) if not force \
                else t + clock_period
            self._wall_clock = wall + clock_period
        sent = None
        if force or (t + eps >= self._next_pose and wall >= self._wall_pose):
            stamp = stamp or time_msg(self._stamp_ns())
            self._publish_pose(stamp)
            self._publish_joints(stamp)
            self._next_pose = max(self._next_pose + pose_period, t) if not force \
                else t + pose_period
            self._wall_pose = wall + pose_period
            sent = stamp
            self._check_on_table()  # with every pose sent (and every forced one)
        rate = self.settings.marker_rate
        if rate > 0 and (force or wall >= self._next_marker):  # for people: wall time
            self._publish_visuals(stamp or time_msg(self._stamp_ns()))
            self._next_marker = wall + 1.0 / rate
        return sent

    def _check_on_table(self) -> None:
        on_table = self.world.box_on_table()
        if on_table != self._box_on_table:
            if self._box_on_table is not None and not on_table:
                pos, _ = self.world.box_pose_3d()
                self.get_logger().error(f"the box fell off the table: it is at "
                                        f"{np.round(pos, 3).tolist()}; /sim/reset_box puts it back")
            self._box_on_table = on_table
            self._on_table_pub.publish(Bool(data=on_table))

    # --- what RViz and Foxglove show (push_sim.visuals) ------------------------------------
    def _box_info(self) -> BoxInfo:
        """The box and the pusher of this world, for /box/info (recorded into every bag)."""
        cfg = self.world.config
        msg = BoxInfo()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = "box"
        msg.name = "box"
        msg.size_x, msg.size_y, msg.size_z = (float(v) for v in cfg.box_size)
        msg.pusher_radius = float(cfg.pusher.radius)
        msg.source = f"simulation: world {cfg.name}"
        return msg

    def _init_visuals(self) -> None:
        self._planner_goal = None
        self._planner_sigma: Optional[float] = None
        self._next_marker = 0.0  # monotonic time of the next /sim/markers
        self._tf_pub = None
        if self.settings.marker_rate <= 0:
            return
        self._description_pub = self.create_publisher(String, "/robot_description", LATCHED)
        try:
            self._description_pub.publish(String(data=self.world.urdf_path.read_text()))
        except OSError as exc:  # reported; the simulation goes on without a description
            self.get_logger().error(f"no /robot_description: cannot read the robot's URDF "
                                    f"{self.world.urdf_path}: {exc}")
        self._marker_pub = self.create_publisher(MarkerArray, "/sim/markers", LATCHED)
        self.create_subscription(PlannerStatus, "/planner/status", self._on_planner_status,
                                 LATCHED)
        if visuals.tf_available():
            from tf2_msgs.msg import TFMessage
            self._tf_pub = self.create_publisher(TFMessage, "/tf", 100)
        else:
            self.get_logger().info("tf2_msgs is not importable (no ROS install): no /tf; "
                                   "/sim/markers and /robot_description are published")

    def _on_planner_status(self, msg: PlannerStatus) -> None:
        with self._lock:
            self._planner_goal = list(msg.goal)
            if msg.phase == PlannerStatus.PHASE_PUSHING:
                self._planner_sigma = float(msg.last_uncertainty)

    def _publish_visuals(self, stamp: TimeMsg) -> None:
        """Markers (and /tf) of the world now; called by the physics thread."""
        cfg = self.world.config
        pos, orn = self.world.box_pose_3d()
        with self._lock:
            goal, sigma = self._planner_goal, self._planner_sigma
        markers = visuals.scene_markers(cfg, self.world.surface.regions(), stamp)
        markers.append(visuals.box_marker(pos, orn, cfg.box_size, sigma, stamp))
        markers.append(visuals.goal_marker(goal, cfg.box_size, cfg.table_height + 0.002, stamp))
        self._marker_pub.publish(visuals.marker_array(markers))
        if self._tf_pub is not None:
            msg = visuals.tf_message(self.world.link_poses(), (pos, orn), stamp)
            if msg is not None:
                self._tf_pub.publish(msg)

    def _publish_pose(self, stamp: TimeMsg) -> None:
        pos, orn = self.world.box_pose_3d()
        msg = PoseStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = WORLD_FRAME
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in pos)
        (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
         msg.pose.orientation.w) = (float(v) for v in orn)
        self._pose_pub.publish(msg)

    def _publish_joints(self, stamp: TimeMsg) -> None:
        names, q, v = self.world.joint_state()
        msg = JointState()
        msg.header.stamp = stamp
        msg.header.frame_id = ""
        msg.name = names
        msg.position = q.tolist()
        msg.velocity = v.tolist()
        self._joint_pub.publish(msg)

    # --- pacing ---------------------------------------------------------------------------------
    def _pace_reset(self) -> None:
        self._pace_wall = time.monotonic()
        self._pace_sim = self._now() if hasattr(self, "_slept") else 0.0

    def _pace(self, factor: float) -> None:
        """Sleep so that simulated time runs at ``factor`` x the wall clock (0: no sleep)."""
        if factor <= 0.0:
            return
        target = self._pace_wall + (self._now() - self._pace_sim) / factor
        now = time.monotonic()
        if target > now:
            time.sleep(target - now)
        elif now - target > MAX_LAG:
            self._pace_reset()

    def _after_step(self) -> bool:
        self._publish()
        with self._lock:
            factor = self.settings.real_time_factor
        self._pace(factor)
        return self._running

    # --- physics thread -------------------------------------------------------------------------
    def _physics_loop(self) -> None:
        mode_busy = False
        while self._running:
            try:
                job = self._jobs.get_nowait()
            except queue.Empty:
                job = None
            if job is not None:
                if not mode_busy:
                    self._pace_reset()
                    mode_busy = True
                self._asleep = False
                try:
                    job.result = job.run()
                except Exception as exc:  # noqa: BLE001 - reported to the caller, never kills the thread
                    job.error = exc
                finally:
                    job.done.set()
                continue
            if mode_busy:
                self._pace_reset()
                mode_busy = False
            with self._lock:
                idle = self.settings.idle_real_time_factor
            if idle <= 0.0:
                # Paused: no steps; the current state is re-sent at pose_rate (wall clock) with
                # its unchanged stamp, so that late subscribers still get a pose.
                try:
                    job = self._jobs.get(timeout=1.0 / self.settings.pose_rate)
                    self._jobs.put(job)
                except queue.Empty:
                    self._publish(force=True)
                self._pace_reset()
                continue
            # Everything at rest: sleep (no physics) until the next job, so that idle time, which
            # depends on the wall clock, never changes what the next push does. Checked before
            # stepping, exactly as _settle_world does: both stop at the same first rest state.
            try:
                if not self._asleep and self.world.quiescent():
                    self._asleep = True
                if self._asleep:
                    self._slept += 1
                else:
                    self.world.step()
                self._publish()
            except Exception as exc:  # noqa: BLE001 - keep serving; a broken world shows in the log
                if not self.context.ok():  # SIGINT shut the context down: we are stopping
                    break
                self.get_logger().error(f"physics step failed: {exc!r}")
                time.sleep(0.1)
            self._pace(idle)

    def _settle_world(self) -> None:
        """Step (publishing, paced) until the world is quiescent, at most MAX_PRE_SETTLE s.

        A call may arrive while the world still moves after the previous one; starting only
        once it rests makes the start state independent of when the call arrived.
        """
        for _ in range(int(MAX_PRE_SETTLE / self.world.config.time_step)):
            if self.world.quiescent():
                return
            self.world.step()
            self._after_step()
        self.get_logger().debug("the world did not come to rest before the call")

    def _submit(self, run: Callable[[], object]):
        job = _Job(run)
        self._jobs.put(job)
        while not job.done.wait(0.1):
            if not (self._running and rclpy.ok(context=self.context)):
                raise RuntimeError("sim_node is shutting down")
        if job.error is not None:
            raise job.error
        return job.result

    # --- services -------------------------------------------------------------------------------
    def _claim(self) -> bool:
        with self._lock:
            if self._busy:
                return False
            self._busy = True
            return True

    def _release(self) -> None:
        with self._lock:
            self._busy = False

    def _on_execute(self, request: ExecuteTrajectory.Request, response: ExecuteTrajectory.Response):
        response.success = False
        response.final_error = float("nan")
        response.box_on_table = bool(self._box_on_table)
        response.box_pose = [float("nan")] * 3
        if not self._claim():
            response.message = "refused: another trajectory or reset is running"
            return response
        try:
            traj = request.trajectory
            names = list(traj.joint_names)
            times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in traj.points]
            bad = [k for k, p in enumerate(traj.points) if len(p.positions) != len(names)]
            if bad:
                got = len(traj.points[bad[0]].positions)
                response.message = (f"refused: point {bad[0]} has {got} positions for "
                                    f"{len(names)} joints")
                return response
            positions = np.array([list(p.positions) for p in traj.points], dtype=float)
            settle = float(request.settle_time)
            if not (math.isfinite(settle) and 0.0 <= settle <= MAX_SETTLE_TIME):
                response.message = f"refused: settle_time must be in [0, {MAX_SETTLE_TIME}] s, " \
                                   f"got {settle!r}"
                return response
            try:
                self.world.check_trajectory(names, times, positions.reshape(len(times), -1)
                                            if len(times) else np.zeros((0, len(names))))
            except ValueError as exc:
                response.message = f"refused: {exc}"
                return response

            def run():
                self._settle_world()
                noise = self.world.begin_push()
                outcome = self.world.run_trajectory(names, times, positions, settle_time=settle,
                                                    on_step=self._after_step)
                if outcome.box_on_table and not outcome.aborted:
                    # Answer only once everything rests: every pose published until the next
                    # call is then the same, whenever a reader samples it.
                    self._settle_world()
                stamp = self._publish(force=True)
                return noise, outcome, stamp, self.world.box_pose()

            noise, outcome, stamp, pose = self._submit(run)
            response.success = not outcome.aborted
            response.final_error = outcome.final_error
            response.box_on_table = outcome.box_on_table
            response.box_pose = [float(v) for v in pose]
            response.settled_stamp = stamp
            response.settled = outcome.settled
            notes = [f"ran {len(times)} points in {outcome.duration:.2f} s simulated time",
                     f"final joint error {outcome.final_error:.4f} rad"]
            if not outcome.settled:
                notes.append("the box was still moving when the settle time ran out")
            if not outcome.box_on_table:
                notes.append("the box fell off the table")
            if outcome.aborted:
                notes.append("aborted: shutting down")
            if self.world.config.noise.enabled:
                notes.append(f"noise: table friction x {noise.table_jitter:.3f}, pusher "
                             f"friction {noise.pusher_box_friction:.2f}, robot offset "
                             f"{np.round(np.array(noise.robot_offset) * 1000, 1).tolist()} mm, "
                             f"{noise.zone_fraction:.0%} of the box on the unpredictable zone")
            response.message = "; ".join(notes)
            self.get_logger().info(f"trajectory done: {response.message}")
            return response
        except Exception as exc:  # noqa: BLE001 - never let a bad request kill the node
            self.get_logger().error(f"execute_trajectory failed: {exc!r}")
            response.success = False
            response.message = f"failed: {exc}"
            return response
        finally:
            self._release()

    def _on_reset(self, request: ResetBox.Request, response: ResetBox.Response):
        response.success = False
        if not self._claim():
            response.message = "refused: a trajectory or reset is running"
            response.pose = [float("nan")] * 3
            return response
        try:
            pose = [float(v) for v in request.pose]
            seed = int(request.seed)
            if seed < -1:
                response.message = f"refused: seed must be -1 (keep) or >= 0, got {seed}"
                response.pose = [float(v) for v in self.world.box_pose()]
                self.get_logger().warning(f"reset_box: {response.message}")
                return response

            def run():
                self._settle_world()
                try:
                    if seed >= 0:
                        why = self.world.pose_on_table(pose)   # refused before anything moves
                        if why:
                            raise ValueError(why)
                        self.world.reseed(seed)
                    after = self.world.reset_box(pose)
                    self._settle_world()
                    after = self.world.box_pose()
                    self._publish(force=True)
                    return True, "", after
                except ValueError as exc:
                    return False, str(exc), self.world.box_pose()

            ok, why, after = self._submit(run)
            response.success = ok
            response.pose = [float(v) for v in after]
            response.message = ((f"box at {np.round(after, 4).tolist()}"
                                 + (f", world seed {seed}, robot at home" if seed >= 0 else ""))
                                if ok else f"refused: {why}")
            if ok:
                self.get_logger().info(f"reset_box {np.round(pose, 4).tolist()}: "
                                       f"{response.message}")
            else:
                self.get_logger().warning(f"reset_box {np.round(pose, 4).tolist()}: "
                                          f"{response.message}")
            return response
        except Exception as exc:  # noqa: BLE001 - never let a bad request kill the node
            self.get_logger().error(f"reset_box failed: {exc!r}")
            response.message = f"failed: {exc}"
            response.pose = [float("nan")] * 3
            return response
        finally:
            self._release()

    def shutdown(self) -> None:
        """Stop the physics thread and close the world."""
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.world.close()


def main(args=None):
    return run_node(SimNode, "sim_node", num_threads=4, args=args)


if __name__ == "__main__":
    main()
