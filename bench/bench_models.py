"""Benchmark of the forward models: training time and prediction latency (prints numbers).

    python bench/bench_models.py                 # everything at the paper's setting (~2-3 min)
    python bench/bench_models.py --epochs 300    # shorter E-MDN training (time is linear in it)
    python bench/bench_models.py --skip-physics --threads 1 --json out.json

E-MDN training: 326 synthetic transitions (push_models.synthetic), M=10, 3 x 20 tanh, K=1,
batch 5, adversarial on, Adam lr 1e-3, --epochs (default 3000 = the paper's Experiment 1).
GP: 326 points, default GPConfig (150 Adam iterations). Latency: median over repeats of one
in-process call at N = 150, 1500, 40000 rows, with torch intra-op threads = --threads.
Physics: pybullet seconds per call at N = 1 and N = 150 (one push per row).
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

import numpy as np
import torch

from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.synthetic import SyntheticPushWorld
from push_models.training import train_emdn, train_gp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import median_call_seconds, write_json

LOG = logging.getLogger("bench_models")



def _inputs(n, rng):
    w = SyntheticPushWorld()
    d = w.sample(n, rng)
    return (torch.tensor(d["states"], dtype=torch.float32),
            torch.tensor(d["actions"], dtype=torch.float32))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--epochs", type=int, default=3000, help="E-MDN epochs (paper: 3000)")
    ap.add_argument("--n-train", type=int, default=326, help="training transitions (paper: 326)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads for the latency runs")
    ap.add_argument("--sizes", type=int, nargs="+", default=[150, 1500, 40000])
    ap.add_argument("--skip-training", action="store_true")
    ap.add_argument("--skip-gp", action="store_true")
    ap.add_argument("--skip-physics", action="store_true")
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    results = {"torch": torch.__version__, "threads": args.threads, "cpus": os.cpu_count(),
               "loadavg_start": os.getloadavg()}
    rng = np.random.default_rng(0)
    world = SyntheticPushWorld()
    data = world.sample(args.n_train, rng)
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs, load average "
          f"{results['loadavg_start'][0]:.2f}")

    cfg = EMDNConfig(epochs=args.epochs)
    if not args.skip_training:
        model, hist = train_emdn(data["states"], data["actions"], data["next_states"], cfg)
        secs = hist["train_seconds"]
        per_step = secs / max(hist["steps"], 1)
        results["emdn_train"] = {"seconds": secs, "steps": hist["steps"],
                                 "us_per_step": per_step * 1e6,
                                 "epochs": args.epochs, "projected_3000_epochs_s":
                                 per_step * 3000 * int(np.ceil(args.n_train / cfg.batch_size)),
                                 "final_nll": hist["epoch_nll"][-1] if hist["epoch_nll"] else None}
        print(f"E-MDN train: {args.n_train} transitions, M=10, 3x20, batch 5, {args.epochs} "
              f"epochs, adversarial: {secs:.1f} s ({hist['steps']} steps, "
              f"{per_step * 1e6:.0f} us/step; "
              f"3000 epochs would take {results['emdn_train']['projected_3000_epochs_s']:.0f} s)")
    else:
        model = EnsembleMDN(cfg)

    gp = None
    if not args.skip_gp:
        gp, ghist = train_gp(data["states"], data["actions"], data["next_states"])
        results["gp_train"] = {"seconds": ghist["train_seconds"], "n": args.n_train}
        print(f"GP train: {args.n_train} points, exact, {len(ghist['loss'])} Adam iterations: "
              f"{ghist['train_seconds']:.1f} s")

    torch.set_num_threads(args.threads)
    results["latency_us"] = {}
    for n in args.sizes:
        s, a = _inputs(n, rng)
        rows = {
            "emdn.predict": lambda s=s, a=a: model.predict(s, a),
            "emdn.predict_mean_uncertainty":
                lambda s=s, a=a: model.predict_mean_uncertainty(s, a),
            "emdn.predict_delta": lambda s=s, a=a: model.predict_delta(s, a),
        }
        if gp is not None:
            rows["gp.predict"] = lambda s=s, a=a: gp.predict(s, a)
        for name, fn in rows.items():
            med, reps, best = median_call_seconds(fn, budget_s=1.0 if n <= 1500 else 3.0)
            results["latency_us"][f"{name}@{n}"] = med * 1e6
            results["latency_us"][f"{name}@{n}.min"] = best * 1e6
            print(f"latency {name:32s} N={n:6d}: {med * 1e6:10.1f} us  median of {reps}, "
                  f"min {best * 1e6:.1f} us")

    if not args.skip_physics:
        from push_models.physics import PhysicsModel
        phys = PhysicsModel()
        results["physics_s"] = {}
        for n in (1, 150):
            s, a = _inputs(n, rng)
            med, reps, _ = median_call_seconds(lambda s=s, a=a: phys.predict(s, a),
                                                min_repeats=3,
                                                budget_s=3.0)
            results["physics_s"][str(n)] = med
            print(f"physics predict N={n:4d}: {med * 1e3:9.1f} ms per call, "
                  f"{med / n * 1e3:7.2f} ms per row  (median of {reps})")
        phys.close()
    results["loadavg_end"] = os.getloadavg()
    print(f"load average at the end {results['loadavg_end'][0]:.2f} (other processes on this "
          f"machine inflate every number above)")
    write_json(args.json, results)
    return results


if __name__ == "__main__":
    main()
