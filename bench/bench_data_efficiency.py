"""Data efficiency: position error, yaw error and 2-sigma coverage against the number of training
pushes, for the E-MDN, the GP, Box2D (its frictions fitted), the analytic model and the hybrid,
every one trained through the one training path (push_models.training.train_model: calibrated on
a validation share, or by cross-validation while that share is small).

* **sim**: general pushes (any face and contact, up to 70 deg off the normal, 1-7 cm) in the
  planar world (push_sim.direct: the executor's planning and the world's physics, no graph),
  protocol ``even``; 25, 50, 100, 200, 400, 800 training pushes (the first n of one seeded
  draw, so a larger set contains the smaller ones) and 300 held-out pushes of another draw;
* **real**: the MIT Push trials (../shared/data/mit_push), 5, 10, 15, 20 of the train trials,
  evaluated on the 12 val trials (the data allow no more).

Target (issue: data efficiency in sim): the hybrid at 50 pushes at least as accurate (position
and yaw) as the E-MDN at 400.

Run: ``python bench/bench_data_efficiency.py [--json out.json] [--epochs 3000] [--sizes ...]``
(some hours at the paper's 3000 epochs on a 2-core machine, most of it the hybrid: every
adversarial step goes through the analytic model's Jacobian, and below 20 validation rows each
model trains five more times for the cross-validated calibration; the hybrid on 25 pushes took
554 s beside three other jobs; ``--cache DIR`` keeps the collected sim pushes; ``--no-sim`` or
``--no-real`` leaves one curve out).
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.bench_real_pushes import SHARED, import_split, score
from bench.common import write_json
from push_common import provenance

LOG = logging.getLogger("bench_data_efficiency")
MODELS = ("hybrid", "analytic", "emdn", "gp", "box2d")
SIM_SIZES = (25, 50, 100, 200, 400, 800)
REAL_SIZES = (5, 10, 15, 20)
TEST_PUSHES = 300
VALIDATION_SHARE = 0.2


def sim_pushes(n: int, seed: int, cache: str = ""):
    """``n`` general pushes in the planar world as Transitions (cached in ``cache``)."""
    from push_common.world_config import world_config
    from push_models.dataset import Transitions
    path = Path(cache) / f"planar_even_general_{n}_seed{seed}.npz" if cache else None
    if path is not None and path.exists():
        return Transitions.load_npz(path)
    from push_sim.collection import CollectionPlan, protocol_config
    from push_sim.direct import collect
    from push_sim.world import PushWorld
    t0 = time.monotonic()
    cfg = world_config("planar")
    with PushWorld(cfg, seed=seed) as w:
        plan = CollectionPlan(protocol_config("even", w.config, pushes=n),
                              np.random.default_rng(seed))
        d = collect(w, plan)
    LOG.info("sim: %d pushes in %.0f s (failures %s)", len(d.states), time.monotonic() - t0,
             d.failures)
    k = len(d.states)
    t = Transitions(d.states, d.actions, d.next_states, np.full(k, f"sim{seed}"), np.arange(k),
                    np.arange(k, dtype=np.uint64), box_size=cfg.box_size[:2],
                    pusher_radius=cfg.pusher.radius)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        t.save_npz(path)
    return t


def curve(train_all, test, sizes, models, cfg) -> dict:
    """{kind: [{n, position_rmse, yaw_rmse, within_2sigma_all, ...}]} over the sizes."""
    from push_models.training import train_model
    out = {}
    for kind in models:
        rows = []
        for n in sizes:
            if n > len(train_all):
                continue
            data = train_all.select(np.arange(n))
            n_val = int(round(VALIDATION_SHARE * n))
            train, val = data.select(np.arange(n - n_val)), data.select(np.arange(n - n_val, n))
            t0 = time.monotonic()
            model, history = train_model(kind, train, cfg, validation=val if n_val else None)
            r = dict(score(model, test), pushes=n, seconds=round(time.monotonic() - t0, 1))
            cal = history.get("calibration") or {}
            r["calibration"] = cal.get("how", cal.get("skipped", "none"))
            if "residual_weight" in history:
                r["residual_weight"] = history["residual_weight"]
            rows.append(r)
            LOG.info("%-8s %4d pushes: position %6.2f mm  yaw %6.2f deg  within 2 sigma "
                     "%5.1f %%  (%.0f s)", kind, n, 1e3 * r["position_rmse"],
                     math.degrees(r["yaw_rmse"]), 100 * r["within_2sigma_all"], r["seconds"])
        out[kind] = rows
    return out


def at(rows: list, n: int):
    return next((r for r in rows if r["pushes"] == n), None)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", type=Path)
    p.add_argument("--epochs", type=int, default=3000, help="E-MDN epochs (the paper's 3000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sizes", type=int, nargs="+", default=list(SIM_SIZES))
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    p.add_argument("--cache", default="", help="folder for the collected sim pushes")
    p.add_argument("--no-real", action="store_true", help="leave the MIT Push curve out")
    p.add_argument("--no-sim", action="store_true",
                   help="leave the sim curve out (the MIT Push curve alone)")
    args = p.parse_args(argv)
    if args.no_sim and args.no_real:
        p.error("--no-sim with --no-real leaves nothing to measure")
    if args.no_sim and not (SHARED / "train").is_dir():
        p.error(f"--no-sim: the MIT Push trials are not here ({SHARED}), nothing to measure")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("push_models").setLevel(logging.WARNING)
    from push_models.base import set_torch_threads
    from push_models.training import TrainingConfig
    set_torch_threads()
    cfg = TrainingConfig(epochs=args.epochs, seed=args.seed)
    provenance.current().add_seeds(seed=args.seed, test_seed=args.seed + 1000)
    results = {"epochs": args.epochs, "validation_share": VALIDATION_SHARE}
    if not args.no_sim:
        train_all = sim_pushes(max(args.sizes), args.seed, args.cache)
        test = sim_pushes(TEST_PUSHES, args.seed + 1000, args.cache)
        results["sim"] = {"world": "planar", "protocol": "even", "test_pushes": len(test),
                          "curves": curve(train_all, test, args.sizes, args.models, cfg)}
    if not args.no_real and (SHARED / "train").is_dir():
        with tempfile.TemporaryDirectory() as tmp:
            train = import_split(SHARED / "train", Path(tmp) / "train")
            val = import_split(SHARED / "val", Path(tmp) / "val")
        provenance.current().add_data([SHARED / "train", SHARED / "val"])
        order = np.random.default_rng(args.seed).permutation(len(train))
        results["real"] = {"test_trials": len(val),
                           "curves": curve(train.select(order), val, REAL_SIZES, args.models,
                                           cfg)}
    c = results["sim"]["curves"] if "sim" in results else {}
    h50, e400 = at(c.get("hybrid", []), 50), at(c.get("emdn", []), 400)
    if h50 and e400:
        ok = h50["position_rmse"] <= e400["position_rmse"] and \
            h50["yaw_rmse"] <= e400["yaw_rmse"]
        results["verdicts"] = [{"target": "sim: hybrid at 50 pushes at least as accurate as "
                                          "the E-MDN at 400 (position and yaw)",
                                "value": f"{1e3 * h50['position_rmse']:.2f} mm / "
                                         f"{math.degrees(h50['yaw_rmse']):.2f} deg vs "
                                         f"{1e3 * e400['position_rmse']:.2f} / "
                                         f"{math.degrees(e400['yaw_rmse']):.2f}", "ok": ok}]
        LOG.info("target: hybrid@50 <= E-MDN@400: %s (%s)", "met" if ok else "MISSED",
                 results["verdicts"][0]["value"])
    write_json(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
