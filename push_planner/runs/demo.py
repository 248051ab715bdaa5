"""The main job (scripts/demo.sh): data, models, planning and pushing in simulation, with results.

1. Collects random pushes with the simulated Baxter into rosbag2 bags (scripts/collect.sh);
   bags from an earlier run in the same data folder are reused.
2. Trains the E-MDN and the GP on them (push_train; those of the chosen treatments).
3. Starts the graph: sim_node, executor_node, model_server, mppi_node (the paper's Experiment 2
   parameters), and for each forward model (the Box2D baseline, E-MDN, GP) pushes the box from
   the two start poses of Experiment 2 to their goals (Pose 1: same orientation, another
   position; Pose 2: the goal turned 90 degrees anticlockwise).
4. Writes the paper's Table I for this run (Markdown and CSV), one push-sequence figure per run,
   and a short strip of frames of the Baxter pushing rendered by pybullet's headless renderer.
5. Uncertainty-averse pushing in the planar world: random general pushes (any face, contact,
   angle and length; reused like the bags of step 1), the hybrid model on them (the analytic
   push model plus an E-MDN on its residuals), and three runs from one start to a goal (position
   and yaw) across the unpredictable zone, planning general pushes: gamma = 0, Algorithm 1 with
   gamma > 0, and Algorithm 2's waypoints followed with gamma = 0 (push_planner.runs.aversion).
   Writes the paths over the heat map with the zone (aversion.png), every push of every run
   (aversion.json), and says in one line what aversion bought in success, boxes lost and pushes.

Every step says what it does; a failing step stops the graph, names the step and its log, and
exits non-zero. ``--aversion-only`` runs step 5 alone (with its timings.json).
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import logging
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Optional

import numpy as np

from push_common import provenance
from push_common.commands import command_action
from push_common.world_config import WorldConfig
from push_planner.config import MPPIConfig, config_file, mppi_preset, node_parameters
from push_planner.runs.episodes import EpisodeClient, push_lines, table_q, weighted_cost
from push_planner.runs.figures import push_sequence_figure, surface_regions
from push_planner.runs.launching import ROOT, Launcher, exit_on_sigterm, restore_sigint

LOG = logging.getLogger("demo")
#: (a, b) of the box of both simulated worlds: how an executed command reads as an action.
HALF_EXTENTS = WorldConfig().half_extents
#: The planner of Table I (config/table1.yaml: the paper's Experiment 2) and its Q, which
#: weights Table I's error.
TABLE1 = "table1"
Q_TABLE = table_q()
# Experiment 2's two start poses and goals per world. Baxter: 0.42 m apart along the simulated
# arm's reachable box workspace (x 0.55-0.72, y -0.50-0.00: 84 % of its 0.50 m length, as the
# paper's goals lay about 0.7 m apart on the real robot's table), on the line x = 0.56 whose box
# stays clear of the unpredictable zone (x >= 0.64). Planar: clear of its zone (y -0.16..0.16).
POSES = {
    "baxter": {"Pose 1": ((0.56, -0.46, 0.0), (0.56, -0.04, 0.0)),
               "Pose 2": ((0.56, -0.46, 0.0), (0.56, -0.04, np.pi / 2))},
    "planar": {"Pose 1": ((-0.30, -0.30, 0.0), (0.05, -0.30, 0.0)),
               "Pose 2": ((-0.30, -0.30, 0.0), (0.05, -0.30, np.pi / 2))},
}
# Goals outside this [x_min, x_max, y_min, y_max] (m) are refused by mppi_node, per world.
PLANNER_WORKSPACE = {"baxter": [0.40, 1.10, -0.80, 0.40], "planar": [-0.55, 0.55, -0.45, 0.45]}
# The paper's three rows, and the pybullet physics model (the world's own engine with nominal
# friction: nearly an oracle, and slow to query) on request.
TREATMENTS = (("MPPI-Box2D", "box2d"), ("MPPI-E-MDN", "emdn"), ("MPPI-GP", "gp"),
              ("MPPI-Physics", "physics"))
DEFAULT_TREATMENTS = ("box2d", "emdn", "gp")
PAPER = {("MPPI-Box2D", "Pose 1"): (0.800, 0.112, 13), ("MPPI-E-MDN", "Pose 1"): (0.795, 0.057, 8),
         ("MPPI-GP", "Pose 1"): (0.764, 0.255, 12), ("MPPI-Box2D", "Pose 2"): (0.766, 0.097, 12),
         ("MPPI-E-MDN", "Pose 2"): (0.768, 0.079, 8), ("MPPI-GP", "Pose 2"): (0.729, 0.072, 9)}


class StepFailed(Exception):
    """A step of the demo or the experiments failed; ``log`` is where its output went."""

    def __init__(self, step: str, message: str, log: Path | None = None):
        super().__init__(message)
        self.step, self.log = step, log

    def report(self, prog: str) -> int:
        """Say which step failed and where its log is, on stderr; the exit status, 1."""
        print(f"{prog}: step '{self.step}' failed: {self}", file=sys.stderr)
        if self.log:
            print(f"{prog}: its log is {self.log}", file=sys.stderr)
        return 1


def say(msg: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run_logged(step: str, cmd: list, log: Path, timeout: float,
               echo: Optional[str] = None) -> None:
    """Run ``cmd`` in its own process group, output to ``log`` (and the last lines on failure);
    lines that start with ``echo`` (progress lines) are also shown on the terminal."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as fh:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=ROOT,
                                start_new_session=True, text=True, errors="replace")

        def copy():
            for line in proc.stdout:
                fh.write(line)
                fh.flush()
                if echo and line.startswith(echo):
                    say("          " + line[len(echo):].strip())
        copier = threading.Thread(target=copy, name=f"{step}-output", daemon=True)
        copier.start()
        try:
            rc = proc.wait(timeout=timeout)
            copier.join(timeout=10.0)
        except subprocess.TimeoutExpired:
            _stop_group(proc, grace=20.0)
            raise StepFailed(step, f"timed out after {timeout:.0f} s", log) from None
        except BaseException:     # Ctrl-C, or SIGTERM (launching.exit_on_sigterm's SystemExit)
            _stop_group(proc)
            raise
    if rc != 0:
        tail = "".join(log.read_text(errors="replace").splitlines(True)[-8:])
        raise StepFailed(step, f"exit code {rc}:\n{tail}", log)


def _stop_group(proc: subprocess.Popen, grace: float = 30.0) -> None:
    """SIGINT the process group of ``proc`` (its own session), SIGKILL it after ``grace`` s."""
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue


def count_transitions(data_dir: Path) -> int:
    from push_models.dataset import DatasetError, read_transitions
    if not data_dir.exists():
        return 0
    try:
        t, _ = read_transitions([data_dir])
    except DatasetError:
        return 0
    return len(t)


def collect(args, out: Path) -> None:
    data = Path(args.data)
    have = count_transitions(data)
    if have >= args.pushes:
        say(f"step 1/5: reusing {have} pushes already collected in {data}")
        return
    if data.exists():
        stale = data.with_name(data.name + f".incomplete-{int(time.time())}")
        data.rename(stale)
        say(f"step 1/5: {data} held only {have} pushes; moved it to {stale}")
    robot = "Baxter(s)" if args.world == "baxter" else "planar world(s)"
    say(f"step 1/5: collecting {args.pushes} random pushes with {args.workers} simulated "
        f"{robot} into {data} (rosbag2, MCAP)")
    t0 = time.monotonic()
    run_logged("collect", ["bash", str(ROOT / "scripts" / "collect.sh"), "--pushes",
                           str(args.pushes), "--out", str(data), "--workers", str(args.workers),
                           "--seed", str(args.seed), "--world", args.world],
               out / "logs" / "collect.log",
               timeout=args.pushes * 12 + 120, echo="[collect.sh] ")
    say(f"          {count_transitions(data)} transitions in {time.monotonic() - t0:.0f} s")


def train(args, out: Path) -> dict:
    models = {}
    for kind, extra in (("emdn", ["--epochs", str(args.epochs)]), ("gp", [])):
        if kind not in args.treatments:    # only the models Table I plans with
            continue
        path = out / "models" / f"{kind}.pt"
        path.parent.mkdir(parents=True, exist_ok=True)
        say(f"step 2/5: training the {'E-MDN (M=10, 3x20)' if kind == 'emdn' else 'GP'} on "
            f"{args.data}")
        t0 = time.monotonic()
        run_logged(f"train {kind}", [str(ROOT / "install/push_planner/lib/push_planner/push_train"),
                                     "--bags", str(args.data), "--model", kind, "--out",
                                     str(path), "--seed", str(args.seed), "--quiet", *extra],
                   out / "logs" / f"train_{kind}.log", timeout=1800)
        lines = (out / "logs" / f"train_{kind}.log").read_text().splitlines()
        for line in lines[-4:-1]:
            print("          " + line)
        say(f"          {kind} trained in {time.monotonic() - t0:.0f} s -> {path}")
        models[kind] = path
    models["physics"] = "physics"
    models["box2d"] = "box2d"
    return models


def start_graph(args, out: Path) -> Launcher:
    launcher = Launcher(out / "logs")
    launcher.start("sim_node", params={"seed": args.seed, "real_time_factor": 0.0,
                                       "world": args.world})
    launcher.start("executor_node", params={"world": args.world})
    launcher.start("model_server", params={"model_path": "box2d"})
    launcher.start("mppi_node", args=["--ros-args", "--params-file", str(config_file(TABLE1))],
                   params={"push_budget": args.budget, "seed": args.seed,
                           "workspace": PLANNER_WORKSPACE[args.world]})
    return launcher


def planner_text(c: MPPIConfig) -> str:
    """The paper's numbers of a planner, as its text writes them."""
    q = ", ".join(f"{v:g}" for v in c.q_diag)
    return (f"Q = diag({q}), N = {c.num_samples}, T = {c.horizon}, L = {c.decay_steps}, "
            f"h = {c.temperature:g}, rho = {c.rho:g}, dt = {c.dt:g}")


def table1_text() -> str:
    """Table I's planner and its goal rule, in words."""
    p = node_parameters(TABLE1)
    return (f"{planner_text(mppi_preset(TABLE1))}; a run ends when the box is within "
            f"{100 * p['position_tolerance']:g} cm and {p['angle_tolerance']:g} rad of the goal")


def table_measures(r: dict) -> dict:
    """What a Table I row shows beside the cost ratio, which the stopping rule bounds (a run
    that reaches stops at a cost of at most 1.5 x 0.02^2 + 0.01 x 0.2^2 = 0.001): the final
    position error (mm) and yaw error (deg) and, where the paper gives its step count k, the
    final / initial cost after k pushes (the last pose if the run was shorter)."""
    poses, goal = np.asarray(r["poses"], float), np.asarray(r["goal"], float)
    p = PAPER.get((r["treatment"], r["pose"]))
    out = {"final_position_error_mm": 1e3 * float(np.hypot(*(poses[-1, :2] - goal[:2]))),
           "final_yaw_error_deg": math.degrees(abs(math.remainder(poses[-1, 2] - goal[2],
                                                                  2 * math.pi))),
           "paper_steps": None if p is None else int(p[2]), "ratio_at_paper_steps": None}
    if p is not None:
        at = poses[min(int(p[2]), len(poses) - 1)]
        out["ratio_at_paper_steps"] = weighted_cost(at, goal, Q_TABLE) / r["initial_cost"]
    return out


def write_table(rows: list, out: Path) -> str:
    record = provenance.current().record()
    with open(out / "table.csv", "w", newline="") as fh:
        fh.write(provenance.csv_header(record))
        w = csv.writer(fh)
        w.writerow(["treatment", "start_pose", "initial_cost", "final_cost", "final_over_initial",
                    "pushes", "reached", "final_position_error_mm", "final_yaw_error_deg",
                    "over_initial_at_paper_steps", "paper_initial_cost", "paper_final_cost",
                    "paper_final_over_initial", "paper_pushes"])
        for r in rows:
            p = PAPER.get((r["treatment"], r["pose"]), (None, None, None))
            m = table_measures(r)
            w.writerow([r["treatment"], r["pose"], f"{r['initial_cost']:.3f}",
                        f"{r['final_cost']:.3f}", f"{r['final_cost'] / r['initial_cost']:.3f}",
                        r["pushes"], r["reached"], f"{m['final_position_error_mm']:.1f}",
                        f"{m['final_yaw_error_deg']:.1f}",
                        None if m["ratio_at_paper_steps"] is None
                        else f"{m['ratio_at_paper_steps']:.3f}", p[0], p[1],
                        None if p[0] is None else f"{p[1] / p[0]:.3f}", p[2]])
    lines = ["| Treatment | Starting pose | Reached | Steps | Final position error (mm) | "
             "Final yaw error (deg) | Final / initial after the paper's steps | Final / initial "
             "cost | Initial cost | Final cost | Paper: final / initial | Paper: initial / "
             "final / steps |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p = PAPER.get((r["treatment"], r["pose"]))
        m = table_measures(r)
        paper = f"{p[0]:.3f} / {p[1]:.3f} / {p[2]}" if p else "-"
        ratio = f"{p[1] / p[0]:.3f}" if p else "-"
        at_paper = ("-" if m["ratio_at_paper_steps"] is None else
                    f"{m['ratio_at_paper_steps']:.3f} ({m['paper_steps']})")
        lines.append(f"| {r['treatment']} | {r['pose']} | {'yes' if r['reached'] else 'no'} | "
                     f"{r['pushes']} | {m['final_position_error_mm']:.1f} | "
                     f"{m['final_yaw_error_deg']:.1f} | {at_paper} | "
                     f"{r['final_cost'] / r['initial_cost']:.3f} | {r['initial_cost']:.3f} | "
                     f"{r['final_cost']:.3f} | {ratio} | {paper} |")
    table = "\n".join(lines) + "\n"
    provenance.write_markdown(out / "table.md",
        "Table I of this run: cost = (x - x_goal)^T Q (x - x_goal) with Q = diag"
        f"{tuple(Q_TABLE)} (m^2, rad^2); steps = pushes executed. A run stops within 2 cm and "
        "0.2 rad of the goal, where the cost is at most 0.001, so a reached run's final / "
        "initial cost is small whatever the planner: the pushes, the final errors and the cost "
        "after the paper's number of steps are what the rule does not fix (the paper's best "
        "final / initial: 0.072, MPPI-E-MDN Pose 1).\n\n" + table, record)
    return table


def run_episodes(args, out: Path, models: dict, launcher: Launcher) -> list:
    rows = []
    say(f"step 3/5: pushing the box with MPPI (Experiment 2: "
        f"{planner_text(mppi_preset(TABLE1))})")
    with EpisodeClient("demo_client") as client:
        client.pose(timeout=120.0)
        for name, kind in TREATMENTS:
            if kind not in args.treatments:
                continue
            client.set_parameters("model_server", model_path=str(models[kind]))
            for pose_name, (start, goal) in POSES[args.world].items():
                for proc in launcher.processes:
                    if not proc.alive():
                        raise StepFailed("graph", f"{proc.name} died", proc.log_path)
                say(f"          {name}, {pose_name}: from {list(start)} to {list(goal)}")
                ep = client.run(start, goal, timeout=args.budget * 60.0,
                                on_push=push_lines(args.budget, say))
                c0, c1 = weighted_cost(ep.poses[0], goal, Q_TABLE), weighted_cost(
                    ep.poses[-1], goal, Q_TABLE)
                tag = f"{kind}_{pose_name.replace(' ', '').lower()}"
                push_sequence_figure(out / f"pushes_{tag}.png", ep.poses, goal,
                                     rollouts=ep.rollouts, uncertainty=ep.uncertainty,
                                     surface=surface_regions(args.world),
                                     title=f"{name}, {pose_name}: cost {c0:.3f} -> {c1:.3f} in "
                                           f"{ep.pushes} pushes")
                rows.append({"treatment": name, "pose": pose_name, "goal": list(goal),
                             "initial_cost": c0,
                             "final_cost": c1, "pushes": ep.pushes, "attempts": ep.attempts,
                             "reached": ep.reached, "message": ep.message,
                             "poses": ep.poses.tolist(), "seconds": ep.wall_time,
                             "lost": ep.lost, "final_phase": ep.final_phase,
                             "actions": [command_action(r.command, HALF_EXTENTS).tolist()
                                         for r in ep.executed],
                             "push_records": ep.push_records(HALF_EXTENTS)})
                say(f"          {name:<13} {pose_name}: cost {c0:.3f} -> {c1:.3f} in "
                    f"{ep.pushes} pushes ({ep.final_phase}, {ep.wall_time:.0f} s)")
    return rows


def render_strip(args, out: Path, row: dict) -> Path:
    """Frames of the Baxter replaying one run's pushes, from pybullet's headless renderer, as a
    PNG strip and a GIF; pybullet's own output goes to logs/render.log."""
    from push_common.quiet import c_output_to
    # pybullet's banner and URDF warnings go to the log, not the user's terminal
    with c_output_to(out / "logs" / "render.log"):
        from push_sim.render import render_push_strip
        return render_push_strip(out / "baxter_pushing.png", row["poses"][0], row["actions"],
                                 seed=args.seed)


class StepClock:
    """Wall time of the demo's steps: ``with clock("name"): ...`` or ``clock.record(name, s)``."""

    def __init__(self):
        self.seconds: dict = {}

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0 = time.monotonic()
        try:
            yield
        finally:
            self.record(name, time.monotonic() - t0)

    def record(self, name: str, seconds: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + float(seconds)

    def table(self) -> str:
        return "\n".join(f"          {name:<64} {s:7.1f} s" for name, s in self.seconds.items())


def _stop(launcher: Launcher, out: Path) -> None:
    codes = launcher.stop_all()
    bad = {k: v for k, v in codes.items() if v not in (0, None)}
    if bad:
        print(f"demo: nodes exited with {bad}; logs in {out / 'logs'}", file=sys.stderr)


def aversion_run(args, out: Path) -> dict:
    """Step 5: the three planners of push_planner.runs.aversion from one start across the zone."""
    from push_models.dataset import read_transitions
    from push_models.io import load_model
    from push_planner.runs import aversion, parallel, planar_runs
    from push_planner.runs.figures import paths_over_heatmap
    data_dir = Path(args.data).with_name(Path(args.data).name + "_aversion_general")
    say(f"step 5/5: uncertainty-averse pushing in the planar world ({args.aversion_pushes} "
        "general pushes, the hybrid model, three planners)")
    planar_runs.collect(data_dir, args.aversion_pushes, args.workers, args.seed,
                        out / "logs" / "collect_aversion.log", run_logged,
                        lambda m: say("          " + m), through_centre=False)
    data, _ = read_transitions([data_dir])
    provenance.current().add_data([data_dir])
    path = out / "models" / "hybrid_planar.pt"
    t0 = time.monotonic()
    # with a place field, as the study's hybrid: general pushes otherwise hide the zone from
    # the heat map (README, "Forward models"), and Algorithm 2's path has nothing to go round
    planar_runs.train_model_file("hybrid", data, path, args.aversion_epochs, args.seed,
                                 place_field=True, fold_workers=args.workers)
    say(f"          hybrid (analytic + E-MDN M=10, 3x20, {args.aversion_epochs} epochs, place "
        f"field) trained "
        f"on {len(data)} planar pushes "
        f"in {time.monotonic() - t0:.0f} s -> {path}")
    model = load_model(path)
    heat = planar_runs.heatmap(model, 30, 32, args.seed, through_centre=False)
    start, goal = aversion.DEMO_START, aversion.DEMO_GOAL
    common = {"push_budget": args.aversion_budget, "seed": args.seed,
              "position_tolerance": aversion.POSITION_TOLERANCE,
              "angle_tolerance": aversion.ANGLE_TOLERANCE}
    planners = aversion.PLANNERS[:3]   # gamma = 0, Algorithm 1, Algorithm 2 + 1
    # One episode per planner, each on a graph of its own, on --workers graphs at once
    # (push_planner.runs.parallel: each episode starts with /sim/reset_box and the world seed,
    # so its record is the same whatever the number of workers); Algorithm 2's, the longest,
    # first
    chunks = [parallel.Chunk(p.key, p.params_file, p.path_optimiser, dict(common), {},
                             str(out / "logs" / f"aversion_{p.key}"), str(path),
                             tuple(np.asarray(a) for a in heat),
                             (parallel.Episode(p.key, tuple(start), tuple(goal),
                                               world_seed=args.seed, pair=0, seed=args.seed),))
              for p in sorted(planners, key=lambda q: not q.path_optimiser)]
    workers = min(args.workers, len(chunks))
    say(f"          the three planners on {workers} graph{'s' if workers > 1 else ''} at once")
    results = parallel.run_chunks(chunks, workers,
                                  progress=lambda done, total, line: say(f"          {line}"))
    runs = {c.planner: recs[0] for c, recs in zip(chunks, results)}
    waypoints = runs["alg2"].get("waypoints")
    labels = {p.key: p.label for p in planners}
    paths_over_heatmap(out / "aversion.png", *heat,
                       {labels[k]: r["poses"] for k, r in runs.items()}, waypoints=waypoints,
                       start=start, goal=goal, surface=surface_regions(aversion.WORLD),
                       title="Uncertainty-averse pushing across the unpredictable zone")
    provenance.write_json(out / "aversion.json", runs, provenance.current().record())
    say("          " + aversion_line(runs))
    return runs


def aversion_line(runs: dict) -> str:
    """Step 5's one line: what aversion bought, in outcomes the world measured (success within
    2 cm and 0.2 rad, boxes lost, pushes to success or the pushes used, pushes in the zone), for
    gamma = 0 -> Algorithm 1 averse (Algorithm 2)."""
    g0, av, a2 = runs["gamma0"], runs["averse"], runs["alg2"]

    def yes(r):
        return "yes" if r["success"] else "no"

    def pushes(r):
        return r["pushes_to_success"] if r["success"] else r["pushes"]

    def lost(r):
        return "lost" if r.get("lost") else "kept"
    return (f"aversion bought: reached {yes(g0)} -> {yes(av)} (Algorithm 2: {yes(a2)}), box "
            f"{lost(g0)} -> {lost(av)} ({lost(a2)}), pushes {pushes(g0)} -> {pushes(av)} "
            f"({pushes(a2)}), pushes in the zone {g0['pushes_in_zone']} -> "
            f"{av['pushes_in_zone']} ({a2['pushes_in_zone']}); final error "
            f"{1e3 * g0['final_error']:.0f} -> {1e3 * av['final_error']:.0f} mm "
            f"({1e3 * a2['final_error']:.0f})")


def main(argv=None) -> int:
    exit_on_sigterm()  # a terminated run still stops the nodes it started
    restore_sigint()   # and the steps it starts can be stopped with SIGINT
    p = argparse.ArgumentParser(prog="demo.sh", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(ROOT / "results" / "demo"), help="results folder")
    p.add_argument("--data", default=str(ROOT / "data" / "demo"), help="bag folder (reused)")
    p.add_argument("--pushes", type=int, default=160, help="pushes to collect")
    p.add_argument("--workers", type=int, default=2, help="parallel simulations to collect with")
    p.add_argument("--epochs", type=int, default=3000, help="E-MDN epochs (the paper's 3000)")
    p.add_argument("--budget", type=int, default=30, help="push budget per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--world", default="baxter", choices=("baxter", "planar"),
                   help="the simulated world: Baxter, or the planar world with a free pusher")
    p.add_argument("--treatments", nargs="+", default=list(DEFAULT_TREATMENTS),
                   choices=[k for _, k in TREATMENTS], help="forward models to plan with")
    p.add_argument("--aversion-pushes", type=int, default=300,
                   help="step 5: planar pushes to collect (into <data>_aversion, reused); 0 "
                        "leaves the step out")
    p.add_argument("--aversion-budget", type=int, default=60,
                   help="step 5: push budget per run (general pushes of 1-7 cm, position and yaw)")
    p.add_argument("--aversion-epochs", type=int, default=300,
                   help="step 5: the hybrid's E-MDN epochs (300, as the study's hybrid; with "
                        "its place field Algorithm 2's path goes round the zone)")
    p.add_argument("--aversion-only", action="store_true",
                   help="run step 5 alone (the planar world: no Baxter pushes, models or Table I)")
    args = p.parse_args(argv)
    if args.aversion_only and args.aversion_pushes <= 0:
        p.error("--aversion-only needs --aversion-pushes > 0")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run = provenance.begin(seeds={"seed": args.seed}, configs=[config_file(TABLE1)])
    t0 = time.monotonic()
    launcher = None
    clock = StepClock()
    try:
        if not args.aversion_only:  # steps 1-4: the Baxter pushes, models and Table I
            with clock("collection"):
                collect(args, out)
            run.add_data([args.data])
            with clock("training"):
                models = train(args, out)
            say("          starting sim_node, executor_node, model_server and mppi_node")
            with clock("Table I runs"):
                launcher = start_graph(args, out)
                rows = run_episodes(args, out, models, launcher)
            for r in rows:
                clock.record(f"  {r['treatment']}, {r['pose']}", r["seconds"])
            table = write_table(rows, out)
            provenance.write_json(out / "runs.json", {"runs": rows}, provenance.current().record())
            say("step 4/5: results")
            print(table)
            if args.world == "baxter":
                say("          rendering the Baxter replaying the first run's pushes (pybullet, "
                    "headless)")
                with clock("rendering"):
                    render_strip(args, out, rows[0])
            _stop(launcher, out)
            launcher = None
        if args.aversion_pushes > 0:
            with clock("step 5: uncertainty-averse runs (collection, training, 3 runs)"):
                aversion_run(args, out)
        clock.record("total", time.monotonic() - t0)
        provenance.write_json(out / "timings.json", {"seconds": clock.seconds},
                              provenance.current().record())
        say("wall time by step:\n" + clock.table())
        say(f"done in {time.monotonic() - t0:.0f} s. Written to {out}:")
        for f in sorted(out.iterdir()):
            if f.is_file():
                print(f"          {f}")
        return 0
    except StepFailed as exc:
        return exc.report("demo")
    except (TimeoutError, RuntimeError) as exc:
        print(f"demo: step 'push runs' failed: {exc}; node logs are in {out / 'logs'}",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("demo: interrupted", file=sys.stderr)
        return 130
    finally:
        if launcher is not None:
            _stop(launcher, out)


if __name__ == "__main__":
    sys.exit(main())
