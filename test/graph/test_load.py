"""Load on the model server: concurrent clients, every request answered.

8 client processes (test/load_client.py) send 50 requests of N = 150 each (1000 in the slow
variant, run with --slow; PUSH_LOAD_REQUESTS=n: n) and print p50/p99. Clients and server use
push_common.qos.PREDICT_QOS (KEEP_LAST 100: with the default 10, about 1 % of replies
were lost under this load). Each client first warms up until one reply comes back. A request
whose answer does not come within 5 s is sent again once and counted; at most 1 % may need it.
The client keeps listening for the first reply, so a late reply (repaired by the reliable
protocol) is told apart from one that never comes; both numbers are printed.
"""
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import wait_until

REQUESTS = int(os.environ.get("PUSH_LOAD_REQUESTS", 50))
SLOW_REQUESTS = 1000
CLIENTS = 8
CLIENT = Path(__file__).parents[1] / "load_client.py"   # one client per process


@pytest.mark.parametrize("requests", [REQUESTS,
                                      pytest.param(SLOW_REQUESTS, marks=pytest.mark.slow)],
                         ids=["default", "slow"])
def test_eight_concurrent_clients_get_every_answer(launch, tmp_path, requests):
    from push_models.emdn import EMDNConfig, EnsembleMDN
    from push_models.io import save_model
    path = tmp_path / "emdn.pt"
    save_model(EnsembleMDN(EMDNConfig()), path)
    server = launch.start("model_server", params={"model_path": str(path)})
    clients = [launch.start_command([sys.executable, str(CLIENT), str(i), str(requests)],
                                    name=f"load_client_{i}") for i in range(CLIENTS)]
    assert wait_until(lambda: not any(c.alive() for c in clients), 60.0 + requests * 1.0), \
        [c.log()[-500:] for c in clients]
    out, lost = {}, 0
    for i, c in enumerate(clients):
        assert c.popen.returncode == 0, c.log()[-2000:]
        d = json.loads(c.log().strip().splitlines()[-1])
        out[i] = (d["latencies"], d["errors"], d["retries"])
        lost += len(d["lost"])
    errors = [e for _, errs, _ in out.values() for e in errs]
    assert not errors, errors[:5]
    lat = np.concatenate([np.array(v) for v, _, _ in out.values()]) * 1e3
    retried = sum(len(r) for _, _, r in out.values())
    assert len(lat) == CLIENTS * requests
    # Every request is answered, within one retry. A rare reply is still lost (about 1 in 400
    # in some suite runs, none in 8 x 1000 alone), so retries are bounded, not forbidden.
    assert retried <= 0.01 * CLIENTS * requests, \
        f"{retried} replies lost: {[(i, r) for i, (_, _, r) in out.items() if r]}"
    if retried:  # shown in the warnings summary, also without -s (CI logs)
        warnings.warn(f"{retried} PredictPush requests not answered within 5 s and sent again, "
                      f"{lost} of them never answered", stacklevel=1)
    print(f"\n{CLIENTS} clients x {requests} requests (N = 150): p50 "
          f"{np.percentile(lat, 50):.1f} ms, p99 {np.percentile(lat, 99):.1f} ms, "
          f"{retried} not answered within 5 s and sent again, {lost} of them never answered "
          f"(the rest late, not lost)")
    assert server.alive()
    assert server.stop() == 0


RECORDER_SECONDS, SLOW_RECORDER_SECONDS = 5.0, 60.0
# The graph's normal rates (sim_node: pose_rate 50 Hz, joint states with it; about one push a
# second), ten times over.
TEN_X = {"/box/pose": 500.0, "/joint_states": 500.0, "/push_result": 10.0}


@pytest.mark.parametrize("seconds", [RECORDER_SECONDS,
                                     pytest.param(SLOW_RECORDER_SECONDS, marks=pytest.mark.slow)],
                         ids=["default", "slow"])
def test_recorder_at_ten_times_the_normal_rate_writes_every_message(launch, graph, tmp_path,
                                                                    seconds):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from push_interfaces.msg import PushResult
    from push_models.bags import open_bag

    from ros_helpers import wait_until

    bag = tmp_path / "fast"
    rec = launch.start("recorder_node", params={"output": str(bag), "topic_scan_period": 0.2,
                                                "topics": list(TEN_X)})
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    kinds = {"/box/pose": PoseStamped, "/joint_states": JointState, "/push_result": PushResult}
    pubs = {t: graph.publisher(kinds[t], t, qos) for t in TEN_X}
    for t, p in pubs.items():
        assert graph.wait_for_subscribers(p, 1, 30.0), f"recorder never subscribed {t}"
    joints = JointState(name=[f"right_j{i}" for i in range(7)], position=[0.1] * 7)
    sent = {t: 0 for t in TEN_X}
    t0 = time.monotonic()
    next_at = {t: t0 for t in TEN_X}
    while True:
        now = time.monotonic()
        if now - t0 >= seconds:
            break
        for t, rate in TEN_X.items():
            while next_at[t] <= now:
                msg = kinds[t]() if t != "/joint_states" else joints
                if t == "/push_result":
                    msg.command.id = sent[t] + 1
                pubs[t].publish(msg)
                sent[t] += 1
                next_at[t] += 1.0 / rate
        time.sleep(0.0005)
    elapsed = time.monotonic() - t0
    total = sum(sent.values())

    def on_disk():
        try:
            with open_bag(bag) as b:
                return sum(s.count for s in b.topics.values())
        except Exception:  # noqa: BLE001 - not flushed yet
            return -1
    assert wait_until(lambda: on_disk() >= total, 60.0, period=0.2), (on_disk(), total)
    assert rec.stop(timeout=30.0) == 0, rec.log()[-2000:]
    log = rec.log()
    for t, n in sent.items():
        assert f"{t}: received {n}, written {n}" in log, (t, n, log[-1500:])
    with open_bag(bag) as b:
        assert {t: s.count for t, s in b.topics.items()} == sent
    print(f"\nrecorder: {total} messages in {elapsed:.1f} s "
          f"({total / elapsed:.0f}/s, 10x the graph's normal rate), all written")
