"""bag_player: replay a rosbag2 bag onto its topics, like ``ros2 bag play``.

Messages go out at their recorded timing divided by ``rate`` (rate 2 plays twice as fast), as the
serialized bytes stored in the bag (raw publishing: nothing is decoded). Optional ``/clock``
(rosgraph_msgs/Clock, the bag's time) at ``clock_frequency`` Hz for nodes with
``use_sim_time:=true``, looping, a topic filter. Exits 0 when the bag has been played (unless
``loop``), 2 when the bag cannot be opened, 1 when it cannot be read to the end.

Usage: ``bag_player BAG [--ros-args -p rate:=2.0 -p topics:="[/push_result]" -p clock:=true]``
(the positional BAG sets the ``bag`` parameter). Parameters: the fields of
:class:`PlayerConfig`, with their descriptions and ranges, read once when the player starts.

QoS per topic: RELIABLE if every publisher recorded in the bag offered it (else BEST_EFFORT),
TRANSIENT_LOCAL likewise (else VOLATILE), KEEP_LAST ``qos_depth``; RELIABLE/VOLATILE when the
bag holds no QoS. ``/clock``: RELIABLE, VOLATILE, depth 10.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import threading
import time
from typing import Optional

from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from push_common.ros_params import declare, names
from push_common.runtime import run_node
from push_common.settings import check_settings, setting
from push_models.bags import BagError, OpenedBag, open_bag
from push_models.recorder_node import message_class


@dataclasses.dataclass(frozen=True)
class PlayerConfig:
    """Settings of ``bag_player``: each field is one of its ROS parameters, all read once, when
    it starts."""

    bag: str = setting("", "bag directory or .mcap/.db3 file to play (or the positional "
                           "argument)")
    rate: float = setting(1.0, "playback speed factor (2.0: twice as fast)",
                          lo=0.001, hi=1000.0)
    loop: bool = setting(False, "play again from the start when done (never exits)")
    #: Topics to play, empty: all (a string array, declared by the node: settings hold numbers
    #: only).
    topics: tuple = ()
    clock: bool = setting(False, "publish the bag's time on /clock")
    clock_frequency: float = setting(100.0, "/clock messages per second (wall time)",
                                     lo=1.0, hi=1000.0)
    start_delay: float = setting(0.0, "seconds to wait before the first message",
                                 lo=0.0, hi=3600.0)
    wait_for_subscribers: int = setting(0, "before playing, wait until every played topic has "
                                           "this many subscribers (at most wait_timeout s)",
                                        lo=0, hi=100)
    wait_timeout: float = setting(10.0, "seconds to wait for subscribers", lo=0.0, hi=3600.0)
    qos_depth: int = setting(1000, "publisher queue depth (KEEP_LAST)", lo=1, hi=100000)

    def __post_init__(self):
        """Raise ValueError (or TypeError) naming the bad value."""
        if isinstance(self.topics, str) or not all(isinstance(t, str) for t in self.topics):
            raise ValueError(f"topics must be a list of topic names, got {self.topics!r}")
        object.__setattr__(self, "topics", tuple(t for t in self.topics if t))
        check_settings(self)


class BagPlayerNode(Node):
    """Plays one bag in a background thread; ``done`` is set when it has finished."""

    def __init__(self, **kwargs):
        super().__init__("bag_player", **kwargs)
        # Declared by type, without a value: an empty list has no ROS type of its own.
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            description="topics to play; empty: all", read_only=True))
        cfg = declare(self, PlayerConfig)  # ValueError/TypeError: main() logs it, exits 2
        try:
            requested = self.get_parameter("topics").value or ()
        except ParameterUninitializedException:  # not given: every topic
            requested = ()
        cfg = self.cfg = dataclasses.replace(cfg, topics=tuple(requested))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.clock_period = 1.0 / cfg.clock_frequency
        if not cfg.bag:
            raise ValueError("no bag given: pass BAG or -p bag:=PATH")
        self.bag: OpenedBag = open_bag(cfg.bag)  # BagError: main() logs it and exits 2
        for note in self.bag.notes + self.bag.problems:
            self.get_logger().warning(note)
        missing = [t for t in cfg.topics if t not in self.bag.topics]
        if missing:
            self.get_logger().warning(f"not in the bag, not played: {', '.join(missing)}")
        played = [t for t in (cfg.topics or sorted(self.bag.topics)) if t in self.bag.topics]
        self.publishers_ = {}
        for topic in played:
            info = self.bag.topics[topic]
            try:
                cls = message_class(info.msgtype)
            except (ImportError, AttributeError, ValueError) as exc:
                self.get_logger().warning(f"{topic}: type {info.msgtype} not installed ({exc}); "
                                          f"not played")
                continue
            self.publishers_[topic] = self.create_publisher(cls, topic, self._qos(info.qos))
        if self.cfg.clock:
            self.clock_pub = self.create_publisher(
                Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.played = 0
        self.rc = 0
        self.done = threading.Event()
        self._stop = threading.Event()
        self.get_logger().info(
            f"playing {self.bag.path} ({', '.join(self.publishers_) or 'no topic'}) at rate "
            f"{cfg.rate:g}" + (", looping" if cfg.loop else "")
            + (", with /clock" if cfg.clock else ""))
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _qos(self, offered) -> QoSProfile:
        def value(policy) -> int:  # rosbags' QoS enums are plain Enums of the rmw numbers
            return int(getattr(policy, "value", policy))
        reliable = all(value(q.reliability) == int(ReliabilityPolicy.RELIABLE) for q in offered)
        latched = bool(offered) and all(
            value(q.durability) == int(DurabilityPolicy.TRANSIENT_LOCAL) for q in offered)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.cfg.qos_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """The player reads its parameters once, when it starts: a change of them is refused."""
        fixed = [p.name for p in params if p.name in names(PlayerConfig)]
        if fixed:
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(fixed)}: fixed when bag_player starts"))
        return SetParametersResult(successful=True)

    # -- playback thread -----------------------------------------------------------------------
    def _wait_for_subscribers(self) -> None:
        if not self.cfg.wait_for_subscribers:
            return
        deadline = time.monotonic() + self.cfg.wait_timeout
        while not self._stop.is_set() and time.monotonic() < deadline:
            if all(p.get_subscription_count() >= self.cfg.wait_for_subscribers
                   for p in self.publishers_.values()):
                return
            self._stop.wait(0.05)
        short = [t for t, p in self.publishers_.items()
                 if p.get_subscription_count() < self.cfg.wait_for_subscribers]
        if short:
            self.get_logger().warning(
                f"playing without {self.cfg.wait_for_subscribers} subscriber(s) on "
                f"{', '.join(short)} after {self.cfg.wait_timeout:g} s")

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
            due = t0_wall + (stamp - t0_bag) / 1e9 / self.cfg.rate
            while True:
                if self._stop.is_set():
                    return False
                now = time.monotonic()
                if self.cfg.clock and now >= next_clock:
                    # Never past the message that is due: a late wake-up (loaded machine) would
                    # otherwise run the clock ahead of messages not yet published.
                    self._publish_clock(min(stamp, t0_bag + int((now - t0_wall) * self.cfg.rate
                                                                * 1e9)))
                    next_clock += self.clock_period
                if now >= due:
                    break
                wake = min(due, next_clock) if self.cfg.clock else due
                self._stop.wait(min(max(wake - now, 0.0), 0.1))
            if self.cfg.clock:
                self._publish_clock(stamp)
            self.publishers_[topic].publish(data)
            self.played += 1
        return True

    def _run(self) -> None:
        try:
            if self.cfg.start_delay:
                self._stop.wait(self.cfg.start_delay)
            self._wait_for_subscribers()
            while not self._stop.is_set():
                before = self.played
                if not self._play_once() or not self.cfg.loop:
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
        except Exception as exc:  # noqa: BLE001 - shutdown, or a bad message
            # SIGINT shuts the context down (rclpy's handler) before main() sets _stop: a
            # publish that fails then is the shutdown, not an error.
            if not self._stop.is_set() and self.context.ok():
                self.get_logger().error(f"playback stopped after {self.played} messages: {exc}")
                self.rc = 1
        finally:
            self.done.set()

    def finished(self) -> bool:
        """Whether the bag has been played to its end (or playing failed)."""
        return self.done.is_set()

    def shutdown(self) -> int:
        """Stop playing and close the bag; the exit status (:attr:`rc`)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.bag.close()
        return self.rc


def main(args=None):
    argv = remove_ros_args(args=list(sys.argv if args is None else args))[1:]
    parser = argparse.ArgumentParser(prog="bag_player", description=__doc__.split("\n")[0])
    parser.add_argument("bag", nargs="?", help="bag directory or .mcap/.db3 file")
    ns = parser.parse_args(argv)
    overrides = [Parameter("bag", value=ns.bag)] if ns.bag else []
    return run_node(lambda: BagPlayerNode(parameter_overrides=overrides), "bag_player",
                    num_threads=1, args=args,
                    errors=(ValueError, TypeError, ParameterException, BagError))


if __name__ == "__main__":
    raise SystemExit(main())
