"""The paper's four experiments in simulation, and a study of what aversion buys
(scripts/experiments.sh).

* exp1: random pushes through the box centre (the paper's simulation) over the planar world's
  table, lesioned three ways; an E-MDN (M = 10, 3 x 20, K = 1, 3000 epochs) and a GP per lesion;
  the data next to each uncertainty heat map (the paper's Figure 3) and the ratio of the mean
  uncertainty (total and epistemic) inside the lesioned region to the rest.
* exp2: the demo's Table I (Baxter world) over several seeds, with mean and spread.
* exp3: Algorithm 1 with the paper's Experiment 3 settings (config/experiment3.yaml: gamma = 115
  for 150 pushes, then 0; an E-MDN of one hidden layer of 25 on 261 pushes) against gamma = 0,
  from a start to a goal whose straight line crosses the unpredictable zone, and the study's
  unit-consistent pair beside it; both paths over the heat map with the sampled rollouts and the
  uncertainty circles (the paper's Figure 4).
* exp4: Algorithm 2 (config/experiment4.yaml) over the heat map that exp1 builds, followed by
  MPPI with gamma = 0 (the paper's Figure 5).
* study: at least 20 start/goal pairs across the zone, the planners of push_planner.runs.aversion:
  success, pushes, final error and its 90th percentile, outcomes outside the model's 2-sigma
  prediction and pushes in the zone, with confidence intervals.

Experiments 1, 3, 4 and the study run in the planar world (the paper ran them in a planar
simulation; its gantry reaches around the zone, which the Baxter arm cannot with the box clear
of it). Every experiment writes its numbers as JSON and Markdown and its figures as PNG into
its folder under ``--out``, with its seed and parameters.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional

import numpy as np
import yaml

from push_common import provenance
from push_planner.runs import aversion, demo, planar_runs
from push_planner.runs.demo import StepFailed, run_logged, say
from push_planner.runs.episodes import weighted_cost
from push_planner.runs.launching import ROOT, exit_on_sigterm, restore_sigint

WORLD, WS, ZONES = planar_runs.WORLD, planar_runs.WS, planar_runs.ZONES
# Three lesions away from the zone, two of them at the data's edge (x0, x1, y0, y1; m).
LESIONS = {
    "corner": (0.25, 0.45, 0.15, 0.35),
    "edge strip": (-0.45, 0.45, -0.35, -0.25),
    "hole": (-0.40, -0.24, 0.18, 0.34),
}
START3, GOAL3 = aversion.DEMO_START, aversion.DEMO_GOAL   # the straight line crosses the zone
EXP3_PUSHES = 261                                     # the paper's Experiment 3 data
EXP3_HIDDEN = (25,)                                   # ... and its E-MDN's one hidden layer
# Exp 3 and 4 count a run as reaching the goal by position alone: through-centre pushes (the
# paper's "pushed at its CoR, so it will not rotate") cannot steer the box's yaw.
REACH = {"position_tolerance": 0.03, "angle_tolerance": 3.14}
PLANAR_MPPI, PLANAR_OPTIMISER = planar_runs.PLANAR_MPPI, planar_runs.PLANAR_OPTIMISER

def write_results(folder: Path, name: str, data: dict, markdown: str) -> None:
    """``<name>.json`` and ``<name>.md`` with the run's provenance (push_common.provenance)."""
    record = provenance.current().record()
    provenance.write_json(folder / f"{name}.json", data, record)
    provenance.write_markdown(folder / f"{name}.md", markdown, record)
    print(markdown)


def read_data(args, folder: Path):
    """The planar pushes of exp1, exp3, exp4 and the study (collected once, then reused)."""
    from push_models.dataset import read_transitions
    data_dir = planar_runs.collect(Path(args.data) / "planar_even_centre", args.pushes,
                                   args.workers, args.seed, folder / "logs" / "collect.log",
                                   run_logged, say)
    data, _ = read_transitions([data_dir])
    provenance.current().add_data([data_dir])
    return data_dir, data


def train_on(kind, transitions, args, path: Path, hidden=None):
    """Train as push_train does (training part; sigma calibrated on the validation part); an
    E-MDN with ``args.prior_scale`` (0: the paper's network)."""
    return planar_runs.train_model_file(kind, transitions, path, args.epochs, args.seed, hidden,
                                        args.prior_scale,
                                        place_field=getattr(args, "place_field", False),
                                        fold_workers=getattr(args, "workers", 1),
                                        place_field_lengths=getattr(args, "place_field_lengths",
                                                                    False))


def heatmap(model, args, component: str = "total"):
    return planar_runs.heatmap(model, args.resolution, args.actions, args.seed, component)


def _clear_of(xs, ys, regions, margin: float) -> np.ndarray:
    """[H, W] cells farther than ``margin`` from every region (x0, x1, y0, y1)."""
    X, Y = np.meshgrid(xs, ys)
    keep = np.ones(X.shape, bool)
    for x0, x1, y0, y1 in regions:
        keep &= ~((X > x0 - margin) & (X < x1 + margin) & (Y > y0 - margin) & (Y < y1 + margin))
    return keep


def lesion_ratio(grid, xs, ys, region) -> dict:
    """Mean uncertainty inside ``region`` against the rest, and against the rest whose box
    cannot touch a zone (cells 0.08 m or more from it: the zone's own, aleatoric, uncertainty
    left out)."""
    from push_models.heatmap import region_ratio
    out = region_ratio(grid, xs, ys, [region])
    X, Y = np.meshgrid(xs, ys)
    inside = ((X >= region[0]) & (X <= region[1]) & (Y >= region[2]) & (Y <= region[3]))
    rest = ~inside & _clear_of(xs, ys, ZONES, 0.08)
    out["mean_outside_clear"] = float(grid[rest].mean())
    out["ratio_clear"] = out["mean_inside"] / out["mean_outside_clear"]
    return out


def _inside_against_clear(grid, xs, ys, inside_of, clear_of) -> dict:
    """A heat map's mean inside the rectangles ``inside_of`` against its cells 0.08 m or more
    from every rectangle of ``clear_of`` (where the box cannot touch them)."""
    from push_models.dataset import in_regions
    X, Y = np.meshgrid(xs, ys)
    inside = in_regions(np.stack([X.ravel(), Y.ravel()], -1), inside_of).reshape(X.shape)
    clear = _clear_of(xs, ys, clear_of, 0.08)
    mi, mo = float(grid[inside].mean()), float(grid[clear].mean())
    return {"inside": mi, "clear": mo, "ratio": mi / mo}


def zone_ratio(heat) -> dict:
    """The heat map's mean uncertainty inside the zone against the cells whose box cannot touch
    it (0.08 m or more away): whether the model sees the zone at all."""
    return _inside_against_clear(*heat, ZONES[:1], ZONES)


def unseen_ratios(model, args, heat, rects) -> dict:
    """Experiment 1's measure over the unseen regions ``rects``: the mean epistemic and total
    sigma-hat of the heat map (general pushes) inside them against the cells whose box cannot
    touch them (0.08 m or more away)."""
    epi = planar_runs.heatmap(model, args.resolution, args.actions, args.seed,
                              component="epistemic", through_centre=False)
    return {"rectangles": [list(map(float, r)) for r in rects],
            "epistemic": _inside_against_clear(*epi, rects, rects),
            "total": _inside_against_clear(*heat, rects, rects)}


def _unseen_line(rec) -> str:
    e, t = rec["epistemic"], rec["total"]
    return (f"the heat map's epistemic sigma-hat {e['inside'] * 1e3:.1f} mm inside it against "
            f"{e['clear'] * 1e3:.1f} mm where the box cannot touch it ({e['ratio']:.2f}x; total "
            f"{t['inside'] * 1e3:.1f} against {t['clear'] * 1e3:.1f} mm, {t['ratio']:.2f}x).")


def _zone_line(heat) -> str:
    z = zone_ratio(heat)
    return (f"The model's heat map: mean sigma-hat {z['inside'] * 1e3:.1f} mm inside the zone "
            f"against {z['clear'] * 1e3:.1f} mm where the box cannot touch it ({z['ratio']:.2f}x).")


# --- Experiment 1 ---------------------------------------------------------------------------
def exp1(args) -> dict:
    from push_planner.runs.figures import lesion_figure, surface_regions
    # the paper's E-MDN in exp1/, one with a randomized prior (the remedy) beside it
    folder = Path(args.out) / ("exp1" if args.prior_scale == 0 else
                               f"exp1_prior{args.prior_scale:g}")
    folder.mkdir(parents=True, exist_ok=True)
    data_dir, data = read_data(args, folder)
    results, rows, rows_epi = {}, [], []
    for name, region in LESIONS.items():
        kept, removed = data.lesion([region])
        results[name] = {"region": region, "removed": removed, "kept": len(kept)}
        for kind in ("emdn", "gp"):
            say(f"exp1: {kind} on the data lesioned at {name} {region} ({removed} removed)")
            model = train_on(kind, kept, args, folder / "models" / f"{kind}_{name}.pt")
            for component in ("total", "epistemic"):
                grid, xs, ys = heatmap(model, args, component)
                tag = "" if component == "total" else "_epistemic"
                np.save(folder / f"heatmap_{kind}_{name.replace(' ', '_')}{tag}.npy", grid)
                results[name][kind + tag] = lesion_ratio(grid, xs, ys, region)
                if kind == "emdn":
                    (rows if component == "total" else rows_epi).append(
                        {"states": kept.states, "next_states": kept.next_states,
                         "regions": [region], "grid": grid, "xs": xs, "ys": ys,
                         "title": f"lesion '{name}'"})
    lesion_figure(folder / "lesions_emdn.png", rows, surface=surface_regions(WORLD))
    lesion_figure(folder / "lesions_emdn_epistemic.png", rows_epi,
                  surface=surface_regions(WORLD))
    md = ["# Experiment 1: uncertainty where data are missing", "",
          f"{len(data)} pushes through the box centre over the planar world's workspace "
          f"({provenance.relative(data_dir)}; protocol 'even': resets anywhere in the "
          f"workspace); seed {args.seed}; "
          f"E-MDN M = 10, 3 x 20, K = 1, {args.epochs} epochs, randomized prior scale "
          f"{args.prior_scale:g} (0: the paper's network); GP as push_train trains it; both "
          "calibrated on their validation part; heat "
          f"map: mean sigma-hat over {args.actions} random (push through the centre, yaw) "
          f"samples, the same samples in every cell; {args.resolution} x {args.resolution} "
          "cells. 'rest' = every cell outside the lesion; 'rest clear of the zone' leaves out "
          "the cells whose box can touch the unpredictable zone (its uncertainty is aleatoric, "
          "not lack of data).", "",
          "| lesion | region (x0, x1, y0, y1) | removed | uncertainty | E-MDN inside / rest / "
          "rest clear (mm) | ratio (clear) | GP inside / rest / rest clear (mm) | ratio (clear) |",
          "|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        for tag, label in (("", "total (paper)"), ("_epistemic", "epistemic only")):
            cells = []
            for kind in ("emdn", "gp"):
                e = r[kind + tag]
                cells += [f"{e['mean_inside'] * 1e3:.2f} / {e['mean_outside'] * 1e3:.2f} / "
                          f"{e['mean_outside_clear'] * 1e3:.2f}",
                          f"{e['ratio']:.2f} ({e['ratio_clear']:.2f})"]
            md.append(f"| {name} | {r['region']} | {r['removed']} | {label} | "
                      + " | ".join(cells) + " |")
    met = {f"{kind}{tag}": sum(r[kind + tag]["ratio"] >= 2.0 for r in results.values())
           for kind in ("emdn", "gp") for tag in ("", "_epistemic")}
    md += ["", "Target: ratio >= 2 for at least 2 of 3 lesions, total and epistemic. Lesions "
           "at >= 2x the rest: " + ", ".join(f"{k.replace('_', ' ')} {v}/3"
                                             for k, v in met.items()) + ".",
           "", "Figures: lesions_emdn.png (total sigma-hat, as the paper), "
           "lesions_emdn_epistemic.png (the ensemble's disagreement alone)."]
    out = {"experiment": 1, "seed": args.seed, "epochs": args.epochs, "pushes": len(data),
           "prior_scale": args.prior_scale,
           "world": WORLD, "protocol": "even", "through_centre": True, "lesions": results,
           "lesions_at_2x": met}
    write_results(folder, "exp1", out, "\n".join(md) + "\n")
    return out


# --- Experiment 2 ---------------------------------------------------------------------------
def exp2(args) -> dict:
    folder = Path(args.out) / "exp2"
    folder.mkdir(parents=True, exist_ok=True)
    all_rows = []
    for seed in args.seeds:
        say(f"exp2: seed {seed}")
        run_args = argparse.Namespace(**vars(args))
        run_args.seed, run_args.data = seed, str(Path(args.data) / "demo")
        run_args.budget, run_args.treatments = args.exp2_budget, list(demo.DEFAULT_TREATMENTS)
        run_args.pushes, run_args.world = args.exp2_pushes, "baxter"
        sub = folder / f"seed{seed}"
        sub.mkdir(parents=True, exist_ok=True)
        demo.collect(run_args, sub)
        models = demo.train(run_args, sub)
        launcher = demo.start_graph(run_args, sub)
        try:
            rows = demo.run_episodes(run_args, sub, models, launcher)
        finally:
            launcher.stop_all()
        for r in rows:
            r["seed"] = seed
        all_rows += rows
    md = exp2_markdown(list(args.seeds), all_rows)
    out = {"experiment": 2, "seeds": list(args.seeds), "world": "baxter",
           "protocol": "start_region", "runs": all_rows}
    write_results(folder, "exp2", out, md)
    return out


PAPER_BEST = 0.057   # Table I's best final cost (MPPI-E-MDN, Pose 1, on the real Baxter)


def exp2_markdown(seeds, rows) -> str:
    """Experiment 2's table over seeds (also: ``exp2_markdown(**json.load(exp2.json))``-style
    regeneration from saved runs)."""
    md = ["# Experiment 2: Table I over seeds", "", f"seeds {list(seeds)}; "
          f"{demo.table1_text()} (reached) or after the push budget.", "",
          "| Treatment | Pose | initial cost | final cost mean +- sd | final / initial | pushes "
          f"mean +- sd | reached | pushes until cost <= {PAPER_BEST} | paper initial / final / "
          "steps |", "|---|---|---|---|---|---|---|---|---|"]
    for name, _ in demo.TREATMENTS:
        for pose in demo.POSES["baxter"]:
            rs = [r for r in rows if r["treatment"] == name and r["pose"] == pose]
            if not rs:
                continue
            goal = demo.POSES["baxter"][pose][1]
            fc = np.array([r["final_cost"] for r in rs])
            ic = np.array([r["initial_cost"] for r in rs])
            pu = np.array([r["pushes"] for r in rs])
            first = []
            for r in rs:
                costs = [weighted_cost(p, goal, demo.Q_TABLE) for p in r["poses"]]
                first.append(next((i for i, c in enumerate(costs) if c <= PAPER_BEST), None))
            hit = [k for k in first if k is not None]
            p = demo.PAPER[(name, pose)]
            md.append(f"| {name} | {pose} | {ic.mean():.3f} | {fc.mean():.3f} +- {fc.std():.3f}"
                      f" | {(fc / ic).mean():.3f} | {pu.mean():.1f} +- {pu.std():.1f} | "
                      f"{sum(r['reached'] for r in rs)}/{len(rs)} | "
                      f"{', '.join(str(k) for k in hit) or '-'}"
                      f"{'' if len(hit) == len(rs) else f' ({len(rs) - len(hit)} never)'} | "
                      f"{p[0]:.3f} / {p[1]:.3f} / {p[2]} |")
    md += ["", f"The paper's final / initial cost ratio is {0.057 / 0.795:.3f} at best "
           f"(E-MDN, Pose 1) and {0.255 / 0.764:.3f} at worst (GP, Pose 1)."]
    return "\n".join(md) + "\n"


# --- Experiments 3 and 4 ----------------------------------------------------------------------
def _exp3_model(args, folder: Path):
    """The paper's Experiment 3 model: an E-MDN (M = 10, one hidden layer of 25, K = 1) on 261
    pushes (a seeded draw from the planar data), and its heat map."""
    from push_models.io import load_model
    path = folder / "models" / "emdn_261_1x25.pt"
    _, data = read_data(args, folder)
    if not path.exists():
        pick = np.random.default_rng(args.seed).choice(len(data), min(EXP3_PUSHES, len(data)),
                                                       replace=False)
        say(f"exp3: training the E-MDN (M = 10, 1 x 25) on {len(pick)} pushes")
        train_on("emdn", data.select(np.sort(pick)), args, path, hidden=EXP3_HIDDEN)
    model = load_model(path)
    return path, model, heatmap(model, args)


def _study_model(args, folder: Path, world_cfg=None):
    """The study's model: the hybrid (analytic + E-MDN M = 10, 3 x 20, K = 1) on the planar
    world's general pushes (collected once, then reused; those touching an unseen region of
    ``world_cfg`` set aside, and counted in ``args.unseen_left_out``), and its heat map of
    general pushes."""
    from push_models.dataset import read_transitions
    from push_models.io import load_model
    data_dir = planar_runs.collect(Path(args.data) / "planar_even_general", args.pushes,
                                   args.workers, args.seed, folder / "logs" / "collect.log",
                                   run_logged, say, through_centre=False)
    data, _ = read_transitions([data_dir])
    provenance.current().add_data([data_dir])
    place = getattr(args, "place_field", False)
    left_out = 0
    if world_cfg is not None and aversion.unseen_rectangles(world_cfg):
        total = len(data)
        data, left_out = aversion.leave_out_unseen(data, world_cfg)
        say(f"study: {left_out} of {total} pushes touch the unseen region "
            f"{aversion.unseen_rectangles(world_cfg)}: set aside, {len(data)} trained on")
    args.unseen_left_out = left_out
    lengths = place and getattr(args, "place_field_lengths", False)
    name = ("hybrid_all_3x20" + ("_place" if place else "") + ("_lengths" if lengths else "")
            + ("_unseen" if left_out else ""))
    path = folder / "models" / f"{name}.pt"
    if not path.exists():
        say(f"study: training the hybrid (analytic + E-MDN M = 10, 3 x 20"
            f"{', place field' if place else ''}) on {len(data)} general pushes")
        train_on("hybrid", data, args, path)
    model = load_model(path)
    return path, model, planar_runs.heatmap(model, args.resolution, args.actions, args.seed,
                                            through_centre=False)


def _drop_rollouts(runs: dict) -> dict:
    return {k: {f: v for f, v in r.items() if f != "rollouts"} for k, r in runs.items()}


def exp3(args, shared=None) -> dict:
    from push_planner.runs.figures import paths_over_heatmap, surface_regions
    folder = Path(args.out) / "exp3"
    folder.mkdir(parents=True, exist_ok=True)
    model_path, model, heat = shared or _exp3_model(args, folder)
    common = dict(PLANAR_MPPI, **REACH, push_budget=args.budget, seed=args.seed)
    paper, paper0 = "paper: gamma 115 for 150 pushes", "paper: gamma 0"
    averse = yaml.safe_load((ROOT / "config" / "planar_averse.yaml").read_text())
    g = averse["mppi_node"]["ros__parameters"]
    unit, unit0 = (f"unit-consistent: gamma {g['gamma']:g} for {g['gamma_pushes']} pushes",
                   "unit-consistent: gamma 0")
    # (label, parameter file, overrides)
    variants = [(paper, "experiment3.yaml", {}), (paper0, "experiment3.yaml", {"gamma": 0.0}),
                (unit, "planar_averse.yaml", {}), (unit0, "planar_gamma0.yaml", {})]
    runs = {}
    for label, file, extra in variants:
        say(f"exp3: {label} ({file})")
        runs[label] = planar_runs.run_pairs(
            folder / "logs" / label.split(":")[0], model_path, model, heat, file,
            dict(common, **extra), [(START3, GOAL3)], args.seed, label=f"exp3 {label}", say=say,
            keep_rollouts=True)[0]
    for name, pair in (("paper", (paper, paper0)), ("unit_consistent", (unit, unit0))):
        paths_over_heatmap(folder / f"exp3_{name}.png", *heat,
                           {k: runs[k]["poses"] for k in pair}, start=START3, goal=GOAL3,
                           rollouts={k: runs[k]["rollouts"] for k in pair},
                           uncertainty={k: runs[k]["uncertainty"] for k in pair},
                           title=f"Experiment 3 ({name.replace('_', '-')} settings): "
                                 "uncertainty-averse MPPI", surface=surface_regions(WORLD))
    out = {"experiment": 3, "seed": args.seed, "world": WORLD, "protocol": "even",
           "through_centre": True, "pushes": EXP3_PUSHES, "hidden": list(EXP3_HIDDEN),
           "start": START3, "goal": GOAL3, "model": provenance.relative(model_path),
           "gamma_mapping": gamma_mapping(g), "zone_ratio": zone_ratio(heat),
           "runs": _drop_rollouts(runs)}
    write_results(folder, "exp3", out, _paths_md("Experiment 3", runs, {paper: paper0,
                                                                       unit: unit0},
                                                 dict(out, heat=heat)))
    return out


def gamma_mapping(averse_params: dict) -> dict:
    """How the paper's gamma = 115 (with Q = 0.5 I) maps to metres, and what the study's gamma
    is in the paper's terms.

    MPPI's weights depend on the costs only through their differences scaled by their spread,
    so multiplying every cost by a constant changes nothing. In a length unit of u metres the
    paper's running cost is 115 sigma / u + 0.5 e^2 / u^2; times u^2 it is (115 u) sigma +
    0.5 e^2 with sigma and e in metres. The paper's setting is therefore gamma = 115 u per metre
    at Q = 0.5, i.e. gamma / q = 230 u: with u = 1 m (Box2D's unit) gamma = 115 per metre. The
    study's planner (Q = 1.5, gamma = G) has gamma / q = G / 1.5, the paper's with
    u = G / (1.5 * 230) m.
    """
    q = float(averse_params["q_diag"][0])
    g = float(averse_params["gamma"])
    return {"paper_gamma_over_q_per_metre_unit": 115.0 / 0.5, "study_gamma": g, "study_q": q,
            "study_gamma_over_q": g / q, "paper_unit_equivalent_m": (g / q) / (115.0 / 0.5)}


def exp4(args, shared=None) -> dict:
    from push_planner.runs.figures import paths_over_heatmap, surface_regions
    folder = Path(args.out) / "exp4"
    folder.mkdir(parents=True, exist_ok=True)
    model_path, model, heat = shared or _exp3_model(args, folder)
    common = dict(PLANAR_MPPI, **REACH, push_budget=args.budget, seed=args.seed)
    runs = {}
    alg2, straight = "Algorithm 2 waypoints, then MPPI (gamma 0)", "straight (no waypoints)"
    for label, optimiser in ((alg2, True), (straight, False)):
        say(f"exp4: {label}")
        params = dict(common) if optimiser else dict(common, wait_for_waypoints=0.0)
        runs[label] = planar_runs.run_pairs(
            folder / "logs" / ("alg2" if optimiser else "straight"), model_path, model, heat,
            "experiment4.yaml", params, [(START3, GOAL3)], args.seed, optimiser=optimiser,
            label=f"exp4 {label}", say=say)[0]
    waypoints = runs[alg2].get("waypoints")
    paths_over_heatmap(folder / "exp4_paths.png", *heat,
                       {k: v["poses"] for k, v in runs.items()}, waypoints=waypoints,
                       start=START3, goal=GOAL3, title="Experiment 4: Algorithm 2 + MPPI",
                       surface=surface_regions(WORLD))
    out = {"experiment": 4, "seed": args.seed, "world": WORLD, "protocol": "even",
           "through_centre": True, "start": START3, "goal": GOAL3,
           "model": provenance.relative(model_path),
           "parameters": "config/experiment4.yaml", "overrides": {"mppi_node": PLANAR_MPPI,
                                                                  "path_optimizer_node":
                                                                  PLANAR_OPTIMISER},
           "waypoints": waypoints, "zone_ratio": zone_ratio(heat), "runs": _drop_rollouts(runs)}
    write_results(folder, "exp4", out, _paths_md("Experiment 4", runs, {alg2: straight},
                                                 dict(out, heat=heat)))
    return out


def _paths_md(title, runs, baselines: dict, out: dict) -> str:
    """The table of executed paths; ``baselines``: run label -> the label it is compared with."""
    md = [f"# {title}", "", f"Planar world; start {START3}, goal {GOAL3} (the straight line "
          f"crosses the unpredictable zone {ZONES[0]}); push budget "
          f"{runs[next(iter(runs))]['budget']};"
          " reached = within 3 cm (yaw free: through-centre pushes cannot turn the box). "
          "Uncertainty = Experiment 1's heat map (mean sigma-hat over random pushes and yaws) at "
          "every pose of the executed path. " + _zone_line(out["heat"]), "",
          "| run | mean uncertainty (mm) | summed (m) | length (m) | pushes (attempts) | pushes in "
          "the zone | outcomes outside 2 sigma | final error (m) | reached |",
          "|---|---|---|---|---|---|---|---|---|"]
    for k, v in runs.items():
        md.append(f"| {k} | {v['mean_uncertainty'] * 1e3:.2f} | {v['summed_uncertainty']:.4f} |"
                  f" {v['length']:.3f} | {v['pushes']} ({v['attempts']}) | "
                  f"{v['pushes_in_zone']} | {v.get('outside_2sigma', 0)}/"
                  f"{v.get('n_predicted', 0)} | {v['final_position_error']:.3f} | "
                  f"{'yes' if v['reached'] else 'no'} |")
    md.append("")
    for k, baseline in baselines.items():
        base = runs[baseline]["mean_uncertainty"]
        v = runs[k]
        below = 100 * (1 - v["mean_uncertainty"] / base)
        ok = below >= 30 and v["reached"]
        md.append(f"- {k}: mean uncertainty {below:.0f}% below {baseline}'s; "
                  f"{'reached' if v['reached'] else 'did not reach'} the goal (target: >= 30% "
                  f"below while reaching the goal: {'met' if ok else 'not met'}).")
    if "gamma_mapping" in out:
        m = out["gamma_mapping"]
        md += ["", f"Units: the weights depend on the costs only up to a common factor, so in a "
               f"length unit of u metres the paper's gamma = 115 at Q = 0.5 is gamma / q = "
               f"{m['paper_gamma_over_q_per_metre_unit']:.0f} u per metre. The unit-consistent "
               f"pair (the study's planners: Experiment 2's Q = {m['study_q']:g}, N = 150, L = 20"
               f", h = 1, rho = 1, gamma = {m['study_gamma']:g}) has gamma / q = "
               f"{m['study_gamma_over_q']:.1f}: the paper's setting if its unit was "
               f"{100 * m['paper_unit_equivalent_m']:.1f} cm; with Box2D's metre the paper's "
               f"uncertainty weight is {1 / m['paper_unit_equivalent_m']:.0f}x the study's."]
    return "\n".join(md) + "\n"


# --- What aversion buys ---------------------------------------------------------------------
def study_world(name: str):
    """(WorldConfig, sim_node parameters, mppi_node hazards) of the study's world: "planar",
    "hazard" (the planar world with PLANAR_HAZARD_HOLE, known to the planner),
    "hazard_unmapped" (the same hole, not on the planner's map: only the box that falls in
    tells of it) or "unseen" (the planar world whose training data leave out the zone:
    PLANAR_UNSEEN_SURFACE). ValueError when its holes or unseen regions do not suit the pairs
    (aversion.hazard_refusal)."""
    from push_common.world_config import PLANAR_HAZARD_SURFACE, PLANAR_UNSEEN_SURFACE, world_config
    surfaces = {"hazard": PLANAR_HAZARD_SURFACE, "hazard_unmapped": PLANAR_HAZARD_SURFACE,
                "unseen": PLANAR_UNSEEN_SURFACE}
    if name not in STUDY_WORLDS:
        raise ValueError(f"unknown study world {name!r}: {', '.join(STUDY_WORLDS)}")
    cfg = world_config(WORLD, **({"surface": surfaces[name]} if name in surfaces else {}))
    why = aversion.hazard_refusal(cfg)
    if why:
        raise ValueError(f"the {name} world does not suit the study's pairs: {why}")
    flat = [float(v) for h in aversion.hole_rectangles(cfg) for v in h]
    return cfg, ({"holes": flat} if flat else {}), ([] if name == "hazard_unmapped" else flat)


#: The study's worlds (study_world)
STUDY_WORLDS = ("planar", "hazard", "hazard_unmapped", "unseen")


def episode_params(budget: int, hazards: list) -> dict:
    """mppi_node's parameters of every study episode over its file's: the push budget, the
    success tolerances and the hazards the planner is told of."""
    params = {"push_budget": budget, "position_tolerance": aversion.POSITION_TOLERANCE,
              "angle_tolerance": aversion.ANGLE_TOLERANCE}
    if hazards:
        params["hazards"] = hazards
    return params


def study_episodes(key: str, seed: int, pairs) -> tuple:
    """The episodes of ``pairs`` [(start, goal), ...] for planner ``key`` under seed s: pair i
    has world seed 1000 s + i and planner seed s."""
    from push_planner.runs import parallel
    return tuple(parallel.Episode(key=f"{key}/seed{seed}/pair{i}", start=tuple(st),
                                  goal=tuple(g), world_seed=1000 * seed + i, pair=i, seed=seed)
                 for i, (st, g) in enumerate(pairs))


def study_chunks(args, folder: Path, model_path, heat, planners, sim_params: dict,
                 hazards: list) -> list:
    """The study's episodes (every planner x seed x pair) as parallel.Chunk, one per planner
    and seed (split further when there are fewer of those than workers). Pairs: seed s draws
    ``crossing_pairs(args.pairs, s)``; the episode of pair i under seed s has world seed
    1000 s + i and planner seed s."""
    from push_planner.runs import parallel
    common = episode_params(args.study_budget, hazards)
    groups = [(p, s) for p in planners for s in args.seeds]
    parts = max(1, -(-args.workers // len(groups)))
    chunks = []
    for planner, seed in groups:
        eps = study_episodes(planner.key, seed, aversion.crossing_pairs(args.pairs, seed))
        for k, part in enumerate(parallel.split(eps, parts)):
            chunks.append(parallel.Chunk(
                planner.key, planner.params_file, planner.path_optimiser,
                dict(common, seed=seed), sim_params,
                str(folder / "logs" / planner.key / f"seed{seed}-part{k}"), str(model_path),
                tuple(np.asarray(a) for a in heat), tuple(part)))
    return chunks


def kept_runs(old: Optional[dict], pairs: dict, budget: int, holes: list, model: str,
              planners, world: Optional[str] = None) -> tuple[dict, dict]:
    """The runs of an earlier study.json ``old`` that a new study keeps: those of the planners
    not run again, when ``old`` has the same pairs, budget, holes and model, and the same study
    world when ``world`` is given (else none); and for each kept planner where its runs were
    made ({commit, dirty, command}: the provenance of the study that ran it, carried on when a
    study keeps them again)."""
    if not old or not (old.get("pairs") == pairs and old.get("budget") == budget
                       and old.get("holes") == holes and old.get("model") == model
                       and (world is None or old.get("study_world", "planar") == world)):
        return {}, {}
    runs = {k: v for k, v in old["runs"].items() if k not in planners}
    made = {k: old.get("provenance", {}).get(k) for k in ("commit", "dirty", "command")}
    return runs, {k: old.get("kept_from", {}).get(k, made) for k in runs}


def study(args, shared=None) -> dict:
    from push_planner.runs import parallel
    from push_planner.runs.figures import study_figure, surface_regions
    folder = Path(args.out) / "study"
    folder.mkdir(parents=True, exist_ok=True)
    cfg, sim_params, hazards = study_world(args.study_world)  # refused before any work
    model_path, model, heat = shared or _study_model(args, folder, cfg)
    unseen = aversion.unseen_rectangles(cfg)
    planners = [p for p in aversion.PLANNERS if p.key in args.planners]
    pairs = {s: [[list(map(float, a)), list(map(float, b))]
                 for a, b in aversion.crossing_pairs(args.pairs, s)] for s in args.seeds}
    earlier = folder / "study.json"
    runs, kept_from = kept_runs(json.loads(earlier.read_text()) if earlier.exists() else None,
                                {str(s): v for s, v in pairs.items()}, args.study_budget,
                                hazards, provenance.relative(model_path), args.planners,
                                args.study_world)
    labels = {p.key: p.label for p in aversion.PLANNERS if p.key in runs}
    chunks = study_chunks(args, folder, model_path, heat, planners, sim_params, hazards)
    where = (f"on the Ray cluster at {args.ray}" if args.ray
             else f"on {args.workers} graph{'s' if args.workers > 1 else ''} at once")
    say(f"study: {len(planners)} planners x {len(args.seeds)} seeds x {args.pairs} pairs = "
        f"{sum(len(c.episodes) for c in chunks)} episodes {where}")
    results = parallel.run_chunks(chunks, args.workers, args.ray,
                                  progress=lambda done, total, line: say(f"study: {line}"))
    for planner in planners:
        labels[planner.key] = planner.label
        runs[planner.key] = [r for c, recs in zip(chunks, results) if c.planner == planner.key
                             for r in recs]
    order = [p.key for p in aversion.PLANNERS if p.key in runs]
    runs, labels = {k: runs[k] for k in order}, {k: labels[k] for k in order}
    for v in runs.values():
        for r in v:
            if unseen:
                r.update(aversion.unseen_measures(r, unseen))
    summaries = {k: aversion.summarise(v) for k, v in runs.items()}
    for k, v in runs.items():
        summaries[k]["mean_uncertainty_along_path"] = float(np.mean(
            [r["mean_uncertainty"] for r in v]))
    n_runs = len(args.seeds) * args.pairs
    world = {"hazard": " with a hole in the zone (hazard world)",
             "hazard_unmapped": " with a hole in the zone that the planner is not told of "
                                "(hazard world, unmapped)",
             "unseen": " whose training data leave out the zone (unseen world)"}
    setup = (f"Planar world{world.get(args.study_world, '')}; "
             f"{args.pairs} start/goal pairs per seed, seeds {', '.join(map(str, args.seeds))} "
             f"({n_runs} episodes per planner; push_planner.runs.aversion.crossing_pairs) whose "
             f"straight line crosses the unpredictable zone {ZONES[0]}; push budget "
             f"{args.study_budget}; model: the hybrid (analytic + E-MDN M = 10, 3 x 20, "
             f"{args.epochs} epochs) on {model_path.name}; every planner plans general pushes "
             "(contact_mode free) as the data were collected. " + _zone_line(heat)
             + " Parameter files "
             + ", ".join(f"config/{p.params_file}" for p in aversion.PLANNERS if p.key in runs)
             + ".")
    if kept_from:
        setup += (" Kept from the earlier study.json in this folder (same pairs, budget, holes "
                  "and model), not run again: " + "; ".join(
                      f"{labels[k]} (commit {str(v.get('commit'))[:12]}"
                      f"{', dirty' if v.get('dirty') else ''})" for k, v in kept_from.items())
                  + ".")
    unseen_rec = None
    if unseen:
        unseen_rec = unseen_ratios(model, args, heat, unseen)
        unseen_rec["left_out"] = int(getattr(args, "unseen_left_out", 0))
        setup += (f" The training data leave out the unseen region {unseen} "
                  f"({unseen_rec['left_out']} pushes set aside); " + _unseen_line(unseen_rec))
    md = aversion.study_markdown(summaries, labels, setup)
    md += "\n| planner | mean sigma-hat along the path (mm) |\n|---|---|\n" + "".join(
        f"| {labels[k]} | {1e3 * s['mean_uncertainty_along_path']:.2f} |\n"
        for k, s in summaries.items())
    study_figure(folder / "study.png", *heat, runs, labels, surface=surface_regions(cfg))
    out = {"study": "aversion", "seeds": list(args.seeds), "world": WORLD,
           "study_world": args.study_world, "holes": hazards,
           "world_holes": sim_params.get("holes", []),
           "pairs": {str(s): v for s, v in pairs.items()},
           "budget": args.study_budget, "model": provenance.relative(model_path),
           "zone_ratio": zone_ratio(heat), "unseen": unseen_rec,
           "workers": args.workers, "ray": bool(args.ray), "kept_from": kept_from,
           "summaries": summaries, "runs": runs}
    write_results(folder, "study", out, md)
    return out


def main(argv=None) -> int:
    restore_sigint()
    exit_on_sigterm()  # a terminated run still stops the nodes it started
    p = argparse.ArgumentParser(prog="experiments.sh", description=__doc__.split("\n\n")[0])
    p.add_argument("which", choices=("exp1", "exp2", "exp3", "exp4", "study", "all"))
    p.add_argument("--out", default=str(ROOT / "results" / "experiments"))
    p.add_argument("--data", default=str(ROOT / "data"))
    p.add_argument("--pushes", type=int, default=800,
                   help="planar pushes to collect for exp1, exp3, exp4 and the study")
    p.add_argument("--workers", type=int, default=2,
                   help="simulators at once: collection workers, and the study's episodes "
                        "(each graph in its own ROS domain)")
    p.add_argument("--epochs", type=int, default=3000, help="E-MDN epochs (the paper's 3000)")
    p.add_argument("--budget", type=int, default=200,
                   help="exp3/exp4 push budget (past the paper's gamma switch at 150)")
    p.add_argument("--study-budget", type=int, default=60,
                   help="the study's push budget (general pushes, position and yaw)")
    p.add_argument("--pairs", type=int, default=20, help="the study's start/goal pairs per seed")
    p.add_argument("--planners", nargs="+", default=list(aversion.STUDY_PLANNERS),
                   choices=[q.key for q in aversion.PLANNERS], help="the study's planners")
    p.add_argument("--study-world", default="planar", choices=STUDY_WORLDS,
                   help="the study's world: the planar world, the same with a hole in the "
                        "zone (push_common.world_config.PLANAR_HAZARD_HOLE; the planner is "
                        "told where it is), the same hole not on the planner's map "
                        "(hazard_unmapped), or the planar world whose training data leave out "
                        "the zone (PLANAR_UNSEEN_SURFACE)")
    p.add_argument("--ray", metavar="ADDRESS",
                   help="run the study's episodes on the Ray cluster at ADDRESS (HOST:PORT of "
                        "its head; 'local' starts one here) instead of --workers graphs here")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                   help="exp2's seeds, and the study's (pairs, planner and world seeds)")
    p.add_argument("--exp2-pushes", type=int, default=160, help="exp2: Baxter pushes (the demo's)")
    p.add_argument("--exp2-budget", type=int, default=30, help="exp2: push budget (the demo's)")
    p.add_argument("--prior-scale", type=float, default=0.0,
                   help="E-MDN randomized prior (push_models.emdn); 0, the default here, is the "
                        "paper's network")
    p.add_argument("--place-field", action="store_true",
                   help="the study's hybrid with a variance over the table fitted on "
                        "out-of-fold errors (push_models.place_field)")
    p.add_argument("--place-field-lengths", action="store_true",
                   help="with --place-field: the field grows with the push length, (L / "
                        "L_ref)^q, q chosen by the held-out likelihood (not in the paper)")
    p.add_argument("--resolution", type=int, default=30, help="heat-map cells per axis")
    p.add_argument("--actions", type=int, default=32, help="heat-map samples per cell")
    args = p.parse_args(argv)
    from push_planner.runs import parallel
    try:   # refused at start-up, before anything is started
        parallel.check_workers(args.workers)
        if args.which in ("study", "all"):
            study_world(args.study_world)
            if args.ray:
                parallel.connect_ray(args.ray)
    except (ValueError, RuntimeError) as exc:
        p.error(str(exc))
    Path(args.out).mkdir(parents=True, exist_ok=True)
    provenance.begin(seeds={"seed": args.seed, "exp2_seeds": list(args.seeds)})
    try:
        if args.which in ("exp1", "all"):
            exp1(args)
        if args.which in ("exp2", "all"):
            exp2(args)
        if args.which in ("exp3", "exp4", "all"):
            folder = Path(args.out) / "exp3"
            folder.mkdir(parents=True, exist_ok=True)
            shared = _exp3_model(args, folder)
            if args.which in ("exp3", "all"):
                exp3(args, shared)
            if args.which in ("exp4", "all"):
                exp4(args, shared)
        if args.which in ("study", "all"):
            study(args)
        say(f"results in {args.out}")
        return 0
    except StepFailed as exc:
        return exc.report("experiments")
    except (TimeoutError, RuntimeError) as exc:
        print(f"experiments: failed: {exc}; logs under {args.out}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
