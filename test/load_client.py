"""One PredictPush load client in a process of its own (test_load.py starts 8 of them).

Run: python test/load_client.py INDEX REQUESTS  -> prints one JSON line: latencies (s), errors,
the indices of requests not answered within 5 s (sent again: "retries") and, of those, the ones
whose first reply never came ("lost"; the others were late, not lost).
"""
import json
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from push_common.qos import PREDICT_QOS
from push_interfaces.srv import PredictPush
from push_models.predict_request import to_field


def main(index: int, n_requests: int) -> dict:
    rclpy.init()
    node = Node(f"load_client_{index}")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    cli = node.create_client(PredictPush, "/forward_model/predict", qos_profile=PREDICT_QOS)
    rng = np.random.default_rng(index)
    lat, errors, retries, stale, lost = [], [], [], [], []
    try:
        if not cli.wait_for_service(timeout_sec=30.0):
            errors.append("service not available")
            return {"latencies": lat, "errors": errors, "retries": retries, "lost": lost}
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
            first = cli.call_async(req)
            ex.spin_until_future_complete(first, timeout_sec=5.0)
            r = first.result()
            if r is None:
                # Not answered in 5 s: send it again, but keep listening for the first reply too,
                # to tell a late reply (reliable repair) from one that never comes.
                retries.append(k)
                second = cli.call_async(req)
                stale.append((k, first))
                deadline = time.monotonic() + 10.0
                while not (first.done() or second.done()) and time.monotonic() < deadline:
                    ex.spin_once(timeout_sec=0.05)
                r = first.result() if first.done() else second.result()
                if not second.done():
                    cli.remove_pending_request(second)
            if r is None or not r.success or len(r.mean) != 450:
                errors.append(f"request {k}: {None if r is None else r.message}")
                continue
            lat.append(time.perf_counter() - t0)
        # Give each first request that needed a retry 5 s more: a reply that comes is late, one
        # that does not is lost.
        deadline = time.monotonic() + 5.0
        while any(not f.done() for _, f in stale) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        lost = [k for k, f in stale if not f.done()]
        for _, f in stale:
            if not f.done():
                cli.remove_pending_request(f)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return {"latencies": lat, "errors": errors, "retries": retries, "lost": lost}


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]), int(sys.argv[2]))), flush=True)
