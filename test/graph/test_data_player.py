"""bag_player through its installed executable: every message, in order, at the recorded timing
times the rate; /clock; topic filter; exits by itself."""
from __future__ import annotations

import time

from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from push_interfaces.msg import PushResult

from data_bags import random_pushes, write_bag

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def test_replays_every_message_in_order_at_rate(launch, graph, tmp_path):
    pushes = random_pushes(40, seed=11)
    for i, p in enumerate(pushes):  # 40 results 50 ms apart: 1.95 s of bag time
        p.stamp_ns = 10**18 + i * 50_000_000
    bag = write_bag(tmp_path / "play", pushes, poses=30)
    results = graph.collect(PushResult, "/push_result", RELIABLE)
    poses = graph.collect(PoseStamped, "/box/pose", RELIABLE)
    clock = graph.collect(Clock, "/clock", 100)
    player = launch.start("bag_player", args=[str(bag)], params={
        "rate": 2.0, "topics": ["/push_result"], "clock": True, "wait_for_subscribers": 1})
    # Timed from the 10th message, not the first: the first few can come late together (the
    # reliable writer still matching the subscriber; CI measured 0.68 s first to last).
    assert results.wait_count(10, timeout=20.0), player.log()
    t_tenth = time.monotonic()
    assert results.wait_count(40, timeout=20.0), f"got {len(results)}: {player.log()}"
    t_last = time.monotonic()
    assert [m.command.id for m in results.messages] == [p.id for p in pushes]
    assert results.messages[5].command.contact == pushes[5].contact
    # 30 x 50 ms of bag time from the 10th to the 40th at rate 2: about 0.75 s (at rate 1,
    # 1.5 s; with no pacing, none).
    assert 0.5 < t_last - t_tenth < 1.45, t_last - t_tenth
    player.popen.wait(timeout=20.0)
    assert player.popen.returncode == 0, player.log()
    assert "played 40 messages" in player.log()
    assert len(poses) == 0  # filtered out
    stamps = [c.clock.sec * 10**9 + c.clock.nanosec for c in clock.messages]
    assert stamps and min(stamps) >= 10**18 and max(stamps) <= pushes[-1].stamp_ns
    assert stamps == sorted(stamps)


def test_missing_bag_exits_2_with_a_reason(launch, tmp_path):
    player = launch.start("bag_player", args=[str(tmp_path / "nothing")])
    player.popen.wait(timeout=20.0)
    assert player.popen.returncode == 2
    assert "does not exist" in player.log() and "Traceback" not in player.log()


def test_loop_plays_again_until_stopped(launch, graph, tmp_path):
    pushes = random_pushes(5, seed=12)
    for i, p in enumerate(pushes):
        p.stamp_ns = 10**18 + i * 10_000_000
    bag = write_bag(tmp_path / "loop", pushes)
    results = graph.collect(PushResult, "/push_result", RELIABLE)
    player = launch.start("bag_player", args=[str(bag)], params={
        "loop": True, "rate": 5.0, "wait_for_subscribers": 1})
    assert results.wait_count(15, timeout=20.0), player.log()
    assert [m.command.id for m in results.messages[:15]] == [p.id for p in pushes] * 3
    assert player.alive()
    assert player.stop(timeout=10.0) == 0, player.log()


def test_bad_parameters_exit_2_with_a_reason(launch, tmp_path):
    bag = write_bag(tmp_path / "one", random_pushes(1, seed=13))
    for args, params, text in [([str(bag)], {"rate": 0.0}, "rate"),
                               ([str(bag)], {"wait_for_subscribers": 500}, "wait_for_subscribers"),
                               ([], {}, "no bag given")]:
        player = launch.start("bag_player", args=args, params=params)
        player.popen.wait(timeout=20.0)
        assert player.popen.returncode == 2, (params, player.log())
        assert text in player.log() and "Traceback" not in player.log(), player.log()
