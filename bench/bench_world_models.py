"""What the forward models make of a world whose predictability varies: the learned models'
(E-MDN, hybrid) sigma-hat inside the unpredictable zone against outside, and the Box2D
baseline's and the learned models' errors against the world, outside the zone, inside it and
across the friction patch.

Per world (planar and/or baxter):
1. random pushes in-process (push_sim.direct: the collector's decisions and the executor's
   planning without the ROS graph), protocol ``even`` (resets anywhere in the workspace, any yaw,
   every 10 pushes) so that every region has data; 80 / 20 train / test split;
2. the E-MDN at the paper's size (M = 10, 3 x 20, K = 1, batch 5, adversarial) and the hybrid
   (analytic model + that E-MDN on its residuals) through the one training path
   (push_models.training.train_model: 70 / 10 / 20 train / validation / test, the residual's
   weight on the validation part, sigma uncalibrated: a calibration scales the heat map's cells
   per dimension alike), and the Box2D baseline with nominal parameters
   (load_forward_model('box2d'), which knows nothing about tiles, zones or patches);
3. the heat map of push_models.heatmap (mean sigma-hat over 64 random actions and yaws, common
   samples) over the box workspace: mean over cells whose centre lies in the zone, against
   cells whose box cannot touch the zone (centre farther than the box's half diagonal from it);
   total and epistemic;
4. test-push errors (position mm, yaw deg, and the scalar sqrt(dx^2 + dy^2 + (0.1 dtheta)^2)),
   grouped by where the push started: "zone" (>= half the footprint on zone tiles), "patch edge"
   (the footprint partly on a friction patch), "plain" (neither).

Pushes are general (any face and contact, up to 70 deg off the normal, 1-7 cm long), or with
``--through-centre`` through the box centre (the paper's simulation). ``--place-field`` gives the
hybrid a variance over the table fitted on out-of-fold errors of its training part
(push_models.place_field: five more trainings). ``--yaw-harmonics 4`` gives the learned
models sin 4 theta and cos 4 theta of the box's world yaw as inputs (EMDNConfig.yaw_harmonics).

Run: python -m bench.bench_world_models [--worlds planar baxter] [--pushes 800 300]
         [--epochs 1000] [--models emdn hybrid] [--place-field] [--json FILE]
         [--save-models DIR] [--yaw-harmonics K ...]
"""
from __future__ import annotations

import argparse
import copy
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from push_common.geometry import state_delta_box
from push_common.world_config import Rectangle, world_config
from push_models.base import set_torch_threads
from push_models.dataset import Transitions
from push_models.heatmap import uncertainty_heatmap
from push_models.io import load_forward_model
from push_sim.collection import CollectionPlan, protocol_config
from push_sim.direct import collect
from push_sim.world import PushWorld

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import write_json

ANGLE_SCALE = 0.1


def rect_distance(x, y, r) -> np.ndarray:
    dx = np.maximum(np.maximum(r.x[0] - x, x - r.x[1]), 0.0)
    dy = np.maximum(np.maximum(r.y[0] - y, y - r.y[1]), 0.0)
    return np.hypot(dx, dy)


def groups(world: PushWorld, states: np.ndarray) -> np.ndarray:
    """'zone' / 'patch edge' / 'plain' per start state [N, 3]."""
    cfg = world.config
    zone = world.surface.zone_fraction(states, cfg.half_extents)
    patch = np.zeros(len(states))
    if cfg.surface.patches:
        # Share of the footprint on patch tiles, from the layout (patch tiles have its value).
        mu = cfg.surface.patches[0].friction
        a, b = cfg.half_extents
        u = (np.arange(6) + 0.5) / 6 * 2 - 1
        gx, gy = np.meshgrid(u * a, u * b, indexing="ij")
        c, s = np.cos(states[:, 2]), np.sin(states[:, 2])
        px = states[:, None, 0] + c[:, None] * gx.ravel() - s[:, None] * gy.ravel()
        py = states[:, None, 1] + s[:, None] * gx.ravel() + c[:, None] * gy.ravel()
        on = world.surface.layout_at(np.column_stack([px.ravel(), py.ravel()])) == mu
        patch = on.reshape(len(states), -1).mean(1)
    out = np.full(len(states), "plain", dtype=object)
    out[(patch > 0.1) & (patch < 0.9)] = "patch edge"
    out[zone >= 0.5] = "zone"
    out[(zone > 0) & (zone < 0.5)] = "zone edge"
    return out


def errors(model, states, actions, nexts) -> np.ndarray:
    """[N, 3] (position error m, yaw error rad, scalar m) of ``model`` on the rows."""
    pred = model.predict_numpy(states, actions)
    d = state_delta_box(pred.mean, nexts)
    pos = np.hypot(d[:, 0], d[:, 1])
    yaw = np.abs(d[:, 2])
    return np.column_stack([pos, yaw, np.sqrt(pos ** 2 + (ANGLE_SCALE * yaw) ** 2)])


def run_world(name: str, pushes: int, epochs: int, seed: int, tile_friction=None,
              hidden=(20, 20, 20), through_centre: bool = False, zone=None,
              models=("emdn", "hybrid"), place_field: bool = False,
              save_models: Optional[Path] = None, yaw_harmonics: tuple = ()) -> dict:
    t0 = time.time()
    cfg = world_config(name)
    if tile_friction is not None:
        cfg = replace(cfg, surface=replace(cfg.surface, tile_friction=tuple(tile_friction)))
    if zone is not None:
        z = replace(cfg.surface.zones[0], region=Rectangle(tuple(zone[:2]), tuple(zone[2:])))
        cfg = replace(cfg, surface=replace(cfg.surface, zones=(z,)))
    with PushWorld(cfg, seed=seed) as world:
        plan = CollectionPlan(protocol_config("even", world.config, pushes=pushes,
                                              through_centre=through_centre),
                              np.random.default_rng(seed))
        data = collect(world, plan)
        t_collect = time.time() - t0
        print(f"{name}: {len(data.states)} pushes in {t_collect:.0f} s "
              f"({60 * len(data.states) / t_collect:.0f}/min in-process), failures "
              f"{data.failures}", flush=True)
        from push_models.training import TrainingConfig, train_model
        rng = np.random.default_rng(seed)
        order = rng.permutation(len(data.states))
        n_train, n_val = int(0.7 * len(order)), int(0.1 * len(order))
        tr, va, te = order[:n_train], order[n_train:n_train + n_val], order[n_train + n_val:]
        k = len(data.states)
        every = Transitions(data.states, data.actions, data.next_states, np.full(k, name),
                            np.arange(k), np.arange(k, dtype=np.uint64),
                            box_size=world.config.box_size[:2],
                            pusher_radius=world.config.pusher.radius)
        cfg = TrainingConfig(epochs=epochs, seed=seed, hidden=tuple(hidden), calibrate=False,
                             place_field=place_field, yaw_harmonics=yaw_harmonics or None)
        learned, t_train, place = {}, {}, {}
        for kind in models:
            t1 = time.time()
            learned[kind], hist = train_model(kind, every.select(tr), cfg,
                                              validation=every.select(va))
            t_train[kind] = time.time() - t1
            if save_models is not None:
                from push_models.io import save_model
                save_models.mkdir(parents=True, exist_ok=True)
                out = save_models / f"{name}_{kind}_{pushes}.pt"
                save_model(learned[kind], out, metadata={
                    "kind": kind, "world": name, "pushes": int(k), "train": int(len(tr)),
                    "epochs": epochs, "seed": seed, "hidden": list(hidden),
                    "made_by": "bench/bench_world_models.py"})
                print(f"{name}: {kind} saved to {out}", flush=True)
            if "place_field" in hist:
                place[kind] = hist["place_field"]
                print(f"{name}: {kind} place field: " + (
                    place[kind].get("skipped") or f"bandwidth {place[kind]['bandwidth']} m, "
                    f"held-out NLL {place[kind]['nll_without']:.3f} -> "
                    f"{place[kind]['nll_with']:.3f}"), flush=True)
            print(f"{name}: {kind} (E-MDN M=10, {'x'.join(map(str, hidden))}, {epochs} "
                  f"epochs) on {len(tr)} pushes in {t_train[kind]:.0f} s", flush=True)
        box2d = load_forward_model("box2d")
        ws = world.config.box_workspace
        heat = {}
        mapped = list(learned.items())
        for kind, model in learned.items():
            if getattr(model, "place", None) is not None:
                # the same model without its field, for the paired comparison
                bare = copy.copy(model)
                bare.set_place_field(None)
                mapped.append((f"{kind} without place field", bare))
        for kind, model in mapped:
            heat[kind] = {}
            for component in ("total", "epistemic"):
                grid, xs, ys = uncertainty_heatmap(model, ws.x, ws.y, resolution=(24, 24),
                                                   theta=None, n_actions=64,
                                                   component=component,
                                                   through_centre=through_centre,
                                                   half_extents=world.config.half_extents)
                gx, gy = np.meshgrid(xs, ys)
                zone = world.config.surface.zones[0].region
                inside = (gx >= zone.x[0]) & (gx <= zone.x[1]) & (gy >= zone.y[0]) & \
                    (gy <= zone.y[1])
                half_diag = math.hypot(*world.config.half_extents)
                clear = rect_distance(gx, gy, zone) > half_diag
                h = {"inside_mm": 1000 * float(grid[inside].mean()),
                     "outside_mm": 1000 * float(grid[clear].mean()),
                     "cells_inside": int(inside.sum()), "cells_clear": int(clear.sum())}
                h["ratio"] = h["inside_mm"] / h["outside_mm"]
                heat[kind][component] = h
                print(f"{name}: {kind} {component} sigma-hat inside the zone "
                      f"{h['inside_mm']:.1f} mm, clear of it {h['outside_mm']:.1f} mm: ratio "
                      f"{h['ratio']:.2f} (target >= 2 for total)", flush=True)
        where = groups(world, data.states[te])
        models_all = dict(learned, box2d=box2d)
        err = {k: errors(m, data.states[te], data.actions[te], data.next_states[te])
               for k, m in models_all.items()}
        preds = {k: m.predict_numpy(data.states[te], data.actions[te])
                 for k, m in learned.items()}
        table = {}
        for g in ("plain", "patch edge", "zone edge", "zone"):
            m = where == g
            if not m.any():
                continue
            table[g] = {"n": int(m.sum())}
            for k, p in preds.items():
                table[g][f"{k}_sigma_hat_mm"] = 1000 * float(p.uncertainty[m].mean())
            for k, e in err.items():
                table[g][k] = {"pos_mm": 1000 * float(e[m, 0].mean()),
                               "yaw_deg": math.degrees(float(e[m, 1].mean())),
                               "scalar_mm": 1000 * float(e[m, 2].mean())}
            print(f"{name}: {g:10s} n={table[g]['n']:3d}  error (scalar mm / pos mm / yaw "
                  "deg): " + "   ".join(
                      f"{k} {table[g][k]['scalar_mm']:5.1f} / {table[g][k]['pos_mm']:5.1f} / "
                      f"{table[g][k]['yaw_deg']:4.1f}" for k in err), flush=True)
    return {"world": name, "through_centre": through_centre,
            "yaw_harmonics": list(yaw_harmonics), "pushes": int(len(data.states)),
            "train": int(len(tr)), "validation": int(len(va)),
            "test": int(len(te)), "epochs": epochs, "collect_s": t_collect,
            "train_s": t_train, "place_field": place, "heatmap": heat, "errors": table}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worlds", nargs="+", default=["planar", "baxter"])
    ap.add_argument("--pushes", nargs="+", type=int, default=[800, 800],
                    help="pushes per world, in the order of --worlds")
    ap.add_argument("--epochs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tile-friction", nargs=2, type=float, default=None,
                    help="override the layout friction range (low high)")
    ap.add_argument("--hidden", default="20,20,20", help="E-MDN hidden layers")
    ap.add_argument("--zone", nargs=4, type=float, default=None,
                    metavar=("X0", "X1", "Y0", "Y1"), help="override the (first) zone's region")
    ap.add_argument("--through-centre", action="store_true",
                    help="pushes (and the heat map's actions) through the box centre")
    ap.add_argument("--models", nargs="+", default=["emdn", "hybrid"],
                    choices=["emdn", "hybrid", "gp"])
    ap.add_argument("--place-field", action="store_true",
                    help="the hybrid with a variance over the table (push_models.place_field)")
    ap.add_argument("--yaw-harmonics", nargs="+", type=int, default=[], metavar="K",
                    help="the learned models' yaw terms sin(K theta), cos(K theta) "
                         "(EMDNConfig.yaw_harmonics; none by default)")
    ap.add_argument("--json", default="")
    ap.add_argument("--save-models", type=Path, default=None, metavar="DIR",
                    help="save each trained model to DIR/<world>_<kind>_<pushes>.pt (for "
                         "bench/bench_plain_floor.py and bench/bench_zone_spread.py)")
    args = ap.parse_args(argv)
    set_torch_threads()
    torch.manual_seed(args.seed)
    pushes = dict(zip(args.worlds, args.pushes + args.pushes[-1:] * len(args.worlds)))
    hidden = tuple(int(v) for v in args.hidden.split(","))
    results = [run_world(w, pushes[w], args.epochs, args.seed, args.tile_friction, hidden,
                         args.through_centre, args.zone, tuple(args.models),
                         args.place_field, args.save_models, tuple(args.yaw_harmonics))
               for w in args.worlds]
    write_json(args.json, results, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
