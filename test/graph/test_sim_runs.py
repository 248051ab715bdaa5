"""Topic-level tests that need fresh simulator processes: reproducibility across runs, a box
pushed off a (small) table, scripts/launch_sim.sh start-up and shutdown, and an executor
stopped in the middle of a push."""
import os
import re
import signal
import time

import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from push_common.qos import LATCHED
from push_common.world_config import WorldConfig
from push_interfaces.msg import PushCommand, PushResult
from push_interfaces.srv import ResetBox

from ros_helpers import ROOT, wait_until

COMMANDS = [(1.0, 0.0, 0.3), (0.0, 1.0, 0.5), (-0.6, 0.8, 0.7)]


def start_pair(launch, sim_params, tag):
    params = {"noise": False, "real_time_factor": 0.0}
    params.update(sim_params)
    sim = launch.start("sim_node", params=params, name=f"sim_node_{tag}")
    ex = launch.start("executor_node", params={"use_sim_time": True}, name=f"executor_node_{tag}")
    return sim, ex


def push(graph, results, pub, cmd_id, action, length=0.05):
    n = len(results)
    pub.publish(PushCommand(id=cmd_id, direction_x=action[0], direction_y=action[1],
                            contact=action[2], push_length=length))
    res = results.wait_new(n, lambda r: r.command.id == cmd_id, timeout=60.0)
    assert res is not None, f"no result for push {cmd_id}"
    return res


def reset(graph, client, pose):
    req = ResetBox.Request()
    req.pose = [float(v) for v in pose]
    return graph.call(client, req, timeout=20.0)


def test_same_seed_same_commands_same_final_pose(launch, graph):
    poses = graph.collect(PoseStamped, "/box/pose")
    results = graph.collect(PushResult, "/push_result")
    pub = graph.publisher(PushCommand, "/push_command")
    finals = []
    for run in range(2):
        sim, ex = start_pair(launch, {"seed": 7}, f"run{run}")
        n = len(poses)
        assert poses.wait_count(n + 2, timeout=30.0), sim.log()[-2000:]
        assert wait_until(lambda: pub.get_subscription_count() == 1, 30.0), ex.log()[-2000:]
        for k, action in enumerate(COMMANDS):
            res = push(graph, results, pub, 10 * run + k + 1, action)
            assert res.success, res.message
        finals.append(list(res.pose_after))
        assert ex.stop() == 0 and sim.stop() == 0
        assert wait_until(lambda: pub.get_subscription_count() == 0, 10.0)
    assert finals[0] == pytest.approx(finals[1], abs=1e-6)
    moved = [a - b for a, b in zip(finals[0][:2], WorldConfig().initial_box_pose[:2])]
    assert max(abs(v) for v in moved) > 0.03  # the box did move


def test_box_pushed_off_small_table_reported(launch, graph):
    on_table = graph.collect(Bool, "/sim/box_on_table", LATCHED)
    results = graph.collect(PushResult, "/push_result")
    pub = graph.publisher(PushCommand, "/push_command")
    client = graph.client(ResetBox, "/sim/reset_box")
    # The default zones and patches lie off this small table: none ([]).
    sim, ex = start_pair(launch, {"table_center": [0.6, -0.2], "table_size": [0.5, 0.5],
                                  "initial_box_pose": [0.6, -0.2, 0.0], "zones": [],
                                  "patches": []}, "small")
    assert on_table.wait_for(lambda m: m and m[-1].data, timeout=30.0), sim.log()[-2000:]
    assert wait_until(lambda: pub.get_subscription_count() == 1, 30.0), ex.log()[-2000:]
    assert reset(graph, client, [0.76, -0.2, 0.0]).success
    res = push(graph, results, pub, 1, (1.0, 0.0, 0.5), length=0.12)
    assert res.status == PushResult.STATUS_BOX_OFF_TABLE and not res.success, res.message
    assert on_table.wait_for(lambda m: not m[-1].data, timeout=10.0)
    assert "fell off the table" in sim.log()
    back = reset(graph, client, [0.6, -0.2, 0.0])
    assert back.success, back.message
    assert on_table.wait_for(lambda m: m[-1].data, timeout=10.0)
    assert sim.alive() and ex.alive()


def test_a_hole_set_as_a_parameter_swallows_the_box(launch, graph):
    """sim_node's ``holes``: a reset over the hole is refused with the reason; a push that
    takes the box centre over it ends with STATUS_BOX_OFF_TABLE."""
    on_table = graph.collect(Bool, "/sim/box_on_table", LATCHED)
    results = graph.collect(PushResult, "/push_result")
    pub = graph.publisher(PushCommand, "/push_command")
    client = graph.client(ResetBox, "/sim/reset_box")
    sim, ex = start_pair(launch, {"holes": [0.66, 0.80, -0.32, -0.18],
                                  "initial_box_pose": [0.57, -0.25, 0.0]}, "hole")
    assert on_table.wait_for(lambda m: m and m[-1].data, timeout=30.0), sim.log()[-2000:]
    assert wait_until(lambda: pub.get_subscription_count() == 1, 30.0), ex.log()[-2000:]
    over = reset(graph, client, [0.62, -0.25, 0.0])
    assert not over.success and "over the hole" in over.message
    assert reset(graph, client, [0.57, -0.25, 0.0]).success
    res = push(graph, results, pub, 1, (1.0, 0.0, 0.5), length=0.12)
    assert res.status == PushResult.STATUS_BOX_OFF_TABLE and not res.success, res.message
    assert on_table.wait_for(lambda m: not m[-1].data, timeout=10.0)
    assert sim.alive() and ex.alive()


@pytest.mark.parametrize("sigint_ignored", [False, True])
def test_launch_script_starts_and_stops_both_nodes(launch, graph, sigint_ignored):
    # sigint_ignored: started as a CI runner or a background shell starts it, with SIGINT
    # ignored; the script must still stop (and stop its nodes) on SIGINT.
    poses = graph.collect(PoseStamped, "/box/pose")
    cmd = ["bash", str(ROOT / "scripts" / "launch_sim.sh"), "--sim-param", "noise:=false"]
    if sigint_ignored:
        cmd = ["bash", "-c", "trap '' INT; exec \"$@\"", "ignore_sigint"] + cmd
    script = launch.start_command(cmd, name="launch_sim")
    assert script.wait_for_log("executor_node pid", timeout=30.0), script.log()
    pids = [int(p) for p in re.findall(r"pid (\d+)", script.log())[:2]]
    assert len(pids) == 2
    assert poses.wait_count(5, timeout=30.0), script.log()
    commands = graph.publisher(PushCommand, "/push_command")
    assert graph.wait_for_subscribers(commands, 1, timeout=30.0), script.log()  # executor up
    for pid in pids:  # each node leads its own process group
        assert os.getpgid(pid) == pid != script.pid
    assert script.stop(timeout=20.0, sig=signal.SIGINT) == 0, script.log()
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert "stopped (status 0)" in script.log()


def test_launch_script_fails_when_a_node_dies(launch):
    script = launch.start_command(["bash", str(ROOT / "scripts" / "launch_sim.sh"),
                                   "--sim-param", "initial_box_pose:=[5.0,0.0,0.0]"],
                                  name="launch_sim_bad")
    assert wait_until(lambda: not script.alive(), 60.0), script.log()
    assert script.popen.returncode == 1
    assert "sim_node" in script.log() and "would not lie on the table" in script.log()


def test_executor_stopped_mid_push_exits_promptly(launch, graph):
    # Real time: a 0.12 m push takes seconds of wall time, so SIGINT lands while the arm moves
    # (the executor's push thread is waiting on the sim's trajectory service).
    joints = graph.collect(JointState, "/joint_states")
    results = graph.collect(PushResult, "/push_result")
    pub = graph.publisher(PushCommand, "/push_command")
    sim, ex = start_pair(launch, {"real_time_factor": 1.0}, "slow")
    assert wait_until(lambda: pub.get_subscription_count() == 1, 30.0), ex.log()[-2000:]
    assert joints.wait_count(3, timeout=30.0), sim.log()[-2000:]
    pub.publish(PushCommand(id=1, direction_x=1.0, direction_y=0.0, contact=0.5, push_length=0.12))
    start = list(joints.last.position)
    assert joints.wait_for(lambda m: max(abs(a - b) for a, b in zip(m[-1].position, start)) > 1e-3,
                           30.0), ex.log()[-2000:]   # the arm is moving
    assert not any(r.command.id == 1 for r in results.messages)
    t0 = time.monotonic()
    assert ex.stop(timeout=20.0) == 0, ex.log()[-3000:]
    assert time.monotonic() - t0 < 5.0, ex.log()[-3000:]
    assert sim.alive()
