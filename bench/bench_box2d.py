"""Benchmark of the Box2D forward model (push_models.box2d_model): latency and step accuracy.

    python bench/bench_box2d.py                      # default config (~10 s)
    python bench/bench_box2d.py --friction-points 2 --vs-physics --json out.json

Latency: median over repeats of one in-process ``predict`` call (torch float32 in, one thread)
at N = 1, 150, 1000 random pushes, and whether N = 150 meets the 50 ms target (MPPI's batch).
Accuracy: the default stepping (Box2DConfig's time_step and iterations) against a fine one
(1/240 s, 50 velocity and 50 position iterations) on --n-accuracy random pushes: mean and
largest difference in position (mm) and angle (deg). --vs-physics also compares with the
pybullet physics model at the world's nominal friction (an oracle of the simulated world's
nominal table; it takes a few seconds).
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

import numpy as np
import torch

from push_common.geometry import paper_actions
from push_models.box2d_model import Box2DConfig, Box2DModel

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import median_call_seconds, write_json

LOG = logging.getLogger("bench_box2d")
TARGET_S = 0.050



def print_difference(label: str, r: dict, digits: int, note: str = "") -> None:
    """One line: mean, 95th percentile and max of the position (mm) and angle (deg) errors."""
    pos = " ".join(f"{k} {r['pos_' + k + '_mm']:.{digits}f}" for k in ("mean", "p95", "max"))
    ang = " ".join(f"{k} {r['ang_' + k + '_deg']:.{digits}f}" for k in ("mean", "p95", "max"))
    print(f"  {label}: position {pos} mm, angle {ang} deg{note}")


#: The paper's push length (m).
PAPER_PUSH_LENGTH = 0.05


def random_actions(n: int, rng: np.random.Generator, config: Box2DConfig) -> np.ndarray:
    """[n, 3] actions (s, alpha, L) of the paper's pushes: direction uniform on the circle,
    contact uniform in [0, 1] on the face it implies, 5 cm long."""
    phi = rng.uniform(-np.pi, np.pi, n)
    rows = np.column_stack([np.cos(phi), np.sin(phi), rng.uniform(0.0, 1.0, n)])
    half = (config.box_size[0] / 2, config.box_size[1] / 2)
    return paper_actions(rows, PAPER_PUSH_LENGTH, half)


def difference(a: np.ndarray, b: np.ndarray) -> dict:
    """Position (mm) and angle (deg) differences of two [n, 3] box-frame delta arrays."""
    pos = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1]) * 1e3
    ang = np.degrees(np.abs(a[:, 2] - b[:, 2]))
    return {"pos_mean_mm": float(pos.mean()), "pos_p95_mm": float(np.percentile(pos, 95)),
            "pos_max_mm": float(pos.max()), "ang_mean_deg": float(ang.mean()),
            "ang_p95_deg": float(np.percentile(ang, 95)), "ang_max_deg": float(ang.max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 150, 1000])
    ap.add_argument("--friction-points", type=int, default=None,
                    help="Box2DConfig.friction_points (default: the config's)")
    ap.add_argument("--n-accuracy", type=int, default=300)
    ap.add_argument("--vs-physics", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    overrides = {} if args.friction_points is None else {"friction_points": args.friction_points}
    config = Box2DConfig.from_world_config(**overrides)
    model = Box2DModel(config)
    results = {"config": config.to_dict(), "latency_ms": {}}
    print(f"Box2D model: time_step 1/{round(1 / config.time_step)} s, iterations "
          f"{config.velocity_iterations}/{config.position_iterations}, friction points "
          f"{config.friction_points}^2, pusher {config.pusher_speed} m/s, settle "
          f"{config.settle_time} s")
    for n in args.sizes:
        a = random_actions(n, rng, config)
        s = np.column_stack([rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
        st = torch.tensor(s, dtype=torch.float32)
        at = torch.tensor(a, dtype=torch.float32)
        med, reps, _ = median_call_seconds(lambda st=st, at=at: model.predict(st, at),
                                           max_repeats=500)
        results["latency_ms"][str(n)] = med * 1e3
        print(f"  N={n:>5}: {med * 1e3:8.2f} ms per call (median of {reps}), "
              f"{med / n * 1e6:7.1f} us per row")
    if 150 in args.sizes:
        ok = results["latency_ms"]["150"] <= TARGET_S * 1e3
        results["target_150_ok"] = ok
        print(f"  target N=150 <= {TARGET_S * 1e3:.0f} ms: {'met' if ok else 'MISSED'}")
    a = random_actions(args.n_accuracy, rng, config)
    coarse = model.simulate_delta(a)
    fine_cfg = dataclasses.replace(config, time_step=1.0 / 240.0, velocity_iterations=50,
                                   position_iterations=50)
    fine = Box2DModel(fine_cfg).simulate_delta(a)
    results["vs_fine"] = difference(coarse, fine)
    print_difference(f"vs fine (1/240 s, 50/50 iterations), {args.n_accuracy} pushes",
                     results["vs_fine"], 3, " (the max is a push near a corner: chaotic)")
    if args.vs_physics:
        from push_models.physics import PhysicsConfig, PhysicsModel
        phys = PhysicsModel(PhysicsConfig.from_world_config(pusher_speed=config.pusher_speed))
        try:
            ref = phys.simulate_delta(a)
        finally:
            phys.close()
        results["vs_physics"] = difference(coarse, ref)
        print_difference("vs pybullet physics (nominal world friction)", results["vs_physics"],
                         2)
    write_json(args.json, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
