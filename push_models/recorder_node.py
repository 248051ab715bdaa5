"""recorder_node: record topics into a rosbag2 bag (MCAP or sqlite3), like ``ros2 bag record``.

Subscribes RAW (serialized) to every topic of the ``topics`` parameter as soon as it has a
publisher (a periodic scan finds topics that appear later), writes the CDR bytes unchanged with
rosbags (push_models.bags.BagWriter, rosbag2 version 9) and flushes them to disk every
``flush_period`` seconds, so a SIGKILL loses at most that much. SIGINT or SIGTERM closes a
complete bag (metadata.yaml, MCAP summary) and logs received and written counts per topic.

Parameters: the fields of :class:`RecorderConfig`, with their descriptions and ranges.
``flush_period`` and ``topic_scan_period`` can be changed while recording; the others are fixed
when the recorder starts (a change of them is refused). A change is validated whole before any of
it is applied.

QoS: per topic, chosen from the publishers' offered QoS as rosbag2 does: RELIABLE if every
publisher is reliable (else BEST_EFFORT), TRANSIENT_LOCAL if every publisher is (else VOLATILE),
KEEP_LAST ``qos_depth``. The offered profiles are stored in the bag.

Publishes ``~/status`` (diagnostic_msgs/DiagnosticStatus, e.g. /recorder/status) after every
flush: level OK or ERROR, the bag path, received and written counts and matched publishers per
topic. It is the recorder's heartbeat: collector_node pauses its pushes when it stops.
"""
from __future__ import annotations

import dataclasses
import importlib
import time
from collections import Counter
from datetime import datetime
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from push_common.ros_params import changes, declare, names, replace_from
from push_common.runtime import run_node
from push_common.settings import check_settings, setting
from push_models.bags import COMPRESSIONS, STORAGES, BagError, BagWriter, check_storage, qos_record


@dataclasses.dataclass(frozen=True)
class RecorderConfig:
    """Settings of ``recorder_node``: each field is one of its ROS parameters."""

    #: Topics to record (a string array, declared by the node: settings hold numbers only).
    topics: tuple = ("/push_command", "/push_result", "/box/pose", "/box/info")
    output: str = setting("", "bag directory to create (must not exist); empty: "
                              "bags/push_<date>_<time> in the working directory")
    storage: str = setting("mcap", "storage plugin: mcap (Jazzy's default) or sqlite3",
                           choices=STORAGES)
    compression: str = setting("none", "none, or zstd (MCAP chunk compression; mcap storage "
                                       "only)", choices=COMPRESSIONS)
    max_file_size: int = setting(0, "split: bytes per data file (0: no split by size)",
                                 lo=0, hi=2**62)
    max_file_duration: float = setting(0.0, "split: seconds of messages per data file (0: no "
                                            "split by time)", lo=0.0, hi=1e9)
    flush_period: float = setting(0.5, "seconds between flushes to disk: at most this much is "
                                       "lost on SIGKILL", lo=0.01, hi=1.0)
    topic_scan_period: float = setting(1.0, "seconds between scans of the graph for topics to "
                                            "record", lo=0.05, hi=60.0)
    qos_depth: int = setting(1000, "subscription queue depth (KEEP_LAST)", lo=1, hi=100000)

    def __post_init__(self):
        """Raise ValueError (or TypeError) naming the bad value."""
        topics = self.topics
        if isinstance(topics, str) or not topics or \
                not all(isinstance(t, str) and t.strip() for t in topics):
            raise ValueError(f"topics must be a non-empty list of topic names, got {topics!r}")
        object.__setattr__(self, "topics", tuple(topics))
        check_settings(self)
        check_storage(self.storage, self.compression)


#: The parameters that can change while recording (the others are read once, at the start).
LIVE = ("flush_period", "topic_scan_period")
TOPICS_DOC = ("topics to record (absolute names); ones that appear later are picked up by the "
              "topic scan")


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
        self.declare_parameter("topics", list(RecorderConfig.topics),
                               ParameterDescriptor(description=TOPICS_DOC, read_only=True))
        cfg = declare(self, RecorderConfig)  # ValueError/TypeError: main() logs it, exits 2
        cfg = dataclasses.replace(cfg, topics=tuple(self.get_parameter("topics").value or ()))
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
        """Validate the whole change, then apply it: only the periods change while recording."""
        changed = changes(params)
        fixed = [n for n in names(RecorderConfig) if n in changed and n not in LIVE]
        if fixed:
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(fixed)}: fixed when the recorder starts; only {', '.join(LIVE)} "
                f"change while recording"))
        try:
            cfg = replace_from(self.cfg, changed)
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if cfg.flush_period != self.cfg.flush_period:
            self._flush_timer.cancel()
            self._flush_timer = self.create_timer(cfg.flush_period, self._flush)
        if cfg.topic_scan_period != self.cfg.topic_scan_period:
            self._scan_timer.cancel()
            self._scan_timer = self.create_timer(cfg.topic_scan_period, self._scan)
        self.cfg = cfg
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
        except Exception as exc:  # noqa: BLE001 - a full disk must not end it
            self.write_errors[topic] += 1
            self.get_logger().error(f"{topic}: message not written: {exc}",
                                    throttle_duration_sec=5.0)

    def _flush(self) -> None:
        try:
            self.writer.flush()
            flushed = True
        except Exception as exc:  # noqa: BLE001 - reported; recording goes on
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

    def shutdown(self) -> int:
        """Take what already arrived, close the bag and log the counts; 0 if every received
        message was written."""
        _drain(self.executor, self)
        return self.finish()

    def finish(self) -> int:
        """Close the bag and log the counts; 0 if every received message was written."""
        if self.writer.closed:
            return 0
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs = {}
        try:
            path = self.writer.close()
        except Exception as exc:  # noqa: BLE001 - logged, exit status 1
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
    # The bag is closed between callbacks, never inside one (spin calls shutdown after the loop).
    return run_node(RecorderNode, "recorder", num_threads=1, args=args,
                    errors=(ValueError, TypeError, ParameterException, BagError))


if __name__ == "__main__":
    raise SystemExit(main())
