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
from push_planner.launching import ROOT, Launcher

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


def heatmap(model, args):
    from push_models.heatmap import uncertainty_heatmap
    return uncertainty_heatmap(model, TABLE_X, TABLE_Y, args.resolution, theta=None,
                               n_actions=args.actions, rng=np.random.default_rng(args.seed))


# --- Experiment 1 ---------------------------------------------------------------------------
def exp1(args) -> dict:
    from push_models.dataset import read_transitions
    from push_models.heatmap_cli import region_ratio
    from push_planner.figures import lesion_figure
    folder = Path(args.out) / "exp1"
    folder.mkdir(parents=True, exist_ok=True)
    data_dir = collect_data(args, folder, "exp1", cover_evenly=True)
    data, _ = read_transitions([data_dir])
    results, rows = {}, []
    for name, region in LESIONS.items():
        kept, removed = data.lesion([region])
        results[name] = {"region": region, "removed": removed, "kept": len(kept)}
        for kind in ("emdn", "gp"):
            say(f"exp1: {kind} on the data lesioned at {name} {region} ({removed} removed)")
            model = train_on(kind, kept, args, folder / "models" / f"{kind}_{name}.pt")
            grid, xs, ys = heatmap(model, args)
            np.save(folder / f"heatmap_{kind}_{name}.npy", grid)
            results[name][kind] = region_ratio(grid, xs, ys, [region])
            if kind == "emdn":
                rows.append({"states": kept.states, "next_states": kept.next_states,
                             "regions": [region], "grid": grid, "xs": xs, "ys": ys,
                             "title": f"lesion '{name}'"})
    lesion_figure(folder / "lesions_emdn.png", rows)
    md = ["# Experiment 1: uncertainty where data are missing", "",
          f"{len(data)} pushes over the table ({data_dir}); seed {args.seed}; E-MDN M=10, 3x20, "
          f"{args.epochs} epochs; heat map: mean sigma-hat over {args.actions} random actions "
          f"and random yaw per cell.", "",
          "| lesion | region (x0, x1, y0, y1) | removed | E-MDN inside / outside (mm) | ratio "
          "| GP inside / outside (mm) | ratio |", "|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        e, g = r["emdn"], r["gp"]
        md.append(f"| {name} | {r['region']} | {r['removed']} | {e['mean_inside'] * 1e3:.2f} / "
                  f"{e['mean_outside'] * 1e3:.2f} | {e['ratio']:.2f} | "
                  f"{g['mean_inside'] * 1e3:.2f} / {g['mean_outside'] * 1e3:.2f} | "
                  f"{g['ratio']:.2f} |")
    md += ["", "Target: ratio >= 2 (the lesioned region at least twice as uncertain). Figure: "
           "lesions_emdn.png"]
    out = {"experiment": 1, "seed": args.seed, "epochs": args.epochs, "pushes": len(data),
           "lesions": results}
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
        run_args.budget, run_args.treatments = args.budget, ["physics", "emdn", "gp"]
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
    md = ["# Experiment 2: Table I over seeds", "", f"seeds {list(args.seeds)}; Q = diag(1.5, "
          "1.5, 0.01), N = 150, T = 2, L = 20, h = 1, rho = 1, dt = 0.05.", "",
          "| Treatment | Pose | final cost mean +- sd | pushes mean +- sd | reached | paper final "
          "/ steps |", "|---|---|---|---|---|---|"]
    for name, _ in demo.TREATMENTS:
        for pose in demo.POSES:
            rs = [r for r in all_rows if r["treatment"] == name and r["pose"] == pose]
            if not rs:
                continue
            fc = np.array([r["final_cost"] for r in rs])
            pu = np.array([r["pushes"] for r in rs])
            p = demo.PAPER[(name, pose)]
            md.append(f"| {name} | {pose} | {fc.mean():.3f} +- {fc.std():.3f} | {pu.mean():.1f}"
                      f" +- {pu.std():.1f} | {sum(r['reached'] for r in rs)}/{len(rs)} | "
                      f"{p[1]:.3f} / {p[2]} |")
    out = {"experiment": 2, "seeds": list(args.seeds), "runs": all_rows}
    write_results(folder, "exp2", out, "\n".join(md) + "\n")
    return out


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


def exp3(args, shared=None) -> dict:
    from push_planner.episodes import EpisodeClient
    from push_planner.figures import paths_over_heatmap
    folder = Path(args.out) / "exp3"
    folder.mkdir(parents=True, exist_ok=True)
    model_path, heat = shared or _uncertain_model(args, folder)
    runs = {}
    common = {"file": "experiment3.yaml", "push_budget": args.budget, "seed": args.seed,
              "position_tolerance": 0.03, "angle_tolerance": 3.14}
    for label, params in (("gamma 115 for 150 pushes", dict(common)),
                          ("gamma 0", dict(common, gamma=0.0))):
        say(f"exp3: {label}")
        launcher = _run_graph(args, folder, model_path, params)
        try:
            with EpisodeClient("exp3_client") as client:
                client.pose(timeout=120.0)
                ep = client.run(START3, GOAL3, timeout=args.budget * 30.0)
        finally:
            launcher.stop_all()
        runs[label] = dict(_path_numbers(ep.poses, heat, GOAL3), reached=ep.reached,
                           poses=ep.poses.tolist(), message=ep.message)
    paths_over_heatmap(folder / "exp3_paths.png", *heat,
                       {k: v["poses"] for k, v in runs.items()}, start=START3, goal=GOAL3,
                       title="Experiment 3: uncertainty-averse MPPI (Algorithm 1)")
    out = {"experiment": 3, "seed": args.seed, "start": START3, "goal": GOAL3,
           "lesion": CROSSING, "parameters": "config/experiment3.yaml", "runs": runs}
    write_results(folder, "exp3", out, _paths_md("Experiment 3", runs, "gamma 0"))
    return out


def exp4(args, shared=None) -> dict:
    from push_planner.episodes import EpisodeClient
    from push_planner.figures import paths_over_heatmap
    folder = Path(args.out) / "exp4"
    folder.mkdir(parents=True, exist_ok=True)
    model_path, heat = shared or _uncertain_model(args, folder)
    runs, waypoints = {}, None
    common = {"file": "experiment4.yaml", "push_budget": args.budget, "seed": args.seed,
              "position_tolerance": 0.03, "angle_tolerance": 3.14}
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
        runs[label] = dict(_path_numbers(ep.poses, heat, GOAL3), reached=ep.reached,
                           poses=ep.poses.tolist(), message=ep.message)
    paths_over_heatmap(folder / "exp4_paths.png", *heat,
                       {k: v["poses"] for k, v in runs.items()}, waypoints=waypoints,
                       start=START3, goal=GOAL3, title="Experiment 4: Algorithm 2 + MPPI")
    out = {"experiment": 4, "seed": args.seed, "start": START3, "goal": GOAL3,
           "lesion": CROSSING, "parameters": "config/experiment4.yaml",
           "waypoints": None if waypoints is None else waypoints.tolist(), "runs": runs}
    write_results(folder, "exp4", out, _paths_md("Experiment 4", runs,
                                                 "straight (no waypoints)"))
    return out


def _paths_md(title, runs, baseline) -> str:
    md = [f"# {title}", "", f"start {START3}, goal {GOAL3}; the region {CROSSING} was left out "
          "of the training data.", "", "| run | summed uncertainty (m) | mean (mm) | length (m) "
          "| pushes | final error (m) | reached |", "|---|---|---|---|---|---|---|"]
    for k, v in runs.items():
        md.append(f"| {k} | {v['summed_uncertainty']:.4f} | {v['mean_uncertainty'] * 1e3:.2f} |"
                  f" {v['length']:.3f} | {v['pushes']} | {v['final_position_error']:.3f} | "
                  f"{'yes' if v['reached'] else 'no'} |")
    base = runs[baseline]["mean_uncertainty"]
    for k, v in runs.items():
        if k != baseline and base > 0:
            md.append(f"\n{k}: mean uncertainty {100 * (1 - v['mean_uncertainty'] / base):.0f}% "
                      f"below {baseline} (target: >= 30% while reaching the goal).")
    return "\n".join(md) + "\n"


def main(argv=None) -> int:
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
