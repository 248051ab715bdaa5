"""Epistemic sigma away from the data, and the calibration of sigma-hat, for the E-MDN and the GP
trained on pushes in the simulated worlds (push_sim.direct: no ROS graph).

Part ``epistemic`` (default), planar world:
1. random pushes through the box centre, protocol ``even`` (as bench/bench_world_models.py),
   none starting in a lesioned rectangle of the table; seeded train / validation / test split
   (push_models.train_cli.SPLIT);
2. E-MDN variants (M = 10, 3 x 20, K = 1, batch 5, adversarial; ``--variants``: ``none`` is the
   tanh ensemble as before, ``prior`` adds randomized prior functions, ``relu`` non-saturating
   members) and the GP on the training part;
3. sigma_epistemic as push_models.heatmap maps it (scalar_uncertainty of
   Prediction.sigma_epistemic, the mean over ``--actions`` common (action, yaw) samples) at
   (a) up to 200 training start positions: the in-data median; (b) along ``--directions`` lines
   from the data's centroid, at 0, 0.1, 0.3, 1 and 50 m outside the convex hull of the training
   start positions; (c) on a 3 x 3 grid inside the lesioned rectangle. Printed relative to the
   in-data median (mean and smallest over the lines), with the held-out (validation + test
   parts: nothing is calibrated here) RMSE, NLL and coverage of push_models.training.evaluate
   and the in-data median of the total sigma-hat.

Part ``calibration``, each of ``--worlds``: the same data protocol without the lesion, E-MDN
variants (default ``prior``: EMDNConfig's defaults but ``--epochs``) and the GP trained on the
training part and calibrated on the validation part (push_models.calibration, methods
``coverage`` and ``mle``); the test part's world-frame coverage within 1 and 2 sigma, raw and
calibrated (ideal 68.3 % / 95.4 %), and NLL.

Run (small defaults, a few minutes on 2 cores; the paper's sizes with the flags):
    python -m bench.bench_epistemic [--pushes 400] [--epochs 300] [--variants none prior]
    python -m bench.bench_epistemic --epochs 3000 --variants none prior prior=2 relu --seed 0 1
    python -m bench.bench_epistemic --part calibration --worlds planar baxter --pushes 800 \\
        --epochs 3000 --variants none prior
``--cache DIR`` keeps the collected pushes as .npz files and reuses them.
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import torch

from bench.common import write_json
from push_common import provenance
from push_common.geometry import centre_angle
from push_common.world_config import world_config
from push_models.base import scalar_uncertainty, set_torch_threads
from push_models.calibration import calibrate
from push_models.emdn import EMDNConfig
from push_models.train_cli import SPLIT
from push_models.training import evaluate, train_emdn, train_gp
from push_sim.collection import CollectionPlan, protocol_config
from push_sim.direct import collect
from push_sim.world import PushWorld

DISTANCES = (0.0, 0.1, 0.3, 1.0, 50.0)   # m outside the convex hull (50 m: saturation)
LESION_PLANAR = (0.18, 0.42, -0.32, -0.06)   # x0, x1, y0, y1 (m): clear of the zone and patch


# --------------------------------------------------------------------------------- data
def collect_pushes(world: str, pushes: int, seed: int, cache: str = "") -> dict:
    """{states, actions, next_states} [N, 3] of ``pushes`` through-centre pushes (protocol even)
    in ``world``; read from / written to ``cache`` (a folder) when given."""
    path = Path(cache) / f"{world}_even_centre_{pushes}_seed{seed}.npz" if cache else None
    if path is not None and path.exists():
        d = np.load(path)
        return {k: d[k] for k in ("states", "actions", "next_states")}
    t0 = time.time()
    with PushWorld(world_config(world), seed=seed) as w:
        plan = CollectionPlan(protocol_config("even", w.config, pushes=pushes,
                                              through_centre=True), np.random.default_rng(seed))
        data = collect(w, plan)
    print(f"{world}: {len(data.states)} pushes in {time.time() - t0:.0f} s, failures "
          f"{data.failures}", flush=True)
    out = {"states": data.states, "actions": data.actions, "next_states": data.next_states}
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **out)
    return out


def split(data: dict, seed: int, lesion=None) -> tuple[dict, dict, dict]:
    """Seeded (train, validation, test) by SPLIT; rows starting in ``lesion`` (x0, x1, y0, y1)
    are dropped first."""
    keep = np.ones(len(data["states"]), bool)
    if lesion is not None:
        x, y = data["states"][:, 0], data["states"][:, 1]
        keep = ~((x >= lesion[0]) & (x <= lesion[1]) & (y >= lesion[2]) & (y <= lesion[3]))
    idx = np.flatnonzero(keep)
    idx = idx[np.random.default_rng(seed).permutation(len(idx))]
    cuts = (np.cumsum(SPLIT)[:-1] * len(idx)).astype(int)
    return tuple({k: v[part] for k, v in data.items()} for part in np.split(idx, cuts))


def args3(d: dict):
    return d["states"], d["actions"], d["next_states"]


# --------------------------------------------------------------------------------- probes
def action_samples(n: int, seed: int, half_extents) -> tuple[np.ndarray, np.ndarray]:
    """n common (yaw [n], through-centre action [n, 3]) samples."""
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-np.pi, np.pi, n)
    s = rng.uniform(0.0, 4.0, n)
    return yaw, np.column_stack([s, centre_angle(s, half_extents), np.full(n, 0.05)])


def epistemic_at(model, xy: np.ndarray, yaw, actions, component="epistemic") -> np.ndarray:
    """[P] mean over the (yaw, action) samples of the scalar epistemic (or total) sigma at
    positions xy [P, 2] (metres), as push_models.heatmap computes it."""
    P, A = len(xy), len(yaw)
    states = np.column_stack([np.repeat(xy, A, 0), np.tile(yaw, P)])
    acts = np.tile(actions, (P, 1))
    with torch.no_grad():
        p = model.predict(torch.as_tensor(states, dtype=torch.float32),
                          torch.as_tensor(acts, dtype=torch.float32))
        sig = p.sigma_epistemic if component == "epistemic" else p.sigma
        u = scalar_uncertainty(torch.as_tensor(sig).double(), model.angle_length_scale)
    return u.view(P, A).mean(1).numpy()


def hull_lines(xy: np.ndarray, n_dirs: int, distances=DISTANCES) -> np.ndarray:
    """[n_dirs, len(distances), 2] points on rays from the centroid of xy [n, 2], the given
    distances (m) beyond where each ray leaves the convex hull of xy."""
    from scipy.spatial import ConvexHull
    hull = ConvexHull(xy)
    normals, offsets = hull.equations[:, :2], hull.equations[:, 2]   # n.x + b <= 0 inside
    c = xy.mean(0)
    out = np.empty((n_dirs, len(distances), 2))
    for i, a in enumerate(np.arange(n_dirs) * 2 * np.pi / n_dirs):
        u = np.array([math.cos(a), math.sin(a)])
        nu = normals @ u
        t_exit = np.min(-(normals[nu > 0] @ c + offsets[nu > 0]) / nu[nu > 0])
        out[i] = c + np.outer(t_exit + np.asarray(distances), u)
    return out


def probe(model, train: dict, lesion, n_dirs: int, n_actions: int, seed: int,
          half_extents) -> dict:
    yaw, acts = action_samples(n_actions, seed, half_extents)
    rng = np.random.default_rng(seed)
    xy_train = train["states"][:, :2]
    sample = xy_train[rng.permutation(len(xy_train))[:200]]
    ref = float(np.median(epistemic_at(model, sample, yaw, acts)))
    ref_total = float(np.median(epistemic_at(model, sample, yaw, acts, "total")))
    lines = hull_lines(xy_train, n_dirs)
    on_lines = epistemic_at(model, lines.reshape(-1, 2), yaw, acts).reshape(lines.shape[:2])
    total_lines = epistemic_at(model, lines.reshape(-1, 2), yaw, acts,
                               "total").reshape(lines.shape[:2])
    out = {"in_data_median_mm": 1e3 * ref, "in_data_median_total_mm": 1e3 * ref_total,
           "lines": {f"{d:g}": {"mean_ratio": float(on_lines[:, j].mean() / ref),
                                "min_ratio": float(on_lines[:, j].min() / ref),
                                "mean_mm": 1e3 * float(on_lines[:, j].mean()),
                                "total_mean_mm": 1e3 * float(total_lines[:, j].mean())}
                     for j, d in enumerate(DISTANCES)}}
    if lesion is not None:
        m = 0.03
        gx, gy = np.meshgrid(np.linspace(lesion[0] + m, lesion[1] - m, 3),
                             np.linspace(lesion[2] + m, lesion[3] - m, 3))
        inside = epistemic_at(model, np.column_stack([gx.ravel(), gy.ravel()]), yaw, acts)
        out["lesion"] = {"median_ratio": float(np.median(inside) / ref),
                         "median_mm": 1e3 * float(np.median(inside))}
    return out


def heldout(model, test: dict) -> dict:
    m = evaluate(model, *args3(test))
    w = m["world"]
    return {"rmse_mm": [1e3 * w["rmse"][0], 1e3 * w["rmse"][1]],
            "rmse_deg": math.degrees(w["rmse"][2]), "nll": float(np.mean(w["nll"])),
            "nll_delta": float(np.mean(m["delta"]["nll"])),
            "within_1sigma": w["within_1sigma_all"], "within_2sigma": w["within_2sigma_all"]}


def variant_config(spec: str, epochs: int, seed: int) -> EMDNConfig:
    """EMDNConfig for a --variants entry: none, relu, prior or prior=BETA (tanh members)."""
    base = dict(n_members=10, hidden=(20, 20, 20), n_mixtures=1, batch_size=5, epochs=epochs,
                seed=seed, prior_scale=0.0)
    name, _, value = spec.partition("=")
    if name == "none":
        return EMDNConfig(**base)
    if name == "relu":
        return EMDNConfig(**dict(base, activation="relu"))
    if name == "prior":
        beta = float(value) if value else EMDNConfig().prior_scale or 1.0
        return EMDNConfig(**dict(base, prior_scale=beta))
    raise ValueError(f"unknown variant {spec!r}: none, relu, prior or prior=BETA")


def print_probe(name: str, r: dict, seconds: float) -> None:
    h = r["heldout"]
    lines = "  ".join(f"{d} m: {v['mean_ratio']:5.2f}x (min {v['min_ratio']:4.2f})"
                      for d, v in r["probe"]["lines"].items())
    les = r["probe"].get("lesion")
    print(f"{name:<12} in-data epistemic {r['probe']['in_data_median_mm']:6.2f} mm "
          f"(total {r['probe']['in_data_median_total_mm']:5.2f} mm) | outside the hull {lines}"
          + (f" | lesion {les['median_ratio']:4.2f}x" if les else ""), flush=True)
    print(f"{'':<12} held-out RMSE x/y {h['rmse_mm'][0]:5.2f}/{h['rmse_mm'][1]:5.2f} mm, "
          f"theta {h['rmse_deg']:5.2f} deg, NLL {h['nll']:6.3f} (delta {h['nll_delta']:6.3f}), "
          f"within 1/2 sigma {100 * h['within_1sigma']:4.1f}/{100 * h['within_2sigma']:4.1f} %"
          f"; trained in {seconds:.0f} s", flush=True)


def part_epistemic(args) -> dict:
    world = "planar"
    lesion = tuple(args.lesion)
    data = collect_pushes(world, args.pushes[0], args.seed, args.cache)
    train, val, test = split(data, args.seed, lesion)
    test = {k: np.concatenate([val[k], test[k]]) for k in test}
    half = world_config(world).half_extents
    print(f"{world}: {len(train['states'])} training / {len(test['states'])} held-out pushes, "
          f"lesion x {lesion[:2]} "
          f"y {lesion[2:]} m; E-MDN M=10 3x20 K=1 batch 5, {args.epochs} epochs", flush=True)
    results = {}
    for spec in args.variants:
        t0 = time.time()
        model, _ = train_emdn(*args3(train), variant_config(spec, args.epochs, args.seed))
        r = {"probe": probe(model, train, lesion, args.directions, args.actions, args.seed, half),
             "heldout": heldout(model, test), "train_s": time.time() - t0,
             "pushes": {"train": len(train["states"]), "heldout": len(test["states"])}}
        results[f"emdn:{spec}"] = r
        print_probe(f"emdn {spec}", r, r["train_s"])
    if not args.no_gp:
        t0 = time.time()
        model, _ = train_gp(*args3(train))
        r = {"probe": probe(model, train, lesion, args.directions, args.actions, args.seed, half),
             "heldout": heldout(model, test), "train_s": time.time() - t0,
             "pushes": {"train": len(train["states"]), "heldout": len(test["states"])}}
        results["gp"] = r
        print_probe("gp", r, r["train_s"])
    return results


def part_calibration(args) -> dict:
    results = {}
    pushes = dict(zip(args.worlds, args.pushes + args.pushes[-1:] * len(args.worlds)))
    for world in args.worlds:
        data = collect_pushes(world, pushes[world], args.seed, args.cache)
        train, val, test = split(data, args.seed)
        print(f"{world}: {len(train['states'])} train / {len(val['states'])} validation / "
              f"{len(test['states'])} test pushes", flush=True)
        for kind in [f"emdn {spec}" for spec in args.variants] + ["gp"]:
            t0 = time.time()
            if kind == "gp":
                model, _ = train_gp(*args3(train))
            else:
                cfg = variant_config(kind.split()[1], args.epochs, args.seed)
                model, _ = train_emdn(*args3(train), cfg)
            raw = heldout(model, test)
            row = {"raw": raw, "train_s": time.time() - t0,
                   "pushes": {k: len(d["states"]) for k, d in
                              (("train", train), ("validation", val), ("test", test))}}
            text = [f"raw {100 * raw['within_1sigma']:4.1f}/{100 * raw['within_2sigma']:4.1f} %"
                    f" (NLL {raw['nll']:.3f})"]
            for method in ("coverage", "mle"):
                rec = calibrate(model, *args3(val), method=method)
                cal = heldout(model, test)
                row[method] = {"sigma_scale": rec["sigma_scale"], "test": cal}
                text.append(f"{method} {100 * cal['within_1sigma']:4.1f}/"
                            f"{100 * cal['within_2sigma']:4.1f} % (NLL {cal['nll']:.3f}, sigma x "
                            + "/".join(f"{s:.2f}" for s in rec["sigma_scale"]) + ")")
            results[f"{world}:{kind}"] = row
            print(f"{world} {kind:<12} test within 1/2 sigma: " + "; ".join(text)
                  + f"  [{row['train_s']:.0f} s]", flush=True)
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=("epistemic", "calibration"), default="epistemic")
    ap.add_argument("--worlds", nargs="+", default=["planar", "baxter"],
                    help="worlds of the calibration part (the epistemic part uses planar)")
    ap.add_argument("--pushes", nargs="+", type=int, default=[400],
                    help="pushes per world, in the order of --worlds")
    ap.add_argument("--epochs", type=int, default=300, help="E-MDN epochs (paper: 3000)")
    ap.add_argument("--variants", nargs="+", default=None,
                    help="E-MDN variants: none, prior[=BETA] (EMDNConfig's default beta), relu "
                         "(default: none prior for the epistemic part, prior for calibration)")
    ap.add_argument("--no-gp", action="store_true", help="epistemic part without the GP")
    ap.add_argument("--lesion", nargs=4, type=float, default=LESION_PLANAR,
                    metavar=("X0", "X1", "Y0", "Y1"),
                    help="held-out rectangle of the epistemic part (m, world)")
    ap.add_argument("--directions", type=int, default=8, help="lines leaving the hull")
    ap.add_argument("--actions", type=int, default=32, help="(action, yaw) samples per point")
    ap.add_argument("--seed", type=int, nargs="+", default=[0],
                    help="seeds of the data, the split and the models; each is one run")
    ap.add_argument("--cache", default="", help="folder for the collected pushes (.npz)")
    ap.add_argument("--json", default="", help="also write the results here")
    args = ap.parse_args(argv)
    set_torch_threads()
    if args.variants is None:
        args.variants = ["none", "prior"] if args.part == "epistemic" else ["prior"]
    provenance.current().add_seeds(seeds=list(args.seed))
    part = part_epistemic if args.part == "epistemic" else part_calibration
    runs = {}
    for seed in args.seed:
        runs[str(seed)] = part(argparse.Namespace(**dict(vars(args), seed=seed)))
    if args.json:
        settings = {k: getattr(args, k) for k in ("part", "epochs", "variants", "directions",
                                                   "actions", "no_gp")}
        settings.update(worlds=["planar"] if args.part == "epistemic" else args.worlds,
                        pushes=args.pushes, distances_m=list(DISTANCES),
                        lesion=list(args.lesion) if args.part == "epistemic" else None)
        write_json(args.json, {"settings": settings, "seeds": runs}, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
