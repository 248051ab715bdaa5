"""One PredictPush load client in a process of its own (test_load.py starts 8 of them).

Run: python test/load_client.py INDEX REQUESTS  -> prints one JSON line: latencies (s), errors,
the indices of requests answered only after a retry.
"""
import json
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from push_interfaces.srv import PredictPush
from push_models.predict_request import to_field
from push_models.service_qos import PREDICT_QOS


def main(index: int, n_requests: int) -> dict:
    rclpy.init()
    node = Node(f"load_client_{index}")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    cli = node.create_client(PredictPush, "/forward_model/predict", qos_profile=PREDICT_QOS)
    rng = np.random.default_rng(index)
    lat, errors, retries = [], [], []
    try:
        if not cli.wait_for_service(timeout_sec=30.0):
            errors.append("service not available")
            return {"latencies": lat, "errors": errors, "retries": retries}
        # A reply to a request sent before the server's reply writer has matched this client
        # is lost (wait_for_service only sees the request side): warm up until one is answered.
        warm = PredictPush.Request(states=to_field(np.zeros((1, 3))),
                                   actions=to_field(np.array([[1.0, 0.0, 0.5]])))
        for _ in range(30):
            future = cli.call_async(warm)
            ex.spin_until_future_complete(future, timeout_sec=1.0)
            if future.result() is not None:
                break
            cli.remove_pending_request(future)
        for k in range(n_requests):
            s = np.column_stack([rng.uniform(0.55, 0.7, 150), rng.uniform(-0.4, -0.1, 150),
                                 np.full(150, float(k))])
            a = np.column_stack([np.ones(150), np.zeros(150), rng.uniform(0, 1, 150)])
            req = PredictPush.Request(states=to_field(s), actions=to_field(a))
            t0 = time.perf_counter()
            r = None
            for _attempt in range(2):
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
        node.destroy_node()
        rclpy.try_shutdown()
    return {"latencies": lat, "errors": errors, "retries": retries}


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]), int(sys.argv[2]))), flush=True)
