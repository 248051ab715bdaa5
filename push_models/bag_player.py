"""bag_player: replay a rosbag2 bag onto its topics, like ``ros2 bag play``.

Messages go out at their recorded timing divided by ``rate`` (rate 2 plays twice as fast), as the
serialized bytes stored in the bag (raw publishing: nothing is decoded). Optional ``/clock``
(rosgraph_msgs/Clock, the bag's time) at ``clock_frequency`` Hz for nodes with
``use_sim_time:=true``, looping, a topic filter. Exits 0 when the bag has been played (unless
``loop``), 2 when the bag cannot be opened, 1 when it cannot be read to the end.

Usage: ``bag_player BAG [--ros-args -p rate:=2.0 -p topics:="[/push_result]" -p clock:=true]``
(the positional BAG sets the ``bag`` parameter).

QoS per topic: RELIABLE if every publisher recorded in the bag offered it (else BEST_EFFORT),
TRANSIENT_LOCAL likewise (else VOLATILE), KEEP_LAST 1000; RELIABLE/VOLATILE when the bag holds no
QoS. ``/clock``: RELIABLE, VOLATILE, depth 10.
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from typing import Optional

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from push_models.bags import BagError, OpenedBag, open_bag
from push_models.recorder_node import message_class


class PlayerConfig:
    """Defaults and limits of the ``bag_player`` parameters."""

    bag = ""
    rate = 1.0                 # > 0, playback speed factor
    loop = False
    topics: tuple = ()         # empty: every topic of the bag
    clock = False              # publish /clock
    clock_frequency = 100.0    # Hz
    start_delay = 0.0          # s before the first message
    wait_for_subscribers = 0   # wait until every played topic has this many subscribers
    wait_timeout = 10.0        # s, for wait_for_subscribers
    qos_depth = 1000


class BagPlayerNode(Node):
    """Plays one bag in a background thread; ``done`` is set when it has finished."""

    def __init__(self, **kwargs):
        super().__init__("bag_player", **kwargs)
        c = PlayerConfig
        self.declare_parameter("bag", c.bag, ParameterDescriptor(
            description="bag directory or .mcap/.db3 file to play (or the positional argument)",
            read_only=True))
        self.declare_parameter("rate", c.rate, ParameterDescriptor(
            description="playback speed factor (2.0: twice as fast)", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.001, to_value=1000.0)]))
        self.declare_parameter("loop", c.loop, ParameterDescriptor(
            description="play again from the start when done (never exits)", read_only=True))
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            description="topics to play; empty: all", read_only=True))
        self.declare_parameter("clock", c.clock, ParameterDescriptor(
            description="publish the bag's time on /clock", read_only=True))
        self.declare_parameter("clock_frequency", c.clock_frequency, ParameterDescriptor(
            description="/clock messages per second (wall time)", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=1.0, to_value=1000.0)]))
        self.declare_parameter("start_delay", c.start_delay, ParameterDescriptor(
            description="seconds to wait before the first message", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)]))
        self.declare_parameter("wait_for_subscribers", c.wait_for_subscribers, ParameterDescriptor(
            description="before playing, wait until every played topic has this many "
                        "subscribers (at most wait_timeout s)", read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=100, step=1)]))
        self.declare_parameter("wait_timeout", c.wait_timeout, ParameterDescriptor(
            description="seconds to wait for subscribers", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)]))
        gp = self.get_parameter
        self.rate = float(gp("rate").value)
        self.loop = bool(gp("loop").value)
        self.clock = bool(gp("clock").value)
        self.clock_period = 1.0 / float(gp("clock_frequency").value)
        self.start_delay = float(gp("start_delay").value)
        self.wait_subs = int(gp("wait_for_subscribers").value)
        self.wait_timeout = float(gp("wait_timeout").value)
        if not self.rate > 0:
            raise ValueError(f"rate must be > 0, got {self.rate}")
        path = gp("bag").value
        if not path:
            raise ValueError("no bag given: pass BAG or -p bag:=PATH")
        self.bag: OpenedBag = open_bag(path)  # BagError: main() logs it and exits 2
        for note in self.bag.notes + self.bag.problems:
            self.get_logger().warning(note)
        try:
            requested = [t for t in (gp("topics").value or []) if t]
        except ParameterUninitializedException:  # not given: every topic
            requested = []
        missing = [t for t in requested if t not in self.bag.topics]
        if missing:
            self.get_logger().warning(f"not in the bag, not played: {', '.join(missing)}")
        names = [t for t in (requested or sorted(self.bag.topics)) if t in self.bag.topics]
        self.publishers_ = {}
        for topic in names:
            info = self.bag.topics[topic]
            try:
                cls = message_class(info.msgtype)
            except (ImportError, AttributeError, ValueError) as exc:
                self.get_logger().warning(f"{topic}: type {info.msgtype} not installed ({exc}); "
                                          f"not played")
                continue
            self.publishers_[topic] = self.create_publisher(cls, topic, self._qos(info.qos))
        if self.clock:
            self.clock_pub = self.create_publisher(
                Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.played = 0
        self.rc = 0
        self.done = threading.Event()
        self._stop = threading.Event()
        self.get_logger().info(
            f"playing {self.bag.path} ({', '.join(self.publishers_) or 'no topic'}) at rate "
            f"{self.rate:g}" + (", looping" if self.loop else "") + (", with /clock" if self.clock
                                                                       else ""))
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @staticmethod
    def _qos(offered) -> QoSProfile:
        def value(policy) -> int:  # rosbags' QoS enums are plain Enums of the rmw numbers
            return int(getattr(policy, "value", policy))
        reliable = all(value(q.reliability) == int(ReliabilityPolicy.RELIABLE) for q in offered)
        latched = bool(offered) and all(
            value(q.durability) == int(DurabilityPolicy.TRANSIENT_LOCAL) for q in offered)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=PlayerConfig.qos_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    # -- playback thread -----------------------------------------------------------------------
    def _wait_for_subscribers(self) -> None:
        if not self.wait_subs:
            return
        deadline = time.monotonic() + self.wait_timeout
        while not self._stop.is_set() and time.monotonic() < deadline:
            if all(p.get_subscription_count() >= self.wait_subs
                   for p in self.publishers_.values()):
                return
            self._stop.wait(0.05)
        short = [t for t, p in self.publishers_.items()
                 if p.get_subscription_count() < self.wait_subs]
        if short:
            self.get_logger().warning(f"playing without {self.wait_subs} subscriber(s) on "
                                      f"{', '.join(short)} after {self.wait_timeout:g} s")

    def _publish_clock(self, bag_ns: int) -> None:
        bag_ns = max(bag_ns, self._last_clock)  # never backwards within one pass
        self._last_clock = bag_ns
        self.clock_pub.publish(Clock(clock=Time(sec=bag_ns // 10**9, nanosec=bag_ns % 10**9)))

    def _play_once(self) -> bool:
        """Play the bag once; False when stopped."""
        t0_wall: Optional[float] = None
        t0_bag = 0
        next_clock = 0.0
        self._last_clock = 0  # a new pass starts the clock again (as ros2 bag play --loop)
        for topic, _msgtype, stamp, data in self.bag.messages(list(self.publishers_)):
            if t0_wall is None:
                t0_wall, t0_bag, next_clock = time.monotonic(), stamp, time.monotonic()
            due = t0_wall + (stamp - t0_bag) / 1e9 / self.rate
            while True:
                if self._stop.is_set():
                    return False
                now = time.monotonic()
                if self.clock and now >= next_clock:
                    # Never past the message that is due: a late wake-up (loaded machine) would
                    # otherwise run the clock ahead of messages not yet published.
                    self._publish_clock(min(stamp, t0_bag + int((now - t0_wall) * self.rate
                                                                * 1e9)))
                    next_clock += self.clock_period
                if now >= due:
                    break
                wake = min(due, next_clock) if self.clock else due
                self._stop.wait(min(max(wake - now, 0.0), 0.1))
            if self.clock:
                self._publish_clock(stamp)
            self.publishers_[topic].publish(data)
            self.played += 1
        return True

    def _run(self) -> None:
        try:
            if self.start_delay:
                self._stop.wait(self.start_delay)
            self._wait_for_subscribers()
            while not self._stop.is_set():
                before = self.played
                if not self._play_once() or not self.loop:
                    break
                if self.played == before:
                    self.get_logger().warning("nothing to play: not looping over an empty bag")
                    break
            for pub in self.publishers_.values():
                pub.wait_for_all_acked(Duration(seconds=5.0))
            self.get_logger().info(f"played {self.played} messages from {self.bag.path}")
        except BagError as exc:
            self.get_logger().error(f"playback stopped after {self.played} messages: {exc}")
            self.rc = 1
        except Exception as exc:  # the context went away during shutdown, or a bad message
            # SIGINT shuts the context down (rclpy's handler) before main() sets _stop: a
            # publish that fails then is the shutdown, not an error.
            if not self._stop.is_set() and self.context.ok():
                self.get_logger().error(f"playback stopped after {self.played} messages: {exc}")
                self.rc = 1
        finally:
            self.done.set()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.bag.close()


def main(args=None):
    argv = remove_ros_args(args=list(sys.argv if args is None else args))[1:]
    parser = argparse.ArgumentParser(prog="bag_player", description=__doc__.split("\n")[0])
    parser.add_argument("bag", nargs="?", help="bag directory or .mcap/.db3 file")
    ns = parser.parse_args(argv)
    rclpy.init(args=args)
    overrides = [Parameter("bag", value=ns.bag)] if ns.bag else []
    try:
        node = BagPlayerNode(parameter_overrides=overrides)
    except (ValueError, BagError) as exc:
        rclpy.logging.get_logger("bag_player").fatal(f"not started: {exc}")
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not node.done.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.stop()
        rc = node.rc
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
