"""collector_node + recorder_node against a stand-in simulation with the real interfaces
(test/fake_push_sim.py): N successful pushes, ids increasing, failures counted, the bag holds
exactly the transitions. The real simulation is exercised in test_data_collect_sim.py."""
from __future__ import annotations

import sys
from pathlib import Path

from push_models.dataset import read_transitions

from ros_helpers import wait_until

FAKE_SIM = Path(__file__).parents[1] / "fake_push_sim.py"


def test_collector_records_n_successful_pushes(launch, tmp_path):
    bag = tmp_path / "collected"
    rec = launch.start("recorder_node", name="recorder",
                       params={"output": str(bag), "topic_scan_period": 0.2})
    launch.start_command([sys.executable, str(FAKE_SIM)], name="fake_sim")
    col = launch.start("collector_node", params={
        "pushes": 15, "seed": 3, "reset_every": 5, "wait_for_recorder": "recorder",
        "log_every": 5, "startup_timeout": 30.0, "avoid_regions": [0.60, 0.64, -0.27, -0.23]})
    assert wait_until(lambda: not col.alive(), timeout=60.0), col.log()
    assert col.popen.returncode == 0, col.log()
    log = col.log()
    assert "collected 15 successful pushes" in log
    assert "pushes 15/15 ok" in log and "ik_failed" in log and "resets:" in log
    assert rec.stop(timeout=15.0) == 0, rec.log()

    t, report = read_transitions([bag])
    b = report.bags[0]
    assert b.closed and not b.errors
    assert len(t) == 15
    ik = b.skipped.get("failed:ik_failed", 0)
    assert ik >= 2 and b.results == 15 + sum(b.skipped.values())
    assert b.topics["/push_command"][1] == b.results  # every command was answered
    ids = sorted(t.command_id.tolist())
    assert ids == sorted(set(ids)) and ids[0] >= 1
    # No push started in the avoided region.
    x, y = t.states[:, 0], t.states[:, 1]
    assert not any((0.60 <= x) & (x <= 0.64) & (-0.27 <= y) & (y <= -0.23))


def test_collector_without_simulation_gives_up_with_a_reason(launch):
    col = launch.start("collector_node", params={"pushes": 3, "startup_timeout": 1.0})
    assert wait_until(lambda: not col.alive(), timeout=30.0)
    assert col.popen.returncode == 1
    assert "waiting for service /sim/reset_box" in col.log()


def test_recorder_killed_mid_collection_pauses_the_collector_until_a_new_recorder(
        launch, graph, tmp_path):
    """SIGKILL on the recorder: the first bag keeps what was flushed, the collector pauses (no
    push that no bag would record) and goes on when a restarted recorder writes a second bag."""
    import signal

    from push_interfaces.msg import PushCommand
    from push_models.bags import open_bag

    def readable(bag):
        try:
            with open_bag(bag) as b:
                return b.topics["/push_result"].count if "/push_result" in b.topics else 0
        except Exception:  # noqa: BLE001 - not written yet
            return 0

    first, second = tmp_path / "first", tmp_path / "second"
    rec_params = {"topic_scan_period": 0.2, "flush_period": 0.1,
                  "topics": ["/push_command", "/push_result"]}
    rec = launch.start("recorder_node", name="recorder", params={"output": str(first),
                                                                 **rec_params})
    launch.start_command([sys.executable, str(FAKE_SIM), "--push-time", "0.1"], name="fake_sim")
    commands = graph.collect(PushCommand, "/push_command")
    col = launch.start("collector_node", params={
        "pushes": 60, "seed": 4, "reset_every": 10, "wait_for_recorder": "recorder",
        "recorder_timeout": 2.0, "log_every": 10, "startup_timeout": 30.0})
    assert wait_until(lambda: readable(first) >= 10, timeout=60.0), col.log()
    rec.stop(sig=signal.SIGKILL)
    assert wait_until(lambda: "recorder lost" in col.log(), timeout=30.0), col.log()
    assert col.alive()
    with open_bag(first) as b:
        assert not b.closed
        kept_first = b.topics["/push_result"].count
    assert kept_first >= 10
    # paused: after the in-flight push is answered, no command goes out
    paused_at = len(commands)
    assert not commands.wait_for(lambda c: len(c) > paused_at + 1, 3.0)
    rec2 = launch.start("recorder_node", name="recorder", params={"output": str(second),
                                                                  **rec_params})
    assert wait_until(lambda: not col.alive(), timeout=90.0), col.log()
    assert col.popen.returncode == 0, col.log()
    log = col.log()
    assert "recorder back after" in log and "collected 60 successful pushes" in log
    assert rec2.stop(timeout=15.0) == 0, rec2.log()

    t1, r1 = read_transitions([first])
    t2, r2 = read_transitions([second])
    assert not r1.bags[0].closed and r2.bags[0].closed and not r2.bags[0].errors
    ids1, ids2 = set(t1.command_id.tolist()), set(t2.command_id.tolist())
    assert ids1 and ids2 and not ids1 & ids2
    assert min(ids2) > max(ids1)                  # the second bag carries on where it stopped
    # A push counts only once a recorder heartbeat (sent after each flush) confirms it is on
    # disk, so the bags hold the 60 counted pushes; a push at the very edge of the last flush
    # before the SIGKILL may fall either way.
    assert abs(len(ids1) + len(ids2) - 60) <= 1, (len(ids1), len(ids2), col.log()[-1500:])


def test_progress_lines_come_at_the_promised_interval(launch, tmp_path):
    """Pushes slower than the log interval: a progress line (done/total, rate, ETA) at least
    every progress_period seconds, not only every log_every pushes."""
    import re
    launch.start_command([sys.executable, str(FAKE_SIM), "--push-time", "0.4"], name="fake_sim")
    col = launch.start("collector_node", params={
        "pushes": 8, "seed": 1, "log_every": 1000, "progress_period": 1.0,
        "startup_timeout": 30.0})
    assert wait_until(lambda: not col.alive(), timeout=60.0), col.log()
    assert col.popen.returncode == 0, col.log()
    stamps = [float(t) for t in re.findall(r"\[(\d+\.\d+)\] \[collector\]: pushes \d+/8 ok.*ETA",
                                           col.log())]
    assert len(stamps) >= 2, col.log()
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert max(gaps) < 1.6, gaps
