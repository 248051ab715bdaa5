"""sim_node and executor_node choose their world by parameter: bad world settings stop them at
start-up with the reason (exit 2), never a silent default; the planar world serves the same
topics and services as the Baxter one (real executables, bounded waits)."""
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from push_common.geometry import state_delta_box, yaw_from_quaternion
from push_interfaces.msg import PushCommand, PushResult
from push_interfaces.srv import ResetBox

from ros_helpers import wait_until


def _exits_with(proc, code, text, timeout=30.0):
    assert wait_until(lambda: not proc.alive(), timeout), proc.log()[-2000:]
    assert proc.popen.returncode == code, proc.log()[-2000:]
    assert text in proc.log(), proc.log()[-2000:]


@pytest.mark.parametrize("params, text", [
    ({"world": "moon"}, "world must be one of ('baxter', 'planar'), got 'moon'"),
    ({"world": "planar", "zones": [0.5, 0.9, 0.0, 0.1]}, "is not on the table"),
    ({"zones": [0.60, 0.70, -0.30, -0.20, 0.65, 0.75, -0.25, -0.15]}, "overlaps"),
    ({"zone_friction": [0.0, 1.0]}, "zone_friction must be > 0"),
    ({"zone_friction": [1.0, 0.5]}, "friction must be (low, high) with low <= high"),
    ({"tile_friction": [0.5, 0.2]}, "tile_friction must be"),
    ({"zones": [0.6, 0.7, -0.3]}, "zones needs 4 numbers per zone"),
    ({"patches": [0.44, 0.60, -0.60, -0.44, -1.0]}, "FrictionPatch.friction must be"),
    ({"holes": [0.66, 0.80, -0.32]}, "holes needs 4 numbers per hole"),
    ({"holes": [1.0, 1.3, -0.3, -0.2]}, "hole 0 (x 1.000..1.300, y -0.300..-0.200) is not on"),
])
def test_sim_node_refuses_bad_world_settings(launch, params, text):
    _exits_with(launch.start("sim_node", params=params, name="sim_bad"), 2,
                "not started: ", timeout=30.0)
    assert text in launch.processes[-1].log()


def test_executor_node_refuses_an_unknown_world(launch):
    _exits_with(launch.start("executor_node", params={"world": "moon"}, name="exec_bad"), 2,
                "not started: world must be one of ('baxter', 'planar'), got 'moon'")


def test_planar_world_behind_the_same_interfaces(launch, graph):
    sim = launch.start("sim_node", params={"world": "planar", "noise": False,
                                           "real_time_factor": 0.0})
    ex = launch.start("executor_node", params={"world": "planar", "use_sim_time": True})
    poses = graph.collect(PoseStamped, "/box/pose")
    joints = graph.collect(JointState, "/joint_states")
    results = graph.collect(PushResult, "/push_result")
    pub = graph.publisher(PushCommand, "/push_command")
    reset = graph.client(ResetBox, "/sim/reset_box")
    assert poses.wait_count(2, timeout=30.0), sim.log()[-2000:]
    assert joints.wait_for(lambda m: m and "pusher_x" in m[-1].name, timeout=10.0)
    assert graph.wait_for_subscribers(pub, 1, timeout=30.0), ex.log()[-2000:]
    req = ResetBox.Request()
    req.pose = [0.30, -0.30, 0.5]
    res = graph.call(reset, req, timeout=20.0)
    assert res.success, res.message
    cmd = PushCommand(id=5, direction_x=1.0, direction_y=0.0, contact=0.5, push_length=0.05)
    cmd.header.frame_id = "box"
    n = len(results)
    pub.publish(cmd)
    r = results.wait_new(n, lambda m: m.command.id == 5, timeout=60.0)
    assert r is not None and r.success, (r.message if r else ex.log()[-2000:])
    d = state_delta_box(list(r.pose_before), list(r.pose_after))[0]
    assert 0.045 < d[0] < 0.055 and abs(d[1]) < 0.005 and abs(d[2]) < 0.05, d
    last = poses.last
    q = last.pose.orientation
    assert abs(yaw_from_quaternion((q.x, q.y, q.z, q.w)) - r.pose_after[2]) < 1e-3
    # A push the gantry cannot reach (the box at the table's edge, pushed off it) is refused
    # or reported, and the nodes keep serving.
    req.pose = [0.50, 0.40, 0.0]
    assert graph.call(reset, req, timeout=20.0).success
    far = PushCommand(id=6, direction_x=1.0, direction_y=0.0, contact=0.5, push_length=0.3)
    n = len(results)
    pub.publish(far)
    r = results.wait_new(n, lambda m: m.command.id == 6, timeout=60.0)
    assert r is not None and not r.success, r
    assert r.status in (PushResult.STATUS_OUT_OF_WORKSPACE, PushResult.STATUS_BOX_OFF_TABLE), r
    assert sim.alive() and ex.alive()
