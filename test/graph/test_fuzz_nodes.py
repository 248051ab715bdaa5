"""Random and malformed input thrown at the running nodes (hypothesis): no node dies, every
refusal carries a message, every PushCommand gets exactly one PushResult."""
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from push_interfaces.msg import PushCommand, PushResult
from push_interfaces.srv import PredictPush
from push_models.predict_request import MAX_ABS

from ros_helpers import GraphClient, Launcher

TRIED = {"predict": 0, "command": 0}
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@pytest.fixture(scope="module")
def nodes(tmp_path_factory):
    from push_models.emdn import EMDNConfig, EnsembleMDN
    from push_models.io import save_model
    d = tmp_path_factory.mktemp("fuzz")
    save_model(EnsembleMDN(EMDNConfig(n_members=3, hidden=(8,))), d / "m.pt")
    launcher = Launcher(d / "logs")
    procs = [launcher.start("model_server", params={"model_path": str(d / "m.pt"),
                                                    "max_rows": 2000}),
             launcher.start("sim_node", params={"noise": False}),
             launcher.start("executor_node", params={"use_sim_time": True})]
    client = GraphClient("fuzz_client")
    results = client.collect(PushResult, "/push_result")
    pub = client.publisher(PushCommand, "/push_command")
    assert client.wait_for_subscribers(pub, 1, 60.0), procs[2].log()
    try:
        yield {"client": client, "procs": procs, "results": results, "pub": pub,
               "predict": client.client(PredictPush, "/forward_model/predict"),
               "ids": iter(range(10**6, 10**7))}
    finally:
        client.close()
        launcher.stop_all()
        print(f"\nfuzz: {TRIED['predict']} PredictPush requests and {TRIED['command']} "
              f"PushCommands tried")


@settings(max_examples=80, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(states=st.lists(floats, max_size=40), actions=st.lists(floats, max_size=40))
def test_predict_push_never_breaks_the_server(nodes, states, actions):
    TRIED["predict"] += 1
    r = nodes["client"].call(nodes["predict"], PredictPush.Request(states=states,
                                                                   actions=actions), 30.0)
    n = len(states) // 3
    valid = (len(states) % 3 == 0 and len(states) == len(actions) and n > 0
             and all(math.isfinite(v) and abs(v) <= MAX_ABS for v in states + actions))
    assert r.success == valid, r.message
    if valid:
        assert len(r.mean) == len(r.sigma) == len(r.sigma_epistemic) == 3 * n
        assert len(r.uncertainty) == n and all(map(math.isfinite, r.mean))
    else:
        assert r.message and len(r.mean) == 0


bad_command = st.one_of(
    st.builds(lambda d, c, length: (d[0], d[1], c, length),
              st.tuples(floats, floats), floats, floats),
    st.tuples(st.just(0.0), st.just(0.0), st.floats(0, 1), st.floats(0.01, 0.1)),
    st.tuples(st.just(1.0), st.just(0.0), st.floats(1.0001, 1e9), st.floats(0.01, 0.1)),
    st.tuples(st.just(1.0), st.just(0.0), st.floats(0, 1), st.floats(-1e9, 0.0)))


def is_refusable(cmd):
    dx, dy, c, length = cmd
    finite = all(map(math.isfinite, cmd))
    return (not finite or math.hypot(dx, dy) < 1e-9 or not 0 <= c <= 1 or length <= 0
            or length > 0.3)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(cmd=bad_command.filter(is_refusable))
def test_malformed_push_commands_are_refused_with_a_message(nodes, cmd):
    TRIED["command"] += 1
    cid = next(nodes["ids"])
    msg = PushCommand(id=cid, direction_x=cmd[0], direction_y=cmd[1], contact=cmd[2],
                      push_length=cmd[3])
    n = len(nodes["results"])
    nodes["pub"].publish(msg)
    res = nodes["results"].wait_new(n, lambda m: m.command.id == cid, timeout=30.0)
    assert res is not None, nodes["procs"][2].log()[-2000:]
    assert not res.success and res.message
    assert res.status in (PushResult.STATUS_INVALID_COMMAND, PushResult.STATUS_BUSY)


def test_nodes_survive_bad_input_and_keep_serving(nodes):
    """Meaningful alone too: it sends its own malformed request and command first."""
    client = nodes["client"]
    bad = client.call(nodes["predict"], PredictPush.Request(states=[math.nan] * 3,
                                                            actions=[1.0, 0.0]), 30.0)
    assert not bad.success and bad.message
    cid = next(nodes["ids"])
    n = len(nodes["results"])
    nodes["pub"].publish(PushCommand(id=cid, direction_x=math.inf, direction_y=0.0, contact=0.5,
                                     push_length=0.05))
    res = nodes["results"].wait_new(n, lambda m: m.command.id == cid, timeout=30.0)
    assert res is not None and not res.success and res.message
    good = client.call(nodes["predict"], PredictPush.Request(states=[0.6, -0.2, 0.0],
                                                             actions=[1.0, 0.0, 0.5]), 30.0)
    assert good.success, good.message
    assert all(p.alive() for p in nodes["procs"])
    # Nothing moved: every command this module sent was malformed and refused.
    assert all(not r.success for r in nodes["results"].messages)
