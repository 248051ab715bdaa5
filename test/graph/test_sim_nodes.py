"""Topic-level tests of sim_node and executor_node: the real executables, one shared pair for the
module (noise off, real_time_factor 0), every wait bounded."""
import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from push_common.geometry import (
    FACE_MINUS_X,
    push_direction,
    state_delta_box,
    yaw_from_quaternion,
)
from push_interfaces.msg import PushCommand, PushResult
from push_interfaces.srv import ExecuteTrajectory, ResetBox

START = [0.62, -0.25, 0.0]
PUSH_TIMEOUT = 60.0


def pose_of(msg: PoseStamped):
    q = msg.pose.orientation
    return [msg.pose.position.x, msg.pose.position.y, yaw_from_quaternion((q.x, q.y, q.z, q.w))]


def stamp(msg) -> float:
    return msg.sec + msg.nanosec * 1e-9


class Rig:
    """The shared graph: the two nodes plus the test's own endpoints."""

    def __init__(self, launcher, graph):
        self.launcher = launcher
        self.graph = graph
        self.sim = launcher.start("sim_node", params={"noise": False, "real_time_factor": 0.0})
        self.executor = launcher.start("executor_node", params={"use_sim_time": True})
        self.poses = graph.collect(PoseStamped, "/box/pose")
        self.clock = graph.collect(Clock, "/clock")
        self.joints = graph.collect(JointState, "/joint_states")
        self.results = graph.collect(PushResult, "/push_result")
        self.commands = graph.publisher(PushCommand, "/push_command")
        self.reset_client = graph.client(ResetBox, "/sim/reset_box")
        self.execute_client = graph.client(ExecuteTrajectory, "/sim/execute_trajectory")
        self.next_id = 100
        assert self.poses.wait_count(3, timeout=30.0), self.logs()
        assert graph.wait_for_subscribers(self.commands, 1, timeout=30.0), self.logs()

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.log()[-3000:]}" for p in self.launcher.processes)

    def alive(self) -> bool:
        return self.sim.alive() and self.executor.alive()

    def reset(self, pose):
        req = ResetBox.Request()
        req.pose = [float(v) for v in pose]
        return self.graph.call(self.reset_client, req, timeout=20.0)

    def send(self, direction=(1.0, 0.0), contact=0.5, length=0.05, cmd_id=None,
             face=PushCommand.FACE_IMPLIED) -> PushCommand:
        if cmd_id is None:
            self.next_id += 1
            cmd_id = self.next_id
        cmd = PushCommand(id=cmd_id, direction_x=float(direction[0]),
                          direction_y=float(direction[1]), contact=float(contact),
                          push_length=float(length), face=int(face))
        cmd.header.frame_id = "box"
        self.commands.publish(cmd)
        return cmd

    def result_for(self, cmd: PushCommand, after: int, timeout=PUSH_TIMEOUT,
                   status=None) -> PushResult:
        res = self.results.wait_new(
            after, lambda r: r.command.id == cmd.id and (status is None or r.status == status),
            timeout=timeout)
        assert res is not None, f"no result for push {cmd.id}\n{self.logs()}"
        return res

    def push(self, **kw) -> PushResult:
        n = len(self.results)
        return self.result_for(self.send(**kw), n)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from ros_helpers import GraphClient, Launcher

    launcher = Launcher(tmp_path_factory.mktemp("sim_nodes_logs"))
    graph = GraphClient("test_sim_nodes")
    try:
        yield Rig(launcher, graph)
    finally:
        graph.close()
        codes = launcher.stop_all()
        assert codes == {"executor_node": 0, "sim_node": 0}, codes


def test_clock_advances_and_pose_arrives_at_rate(rig):
    n_clock, n_pose = len(rig.clock), len(rig.poses)
    assert rig.poses.wait_count(n_pose + 40, timeout=10.0)
    assert rig.clock.wait_count(n_clock + 40, timeout=10.0)
    clock = [stamp(m.clock) for m in rig.clock.messages[n_clock:]]
    assert np.all(np.diff(clock) > 0) and clock[-1] > clock[0]
    poses = rig.poses.messages[n_pose:]
    times = np.array([stamp(m.header.stamp) for m in poses])
    assert {m.header.frame_id for m in poses} == {"world"}
    assert np.median(np.diff(times)) == pytest.approx(1.0 / 50.0, abs=1e-3)
    joints = rig.joints.last
    assert joints is not None and "right_s0" in joints.name
    assert len(joints.position) == len(joints.name)


def test_centre_push_moves_box_along_direction(rig):
    assert rig.reset(START).success
    res = rig.push(direction=(1.0, 0.0), contact=0.5, length=0.05)
    assert res.success and res.status == PushResult.STATUS_SUCCESS, res.message
    delta = state_delta_box(list(res.pose_before), list(res.pose_after))[0]
    assert delta[0] >= 0.7 * 0.05
    assert abs(delta[1]) < 0.01 and abs(delta[2]) < 0.05


@pytest.mark.parametrize("contact, sign", [(0.0, -1.0), (1.0, 1.0)])
def test_off_centre_push_rotates_the_right_way(rig, contact, sign):
    # Contact 0 on the -x face is (-a, +b): pushing it along +x turns the box clockwise.
    assert rig.reset(START).success
    res = rig.push(direction=(1.0, 0.0), contact=contact, length=0.05)
    assert res.success, res.message
    dtheta = state_delta_box(list(res.pose_before), list(res.pose_after))[0, 2]
    assert sign * dtheta > 0.1


def test_a_named_face_takes_an_oblique_push_and_the_stroke_goes_where_it_says(rig):
    """Face -x named, the direction 60 deg off its normal (towards +y): a push the first
    convention could not write (the direction implies face -y). The box moves along the push,
    turning the way its torque says; 86 deg off the normal is refused with the reason."""
    assert rig.reset(START).success
    d = push_direction([FACE_MINUS_X], [math.radians(60)])[0]
    res = rig.push(direction=d, contact=0.2, length=0.05, face=PushCommand.FACE_MINUS_X)
    assert res.success, res.message
    assert res.command.face == PushCommand.FACE_MINUS_X
    delta = state_delta_box(list(res.pose_before), list(res.pose_after))[0]
    assert delta[1] > 0.005 and delta[0] > 0.0, delta      # it went +x and +y in the box
    assert rig.reset(START).success
    steep = push_direction([FACE_MINUS_X], [math.radians(86)])[0]
    bad = rig.push(direction=steep, contact=0.5, length=0.05, face=PushCommand.FACE_MINUS_X)
    assert bad.status == PushResult.STATUS_INVALID_COMMAND
    assert "86.0 deg off the inward normal" in bad.message
    assert rig.alive(), rig.logs()


def test_result_poses_are_box_pose_messages(rig):
    assert rig.reset([0.60, -0.30, 0.4]).success
    before_msg = rig.poses.last
    n = len(rig.poses)
    res = rig.push(direction=(0.0, 1.0), contact=0.5, length=0.04)
    assert res.success, res.message
    # pose_after is the /box/pose message with the result's stamp.
    match = rig.poses.wait_new(n, lambda m: m.header.stamp == res.header.stamp, timeout=5.0)
    assert match is not None
    assert list(res.pose_after) == pytest.approx(pose_of(match), abs=1e-12)
    assert list(res.pose_before) == pytest.approx(pose_of(before_msg), abs=1e-6)
    assert res.header.frame_id == "world"
    assert res.command.direction_y == 1.0 and res.command.push_length == pytest.approx(0.04)


@pytest.mark.parametrize("pose, action, status", [
    ([0.95, -0.20, 0.0], (1.0, 0.0), PushResult.STATUS_OUT_OF_WORKSPACE),
    ([0.78, -0.20, 0.0], (-1.0, 0.0), PushResult.STATUS_IK_FAILED),
])
def test_unreachable_push_leaves_box_alone(rig, pose, action, status):
    assert rig.reset(pose).success
    res = rig.push(direction=action, contact=0.5, length=0.05)
    assert not res.success and res.status == status, res.message
    assert "waypoint" in res.message and (" by " in res.message or "tolerance" in res.message)
    assert list(res.pose_after) == pytest.approx(list(res.pose_before), abs=1e-9)
    n = len(rig.poses)
    assert rig.poses.wait_count(n + 2, timeout=10.0)
    assert np.linalg.norm(np.array(pose_of(rig.poses.last))[:2] - np.array(pose[:2])) < 1e-3


@pytest.mark.parametrize("kw, words", [
    (dict(direction=(float("nan"), 0.0)), "non-finite"),
    (dict(direction=(0.0, 0.0)), "zero push direction"),
    (dict(contact=1.5), "outside [0, 1]"),
    (dict(contact=-0.1), "outside [0, 1]"),
    (dict(length=0.0), "must be > 0"),
    (dict(length=-0.05), "must be > 0"),
    (dict(length=float("inf")), "non-finite"),
    (dict(face=9), "face must be 0 (implied) or 1..4"),
    (dict(direction=(-1.0, 0.0), face=PushCommand.FACE_MINUS_X), "180.0 deg off"),
])
def test_bad_command_is_refused_and_nodes_live_on(rig, kw, words):
    assert rig.reset(START).success
    res = rig.push(**kw)
    assert res.status == PushResult.STATUS_INVALID_COMMAND and not res.success
    assert words in res.message
    assert list(res.pose_after) == pytest.approx(list(res.pose_before))
    assert rig.alive(), rig.logs()


def test_busy_duplicate_and_normalised(rig):
    assert rig.reset(START).success
    n = len(rig.results)
    first = rig.send(direction=(2.0, 0.0), length=0.03)
    # Wait until the first push is running (the arm moves), then send two more.
    assert rig.joints.wait_for(lambda msgs: max(abs(v) for v in msgs[-1].velocity) > 0.05,
                               timeout=20.0)
    busy = rig.send(direction=(1.0, 0.0), length=0.03)
    again = rig.send(direction=(1.0, 0.0), length=0.03, cmd_id=first.id)
    assert rig.result_for(busy, n).status == PushResult.STATUS_BUSY
    assert rig.result_for(again, n, status=PushResult.STATUS_DUPLICATE) is not None
    done = rig.result_for(first, n, status=PushResult.STATUS_SUCCESS)
    assert done.success and "normalised from length 2.000" in done.message
    late = rig.push(cmd_id=first.id)  # re-sent after it finished: still a duplicate
    assert late.status == PushResult.STATUS_DUPLICATE
    assert rig.alive()


def test_reset_box_off_table_refused(rig):
    assert rig.reset(START).success
    for pose in ([2.0, 0.0, 0.0], [0.40, -0.2, 0.0], [float("nan"), 0.0, 0.0]):
        res = rig.reset(pose)
        assert not res.success and "refused" in res.message
        assert list(res.pose) == pytest.approx(START, abs=1e-4)
    ok = rig.reset([0.65, -0.10, 1.0])
    assert ok.success and list(ok.pose) == pytest.approx([0.65, -0.10, 1.0], abs=1e-3)


def test_malformed_trajectory_refused(rig):
    req = ExecuteTrajectory.Request()
    req.trajectory = JointTrajectory(joint_names=["right_s0", "left_s1"])
    req.trajectory.points = [JointTrajectoryPoint(positions=[0.0, 0.0])]
    req.trajectory.points[0].time_from_start.sec = 1
    res = rig.graph.call(rig.execute_client, req, timeout=20.0)
    assert not res.success and "one arm" in res.message
    req.trajectory = JointTrajectory(joint_names=["right_s0"])
    req.trajectory.points = [JointTrajectoryPoint(positions=[5.0])]
    req.trajectory.points[0].time_from_start.sec = 1
    res = rig.graph.call(rig.execute_client, req, timeout=20.0)
    assert not res.success and "outside" in res.message
    assert rig.alive()


def _value(value):
    from rcl_interfaces.msg import ParameterType, ParameterValue
    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    if isinstance(value, list):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)


def test_parameter_change_is_checked_whole_before_it_applies(rig):
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import GetParameters, SetParametersAtomically

    node = "/executor_node"
    setter = rig.graph.client(SetParametersAtomically, node + "/set_parameters_atomically")
    getter = rig.graph.client(GetParameters, node + "/get_parameters")

    def change(**values):
        req = SetParametersAtomically.Request(
            parameters=[Parameter(name=k, value=_value(v)) for k, v in values.items()])
        return rig.graph.call(setter, req, 20.0).result

    def get(*names):
        res = rig.graph.call(getter, GetParameters.Request(names=list(names)), 20.0)
        return [v.double_value if v.double_array_value is None or not len(v.double_array_value)
                else list(v.double_array_value) for v in res.values]

    before = get("push_speed", "workspace_x")
    # A valid value beside one the Workspace refuses (x_min > x_max): nothing is applied.
    res = change(push_speed=0.04, workspace_x=[0.9, 0.4])
    assert not res.successful and "Workspace.x" in res.reason, res.reason
    assert get("push_speed", "workspace_x") == before
    res = change(arm="left")
    assert not res.successful and "start-up" in res.reason, res.reason
    assert change(push_speed=0.04).successful
    assert get("push_speed") == [pytest.approx(0.04)]
    assert change(push_speed=before[0]).successful
    assert rig.alive()
