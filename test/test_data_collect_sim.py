"""scripts/collect.sh with the real simulation (sim_node, executor_node): 20 pushes into an MCAP
bag, read back with rosbags and with the independent mcap reader."""
from __future__ import annotations

import os
import subprocess

import pytest
from ros_helpers import LIB_DIR, ROOT, wait_until
from rosbags.rosbag2 import Reader

from push_models.bags import project_typestore
from push_models.dataset import read_transitions

NEEDED = ("sim_node", "executor_node")
needs_sim = pytest.mark.skipif(not all((LIB_DIR / n).exists() for n in NEEDED),
                               reason="sim_node/executor_node are not installed")
COLLECT = str(ROOT / "scripts" / "collect.sh")
PUSHES = 20


def test_unknown_option_prints_usage(tmp_path):
    run = subprocess.run(["bash", COLLECT, "--pushes", "3", "--out", str(tmp_path / "x"),
                          "--frobnicate"], capture_output=True, text=True, timeout=30)
    assert run.returncode == 2
    assert "unknown option '--frobnicate'" in run.stderr and "Usage:" in run.stderr
    assert not (tmp_path / "x").exists()


@needs_sim
def test_a_failing_process_is_named_with_its_log(launch, tmp_path):
    out = tmp_path / "failing"
    script = launch.start_command(
        ["bash", COLLECT, "--pushes", "3", "--out", str(out), "--domain",
         os.environ["ROS_DOMAIN_ID"], "--timeout", "60",
         "--sim-param", "initial_box_pose:=[5.0,0.0,0.0]"], name="collect_failing")
    assert wait_until(lambda: not script.alive(), timeout=90.0), script.log()
    assert script.popen.returncode == 1
    log = script.log()
    assert "worker 0 sim_node ended early" in log and str(out / "logs") in log


@needs_sim
def test_collect_20_pushes_into_an_mcap_bag(launch, tmp_path):
    out = tmp_path / "collected"
    domain = int(os.environ["ROS_DOMAIN_ID"])
    script = launch.start_command(
        ["bash", COLLECT, "--pushes", str(PUSHES), "--out", str(out),
         "--seed", "5", "--storage", "mcap", "--domain", str(domain), "--timeout", "240"],
        name="collect")
    assert wait_until(lambda: not script.alive(), timeout=270.0), script.log()
    assert script.popen.returncode == 0, script.log()
    bag = out / "worker_0"
    assert str(bag) in script.log()

    t, report = read_transitions([out])
    assert report.bags[0].closed and not report.errors
    assert len(t) == PUSHES

    store = project_typestore()
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == "/push_result"]
        results = [store.deserialize_cdr(d, c.msgtype) for c, _, d in reader.messages(conns)]
    assert sum(r.success for r in results) == PUSHES

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        decoded = [m for _s, ch, _m, m in make_reader(
            f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/push_result"])]
    assert sum(m.success for m in decoded) == PUSHES
    assert len(decoded) == len(results)
