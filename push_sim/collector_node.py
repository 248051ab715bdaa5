"""collector_node: random pushes for the training data, as in the paper's data collection.

Publishes random PushCommands on ``/push_command`` (ids increasing from ``first_id``), waits for
each ``/push_result`` (``result_timeout``), and puts the box back with ``/sim/reset_box`` at the
start, every ``reset_every`` successful pushes and whenever push_sim.collection.CollectionPlan
says so (box out of the workspace, a push out of reach, the box fell off, ...). Stops after
``pushes`` successful pushes and exits 0; exits 1 when the simulation is not there
(``startup_timeout``) or ``max_consecutive_failures`` pushes in a row failed. Logs progress every
``log_every`` successful pushes (pushes done, failures by reason, resets by reason, rate).

With ``wait_for_recorder`` set to a node name (collect.sh: "recorder"), the first push waits
until that node subscribes to /push_command and /push_result and its first ``<name>/status``
heartbeat reports both topics matched to their publishers, so the bag misses nothing; and
whenever that recorder leaves the graph later (it crashed or was killed), the collector pauses
before the next push, says so, and goes on when a recorder of that name is back (a restarted
recorder writes a new bag), so no push is made that no bag records. A push whose result comes
back while the recorder is gone is not counted towards ``pushes``. "Gone": the node left the
graph, or, once its ``<name>/status`` heartbeat (recorder_node publishes it after every flush)
has been seen, no heartbeat for ``recorder_timeout`` seconds (a SIGKILLed participant stays in
the DDS graph until its lease runs out, ~20 s).

QoS: /push_command and /push_result RELIABLE, VOLATILE, KEEP_LAST 10 (one message per push; none
may be lost).
"""
from __future__ import annotations

import math
import time
from typing import Optional

import numpy as np
import rclpy
from push_interfaces.msg import PushCommand, PushResult
from diagnostic_msgs.msg import DiagnosticStatus
from push_interfaces.srv import ResetBox
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from push_planner.node_main import construct
from push_sim.collection import (PROTOCOLS, STATUS_BUSY, STATUS_NAMES, CollectionConfig,
                                 CollectionPlan, protocol_config, regions_from_flat)
from push_sim.config import WORLD_NAMES, world_config

HEARTBEAT_MARGIN = 0.05  # s: a result this much older than a recorder heartbeat is on its disk
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def _float_range(lo, hi):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi))]


def _int_range(lo, hi):
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


class CollectorNode(Node):
    """Drives one random-push collection (module docstring)."""

    def __init__(self):
        super().__init__("collector")
        ro = dict(read_only=True)
        d = self.declare_parameter
        d("world", "baxter", ParameterDescriptor(
            description=f"the simulated world, one of {list(WORLD_NAMES)}: the defaults of "
                        "start_region, workspace, table and box_size come from it", **ro))
        d("protocol", "start_region", ParameterDescriptor(
            description=f"data protocol, one of {list(PROTOCOLS)}: 'start_region' resets to "
                        "anywhere in start_region; 'even' covers the workspace evenly; 'paper' "
                        "resets to the world's start pose (within 1 cm, its yaw) every "
                        "reset_every pushes, as the paper's robot did", **ro))
        world_name, protocol = self._value("world"), self._value("protocol")
        if world_name not in WORLD_NAMES:
            raise ValueError(f"unknown world {world_name!r}; the worlds are {list(WORLD_NAMES)}")
        c = protocol_config(protocol, world_config(world_name))   # ValueError: unknown protocol
        d("pushes", c.pushes, ParameterDescriptor(
            description="successful pushes to collect, then exit 0",
            integer_range=_int_range(1, 10**7), **ro))
        d("seed", 0, ParameterDescriptor(description="seed of the random pushes and resets",
                                         integer_range=_int_range(0, 2**31 - 1), **ro))
        d("push_length", c.push_length, ParameterDescriptor(
            description="pusher travel after contact, m", floating_point_range=_float_range(
                0.001, 0.5), **ro))
        d("reset_every", c.reset_every, ParameterDescriptor(
            description="reset the box after this many successful pushes (0: only when needed)",
            integer_range=_int_range(0, 10**6), **ro))
        d("start_region", list(c.start_region), ParameterDescriptor(
            description="[x_min, x_max, y_min, y_max] (m, world) of reset poses", **ro))
        d("workspace", list(c.workspace), ParameterDescriptor(
            description="[x_min, x_max, y_min, y_max] (m, world) the box must stay in", **ro))
        d("table", list(c.table), ParameterDescriptor(
            description="[x_min, x_max, y_min, y_max] (m, world) of the table top", **ro))
        d("cover_evenly", c.cover_evenly, ParameterDescriptor(
            description="draw reset poses uniformly over the workspace, not the start region",
            **ro))
        d("avoid_regions", Parameter.Type.DOUBLE_ARRAY, ParameterDescriptor(
            description="regions where no push starts or ends, 4 numbers each "
                        "[x_min, x_max, y_min, y_max, ...] (m, world); for lesioned data", **ro))
        d("theta_range", list(c.theta_range), ParameterDescriptor(
            description="[low, high] of the reset yaw, rad", **ro))
        d("box_size", list(c.box_size), ParameterDescriptor(
            description="[size_x, size_y] of the box, m", **ro))
        d("through_centre", c.through_centre, ParameterDescriptor(
            description="every push's line passes through the box centre (contact follows from "
                        "the direction), so that the nominal box does not turn", **ro))
        d("margin", c.margin, ParameterDescriptor(
            description="metres a push's predicted end keeps from the workspace edge",
            floating_point_range=_float_range(0.0, 0.49), **ro))
        d("result_timeout", 30.0, ParameterDescriptor(
            description="seconds to wait for a PushResult", floating_point_range=_float_range(
                0.1, 3600.0)))
        d("reset_timeout", 10.0, ParameterDescriptor(
            description="seconds to wait for /sim/reset_box", floating_point_range=_float_range(
                0.1, 600.0)))
        d("startup_timeout", 60.0, ParameterDescriptor(
            description="seconds to wait for the simulation (and recorder) to appear",
            floating_point_range=_float_range(0.1, 3600.0)))
        d("max_consecutive_failures", 50, ParameterDescriptor(
            description="give up (exit 1) after this many failed pushes in a row",
            integer_range=_int_range(1, 10**6)))
        d("log_every", 10, ParameterDescriptor(
            description="log progress every this many successful pushes",
            integer_range=_int_range(1, 10**6)))
        d("first_id", 1, ParameterDescriptor(
            description="id of the first PushCommand; later ones count up",
            integer_range=_int_range(1, 2**62), **ro))
        d("wait_for_recorder", "", ParameterDescriptor(
            description="node name of a recorder to wait for before the first push and to "
                        "pause for whenever it is gone (empty: do not wait)", **ro))
        d("recorder_timeout", 5.0, ParameterDescriptor(
            description="seconds without the recorder's status heartbeat after which it counts "
                        "as gone (only once a heartbeat has been seen)",
            floating_point_range=_float_range(0.1, 600.0)))

        gp = self._value
        cfg = CollectionConfig(
            pushes=gp("pushes"), push_length=gp("push_length"), reset_every=gp("reset_every"),
            start_region=tuple(gp("start_region")), workspace=tuple(gp("workspace")),
            table=tuple(gp("table")), cover_evenly=gp("cover_evenly"),
            avoid=regions_from_flat(gp("avoid_regions") or []),
            theta_range=tuple(gp("theta_range")), box_size=tuple(gp("box_size")),
            margin=gp("margin"), through_centre=gp("through_centre"))
        self.plan = CollectionPlan(cfg, np.random.default_rng(gp("seed")))  # ValueError: exit 2
        self.result_timeout = float(gp("result_timeout"))
        self.reset_timeout = float(gp("reset_timeout"))
        self.startup_timeout = float(gp("startup_timeout"))
        self.max_failures = int(gp("max_consecutive_failures"))
        self.log_every = int(gp("log_every"))
        self.next_id = int(gp("first_id"))
        self.recorder = gp("wait_for_recorder").strip()
        self.recorder_timeout = float(gp("recorder_timeout"))
        self._heartbeat: Optional[float] = None   # monotonic time of the last recorder status
        self._matched_beats = 0   # heartbeats in a row that report both topics matched
        self._recorder_confirmed = False   # a heartbeat has reported both topics matched
        if self.recorder:
            name = self.recorder if self.recorder.startswith("/") else "/" + self.recorder
            self.create_subscription(DiagnosticStatus, name + "/status", self._on_heartbeat, 10)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.cmd_pub = self.create_publisher(PushCommand, "/push_command", QOS)
        self.create_subscription(PushResult, "/push_result", self._on_result, QOS)
        self.reset_client = self.create_client(ResetBox, "/sim/reset_box")

        self.phase = "waiting"
        self.rc: Optional[int] = None          # set when finished: 0 done, 1 failed
        self.pose: Optional[np.ndarray] = None
        self._deadline = time.monotonic() + self.startup_timeout
        self._future = None
        self._reset_reason = ""
        self._reset_failures = 0
        self._pending_id: Optional[int] = None
        self._result: Optional[PushResult] = None
        self._retry_at = 0.0
        self._t0 = time.monotonic()
        self._last_logged = 0
        self._recorder_gone_since: Optional[float] = None
        self._unconfirmed: list = []   # receive times of successes not yet confirmed on disk
        self.create_timer(0.02, self._tick)
        self.get_logger().info(
            f"collecting {cfg.pushes} pushes of {cfg.push_length:g} m in the {world_name} world "
            f"(protocol {protocol}, seed {gp('seed')}, reset "
            f"every {cfg.reset_every}, {'even cover' if cfg.cover_evenly else 'start region'} "
            f"{cfg.workspace if cfg.cover_evenly else cfg.start_region}"
            + (f", avoiding {cfg.avoid}" if cfg.avoid else "") + ")")

    def _value(self, name: str):
        """A parameter's value; None for a typed parameter declared without a default."""
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:
            return None

    def _on_set_parameters(self, params) -> SetParametersResult:
        checks = {"result_timeout": (0.1, 3600.0), "reset_timeout": (0.1, 600.0),
                  "startup_timeout": (0.1, 3600.0), "max_consecutive_failures": (1, 10**6),
                  "log_every": (1, 10**6)}
        for p in params:
            if p.name in checks:
                lo, hi = checks[p.name]
                if not (isinstance(p.value, (int, float)) and lo <= p.value <= hi):
                    return SetParametersResult(successful=False,
                                               reason=f"{p.name} must be in [{lo}, {hi}], "
                                                      f"got {p.value!r}")
        for p in params:
            if p.name == "result_timeout":
                self.result_timeout = float(p.value)
            elif p.name == "reset_timeout":
                self.reset_timeout = float(p.value)
            elif p.name == "max_consecutive_failures":
                self.max_failures = int(p.value)
            elif p.name == "log_every":
                self.log_every = int(p.value)
        return SetParametersResult(successful=True)

    # -- state machine -------------------------------------------------------------------------
    def _finish(self, rc: int, text: str) -> None:
        self.phase = "done" if rc == 0 else "failed"
        self.rc = rc
        (self.get_logger().info if rc == 0 else self.get_logger().error)(text)
        self.get_logger().info(self.plan.stats.line(self.plan.cfg.pushes, self._elapsed()))

    def _elapsed(self) -> float:
        return time.monotonic() - self._t0

    def _ready_to_start(self) -> str:
        """'' when everything needed is there, else what is missing."""
        if not self.reset_client.service_is_ready():
            return "service /sim/reset_box"
        if self.cmd_pub.get_subscription_count() < 1:
            return "a subscriber of /push_command (executor_node)"
        if self.count_publishers("/push_result") < 1:
            return "a publisher of /push_result (executor_node)"
        return self._recorder_missing()

    def _on_heartbeat(self, msg: DiagnosticStatus) -> None:
        """The recorder flushed just before sending this: results that came more than
        HEARTBEAT_MARGIN before it are on its disk. It also says whether the recorder has matched
        publishers on both topics (a restarted recorder needs a moment to subscribe, while the
        killed one still looks subscribed in the DDS graph); two such heartbeats in a row count
        as matched."""
        now = time.monotonic()
        self._heartbeat = now
        values = {kv.key: kv.value for kv in msg.values}
        matched = all(values.get(f"{t} publishers", "0") not in ("", "0")
                      for t in ("/push_command", "/push_result"))
        self._matched_beats = self._matched_beats + 1 if matched else 0
        self._recorder_confirmed = self._recorder_confirmed or matched
        self._unconfirmed = [t for t in self._unconfirmed if t > now - HEARTBEAT_MARGIN]

    def _recorder_missing(self) -> str:
        """'' when no recorder is asked for or it records both topics, else what is missing."""
        if not self.recorder:
            return ""
        if self._heartbeat is not None:
            age = time.monotonic() - self._heartbeat
            if age > self.recorder_timeout:
                return f"a status heartbeat from {self.recorder} (none for {age:.1f} s)"
            # Matched publishers gate resuming after a loss only: a restarted recorder needs a
            # moment to subscribe. While recording goes on, a heartbeat that reports a topic
            # unmatched for a moment (seen on a loaded machine) is no loss: its counts go on.
            if self._recorder_gone_since is not None and self._matched_beats < 2:
                return f"{self.recorder} matching /push_command and /push_result"
            if not self._recorder_confirmed:
                return f"{self.recorder} reporting /push_command and /push_result matched"
            return ""
        try:
            subs = {name for name, _ in self.get_subscriber_names_and_types_by_node(
                self.recorder, "/")}
        except Exception:  # the node is not in the graph (yet, or any more)
            return f"node {self.recorder}"
        missing = {"/push_command", "/push_result"} - subs
        if missing:
            return f"{self.recorder} subscribing to {', '.join(sorted(missing))}"
        if self.cmd_pub.get_subscription_count() < 2:  # executor and recorder matched
            return f"/push_command matching {self.recorder}"
        # The graph shows the recorder subscribed, and our publisher matched it; its own side
        # (its subscriptions matched to our and the executor's publishers) shows only in its
        # heartbeat: a first push sent before that was seen to go unrecorded in a fast world.
        return f"a status heartbeat from {self.recorder} reporting both topics matched"

    def _recorder_ready(self, now: float) -> bool:
        """Pause while the recorder is gone; log when it goes and when it is back."""
        missing = self._recorder_missing()
        if missing:
            if self._recorder_gone_since is None:
                self._recorder_gone_since = now
                self._matched_beats = 0   # only heartbeats after the loss count for resuming
                lost = len(self._unconfirmed)
                self._unconfirmed = []
                # successes the recorder never confirmed on disk do not count
                self.plan.stats.successes -= lost
                if lost:
                    self.plan.stats.failures["unrecorded"] += lost
                self.get_logger().warning(f"recorder lost (waiting for {missing}); pushes "
                                          f"paused until it is back; {lost} push(es) since its "
                                          "last heartbeat not counted")
            return False
        if self._recorder_gone_since is not None:
            self.get_logger().info(f"recorder back after {now - self._recorder_gone_since:.1f} "
                                   "s; pushes resume")
            self._recorder_gone_since = None
        return True

    def _tick(self) -> None:
        if self.rc is not None:
            return
        now = time.monotonic()
        try:
            if self.phase == "waiting":
                missing = self._ready_to_start()
                if not missing:
                    self.get_logger().info("simulation found; starting")
                    self._t0 = now
                    self._start_reset("start")
                elif now > self._deadline:
                    self._finish(1, f"gave up after {self.startup_timeout:g} s waiting for "
                                    f"{missing}")
            elif self.phase == "resetting":
                self._poll_reset(now)
            elif self.phase == "ready" and now >= self._retry_at:
                if self._recorder_ready(now):
                    self._next_push(now)
            elif self.phase == "pushing":
                self._poll_push(now)
        except Exception as exc:  # a bug here must end the run with a message, not hang it
            self._finish(1, f"collection stopped: {type(exc).__name__}: {exc}")

    def _start_reset(self, reason: str) -> None:
        pose = self.plan.reset_pose()
        request = ResetBox.Request()
        request.pose = [float(v) for v in pose]
        self._future = self.reset_client.call_async(request)
        self._reset_reason = reason
        self._deadline = time.monotonic() + self.reset_timeout
        self.phase = "resetting"

    def _poll_reset(self, now: float) -> None:
        if self._future.done():
            response = self._future.result()
            if response is not None and response.success:
                self.pose = np.asarray(response.pose, dtype=float)
                self.plan.reset_done(self._reset_reason)
                self._reset_failures = 0
                self.phase = "ready"
                return
            why = response.message if response is not None else "no response"
        elif now > self._deadline:
            self.reset_client.remove_pending_request(self._future)
            why = f"no answer within {self.reset_timeout:g} s"
        else:
            return
        self._reset_failures += 1
        self.get_logger().warning(f"reset ({self._reset_reason}) failed: {why}")
        if self._reset_failures >= 5:
            self._finish(1, f"{self._reset_failures} resets in a row failed; last: {why}")
        else:
            self._start_reset(self._reset_reason)

    def _next_push(self, now: float) -> None:
        if self.plan.done and self._unconfirmed:
            return  # the last pushes wait for the recorder's next heartbeat
        if self.plan.done:
            self._finish(0, f"collected {self.plan.stats.successes} successful pushes in "
                            f"{self._elapsed():.1f} s")
            return
        reason = self.plan.reset_reason(self.pose)
        if reason:
            self._start_reset(reason)
            return
        action = self.plan.next_action(self.pose)
        if action is None:
            self._start_reset("no_feasible_push")
            return
        msg = PushCommand()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = "box"
        msg.id = self.next_id
        msg.direction_x, msg.direction_y, msg.contact = (float(v) for v in action)
        msg.push_length = float(self.plan.cfg.push_length)
        self._pending_id, self._result = self.next_id, None
        self.next_id += 1
        self.plan.stats.commands += 1
        self._deadline = now + self.result_timeout
        self.phase = "pushing"
        self.cmd_pub.publish(msg)

    def _on_result(self, msg: PushResult) -> None:
        if self.phase == "pushing" and msg.command.id == self._pending_id:
            self._result = msg

    def _poll_push(self, now: float) -> None:
        result = self._result
        if result is None:
            if now > self._deadline:
                self.get_logger().warning(f"no result for push {self._pending_id} within "
                                          f"{self.result_timeout:g} s")
                self._after_failure(self.plan.record_timeout())
            return
        self._pending_id, self._result = None, None
        if result.success and self._recorder_missing():
            # the recorder went away during this push: its bag may not hold the result, so the
            # push does not count; the next one waits for the recorder
            self.plan.stats.failures["unrecorded"] += 1
            pose = np.asarray(result.pose_after, dtype=float)
            if np.all(np.isfinite(pose)):
                self.pose = pose
            self.phase = "ready"
            return
        if not result.success and result.status == STATUS_BUSY:
            self.plan.stats.failures["busy"] += 1
            self._retry_at = now + 0.5
            self.phase = "ready"
            return
        pose = np.asarray(result.pose_after, dtype=float)
        if all(math.isfinite(v) for v in pose):
            self.pose = pose
        reason = self.plan.record_result(result.success, result.status)
        if result.success and self._heartbeat is not None:
            self._unconfirmed.append(now)
        if not result.success:
            self.get_logger().info(f"push {result.command.id} failed: "
                                   f"{STATUS_NAMES.get(result.status, result.status)}: "
                                   f"{result.message}")
        s = self.plan.stats.successes
        if result.success and s % self.log_every == 0 and s != self._last_logged:
            self._last_logged = s
            self.get_logger().info(self.plan.stats.line(self.plan.cfg.pushes, self._elapsed()))
        if reason:
            self._after_failure(reason)
        elif not result.success:
            self._check_failures()
            if self.rc is None:
                self.phase = "ready"
        else:
            self.phase = "ready"

    def _after_failure(self, reason: str) -> None:
        self._check_failures()
        if self.rc is None:
            self._start_reset(reason)

    def _check_failures(self) -> None:
        n = self.plan.stats.consecutive_failures
        if n >= self.max_failures:
            self._finish(1, f"{n} pushes in a row failed; giving up")


def main(args=None):
    rclpy.init(args=args)
    node = construct(CollectorNode, "collector")
    if node is None:
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    rc = 130
    try:
        while rclpy.ok() and node.rc is None:
            executor.spin_once(timeout_sec=0.1)
        rc = node.rc if node.rc is not None else 130
    except (KeyboardInterrupt, ExternalShutdownException):
        node.get_logger().info("interrupted: " + node.plan.stats.line(node.plan.cfg.pushes,
                                                                      node._elapsed()))
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
