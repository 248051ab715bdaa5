"""Bench: PredictPush over DDS, and one MPPI control step through the service.

Run: ``. scripts/env.sh && python bench/bench_service.py [--model FILE] [--requests 500]``

Starts a model_server (an untrained E-MDN with the paper's size, M = 10, 3 x 20, written to a
temporary file, unless ``--model`` names one) in its own process group on this machine's DDS
(loopback), then prints:

* the PredictPush round trip for N = 150 rows (p50 / p99 over ``--requests`` calls), and for
  N = 1 and N = 1500;
* one MPPI control step at the paper's setting (N = 150, T = 2, L = 20: 42 service calls)
  through the service, against the same step with the model in-process.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import write_json
from push_models.base import set_torch_threads
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.io import load_model, save_model
from push_planner.config import MPPIConfig
from push_planner.mppi import MPPI
from push_planner.runs.launching import Launcher, exit_on_sigterm


def main(argv=None) -> int:
    exit_on_sigterm()  # a terminated run still stops the nodes it started
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", help="model file to serve (default: untrained paper-size E-MDN)")
    p.add_argument("--requests", type=int, default=500)
    p.add_argument("--steps", type=int, default=10, help="MPPI steps to time")
    p.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = p.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
    set_torch_threads()
    tmp = tempfile.TemporaryDirectory()
    path = args.model
    if path is None:
        path = str(Path(tmp.name) / "emdn.pt")
        save_model(EnsembleMDN(EMDNConfig()), path)
    launcher = Launcher(Path(tmp.name) / "logs")
    from push_common.runtime import BackgroundNode
    from push_planner.service_model import ServiceForwardModel
    client = None
    try:
        launcher.start("model_server", params={"model_path": path, "stats_period": 0.0})
        client = BackgroundNode("bench_service")
        model = ServiceForwardModel(client.node, timeout=30.0)
        if not model.available(wait=60.0):
            print("model_server did not come up", file=sys.stderr)
            return 1
        rng = np.random.default_rng(0)
        numbers = {"round_trip_ms": {}, "mppi_step_ms": {}}
        print(f"PredictPush round trip over DDS (loopback), model {path}")
        for n, reps in ((1, args.requests), (150, args.requests),
                        (1500, max(50, args.requests // 10))):
            s = np.column_stack([rng.uniform(0.55, 0.7, n), rng.uniform(-0.4, -0.1, n),
                                 rng.uniform(-3, 3, n)])
            a = np.column_stack([np.ones(n), np.zeros(n), rng.uniform(0, 1, n)])
            for _ in range(10):
                model.predict_numpy(s, a)
            lat = []
            for _ in range(reps):
                t0 = time.perf_counter()
                model.predict_numpy(s, a)
                lat.append(time.perf_counter() - t0)
            lat = np.array(lat) * 1e3
            print(f"  N = {n:>5}: p50 {np.percentile(lat, 50):7.2f} ms   p99 "
                  f"{np.percentile(lat, 99):7.2f} ms   ({reps} requests)")
            numbers["round_trip_ms"][str(n)] = {"p50": float(np.percentile(lat, 50)),
                                                "p99": float(np.percentile(lat, 99)),
                                                "requests": reps}
        local = load_model(path)
        state, goal = [0.6, -0.38, 0.0], [0.67, -0.12, 0.0]
        for name, m in (("in-process", local), ("through the service", model)):
            mppi = MPPI(m, MPPIConfig())
            mppi.step(state, goal)
            times = []
            for _ in range(args.steps):
                t0 = time.perf_counter()
                mppi.step(state, goal)
                times.append(time.perf_counter() - t0)
            print(f"MPPI step (N=150, T=2, L=20), {name:<20}: median "
                  f"{np.median(times) * 1e3:8.1f} ms")
            numbers["mppi_step_ms"][name] = float(np.median(times) * 1e3)
        if args.json:
            write_json(args.json, numbers)
        return 0
    finally:
        if client is not None:
            client.close()
        launcher.stop_all()
        tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
