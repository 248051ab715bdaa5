"""Load on the model server: concurrent clients, every request answered.

The default run sends 8 clients x 50 requests of N = 150; PUSH_TEST_SLOW=1 sends the full
8 x 1000 and prints p50/p99. A request whose answer does not come within 5 s is sent again once
(as ServiceForwardModel's callers do after its timeout) and counted: with Fast DDS a reply can be
lost while a new client's response reader is still being matched. Every request must be answered
within that one retry, and the first-try losses stay a small fraction.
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

REQUESTS = 1000 if os.environ.get("PUSH_TEST_SLOW") == "1" else 50
CLIENTS = 8


def client_worker(index, n_requests, out):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node(f"load_client_{index}", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    cli = node.create_client(PredictPush, "/forward_model/predict")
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
    assert retried <= 0.05 * CLIENTS * REQUESTS
    print(f"\n{CLIENTS} clients x {REQUESTS} requests (N = 150): p50 "
          f"{np.percentile(lat, 50):.1f} ms, p99 {np.percentile(lat, 99):.1f} ms, "
          f"{retried} answered only after a retry")
    assert server.alive()
    assert server.stop() == 0
