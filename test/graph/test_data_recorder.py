"""recorder_node through its installed executable: nothing lost, valid bags on SIGINT/SIGTERM,
flushed data readable after SIGKILL, late topics discovered."""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader

from push_interfaces.msg import PushResult
from push_models.bags import BagError, open_bag, project_typestore

from ros_helpers import wait_until

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
FAST = {"topic_scan_period": 0.2}


def _result(i: int) -> PushResult:
    m = PushResult()
    m.header.frame_id = "world"
    m.command.id = i
    m.command.direction_x, m.command.direction_y, m.command.contact = 1.0, 0.0, 0.25
    m.command.push_length = 0.05
    m.pose_before = [0.6, -0.2, 0.1 * (i % 10)]
    m.pose_after = [0.65, -0.2 + 0.001 * i, 0.1]
    m.success, m.status, m.message = True, 0, f"push {i}"
    return m


def _pose(i: int) -> PoseStamped:
    m = PoseStamped()
    m.header.frame_id = "world"
    m.pose.position.x = 0.01 * i
    m.pose.orientation.w = 1.0
    return m


def _publish(graph, topic, msgs, cls):
    pub = graph.publisher(cls, topic, RELIABLE)
    assert graph.wait_for_subscribers(pub, 1, timeout=20.0), f"recorder never subscribed {topic}"
    for m in msgs:
        pub.publish(m)
    return pub


def _readable_count(bag) -> int:
    try:
        with open_bag(bag) as b:
            return sum(1 for _ in b.messages())
    except BagError:
        return -1


def _on_disk(bag, n: int, timeout: float = 10.0) -> bool:
    """Wait until the recorder has received and flushed n messages (faster than waiting for
    DDS acknowledgements, which come with Fast DDS's 3 s heartbeat)."""
    return wait_until(lambda: _readable_count(bag) >= n, timeout=timeout, period=0.1)


def test_sigint_closes_a_valid_mcap_bag_with_every_message(launch, graph, tmp_path):
    bag = tmp_path / "rec"
    rec = launch.start("recorder_node", params={"output": str(bag), **FAST})
    _publish(graph, "/push_result", [_result(i) for i in range(1, 41)], PushResult)
    _publish(graph, "/box/pose", [_pose(i) for i in range(60)], PoseStamped)
    assert _on_disk(bag, 100)
    assert rec.stop(timeout=15.0) == 0, rec.log()
    log = rec.log()
    assert "/push_result: received 40, written 40" in log
    assert "/box/pose: received 60, written 60" in log
    assert (bag / "metadata.yaml").exists()

    # rosbags reads it and decodes with the registered project types.
    store = project_typestore()
    with Reader(bag) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            "/push_result": 40, "/box/pose": 60}
        ids = [store.deserialize_cdr(d, c.msgtype).command.id
               for c, _, d in reader.messages() if c.topic == "/push_result"]
    assert ids == list(range(1, 41))

    # The independent Foxglove readers decode it from the bag's own schemas.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    decoded = {"/push_result": [], "/box/pose": []}
    with open(bag / "rec.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert {s.name for s in summary.schemas.values()} == {
            "push_interfaces/msg/PushResult", "geometry_msgs/msg/PoseStamped"}
        for _schema, channel, _msg, obj in reader.iter_decoded_messages():
            decoded[channel.topic].append(obj)
    r = decoded["/push_result"]
    assert [m.command.id for m in r] == list(range(1, 41))
    assert r[6].message == "push 7" and r[6].command.contact == 0.25
    np.testing.assert_allclose(r[6].pose_after, [0.65, -0.2 + 0.007, 0.1])
    assert [round(m.pose.position.x, 6) for m in decoded["/box/pose"]] == [
        round(0.01 * i, 6) for i in range(60)]


def test_sigterm_closes_a_valid_sqlite3_bag(launch, graph, tmp_path):
    bag = tmp_path / "rec_sql"
    rec = launch.start("recorder_node", params={"output": str(bag), "storage": "sqlite3",
                                                "topics": ["/push_result"], **FAST})
    _publish(graph, "/push_result", [_result(i) for i in range(1, 26)], PushResult)
    assert _on_disk(bag, 25)
    assert rec.stop(timeout=15.0, sig=signal.SIGTERM) == 0, rec.log()
    assert "/push_result: received 25, written 25" in rec.log()
    with Reader(bag) as reader:
        assert reader.message_count == 25
        assert reader.connections[0].msgtype == "push_interfaces/msg/PushResult"


def test_sigkill_leaves_the_flushed_messages_readable(launch, graph, tmp_path):
    bag = tmp_path / "killed"
    rec = launch.start("recorder_node", params={"output": str(bag), "flush_period": 0.5,
                                                "compression": "zstd",
                                                "topics": ["/push_result"], **FAST})
    _publish(graph, "/push_result", [_result(i) for i in range(1, 31)], PushResult)
    t0 = time.monotonic()
    # Flushed within one flush period (plus scheduling slack on a loaded 2-core machine).
    assert wait_until(lambda: _readable_count(bag) == 30, timeout=5.0)
    latency = time.monotonic() - t0
    assert latency < 1.5, f"messages became readable only after {latency:.2f} s"
    os.killpg(rec.pid, signal.SIGKILL)
    rec.popen.wait(timeout=10.0)
    assert not (bag / "metadata.yaml").exists()
    with open_bag(bag) as b:
        assert not b.closed and any("not closed" in n for n in b.notes)
        assert b.topics["/push_result"].count == 30
    from push_models.dataset import read_transitions
    t, report = read_transitions([bag])
    assert len(t) == 30 and not report.bags[0].closed and not report.errors


def test_topics_that_appear_later_are_recorded(launch, graph, tmp_path):
    bag = tmp_path / "late"
    rec = launch.start("recorder_node", params={
        "output": str(bag), "topics": ["/push_result", "/late/pose"], **FAST})
    assert rec.wait_for_log("recording /push_result", timeout=0.1) is False  # nothing there yet
    _publish(graph, "/push_result", [_result(1)], PushResult)
    assert rec.wait_for_log("recording /push_result [push_interfaces/msg/PushResult]", 10.0)
    _publish(graph, "/late/pose", [_pose(i) for i in range(5)], PoseStamped)
    assert _on_disk(bag, 6)
    assert rec.stop(timeout=15.0) == 0, rec.log()
    assert "/late/pose: received 5, written 5" in rec.log()
    with Reader(bag) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {"/push_result": 1,
                                                                    "/late/pose": 5}


def test_a_parameter_change_is_validated_whole_before_it_applies(launch, graph, tmp_path):
    from rcl_interfaces.srv import GetParameters, SetParametersAtomically
    from rclpy.parameter import Parameter

    bag = tmp_path / "params"
    rec = launch.start("recorder_node", name="recorder",
                       params={"output": str(bag), "topics": ["/push_result"], **FAST})
    setter = graph.client(SetParametersAtomically, "/recorder/set_parameters_atomically")
    getter = graph.client(GetParameters, "/recorder/get_parameters")

    def set_atomically(**params):
        msgs = [Parameter(k, value=v).to_parameter_msg() for k, v in params.items()]
        return graph.call(setter, SetParametersAtomically.Request(parameters=msgs), 20.0).result

    def flush_period() -> float:
        req = GetParameters.Request(names=["flush_period"])
        return graph.call(getter, req, 10.0).values[0].double_value

    assert set_atomically(flush_period=0.2).successful, rec.log()
    assert flush_period() == 0.2
    too_long = set_atomically(flush_period=0.25, topic_scan_period=100.0)
    assert not too_long.successful and "topic_scan_period" in too_long.reason
    fixed = set_atomically(flush_period=0.3, storage="sqlite3")
    assert not fixed.successful and "storage" in fixed.reason
    assert flush_period() == 0.2  # neither refused change applied its valid part
    _publish(graph, "/push_result", [_result(i) for i in range(1, 6)], PushResult)
    assert _on_disk(bag, 5)  # still recording, flushing with the accepted period
    assert rec.stop(timeout=15.0) == 0, rec.log()
    assert "/push_result: received 5, written 5" in rec.log()


@pytest.mark.parametrize("params,text", [
    ({"storage": "tape"}, "storage must be one of"),
    ({"topics": [""]}, "topics must be a non-empty list"),
    ({"storage": "sqlite3", "compression": "zstd"}, "zstd with mcap only"),
    ({"flush_period": 0.0}, "flush_period"),
])
def test_bad_parameters_are_refused_with_a_reason(launch, tmp_path, params, text):
    rec = launch.start("recorder_node", params={"output": str(tmp_path / "x"), **params})
    rec.popen.wait(timeout=20.0)
    assert rec.popen.returncode == 2 and text in rec.log() and "Traceback" not in rec.log()


def test_existing_output_is_not_overwritten(launch, tmp_path):
    (tmp_path / "exists").mkdir()
    rec = launch.start("recorder_node", params={"output": str(tmp_path / "exists")})
    rec.popen.wait(timeout=20.0)
    assert rec.popen.returncode == 2 and "exists already" in rec.log()
