"""collector_node + recorder_node against a stand-in simulation with the real interfaces
(test/fake_push_sim.py): N successful pushes, ids increasing, failures counted, the bag holds
exactly the transitions. The real simulation is exercised in test_data_collect_sim.py."""
from __future__ import annotations

import sys
from pathlib import Path

from ros_helpers import wait_until

from push_models.dataset import read_transitions

FAKE_SIM = Path(__file__).with_name("fake_push_sim.py")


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
