"""Bench: the MPPI control step through the graph against the same step in-process.

Run: ``. scripts/env.sh && python bench/bench_graph_planning.py [--pushes 8] [--json F]``

Starts sim_node and executor_node (the planar world, as fast as it runs), model_server serving
an untrained E-MDN of the paper's size (M = 10, 3 x 20; its weights do not change the cost of a
call) and, one after the other, mppi_node with each model source:

* ``file``: the planner's own ``model_path`` (the in-process reference inside the node);
* ``mirror`` (the default): model_server's file loaded in-process by the planner;
* ``service``: every one of the T (L + 1) model calls per step over ``/forward_model/predict``.

Each planner pushes the box ``--pushes`` times towards a far goal; the step time is
PlannerStatus.plan_time of every push after the first (median). The same step is also timed in
this process before the graph starts (MPPI.step on the loaded file, no ROS, nothing else
running), and every row is printed as a ratio to it,
measured in the same run, at the paper's setting (N = 150, T = 2, L = 20) and at N = 1000,
T = 10 (L = 20).

The goal's route (``--route-rounds``, at the paper's setting, model source mirror): one
mppi_node takes goals in turn from the ``/push_box`` action and from ``/goal_pose``; the cost
of a push is the time from one ``pushing`` status to the next (PlannerStatus stamps: planning,
the push, its result and every message in between), median over the pushes after the first of
each goal. Target: the action within 10 % of /goal_pose.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import median_call_seconds, write_json
from push_models.base import set_torch_threads
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.io import load_model, save_model
from push_planner.config import MPPIConfig
from push_planner.mppi import MPPI
from push_planner.runs.launching import Launcher, exit_on_sigterm

START, GOAL = (-0.30, 0.0, 0.0), (0.40, 0.30, 0.0)  # planar world; far: never reached
SETTINGS = {"paper N=150 T=2 L=20": {"num_samples": 150, "horizon": 2, "decay_steps": 20},
            "N=1000 T=10 L=20": {"num_samples": 1000, "horizon": 10, "decay_steps": 20}}
SOURCES = ("file", "mirror", "service")
ROUTES = ("action", "topic")
#: The action may cost at most this much more per push than /goal_pose.
ROUTE_TARGET = 1.10


def in_process_step(path: str, params: dict) -> float:
    """Median seconds of one MPPI.step with the file loaded here (no ROS)."""
    mppi = MPPI(load_model(path), MPPIConfig(**params))
    return median_call_seconds(lambda: mppi.step(START, GOAL), min_repeats=5, budget_s=3.0)[0]


def graph_steps(launcher, client, path: str, source: str, params: dict, pushes: int) -> list:
    """PlannerStatus.plan_time of every push of one mppi_node with model source ``source``."""
    node = dict(params, push_budget=pushes, result_timeout=60.0, publish_rollouts=False,
                workspace=[-0.6, 0.6, -0.5, 0.5], position_tolerance=0.001)
    if source == "file":
        node["model_path"] = path
    else:
        node["model_source"] = source
    proc = launcher.start("mppi_node", params=node, name=f"mppi_node_{source}")
    try:
        if source == "mirror" and not client.status_seen(
                lambda m: m.model.startswith("mirror "), 60.0):
            raise RuntimeError("mppi_node did not mirror the served model: " + proc.log()[-800:])
        episode = client.run(START, GOAL, timeout=pushes * 120.0 + 120.0,
                             planner=f"mppi_node_{source}")
        if len(episode.plan_times) < 2:
            raise RuntimeError(f"{source}: {len(episode.plan_times)} pushes ({episode.message})")
        return episode.plan_times
    finally:
        proc.stop()


def push_cycles(episode_statuses: list) -> list:
    """Seconds between consecutive ``pushing`` statuses (their stamps), the first left out."""
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in episode_statuses]
    return [b - a for a, b in zip(stamps, stamps[1:])][1:]


def route_cycles(launcher, client, path: str, params: dict, pushes: int, rounds: int) -> dict:
    """Per-push cycle times of one mirroring mppi_node, goals alternately through the action
    and on /goal_pose: {route: [s, ...]}."""
    node = dict(params, push_budget=pushes, result_timeout=60.0, publish_rollouts=False,
                workspace=[-0.6, 0.6, -0.5, 0.5], position_tolerance=0.001)
    proc = launcher.start("mppi_node", params=node, name="mppi_node_routes")
    cycles: dict = {r: [] for r in ROUTES}
    try:
        if not client.status_seen(lambda m: m.model.startswith("mirror "), 60.0):
            raise RuntimeError("mppi_node did not mirror the served model: " + proc.log()[-800:])
        for _ in range(rounds):
            for route in ROUTES:
                seen: list = []
                client.run(START, GOAL, timeout=pushes * 120.0 + 120.0,
                           planner="mppi_node_routes", via=route, on_push=seen.append)
                cycles[route] += push_cycles(seen)
        return cycles
    finally:
        proc.stop()


def main(argv=None) -> int:
    exit_on_sigterm()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pushes", type=int, default=8, help="pushes per planner (default 8)")
    p.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    p.add_argument("--route-rounds", type=int, default=2,
                   help="goals per route for the action-versus-/goal_pose row (0: none)")
    p.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = p.parse_args(argv)
    if args.pushes < 2:
        p.error("--pushes must be at least 2 (the first push is a warm-up)")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
    set_torch_threads()
    from push_planner.runs.episodes import EpisodeClient
    tmp = tempfile.TemporaryDirectory()
    path = str(Path(tmp.name) / "emdn.pt")
    save_model(EnsembleMDN(EMDNConfig()), path)
    launcher = Launcher(Path(tmp.name) / "logs")
    numbers: dict = {"model": "untrained E-MDN M=10 3x20", "pushes": args.pushes, "rows": {}}
    # The in-process reference first, with nothing else running (the client node below spins
    # /box/pose callbacks in this process, which would slow it).
    refs = {label: in_process_step(path, SETTINGS[label]) for label in args.settings}
    try:
        launcher.start("sim_node", params={"real_time_factor": 0.0, "world": "planar",
                                           "noise": False})
        launcher.start("executor_node", params={"world": "planar"})
        launcher.start("model_server", params={"model_path": path, "stats_period": 0.0})
        with EpisodeClient("bench_graph_planning") as client:
            client.pose(timeout=120.0)
            # every node up (model_server has loaded torch and the file) before the first planner
            from push_interfaces.srv import PredictPush
            if not client.node.create_client(PredictPush, "/forward_model/predict") \
                    .wait_for_service(timeout_sec=120.0):
                raise RuntimeError("model_server did not come up")
            for label in args.settings:
                params = SETTINGS[label]
                ref = refs[label]
                row = {"in-process (bench, no ROS)": {"median_ms": ref * 1e3, "ratio": 1.0}}
                print(f"{label}: in-process MPPI.step {ref * 1e3:.1f} ms")
                for source in SOURCES:
                    times = graph_steps(launcher, client, path, source, params, args.pushes)
                    med = statistics.median(times[1:])
                    row[f"mppi_node, {source}"] = {"median_ms": med * 1e3, "ratio": med / ref,
                                                   "pushes": len(times)}
                    print(f"  mppi_node, model_source {source:<8}: median {med * 1e3:8.1f} ms "
                          f"= {med / ref:5.2f}x in-process ({len(times)} pushes)")
                numbers["rows"][label] = row
            first = args.settings[0]
            if args.route_rounds > 0:
                cycles = route_cycles(launcher, client, path, SETTINGS[first], args.pushes,
                                      args.route_rounds)
                med = {r: statistics.median(c) for r, c in cycles.items()}
                ratio = med["action"] / med["topic"]
                numbers["goal_route"] = {
                    "setting": first, "rounds": args.route_rounds,
                    "push_cycle_ms": {r: m * 1e3 for r, m in med.items()},
                    "pushes": {r: len(c) for r, c in cycles.items()},
                    "ratio_action_to_topic": ratio, "target": ROUTE_TARGET,
                    "target_met": ratio <= ROUTE_TARGET}
                print(f"{first}: a push through the /push_box action {med['action'] * 1e3:.1f} ms,"
                      f" on /goal_pose {med['topic'] * 1e3:.1f} ms: {ratio:.3f}x "
                      f"(target <= {ROUTE_TARGET:.2f}x: "
                      f"{'met' if ratio <= ROUTE_TARGET else 'MISSED'})")
        write_json(args.json, numbers)
        return 0
    finally:
        launcher.stop_all()
        tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
