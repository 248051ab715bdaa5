"""Load on the model server: concurrent clients, every request answered.

The default run sends 8 clients x 50 requests of N = 150; PUSH_TEST_SLOW=1 sends the full
8 x 1000 and prints p50/p99. Clients and server use push_models.service_qos.PREDICT_QOS
(KEEP_LAST 100: with the default 10, about 1 % of replies were lost under this load). A request
whose answer does not come within 5 s would be sent again once and counted; none may need it.
"""
import os
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from push_interfaces.srv import PredictPush
from push_models.predict_request import to_field
from push_models.service_qos import PREDICT_QOS

REQUESTS = 1000 if os.environ.get("PUSH_TEST_SLOW") == "1" else 50
CLIENTS = 8


def client_worker(index, n_requests, out):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node(f"load_client_{index}", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    cli = node.create_client(PredictPush, "/forward_model/predict", qos_profile=PREDICT_QOS)
    rng = np.random.default_rng(index)
    lat, errors, retries = [], [], []
    try:
        if not cli.wait_for_service(timeout_sec=30.0):
            errors.append("service not available")
            return
        for k in range(n_requests):
            s = np.column_stack([rng.uniform(0.55, 0.7, 150), rng.uniform(-0.4, -0.1, 150),
                                 np.full(150, float(k))])
            a = np.column_stack([np.ones(150), np.zeros(150), rng.uniform(0, 1, 150)])
            req = PredictPush.Request(states=to_field(s), actions=to_field(a))
            t0 = time.perf_counter()
            r = None
            for attempt in range(2):
                future = cli.call_async(req)
                ex.spin_until_future_complete(future, timeout_sec=5.0)
                r = future.result()
                if r is not None:
                    break
                cli.remove_pending_request(future)
                retries.append(k)
            if r is None or not r.success or len(r.mean) != 450:
                errors.append(f"request {k}: {None if r is None else r.message}")
                continue
            lat.append(time.perf_counter() - t0)
    finally:
        out[index] = (lat, errors, retries)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_eight_concurrent_clients_get_every_answer(launch, tmp_path):
    from push_models.emdn import EMDNConfig, EnsembleMDN
    from push_models.io import save_model
    path = tmp_path / "emdn.pt"
    save_model(EnsembleMDN(EMDNConfig()), path)
    server = launch.start("model_server", params={"model_path": str(path)})
    out = {}
    threads = [threading.Thread(target=client_worker, args=(i, REQUESTS, out))
               for i in range(CLIENTS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600.0)
    assert len(out) == CLIENTS
    errors = [e for _, errs, _ in out.values() for e in errs]
    assert not errors, errors[:5]
    lat = np.concatenate([np.array(v) for v, _, _ in out.values()]) * 1e3
    retried = sum(len(r) for _, _, r in out.values())
    assert len(lat) == CLIENTS * REQUESTS
    assert retried == 0, f"{retried} replies lost"
    print(f"\n{CLIENTS} clients x {REQUESTS} requests (N = 150): p50 "
          f"{np.percentile(lat, 50):.1f} ms, p99 {np.percentile(lat, 99):.1f} ms, "
          f"{retried} answered only after a retry")
    assert server.alive()
    assert server.stop() == 0


RECORDER_SECONDS = 60.0 if os.environ.get("PUSH_TEST_SLOW") == "1" else 5.0
# The graph's normal rates (sim_node: pose_rate 50 Hz, joint states with it; about one push a
# second), ten times over.
TEN_X = {"/box/pose": 500.0, "/joint_states": 500.0, "/push_result": 10.0}


def test_recorder_at_ten_times_the_normal_rate_writes_every_message(launch, graph, tmp_path):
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
        if now - t0 >= RECORDER_SECONDS:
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
