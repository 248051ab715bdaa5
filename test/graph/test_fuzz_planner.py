"""Random and malformed goals and parameter sets thrown at a running mppi_node (hypothesis): it
never dies, every goal is answered in /planner/status (numbered "goal #k accepted" or "goal #k
refused: <reason>") exactly as the contract says, and every refused parameter set carries its
reason while an accepted one reads back as set."""
import math

import pytest
from geometry_msgs.msg import PoseStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile

from push_interfaces.msg import PlannerStatus

from ros_helpers import GraphClient, Launcher

LATCHED = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
WORKSPACE = (0.40, 1.10, -0.80, 0.40)       # mppi_node's default goal workspace
TRIED = {"goals": 0, "parameter_sets": 0, "refused_parameters": 0}
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@pytest.fixture(scope="module")
def planner(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz_planner")
    launcher = Launcher(d / "logs")
    # No sim and no model: an accepted goal waits for a pose, so nothing is ever pushed.
    proc = launcher.start("mppi_node", name="fuzz_planner")
    client = GraphClient("fuzz_planner_client")
    status = client.collect(PlannerStatus, "/planner/status", LATCHED)
    pub = client.publisher(PoseStamped, "/goal_pose")
    assert client.wait_for_subscribers(pub, 1, 60.0), proc.log()
    try:
        yield {"proc": proc, "client": client, "status": status, "pub": pub, "sent": [0],
               "set": client.client(SetParameters, "/fuzz_planner/set_parameters"),
               "get": client.client(GetParameters, "/fuzz_planner/get_parameters")}
    finally:
        client.close()
        launcher.stop_all()
        print(f"\nfuzz: {TRIED['goals']} goals and {TRIED['parameter_sets']} parameter sets "
              f"({TRIED['refused_parameters']} single parameters refused) tried on mppi_node")


def goal_is_valid(x, y, q) -> bool:
    finite = all(map(math.isfinite, (x, y, *q)))
    return (finite and sum(v * v for v in q) >= 1e-12
            and WORKSPACE[0] <= x <= WORKSPACE[1] and WORKSPACE[2] <= y <= WORKSPACE[3])


coordinate = st.one_of(any_float, st.floats(-1.5, 1.5))
quaternion = st.one_of(st.tuples(any_float, any_float, any_float, any_float),
                       st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1),
                                 st.floats(-1, 1)),
                       st.just((0.0, 0.0, 0.0, 0.0)))


@settings(max_examples=80, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(x=coordinate, y=coordinate, q=quaternion)
def test_every_goal_is_answered_as_the_contract_says(planner, x, y, q):
    TRIED["goals"] += 1
    planner["sent"][0] += 1
    k = planner["sent"][0]
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.x, msg.pose.position.y = x, y
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = q
    planner["pub"].publish(msg)
    tag = f"goal #{k} "
    status = planner["status"]
    assert status.wait_for(lambda m: any(s.message.startswith(tag) for s in m), 20.0), \
        planner["proc"].log()[-1500:]
    answer = next(s for s in status.messages if s.message.startswith(tag))
    if goal_is_valid(x, y, q):
        assert answer.phase == PlannerStatus.PHASE_PLANNING and "accepted" in answer.message
        assert answer.goal[0] == pytest.approx(x) and answer.goal[1] == pytest.approx(y)
    else:
        assert answer.phase == PlannerStatus.PHASE_REFUSED_GOAL
        assert answer.message.startswith(tag + "refused: ") and len(answer.message) > 25


NAMES_INT = ("num_samples", "horizon", "decay_steps", "push_budget", "seed", "gamma_pushes")
NAMES_FLOAT = ("temperature", "rho", "dt", "gamma", "eta_init", "result_timeout",
               "position_tolerance")
NAMES_ARRAY = ("q_diag", "r_diag", "workspace", "u_init")
value_for = {
    "int": st.one_of(st.integers(-10**6, 10**6), st.integers(0, 200)),
    "float": st.one_of(any_float, st.floats(0.0, 10.0)),
    "array": st.lists(st.one_of(any_float, st.floats(-1.0, 2.0)), max_size=5),
    "wrong": st.one_of(st.text(max_size=5), st.booleans()),
}
one_param = st.one_of(
    st.tuples(st.sampled_from(NAMES_INT), st.one_of(value_for["int"], value_for["wrong"])),
    st.tuples(st.sampled_from(NAMES_FLOAT), st.one_of(value_for["float"], value_for["wrong"])),
    st.tuples(st.sampled_from(NAMES_ARRAY), st.one_of(value_for["array"], value_for["wrong"])),
    st.tuples(st.just("no_such_parameter"), value_for["float"]))


def _same(a, b) -> bool:
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(params=st.lists(one_param, min_size=1, max_size=3, unique_by=lambda p: p[0]))
def test_parameter_sets_are_taken_or_refused_with_a_reason(planner, params):
    TRIED["parameter_sets"] += 1
    client = planner["client"]
    msgs = [Parameter(name, value=value).to_parameter_msg() for name, value in params]
    result = client.call(planner["set"], SetParameters.Request(parameters=msgs), 20.0)
    assert len(result.results) == len(params)
    names = []
    for (name, value), r in zip(params, result.results):
        if r.successful:
            names.append((name, value))
        else:
            TRIED["refused_parameters"] += 1
            assert r.reason, f"{name}={value!r} refused without a reason"
    if names:
        got = client.call(planner["get"], GetParameters.Request(names=[n for n, _ in names]),
                          20.0)
        for (name, value), pv in zip(names, got.values):
            back = parameter_value_to_python(pv)
            assert _same(list(value) if isinstance(value, (list, tuple)) else value,
                         list(back) if isinstance(back, (list, tuple)) else back), (name, back)


def test_planner_survived_and_still_takes_goals(planner):
    assert planner["proc"].alive(), planner["proc"].log()[-2000:]
    # whatever parameters were taken above, a goal inside every workspace a set could leave
    # is still answered
    planner["sent"][0] += 1
    k = planner["sent"][0]
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.x, msg.pose.position.y, msg.pose.orientation.w = 0.6, -0.2, 1.0
    planner["pub"].publish(msg)
    assert planner["status"].wait_for(
        lambda m: any(s.message.startswith(f"goal #{k} ") for s in m), 20.0)
    assert planner["proc"].alive()
