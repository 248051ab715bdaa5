"""recorder_node: record topics into a rosbag2 bag (MCAP or sqlite3), like ``ros2 bag record``.

Subscribes RAW (serialized) to every topic of the ``topics`` parameter as soon as it has a
publisher (a periodic scan finds topics that appear later), writes the CDR bytes unchanged with
rosbags (push_models.bags.BagWriter, rosbag2 version 9) and flushes them to disk every
``flush_period`` seconds, so a SIGKILL loses at most that much. SIGINT or SIGTERM closes a
complete bag (metadata.yaml, MCAP summary) and logs received and written counts per topic.

Parameters (defaults from push_models.bags.RecorderConfig):
    topics (string[]), output (string), storage ("mcap" | "sqlite3"), compression ("none" |
    "zstd"), max_file_size (bytes),
    max_file_duration (s), flush_period (s), topic_scan_period (s), qos_depth.

QoS: per topic, chosen from the publishers' offered QoS as rosbag2 does: RELIABLE if every
publisher is reliable (else BEST_EFFORT), TRANSIENT_LOCAL if every publisher is (else VOLATILE),
KEEP_LAST ``qos_depth``. The offered profiles are stored in the bag.

Publishes ``~/status`` (diagnostic_msgs/DiagnosticStatus, e.g. /recorder/status) after every
flush: level OK or ERROR, the bag path, received and written counts and matched publishers per
topic. It is the
recorder's heartbeat: collector_node pauses its pushes when it stops.
"""
from __future__ import annotations

import importlib
import signal
import threading
import time
from collections import Counter
from datetime import datetime
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from push_models.bags import BagError, BagWriter, RecorderConfig, qos_record


def message_class(msgtype: str):
    """The Python class of 'pkg/msg/Name'; ImportError/AttributeError when not installed."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _ns(duration) -> int:
    return int(getattr(duration, "nanoseconds", 0) or 0)


class RecorderNode(Node):
    """Records the configured topics into one bag; see the module docstring."""

    def __init__(self):
        super().__init__("recorder")
        cfg = RecorderConfig()
        ro = dict(read_only=True)
        self.declare_parameter("topics", list(cfg.topics), ParameterDescriptor(
            description="topics to record (absolute names); ones that appear later are picked "
                        "up by the topic scan", **ro))
        self.declare_parameter("output", cfg.output, ParameterDescriptor(
            description="bag directory to create (must not exist); empty: "
                        "bags/push_<date>_<time> in the working directory", **ro))
        self.declare_parameter("storage", cfg.storage, ParameterDescriptor(
            description="storage plugin: mcap (Jazzy's default) or sqlite3", **ro))
        self.declare_parameter("compression", cfg.compression, ParameterDescriptor(
            description="none, or zstd (MCAP chunk compression; mcap storage only)", **ro))
        self.declare_parameter("max_file_size", cfg.max_file_size, ParameterDescriptor(
            description="split: bytes per data file (0: no split by size)",
            integer_range=[IntegerRange(from_value=0, to_value=2**62, step=1)], **ro))
        self.declare_parameter("max_file_duration", cfg.max_file_duration, ParameterDescriptor(
            description="split: seconds of messages per data file (0: no split by time)",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e9)], **ro))
        self.declare_parameter("flush_period", cfg.flush_period, ParameterDescriptor(
            description="seconds between flushes to disk: at most this much is lost on SIGKILL",
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=1.0)]))
        self.declare_parameter("topic_scan_period", cfg.topic_scan_period, ParameterDescriptor(
            description="seconds between scans of the graph for topics to record",
            floating_point_range=[FloatingPointRange(from_value=0.05, to_value=60.0)]))
        self.declare_parameter("qos_depth", cfg.qos_depth, ParameterDescriptor(
            description="subscription queue depth (KEEP_LAST)",
            integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)], **ro))

        gp = self.get_parameter
        cfg = RecorderConfig(
            topics=tuple(gp("topics").value or ()), output=gp("output").value,
            storage=gp("storage").value, compression=gp("compression").value,
            max_file_size=gp("max_file_size").value,
            max_file_duration=gp("max_file_duration").value,
            flush_period=gp("flush_period").value,
            topic_scan_period=gp("topic_scan_period").value, qos_depth=gp("qos_depth").value)
        cfg.validate()  # ValueError: main() logs it and exits 2
        self.cfg = cfg
        self.wanted = [self._absolute(t) for t in cfg.topics]
        output = cfg.output or f"bags/push_{datetime.now():%Y%m%d_%H%M%S}"
        self.writer = BagWriter(Path(output).expanduser().absolute(), cfg.storage,
                                max_file_size=cfg.max_file_size,
                                max_file_duration_ns=int(cfg.max_file_duration * 1e9),
                                compression=cfg.compression)
        self.received: Counter = Counter()
        self.write_errors: Counter = Counter()
        self.handled = 0
        self._subs = {}
        self._warned: set = set()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._status_pub = self.create_publisher(DiagnosticStatus, "~/status", 10)
        self._scan_timer = self.create_timer(cfg.topic_scan_period, self._scan)
        self._flush_timer = self.create_timer(cfg.flush_period, self._flush)
        self.get_logger().info(
            f"recording {', '.join(self.wanted)} to {self.writer.path} ({cfg.storage}"
            + (f", {cfg.compression}" if cfg.compression != "none" else "") + "; flush "
            f"every {cfg.flush_period:g} s"
            + (f"; split at {cfg.max_file_size} B" if cfg.max_file_size else "")
            + (f"; split every {cfg.max_file_duration:g} s" if cfg.max_file_duration else "")
            + ")")
        self._scan()

    def _absolute(self, topic: str) -> str:
        topic = topic.strip()
        if topic.startswith("/"):
            return topic
        ns = self.get_namespace().rstrip("/")
        return f"{ns}/{topic}"

    # -- parameters ----------------------------------------------------------------------------
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "flush_period" and not 0.01 <= float(p.value) <= 1.0:
                return SetParametersResult(
                    successful=False,
                    reason=f"flush_period must be in [0.01, 1.0] s, got {p.value}")
            if p.name == "topic_scan_period" and not 0.05 <= float(p.value) <= 60.0:
                return SetParametersResult(
                    successful=False,
                    reason=f"topic_scan_period must be in [0.05, 60] s, got {p.value}")
        for p in params:
            if p.name == "flush_period":
                self._flush_timer.cancel()
                self._flush_timer = self.create_timer(float(p.value), self._flush)
            elif p.name == "topic_scan_period":
                self._scan_timer.cancel()
                self._scan_timer = self.create_timer(float(p.value), self._scan)
        return SetParametersResult(successful=True)

    # -- discovery -----------------------------------------------------------------------------
    def _warn_once(self, key, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def _scan(self) -> None:
        if self.writer.closed:
            return
        types = dict(self.get_topic_names_and_types())
        for topic in self.wanted:
            if topic in self._subs or topic not in types:
                continue
            if len(types[topic]) != 1:
                self._warn_once((topic, "types"), f"{topic} has several types {types[topic]}: "
                                f"not recorded")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # nothing to record yet, and no QoS to adapt to
            self._subscribe(topic, types[topic][0], [p.qos_profile for p in publishers])

    def _subscribe(self, topic: str, msgtype: str, offered: list) -> None:
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            self._warn_once((topic, "class"), f"{topic}: type {msgtype} is not installed for "
                            f"Python ({exc}); not recorded")
            return
        try:
            self.writer.add_topic(topic, msgtype, [
                qos_record(int(q.history), q.depth, int(q.reliability), int(q.durability),
                           int(q.liveliness), _ns(q.liveliness_lease_duration), _ns(q.deadline),
                           _ns(q.lifespan)) for q in offered])
        except (BagError, ValueError) as exc:
            self._warn_once((topic, "type"), f"{topic}: cannot record type {msgtype}: {exc}")
            return
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.cfg.qos_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        self._subs[topic] = self.create_subscription(
            cls, topic, lambda data, t=topic: self._on_message(t, data), qos, raw=True)
        self.get_logger().info(
            f"recording {topic} [{msgtype}] ({'reliable' if reliable else 'best effort'}, "
            f"{'transient local' if latched else 'volatile'}, depth {self.cfg.qos_depth})")

    # -- data ----------------------------------------------------------------------------------
    def _on_message(self, topic: str, data: bytes) -> None:
        self.received[topic] += 1
        self.handled += 1
        try:
            self.writer.write(topic, self.get_clock().now().nanoseconds, data)
        except Exception as exc:  # a full disk or a closed bag must not end the node
            self.write_errors[topic] += 1
            self.get_logger().error(f"{topic}: message not written: {exc}",
                                    throttle_duration_sec=5.0)

    def _flush(self) -> None:
        try:
            self.writer.flush()
            flushed = True
        except Exception as exc:
            flushed = False
            self.get_logger().error(f"flush of {self.writer.path} failed: {exc}",
                                    throttle_duration_sec=5.0)
        self._publish_status(flushed)

    def _publish_status(self, flushed: bool) -> None:
        """~/status after every flush: the heartbeat that says what reached the disk (the
        collector pauses when it stops), with received and written counts per topic."""
        st = DiagnosticStatus()
        st.name = self.get_fully_qualified_name()
        st.hardware_id = str(self.writer.path)
        ok = flushed and not self.write_errors
        st.level = DiagnosticStatus.OK if ok else DiagnosticStatus.ERROR
        st.message = (f"recording to {self.writer.path}" if ok else
                      f"write or flush failed: {sum(self.write_errors.values())} messages "
                      "not written" if self.write_errors else "flush failed")
        st.values = [KeyValue(key="path", value=str(self.writer.path))]
        for topic in sorted(set(self.wanted) | set(self.received)):
            sub = self._subs.get(topic)
            st.values += [KeyValue(key=f"{topic} received", value=str(self.received[topic])),
                          KeyValue(key=f"{topic} written",
                                   value=str(self.writer.counts.get(topic, 0))),
                          KeyValue(key=f"{topic} publishers",
                                   value=str(sub.get_publisher_count() if sub else 0))]
        self._status_pub.publish(st)

    def finish(self) -> int:
        """Close the bag and log the counts; 0 if every received message was written."""
        if self.writer.closed:
            return 0
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs = {}
        try:
            path = self.writer.close()
        except Exception as exc:
            self.get_logger().error(f"closing {self.writer.path} failed: {exc}")
            return 1
        ok = True
        for topic in sorted(set(self.wanted) | set(self.received)):
            got, wrote = self.received.get(topic, 0), self.writer.counts.get(topic, 0)
            ok &= got == wrote
            level = self.get_logger().info if got == wrote else self.get_logger().error
            level(f"{topic}: received {got}, written {wrote}")
        self.get_logger().info(f"closed bag {path} ({sum(self.writer.counts.values())} messages)")
        return 0 if ok else 1


def _drain(executor, node: RecorderNode, limit_s: float = 1.0) -> None:
    """Take the messages that already arrived before the bag closes (bounded)."""
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        before = node.handled
        executor.spin_once(timeout_sec=0.05)
        if node.handled == before:
            break


def main(args=None):
    # Our own SIGINT/SIGTERM handlers: the node stops between callbacks, never inside one, and
    # closes the bag.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        node = RecorderNode()
    except (ValueError, BagError) as exc:
        rclpy.logging.get_logger("recorder").fatal(f"not started: {exc}")
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    rc = 0
    try:
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
        _drain(executor, node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rc = node.finish()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
