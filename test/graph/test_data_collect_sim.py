"""scripts/collect.sh with the real simulation (sim_node, executor_node): 20 pushes into an MCAP
bag, read back with rosbags and with the independent mcap reader."""
from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from push_models.bags import project_typestore
from push_models.dataset import read_transitions

from ros_helpers import LIB_DIR, ROOT, wait_until

NEEDED = ("sim_node", "executor_node")
needs_sim = pytest.mark.skipif(not all((LIB_DIR / n).exists() for n in NEEDED),
                               reason="sim_node/executor_node are not installed")
COLLECT = str(ROOT / "scripts" / "collect.sh")
PUSHES = 10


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
def test_collect_pushes_into_an_mcap_bag(launch, tmp_path):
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


@needs_sim
def test_planar_world_paper_protocol_resets_to_the_start_every_k(launch, tmp_path):
    """The planar world behind the same graph (sim, executor, collector, recorder), with the
    paper's protocol: a reset to the start pose (within 1 cm, its yaw) every 3 pushes,
    pushes through the box centre."""
    out = tmp_path / "planar"
    domain = int(os.environ["ROS_DOMAIN_ID"])
    script = launch.start_command(
        ["bash", COLLECT, "--pushes", "7", "--out", str(out), "--world", "planar",
         "--protocol", "paper", "--reset-every", "3", "--through-centre", "--seed", "2",
         "--domain", str(domain), "--timeout", "200"], name="collect_planar")
    assert wait_until(lambda: not script.alive(), timeout=230.0), script.log()
    assert script.popen.returncode == 0, script.log()
    t, report = read_transitions([out])
    assert len(t) == 7 and report.bags[0].closed
    order = sorted(range(len(t)), key=lambda i: int(t.command_id[i]))
    start = (-0.35, 0.0, 0.0)   # push_common.world_config.world_config("planar").initial_box_pose
    for k, i in enumerate(order):
        s = t.states[i]
        near = abs(s[0] - start[0]) <= 0.011 and abs(s[1] - start[1]) <= 0.011 \
            and abs(s[2] - start[2]) < 0.01
        if k % 3 == 0:          # pushes 1, 4, 7: right after a reset
            assert near, (k, s)
        else:                   # the others start where the previous push left the box
            prev = t.next_states[order[k - 1]]
            assert np.allclose(s, prev, atol=1e-3), (k, s, prev)
    # Pushed through the centre: the angle is the one centre_angle gives; the bag says its box
    from push_common.geometry import centre_angle
    assert t.box_size == (0.16, 0.10) and report.bags[0].box_source.startswith("box from sim")
    assert np.allclose(t.actions[:, 1], centre_angle(t.actions[:, 0], (0.08, 0.05)), atol=1e-9)
    log = (out / "logs" / "worker_0_collector.log").read_text()
    assert "planar world (protocol paper" in log and "scheduled 2" in log


def test_bad_world_or_protocol_is_refused(tmp_path):
    for args, why in ((["--world", "moon"], "--world must be baxter or planar"),
                      (["--protocol", "random"], "--protocol must be")):
        run = subprocess.run(["bash", COLLECT, "--pushes", "3", "--out", str(tmp_path / "x"),
                              *args], capture_output=True, text=True, timeout=30)
        assert run.returncode == 2 and why in run.stderr, run.stderr
