"""Forward models on real pushes: the MIT Push trials of ../shared/data/mit_push (rect1 on
plywood), imported into this project's bags (push_dataset import-mit) and read back like any
other bag, then every model trained through the one training path (push_models.training).

Protocols (every number from held-out trials):

* ``train -> val``: trained on the 20 train trials, evaluated on the 12 val trials;
* ``4-fold``: the 32 trials in 4 seeded folds of 8, each model trained on 24 and evaluated on
  the other 8, the errors pooled (every trial predicted once by a model that did not see it).

Per model: the position error (RMS of the box centre's error, mm), the yaw error (RMS, deg) and
the 2-sigma coverage over all outputs (x, y, theta; world frame), next to two baselines that
need no model: "no motion" and "the box follows the tip" (it moves the push's length along its
direction and does not turn). The targets (issue: real pushes): hybrid <= 5 mm and <= 5 deg, no
larger than fitted Box2D's and than the analytic model's alone, coverage >= 80 %.

Run: ``python bench/bench_real_pushes.py [--json out.json] [--epochs 3000]``. The data stay in
../shared (never copied into the repository); without them the script says so and exits 0.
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
from bench.common import write_json
from push_common import provenance

LOG = logging.getLogger("bench_real_pushes")
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "mit_push"
MODELS = ("analytic", "hybrid", "box2d", "emdn", "gp")
POSITION_TARGET_MM, YAW_TARGET_DEG, COVERAGE_TARGET = 5.0, 5.0, 0.80
SAME = 1e-4        # relative: errors this close are the same (float32 rounding, 0.01 %)


def import_split(folder: Path, out: Path):
    """The trials of ``folder`` through push_dataset import-mit into a bag, read back."""
    from push_models.dataset import read_transitions
    from push_models.mit_push import import_main
    rc = import_main([str(folder), "--out", str(out)])
    if rc != 0:
        raise RuntimeError(f"push_dataset import-mit {folder} exited {rc}")
    t, _ = read_transitions([out])
    return t


def baselines(test) -> dict:
    """Errors of 'no motion' and 'the box follows the tip' on ``test``."""
    from push_common.geometry import apply_delta_box, push_contact
    c = push_contact(test.actions, test.half_extents)
    follow = np.column_stack([c["length"][:, None] * c["direction"], np.zeros(len(test))])
    out = {}
    for name, pred in (("no motion", test.states),
                       ("box follows the tip", apply_delta_box(test.states, follow))):
        err = pred - test.next_states
        err[:, 2] = np.angle(np.exp(1j * err[:, 2]))
        out[name] = {"position_rmse": float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, 1)))),
                     "yaw_rmse": float(np.sqrt(np.mean(err[:, 2] ** 2)))}
    return out


def score(model, test) -> dict:
    """Position and yaw RMS and 2-sigma coverage (push_models.training.evaluate)."""
    from push_models.train_cli import error_summary
    from push_models.training import evaluate
    m = evaluate(model, test.states, test.actions, test.next_states)
    return dict(error_summary(m), within_2sigma_all=m["world"]["within_2sigma_all"],
                within_1sigma_all=m["world"]["within_1sigma_all"], n=m["n"],
                mean_uncertainty=m["mean_uncertainty"])


def pooled(parts: list) -> dict:
    """Pool fold scores by their row counts (RMS of RMS weighted by n; coverage likewise)."""
    n = np.array([p["n"] for p in parts], float)
    out = {"n": int(n.sum())}
    for k in ("position_rmse", "yaw_rmse"):
        out[k] = float(np.sqrt(np.sum(n * np.array([p[k] for p in parts]) ** 2) / n.sum()))
    for k in ("within_2sigma_all", "within_1sigma_all", "mean_uncertainty"):
        out[k] = float(np.sum(n * np.array([p[k] for p in parts])) / n.sum())
    return out


def run(args) -> dict:
    from push_models.dataset import Transitions
    from push_models.training import TrainingConfig, train_model
    cfg = TrainingConfig(epochs=args.epochs, seed=args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        train = import_split(SHARED / "train", Path(tmp) / "train")
        val = import_split(SHARED / "val", Path(tmp) / "val")
    provenance.current().add_data([SHARED / "train", SHARED / "val"])
    provenance.current().add_seeds(seed=args.seed)
    everything = Transitions.concat([train, val])
    results = {"box_size": list(train.box_size), "pusher_radius": train.pusher_radius,
               "trials": {"train": len(train), "val": len(val)}, "epochs": args.epochs,
               "protocols": {}}
    folds = everything.split_index((0.25,) * 4, seed=args.seed)
    protocols = {"train -> val": [(train, val)],
                 "4-fold": [(everything.select(folds != k), everything.select(folds == k))
                            for k in range(4)]}
    for name, splits in protocols.items():
        rows = {"baselines": {}}
        base = [baselines(te) for _, te in splits]
        for b in base[0]:
            rows["baselines"][b] = pooled([dict(bb[b], n=len(te), within_2sigma_all=0.0,
                                                within_1sigma_all=0.0, mean_uncertainty=0.0)
                                           for bb, (_, te) in zip(base, splits)])
        for kind in args.models:
            t0 = time.monotonic()
            parts, weights = [], []
            for tr, te in splits:
                model, history = train_model(kind, tr, cfg)
                parts.append(score(model, te))
                if "residual_weight" in history:
                    weights.append(history["residual_weight"])
                if kind == "analytic":
                    weights.append([model.pusher_friction, model.limit_surface])
            rows[kind] = dict(pooled(parts), seconds=round(time.monotonic() - t0, 1))
            if weights:
                rows[kind]["fitted" if kind == "analytic" else "residual_weight"] = weights
            r = rows[kind]
            LOG.info("%-12s %-8s position %6.2f mm  yaw %6.2f deg  within 2 sigma %5.1f %%  "
                     "(%d trials, %.0f s)", name, kind, 1e3 * r["position_rmse"],
                     math.degrees(r["yaw_rmse"]), 100 * r["within_2sigma_all"], r["n"],
                     r["seconds"])
        for b, r in rows["baselines"].items():
            LOG.info("%-12s %-20s position %6.2f mm  yaw %6.2f deg", name, b,
                     1e3 * r["position_rmse"], math.degrees(r["yaw_rmse"]))
        results["protocols"][name] = rows
    results["verdicts"] = verdicts(results)
    for v in results["verdicts"]:
        LOG.info("target %-70s %s", v["target"], "met" if v["ok"] else "MISSED")
    return results


def verdicts(results: dict) -> list[dict]:
    """The targets on every protocol that has the models they compare."""
    out = []
    for name, rows in results["protocols"].items():
        h = rows.get("hybrid")
        if h is None:
            continue
        pos, yaw = 1e3 * h["position_rmse"], math.degrees(h["yaw_rmse"])
        out.append({"target": f"{name}: hybrid position <= {POSITION_TARGET_MM:g} mm",
                    "value": pos, "ok": pos <= POSITION_TARGET_MM})
        out.append({"target": f"{name}: hybrid yaw <= {YAW_TARGET_DEG:g} deg", "value": yaw,
                    "ok": yaw <= YAW_TARGET_DEG})
        out.append({"target": f"{name}: hybrid 2-sigma coverage >= 80 %",
                    "value": 100 * h["within_2sigma_all"],
                    "ok": h["within_2sigma_all"] >= COVERAGE_TARGET})
        for other in ("box2d", "analytic"):
            o = rows.get(other)
            if o is None:
                continue
            # "no larger": within float32 rounding (a residual of weight 0 leaves the
            # analytic mean, computed again in float32)
            ok = h["position_rmse"] <= o["position_rmse"] * (1 + SAME) and \
                h["yaw_rmse"] <= o["yaw_rmse"] * (1 + SAME)
            out.append({"target": f"{name}: hybrid position and yaw <= {other}'s",
                        "value": f"{pos:.2f} mm / {yaw:.2f} deg vs "
                                 f"{1e3 * o['position_rmse']:.2f} / "
                                 f"{math.degrees(o['yaw_rmse']):.2f}", "ok": ok})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", type=Path, help="write the numbers here")
    p.add_argument("--epochs", type=int, default=3000, help="E-MDN epochs (the paper's 3000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("push_models").setLevel(logging.WARNING)
    if not (SHARED / "train").is_dir():
        LOG.info("no MIT Push trials at %s: not measured", SHARED)
        write_json(args.json, {"measured": False, "note": f"no data at {SHARED.name}"})
        return 0
    from push_models.base import set_torch_threads
    set_torch_threads()
    results = run(args)
    results["measured"] = True
    write_json(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
