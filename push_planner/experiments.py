"""The paper's four experiments in simulation (scripts/experiments.sh).

* exp1: data over the whole table, lesioned three ways; an E-MDN and a GP per lesion; the data
  next to each uncertainty heat map (the paper's lesion figure) and the ratio of the mean
  uncertainty inside the lesioned region to outside it.
* exp2: the demo's Table I over several seeds, with mean and spread.
* exp3: Algorithm 1 with the uncertainty penalty (gamma = 115 for 150 pushes, then 0; the paper's
  Experiment 3 parameters) against gamma = 0, from a start to a goal whose straight line crosses a
  region left out of the training data; both executed paths over the heat map.
* exp4: Algorithm 2's waypoints over the same heat map, followed by MPPI without an uncertainty
  penalty.

Every experiment writes its numbers as JSON and Markdown and its figures as PNG into its folder
under ``--out``, with its seed and parameters.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from push_planner import demo
from push_planner.demo import StepFailed, run_logged, say
from push_planner.episodes import weighted_cost
from push_planner.launching import ROOT, Launcher, exit_on_sigterm, restore_sigint

TABLE_X, TABLE_Y = (0.53, 0.74), (-0.52, 0.02)   # heat-map extent: the box workspace and a margin
LESIONS = {
    "corner": (0.55, 0.62, -0.50, -0.36),
    "centre": (0.60, 0.68, -0.30, -0.18),
    "strip": (0.55, 0.72, -0.10, 0.00),
}
CROSSING = LESIONS["centre"]                      # exp3/exp4: the straight line crosses it
START3, GOAL3 = (0.62, -0.44, 0.0), (0.62, -0.04, 0.0)


def write_results(folder: Path, name: str, data: dict, markdown: str) -> None:
    (folder / f"{name}.json").write_text(json.dumps(data, indent=2, default=float))
    (folder / f"{name}.md").write_text(markdown)
    print(markdown)


def collect_data(args, folder: Path, name: str, cover_evenly: bool) -> Path:
    data = Path(args.data) / name
    have = demo.count_transitions(data)
    if have >= args.pushes:
        say(f"{name}: reusing {have} pushes in {data}")
        return data
    if data.exists():
        data.rename(data.with_name(data.name + f".incomplete-{int(time.time())}"))
    cmd = ["bash", str(ROOT / "scripts" / "collect.sh"), "--pushes", str(args.pushes), "--out",
           str(data), "--workers", str(args.workers), "--seed", str(args.seed)]
    if cover_evenly:
        cmd.append("--cover-evenly")
    say(f"{name}: collecting {args.pushes} pushes into {data}")
    run_logged(f"{name} collect", cmd, folder / "logs" / "collect.log",
               timeout=args.pushes * 12 + 120)
    return data


def train_on(kind, transitions, args, path: Path):
    from push_models.io import save_model
    from push_models.train_cli import SPLIT, train_model
    train, _val, _test = transitions.split(SPLIT, seed=args.seed)
    model, _ = train_model(kind, train, args.epochs if kind == "emdn" else None, args.seed,
                           progress=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_model(model, path, metadata={"transitions": len(transitions), "seed": args.seed})
    return model


def heatmap(model, args, component: str = "total"):
    """The heat map on the table: ``args.actions`` (action, yaw) samples, the same in every cell."""
    from push_models.heatmap import uncertainty_heatmap
    return uncertainty_heatmap(model, TABLE_X, TABLE_Y, args.resolution, theta=None,
                               n_actions=args.actions, rng=np.random.default_rng(args.seed),
                               component=component)


# --- Experiment 1 ---------------------------------------------------------------------------
def exp1(args) -> dict:
    from push_models.dataset import read_transitions
    from push_models.heatmap_cli import region_ratio
    from push_planner.figures import lesion_figure, surface_regions
    folder = Path(args.out) / "exp1"
    folder.mkdir(parents=True, exist_ok=True)
    data_dir = collect_data(args, folder, "exp1", cover_evenly=True)
    data, _ = read_transitions([data_dir])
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
                np.save(folder / f"heatmap_{kind}_{name}{tag}.npy", grid)
                results[name][kind + tag] = region_ratio(grid, xs, ys, [region])
                if kind == "emdn":
                    (rows if component == "total" else rows_epi).append(
                        {"states": kept.states, "next_states": kept.next_states,
                         "regions": [region], "grid": grid, "xs": xs, "ys": ys,
                         "title": f"lesion '{name}'"})
    lesion_figure(folder / "lesions_emdn.png", rows, surface=surface_regions("baxter"))
    lesion_figure(folder / "lesions_emdn_epistemic.png", rows_epi,
                  surface=surface_regions("baxter"))
    md = ["# Experiment 1: uncertainty where data are missing", "",
          f"{len(data)} pushes over the table ({data_dir}; data protocol 'even': resets "
          f"anywhere in the workspace every 10 pushes); seed {args.seed}; E-MDN M=10, 3x20, "
          f"{args.epochs} epochs; heat map: mean sigma-hat over {args.actions} random (action, "
          f"yaw) samples, the same samples in every cell; resolution {args.resolution}.", "",
          "| lesion | region (x0, x1, y0, y1) | removed | uncertainty | E-MDN inside / outside "
          "(mm) | ratio | GP inside / outside (mm) | ratio |", "|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        for tag, label in (("", "total (paper)"), ("_epistemic", "epistemic only")):
            e, g = r["emdn" + tag], r["gp" + tag]
            md.append(f"| {name} | {r['region']} | {r['removed']} | {label} | "
                      f"{e['mean_inside'] * 1e3:.2f} / {e['mean_outside'] * 1e3:.2f} | "
                      f"{e['ratio']:.2f} | {g['mean_inside'] * 1e3:.2f} / "
                      f"{g['mean_outside'] * 1e3:.2f} | {g['ratio']:.2f} |")
    md += ["", "Target: ratio >= 2 (the lesioned region at least twice as uncertain). Figures: "
           "lesions_emdn.png (total sigma-hat, as the paper), lesions_emdn_epistemic.png (the "
           "ensemble's disagreement alone)."]
    out = {"experiment": 1, "seed": args.seed, "epochs": args.epochs, "pushes": len(data),
           "world": "baxter", "protocol": "even", "lesions": results}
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
        run_args.budget, run_args.treatments = args.budget, list(demo.DEFAULT_TREATMENTS)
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
    md = ["# Experiment 2: Table I over seeds", "", f"seeds {list(seeds)}; Q = diag(1.5, "
          "1.5, 0.01), N = 150, T = 2, L = 20, h = 1, rho = 1, dt = 0.05; a run ends when the "
          "box is within 2 cm and 0.2 rad of the goal (reached) or after the push budget.", "",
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


# --- Experiments 3 and 4 ------------------------------------------------------------------------
def _uncertain_model(args, folder: Path):
    from push_models.dataset import read_transitions
    data_dir = collect_data(args, folder, "exp1", cover_evenly=True)
    data, _ = read_transitions([data_dir])
    kept, removed = data.lesion([CROSSING])
    path = folder / "models" / "emdn_crossing.pt"
    say(f"training the E-MDN on {len(kept)} pushes with {CROSSING} left out ({removed} removed)")
    model = train_on("emdn", kept, args, path)
    grid, xs, ys = heatmap(model, args)
    return path, (grid, xs, ys)


def _path_numbers(poses, heat, goal) -> dict:
    from push_planner.path_optimizer import Heatmap
    h = Heatmap(*heat)
    p = np.asarray(poses, float)
    sig = h(p[:, :2])
    return {"summed_uncertainty": float(sig.sum()), "mean_uncertainty": float(sig.mean()),
            "length": float(np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))),
            "final_position_error": float(np.hypot(*(p[-1, :2] - np.asarray(goal)[:2]))),
            "pushes": len(p) - 1}


def _path_run(ep, heat, params) -> dict:
    """One executed path of Experiment 3 or 4: its numbers, poses and planner parameters."""
    return dict(_path_numbers(ep.poses, heat, GOAL3), reached=ep.reached, attempts=ep.attempts,
                poses=ep.poses.tolist(), message=ep.message,
                parameters={k: v for k, v in params.items() if k != "file"})


def _run_graph(args, folder, model_path, planner_params, optimiser: bool = False):
    launcher = Launcher(folder / "logs")
    launcher.start("sim_node", params={"seed": args.seed, "real_time_factor": 0.0})
    launcher.start("executor_node")
    launcher.start("model_server", params={"model_path": str(model_path)})
    launcher.start("mppi_node", args=["--ros-args", "--params-file",
                                      str(ROOT / "config" / planner_params["file"])],
                   params={k: v for k, v in planner_params.items() if k != "file"})
    if optimiser:
        launcher.start("path_optimizer_node", args=["--ros-args", "--params-file",
                                                    str(ROOT / "config" / "experiment4.yaml")],
                       params={"workspace": [TABLE_X[0], TABLE_X[1], TABLE_Y[0], TABLE_Y[1]],
                               "resolution": 0.01, "seed": args.seed,
                               "smoothness_weight": args.smoothness})
    return launcher


# Experiment 2's planner (its Q, N, L, rho; h from --h-sim), which reaches goals on this arm
EXP2_PLANNER = {"q_diag": [1.5, 1.5, 0.01], "num_samples": 150, "decay_steps": 20, "rho": 1.0}


def exp3(args, shared=None) -> dict:
    from push_planner.episodes import EpisodeClient
    from push_planner.figures import paths_over_heatmap, surface_regions
    folder = Path(args.out) / "exp3"
    folder.mkdir(parents=True, exist_ok=True)
    model_path, heat = shared or _uncertain_model(args, folder)
    runs = {}
    common = {"file": "experiment3.yaml", "push_budget": args.budget, "seed": args.seed,
              "position_tolerance": 0.03, "angle_tolerance": 3.14}
    # (label, planner parameters, the label of the gamma = 0 run it is compared with)
    paper, paper0 = "paper: gamma 115 for 150 pushes, h 2", "paper: gamma 0, h 2"
    variants = [(paper, dict(common), paper0), (paper0, dict(common, gamma=0.0), None)]
    if args.gamma_sim > 0:
        # The paper's gamma = 115 and h = 2 were set for its Box2D world's units. Here sigma-hat
        # is in metres (a few mm to cm) while a push changes the goal cost by ~0.01, so 115 sigma
        # swamps the goal term; Q = diag(0.5, 0.5, 0.5) weighs a radian like half a metre (the
        # paper's box was pushed at its centre of rotation and did not turn; ours turns), so the
        # planner trades position for orientation; and N = 10 samples with L = 0 and rho = 2
        # (perturbations of sd 3.2 on unit actions) push in nearly random directions. The scaled
        # pair plans as in Experiment 2 (which reaches goals on this arm) with a gamma for metres.
        scaled = f"Exp. 2 planner, gamma {args.gamma_sim:g} for 150 pushes"
        scaled0 = "Exp. 2 planner, gamma 0"
        planner = dict(common, **EXP2_PLANNER, temperature=float(args.h_sim))
        variants += [(scaled, dict(planner, gamma=float(args.gamma_sim)), scaled0),
                     (scaled0, dict(planner, gamma=0.0), None)]
    for label, params, _ in variants:
        say(f"exp3: {label}")
        launcher = _run_graph(args, folder, model_path, params)
        try:
            with EpisodeClient("exp3_client") as client:
                client.pose(timeout=120.0)
                ep = client.run(START3, GOAL3, timeout=args.budget * 30.0)
        finally:
            launcher.stop_all()
        runs[label] = _path_run(ep, heat, params)
    paths_over_heatmap(folder / "exp3_paths.png", *heat,
                       {k: v["poses"] for k, v in runs.items()}, start=START3, goal=GOAL3,
                       title="Experiment 3: uncertainty-averse MPPI (Algorithm 1)",
                       surface=surface_regions("baxter"))
    out = {"experiment": 3, "seed": args.seed, "world": "baxter", "protocol": "even",
           "start": START3, "goal": GOAL3,
           "lesion": CROSSING, "parameters": "config/experiment3.yaml", "runs": runs}
    write_results(folder, "exp3", out, _paths_md("Experiment 3", runs,
                                                 {k: b for k, _, b in variants if b}))
    return out


def exp4(args, shared=None) -> dict:
    from push_planner.episodes import EpisodeClient
    from push_planner.figures import paths_over_heatmap, surface_regions
    folder = Path(args.out) / "exp4"
    folder.mkdir(parents=True, exist_ok=True)
    model_path, heat = shared or _uncertain_model(args, folder)
    runs, waypoints = {}, None
    common = {"file": "experiment4.yaml", "push_budget": args.budget, "seed": args.seed,
              "position_tolerance": 0.03, "angle_tolerance": 3.14}
    if args.h_sim > 0:  # plan as exp3's scaled pair (Experiment 2's sampling, which works here)
        common.update(EXP2_PLANNER, temperature=float(args.h_sim))
    for label, optimiser in (("Algorithm 2 waypoints", True), ("straight (no waypoints)", False)):
        say(f"exp4: {label}")
        params = dict(common) if optimiser else dict(common, wait_for_waypoints=0.0)
        launcher = _run_graph(args, folder, model_path, params, optimiser=optimiser)
        try:
            with EpisodeClient("exp4_client") as client:
                client.pose(timeout=120.0)
                ep = client.run(START3, GOAL3, timeout=args.budget * 30.0 + 300.0)
                if optimiser:
                    waypoints = client.waypoints(timeout=10.0)
        finally:
            launcher.stop_all()
        runs[label] = _path_run(ep, heat, params)
    paths_over_heatmap(folder / "exp4_paths.png", *heat,
                       {k: v["poses"] for k, v in runs.items()}, waypoints=waypoints,
                       start=START3, goal=GOAL3, title="Experiment 4: Algorithm 2 + MPPI",
                       surface=surface_regions("baxter"))
    out = {"experiment": 4, "seed": args.seed, "world": "baxter", "protocol": "even",
           "start": START3, "goal": GOAL3,
           "lesion": CROSSING, "parameters": "config/experiment4.yaml",
           "waypoints": None if waypoints is None else waypoints.tolist(), "runs": runs}
    write_results(folder, "exp4", out, _paths_md("Experiment 4", runs, {
        "Algorithm 2 waypoints": "straight (no waypoints)"}))
    return out


def _paths_md(title, runs, baselines: dict) -> str:
    """The table of executed paths; ``baselines``: run label -> the label it is compared with."""
    md = [f"# {title}", "", f"start {START3}, goal {GOAL3}; the region {CROSSING} was left out "
          "of the training data; uncertainty = the heat map (mean sigma-hat over random actions) "
          "at every pose of the executed path.", "", "| run | summed uncertainty (m) | mean (mm)"
          " | length (m) | pushes (attempts) | final error (m) | reached |",
          "|---|---|---|---|---|---|---|"]
    for k, v in runs.items():
        md.append(f"| {k} | {v['summed_uncertainty']:.4f} | {v['mean_uncertainty'] * 1e3:.2f} |"
                  f" {v['length']:.3f} | {v['pushes']} ({v.get('attempts', '?')}) | "
                  f"{v['final_position_error']:.3f} | {'yes' if v['reached'] else 'no'} |")
    md.append("")
    for k, baseline in baselines.items():
        base = runs[baseline]["mean_uncertainty"]
        v = runs[k]
        if base > 0:
            below = 100 * (1 - v["mean_uncertainty"] / base)
            ok = below >= 30 and v["reached"]
            md.append(f"- {k}: mean uncertainty {below:.0f}% below {baseline}'s; "
                      f"{'reached' if v['reached'] else 'did not reach'} the goal (target: >= 30% "
                      f"below while reaching the goal: {'met' if ok else 'not met'}).")
    return "\n".join(md) + "\n"


def main(argv=None) -> int:
    restore_sigint()
    exit_on_sigterm()  # a terminated run still stops the nodes it started
    p = argparse.ArgumentParser(prog="experiments.sh", description=__doc__.split("\n\n")[0])
    p.add_argument("which", choices=("exp1", "exp2", "exp3", "exp4", "all"))
    p.add_argument("--out", default=str(ROOT / "results" / "experiments"))
    p.add_argument("--data", default=str(ROOT / "data"))
    p.add_argument("--pushes", type=int, default=300)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--epochs", type=int, default=1000)
    p.add_argument("--budget", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--resolution", type=int, default=30)
    p.add_argument("--actions", type=int, default=32)
    p.add_argument("--gamma-sim", type=float, default=2.0,
                   help="exp3: a second pair of runs (this gamma and 0) with Experiment 2's "
                        "planner and a gamma for this world's metres, beside the paper's pair; 0 "
                        "leaves it out")
    p.add_argument("--h-sim", type=float, default=1.0,
                   help="exp3's second pair and exp4 plan with Experiment 2's planner (Q = diag("
                        "1.5, 1.5, 0.01), N = 150, L = 20, rho = 1) and this h; 0: exp4 keeps "
                        "config/experiment4.yaml")
    p.add_argument("--smoothness", type=float, default=1.0,
                   help="Algorithm 2's optional smoothness weight (0 = the paper's cost)")
    args = p.parse_args(argv)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    try:
        if args.which in ("exp1", "all"):
            exp1(args)
        if args.which in ("exp2", "all"):
            exp2(args)
        shared = None
        if args.which in ("exp3", "exp4", "all"):
            folder = Path(args.out) / "exp3"
            folder.mkdir(parents=True, exist_ok=True)
            shared = _uncertain_model(args, folder)
        if args.which in ("exp3", "all"):
            exp3(args, shared)
        if args.which in ("exp4", "all"):
            exp4(args, shared)
        say(f"results in {args.out}")
        return 0
    except StepFailed as exc:
        print(f"experiments: step '{exc.step}' failed: {exc}", file=sys.stderr)
        if exc.log:
            print(f"experiments: its log is {exc.log}", file=sys.stderr)
        return 1
    except (TimeoutError, RuntimeError) as exc:
        print(f"experiments: failed: {exc}; logs under {args.out}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
