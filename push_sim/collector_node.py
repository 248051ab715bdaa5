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
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from push_common.commands import fill_command
from push_common.graph import executor_missing
from push_common.ros_params import changes, declare, declare_list, read, read_list
from push_common.runtime import run_node
from push_common.settings import Meta, setting
from push_common.world_config import WorldChoice, world_config
from push_interfaces.msg import PushCommand, PushResult
from push_interfaces.srv import ResetBox
from push_sim.collection import (
    PROTOCOLS,
    STATUS_BUSY,
    STATUS_NAMES,
    CollectionPlan,
    protocol_config,
    regions_from_flat,
)
from push_sim.node_params import refuse, refuse_fixed, startup_only

HEARTBEAT_MARGIN = 0.05  # s: a result this much older than a recorder heartbeat is on its disk
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


@dataclass(frozen=True)
class CollectorSettings:
    """collector_node's own parameters; the collection's are CollectionConfig's (its ``avoid``
    regions: ``avoid_regions``)."""

    protocol: str = setting("start_region", "Data protocol: 'start_region' resets to anywhere in "
                                            "start_region; 'even' covers the workspace evenly; "
                                            "'paper' resets to the world's start pose (within "
                                            "1 cm, its yaw) every reset_every pushes, as the "
                                            "paper's robot did.", choices=PROTOCOLS)
    seed: int = setting(0, "Seed of the random pushes and resets.", lo=0, hi=2**31 - 1)
    result_timeout: float = setting(30.0, "Seconds to wait for a PushResult.", lo=0.1, hi=3600.0)
    reset_timeout: float = setting(10.0, "Seconds to wait for /sim/reset_box.", lo=0.1, hi=600.0)
    startup_timeout: float = setting(60.0, "Seconds to wait for the simulation (and recorder) to "
                                           "appear.", lo=0.1, hi=3600.0)
    max_consecutive_failures: int = setting(50, "Give up (exit 1) after this many failed pushes "
                                                "in a row.", lo=1, hi=10**6)
    log_every: int = setting(10, "Log progress every this many successful pushes.", lo=1,
                             hi=10**6)
    progress_period: float = setting(10.0, "... and at least every this many seconds (pushes "
                                           "done of the target, rate, ETA); 0: only every "
                                           "log_every pushes.", lo=0.0, hi=3600.0)
    first_id: int = setting(1, "Id of the first PushCommand; later ones count up.", lo=1,
                            hi=2**62)
    wait_for_recorder: str = setting("", "Node name of a recorder to wait for before the first "
                                         "push and to pause for whenever it is gone (empty: do "
                                         "not wait).")
    recorder_timeout: float = setting(5.0, "Seconds without the recorder's status heartbeat "
                                           "after which it counts as gone (only once a "
                                           "heartbeat has been seen).", lo=0.1, hi=600.0)


# What may change while the collection runs; the rest is read once, at start-up.
RUN_TIME = ("result_timeout", "reset_timeout", "max_consecutive_failures", "log_every",
            "progress_period", "recorder_timeout")
AVOID = Meta(doc="Regions where no push starts or ends, 4 numbers each [x_min, x_max, y_min, "
                 "y_max, ...] (m, world); for lesioned data; [] for none.", kind="floats")


class CollectorNode(Node):
    """Drives one random-push collection (module docstring)."""

    def __init__(self):
        super().__init__("collector")
        world_name = declare(self, WorldChoice).world
        self.settings = s = declare(self, CollectorSettings)
        defaults = protocol_config(s.protocol, world_config(world_name))
        declare_list(self, "avoid_regions", (), AVOID)
        avoid = regions_from_flat(read_list(self, "avoid_regions", AVOID))
        cfg = replace(declare(self, defaults, skip=("avoid",)), avoid=avoid)
        self.plan = CollectionPlan(cfg, np.random.default_rng(s.seed))  # ValueError: exit 2
        self._fixed = startup_only(self, RUN_TIME)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.next_id = s.first_id
        self.recorder = s.wait_for_recorder.strip()
        self._heartbeat: Optional[float] = None   # monotonic time of the last recorder status
        self._matched_beats = 0   # heartbeats in a row that report both topics matched
        self._recorder_confirmed = False   # a heartbeat has reported both topics matched
        if self.recorder:
            name = self.recorder if self.recorder.startswith("/") else "/" + self.recorder
            self.create_subscription(DiagnosticStatus, name + "/status", self._on_heartbeat, 10)

        self.cmd_pub = self.create_publisher(PushCommand, "/push_command", QOS)
        self.result_sub = self.create_subscription(PushResult, "/push_result", self._on_result,
                                                   QOS)
        self.reset_client = self.create_client(ResetBox, "/sim/reset_box")

        self.phase = "waiting"
        self._progress_at: Optional[float] = None  # when the last timed progress line went out
        self.rc: Optional[int] = None          # set when finished: 0 done, 1 failed
        self.pose: Optional[np.ndarray] = None
        self._deadline = time.monotonic() + s.startup_timeout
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
            f"collecting {cfg.pushes} pushes of {cfg.push_length_range[0]:g}-"
            f"{cfg.push_length_range[1]:g} m, up to {math.degrees(cfg.max_push_angle):.0f} deg "
            f"off the face normal, in the {world_name} world "
            f"(protocol {s.protocol}, seed {s.seed}, reset "
            f"every {cfg.reset_every}, {'even cover' if cfg.cover_evenly else 'start region'} "
            f"{cfg.workspace if cfg.cover_evenly else cfg.start_region}"
            + (f", avoiding {cfg.avoid}" if cfg.avoid else "") + ")")

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Only RUN_TIME parameters change while the node runs, checked whole first."""
        changed = changes(params)
        refusal = refuse_fixed(changed, self._fixed)
        if refusal is not None:
            return refusal
        try:
            self.settings = read(self, CollectorSettings, changed)
        except (TypeError, ValueError) as exc:
            return refuse(str(exc))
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
        missing = executor_missing(self, self.cmd_pub, self.result_sub)
        if missing:
            return missing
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
            if age > self.settings.recorder_timeout:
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
        except Exception:  # noqa: BLE001 - rclpy raises a bare error: the node is not in the graph (yet, or any more)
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
                    self._finish(1, f"gave up after {self.settings.startup_timeout:g} s waiting "
                                    f"for {missing}")
            else:
                self._log_progress(now)
                if self.phase == "resetting":
                    self._poll_reset(now)
                elif self.phase == "ready" and now >= self._retry_at:
                    if self._recorder_ready(now):
                        self._next_push(now)
                elif self.phase == "pushing":
                    self._poll_push(now)
        except Exception as exc:  # noqa: BLE001 - a bug here must end the run with a message, not hang it
            self._finish(1, f"collection stopped: {type(exc).__name__}: {exc}")

    def _log_progress(self, now: float) -> None:
        """A progress line once ``progress_period`` passed without one (pushes may be slow)."""
        period = self.settings.progress_period
        if self._progress_at is None:
            self._progress_at = now
        elif period > 0 and now - self._progress_at >= period:
            self._progress_at = now
            self.get_logger().info(self.plan.stats.line(self.plan.cfg.pushes, self._elapsed()))

    def _start_reset(self, reason: str) -> None:
        pose = self.plan.reset_pose()
        request = ResetBox.Request()
        request.pose = [float(v) for v in pose]
        self._future = self.reset_client.call_async(request)
        self._reset_reason = reason
        self._deadline = time.monotonic() + self.settings.reset_timeout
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
            why = f"no answer within {self.settings.reset_timeout:g} s"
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
        fill_command(msg, action)
        self._pending_id, self._result = self.next_id, None
        self.next_id += 1
        self.plan.stats.commands += 1
        self._deadline = now + self.settings.result_timeout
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
                                          f"{self.settings.result_timeout:g} s")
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
        if result.success and s % self.settings.log_every == 0 and s != self._last_logged:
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
        if n >= self.settings.max_consecutive_failures:
            self._finish(1, f"{n} pushes in a row failed; giving up")

    def finished(self) -> bool:
        """Whether the collection has ended (its exit status is set)."""
        return self.rc is not None

    def shutdown(self) -> int:
        """The exit status: the collection's own, or 130 when it was interrupted first."""
        if self.rc is None:
            self.get_logger().info("interrupted: " + self.plan.stats.line(self.plan.cfg.pushes,
                                                                          self._elapsed()))
            return 130
        return self.rc

def main(args=None):
    return run_node(CollectorNode, "collector", num_threads=1, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
