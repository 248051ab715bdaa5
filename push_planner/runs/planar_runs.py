"""Planning runs in the planar world on a live graph: the part the experiments and the demo share.

:func:`collect` gathers the planar world's random pushes through the box centre into bags,
:func:`train_emdn` trains an E-MDN on them, :func:`heatmap` builds Experiment 1's heat map
(the one path_optimizer_node builds too), and :func:`run_pairs` starts sim_node, executor_node,
mppi_node (and path_optimizer_node) with a parameter file from ``config/``, pushes the box from
each start to its goal through :class:`push_planner.runs.episodes.EpisodeClient`, stops the graph
and returns one record per run with the measures of :mod:`push_planner.runs.aversion`.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from push_models.base import box_half_extents
from push_planner.runs import aversion
from push_planner.runs.launching import ROOT, Launcher

WORLD = aversion.WORLD
WS = aversion.workspace(WORLD)              # heat-map extent: the collector's box workspace
ZONES = aversion.zone_rectangles(WORLD)
#: Goals outside this [x_min, x_max, y_min, y_max] (m) are refused by mppi_node.
PLANNER_WORKSPACE = [-0.55, 0.55, -0.45, 0.45]
# What the planar world needs beside a paper parameter file: its goals' workspace and pushes
# through the centre (as the paper's data were collected); the heat map's extent and pushes.
PLANAR_MPPI = {"contact_mode": "centre", "workspace": PLANNER_WORKSPACE}
PLANAR_OPTIMISER = {"workspace": list(WS), "through_centre": True}
# The same for general pushes (any face, contact, angle and length): the planner plans all
# three, so it steers the yaw too.
GENERAL_MPPI = {"contact_mode": "free", "workspace": PLANNER_WORKSPACE}
GENERAL_OPTIMISER = {"workspace": list(WS), "through_centre": False}


def collect(data: Path, pushes: int, workers: int, seed: int, log: Path,
            run_logged: Callable, say: Callable = print, through_centre: bool = True) -> Path:
    """Random pushes in the planar world, protocol 'even' (resets anywhere in the workspace),
    through the box centre or (``through_centre`` false) general ones, into bags under
    ``data``; reused when it holds enough."""
    from push_planner.runs.demo import count_transitions
    have = count_transitions(data)
    if have >= pushes:
        say(f"reusing {have} planar pushes in {data}")
        return data
    if data.exists():
        data.rename(data.with_name(data.name + f".incomplete-{int(time.time())}"))
    cmd = ["bash", str(ROOT / "scripts" / "collect.sh"), "--pushes", str(pushes), "--out",
           str(data), "--workers", str(workers), "--seed", str(seed), "--world", WORLD,
           "--protocol", "even"] + (["--through-centre"] if through_centre else [])
    say(f"collecting {pushes} planar pushes "
        f"{'through the box centre' if through_centre else '(general pushes)'} into {data}")
    t0 = time.monotonic()
    run_logged(f"collect {data.name}", cmd, log, timeout=pushes * 12 + 120, echo="[collect.sh] ")
    say(f"{count_transitions(data)} transitions in {time.monotonic() - t0:.0f} s")
    return data


def train_emdn(transitions, path: Path, epochs: int, seed: int,
               hidden: Optional[Sequence[int]] = None, prior_scale: Optional[float] = None):
    """An E-MDN (M = 10, ``hidden`` or 3 x 20, K = 1) trained as push_train trains it
    (:func:`train_model_file`), saved to ``path``; returns the model."""
    return train_model_file("emdn", transitions, path, epochs, seed, hidden, prior_scale)


def train_model_file(kind: str, transitions, path: Path, epochs: Optional[int], seed: int,
                     hidden: Optional[Sequence[int]] = None,
                     prior_scale: Optional[float] = None, place_field: bool = False,
                     fold_workers: int = 1, place_field_lengths: bool = False):
    """``kind`` (push_models.training.KINDS) trained through the one training path as push_train
    trains it: on the seeded training part (push_models.train_cli.SPLIT), calibrated on the
    validation part (or by cross-validation when it is small), saved to ``path``. ``epochs``
    and ``hidden`` are the E-MDN's (emdn, hybrid); ``prior_scale`` an E-MDN's randomized prior
    (0 = the paper's network, None = the default); ``place_field`` a hybrid's variance over the
    table (push_models.place_field), growing with the push length with
    ``place_field_lengths`` (TrainingConfig.place_field_lengths); ``fold_workers`` processes
    train its cross-validation's folds (TrainingConfig.fold_workers: the same model with any
    number)."""
    from push_models.io import save_model
    from push_models.train_cli import SPLIT
    from push_models.training import TrainingConfig, train_model
    train, val, _test = transitions.split(SPLIT, seed=seed)
    ensemble = kind in ("emdn", "hybrid")
    cfg = TrainingConfig(epochs=epochs if ensemble else None, seed=seed,
                         hidden=tuple(hidden) if ensemble and hidden else None,
                         prior_scale=prior_scale if ensemble else None,
                         place_field=place_field and kind == "hybrid",
                         place_field_lengths=place_field_lengths and place_field
                         and kind == "hybrid",
                         fold_workers=fold_workers)
    model, history = train_model(kind, train, cfg, validation=val)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_model(model, path, metadata={"transitions": len(transitions), "seed": seed,
                                      "calibration": history.get("calibration"),
                                      "place_field": history.get("place_field")})
    return model


def heatmap(model, resolution: int, actions: int, seed: int, component: str = "total",
            through_centre: bool = True):
    """Experiment 1's heat map over the workspace: mean over ``actions`` (push, yaw) samples
    (through the box centre, or general pushes), the same in every cell (path_optimizer_node
    builds the same map)."""
    from push_models.heatmap import uncertainty_heatmap
    return uncertainty_heatmap(model, WS[:2], WS[2:], resolution, theta=None,
                               n_actions=actions, rng=np.random.default_rng(seed),
                               component=component, through_centre=through_centre)


def path_numbers(poses, heat, goal) -> dict:
    """The heat map's uncertainty along an executed path [K + 1, 3], its length and final
    position error."""
    from push_planner.path_optimizer import Heatmap
    h = Heatmap(*heat)
    p = np.asarray(poses, float)
    sig = h(p[:, :2])
    return {"summed_uncertainty": float(sig.sum()), "mean_uncertainty": float(sig.mean()),
            "length": float(np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))),
            "final_position_error": float(np.hypot(*(p[-1, :2] - np.asarray(goal)[:2])))}


def record(ep, heat, model, params: dict, budget: int, holes: Sequence[float] = ()) -> dict:
    """One executed run: the study's measures (with the pushes near ``holes``, sim_node's flat
    list, if any), the path's heat-map numbers, poses, planner parameters and the predicted
    sigma-hat of every push."""
    from push_common.commands import command_action
    half = box_half_extents(model)
    actions = [command_action(r.command, half).tolist() for r in ep.executed]
    rects = [tuple(holes[k:k + 4]) for k in range(0, len(holes), 4)]
    rec = aversion.run_measures(ep.poses, actions, ep.goal, model, budget, holes=rects)
    rec.update(path_numbers(ep.poses, heat, ep.goal), reached=ep.reached, lost=ep.lost,
               final_phase=ep.final_phase, push_records=ep.push_records(half),
               attempts=ep.attempts, poses=ep.poses.tolist(), start=ep.start.tolist(),
               goal=ep.goal.tolist(), message=ep.message, seconds=ep.wall_time,
               uncertainty=[float(u) for u in ep.uncertainty], parameters=dict(params))
    return rec


def start_graph(log_dir: Path, model_path, mppi_file: str, mppi_params: dict, seed: int,
                optimiser: bool = False, optimiser_params: Optional[dict] = None,
                through_centre: bool = True, sim_params: Optional[dict] = None) -> Launcher:
    """sim_node (with ``sim_params``, e.g. holes) and executor_node in the planar world;
    mppi_node with ``config/mppi_file`` and ``mppi_params`` over it, planning with the model
    file in-process; with ``optimiser``, path_optimizer_node with the same file's section,
    PLANAR_OPTIMISER, the hazards of ``mppi_params`` and ``optimiser_params``, on the same model
    file."""
    launcher = Launcher(log_dir)
    try:
        launcher.start("sim_node", params={"seed": seed, "real_time_factor": 0.0,
                                           "world": WORLD, **(sim_params or {})})
        launcher.start("executor_node", params={"world": WORLD})
        params_file = ["--ros-args", "--params-file", str(ROOT / "config" / mppi_file)]
        launcher.start("mppi_node", args=params_file,
                       params=dict(mppi_params, model_path=str(model_path)))
        if optimiser:
            base = PLANAR_OPTIMISER if through_centre else GENERAL_OPTIMISER
            # The path keeps out of the hazards the planner is told of (PathOptimizerConfig's
            # hazards)
            known = {k: mppi_params[k] for k in ("hazards", "hazard_margin")
                     if k in mppi_params}
            launcher.start("path_optimizer_node", args=params_file,
                           params=dict(base, **known, **(optimiser_params or {}),
                                       model_path=str(model_path), seed=seed))
    except BaseException:            # a node that failed to start, or a signal: none is left
        launcher.stop_all()
        raise
    return launcher


def run_pairs(log_dir: Path, model_path, model, heat, mppi_file: str, mppi_params: dict,
              pairs, seed: int, optimiser: bool = False, label: str = "",
              say: Callable = print, keep_rollouts: bool = False,
              through_centre: bool = True, world_seeds: Optional[Sequence[int]] = None,
              sim_params: Optional[dict] = None,
              on_record: Optional[Callable[[int, dict], None]] = None,
              optimiser_params: Optional[dict] = None) -> list:
    """Start the graph, push from every (start, goal) of ``pairs`` in turn, stop the graph.
    ``through_centre``: Algorithm 2's heat map of pushes through the centre (else general).
    ``world_seeds``: one per pair, given to /sim/reset_box, so that each run depends on its
    seeds alone; ``sim_params``: sim_node's (holes: counted in the records); ``on_record(i,
    record)`` is called after every run; ``optimiser_params`` path_optimizer_node's over the
    file's.

    Raises RuntimeError when a node dies and TimeoutError when a run does not finish.
    """
    from push_planner.runs.episodes import EpisodeClient, push_lines
    budget = int(mppi_params["push_budget"])
    holes = (sim_params or {}).get("holes", ())
    launcher = start_graph(log_dir, model_path, mppi_file, mppi_params, seed, optimiser,
                           optimiser_params, through_centre=through_centre,
                           sim_params=sim_params)
    records = []
    try:
        with EpisodeClient("planar_runs_client") as client:
            client.pose(timeout=120.0)
            for i, (start, goal) in enumerate(pairs):
                for proc in launcher.processes:
                    if not proc.alive():
                        raise RuntimeError(f"{proc.name} died; its log is {proc.log_path}")
                # Algorithm 2's node must have the goal too, or it plans no path for it
                ep = client.run(start, goal, timeout=budget * 30.0 + 300.0,
                                also_listening=("path_optimizer_node",) if optimiser else (),
                                on_push=push_lines(budget, say, indent=f"{label} {i + 1}: "),
                                world_seed=None if world_seeds is None else world_seeds[i])
                rec = record(ep, heat, model, dict(mppi_params, file=mppi_file), budget,
                             holes=holes)
                if keep_rollouts:
                    rec["rollouts"] = ep.rollouts
                if optimiser:
                    try:
                        rec["waypoints"] = client.waypoints(timeout=10.0).tolist()
                    except TimeoutError:  # recorded, not fatal: the run went without a path
                        rec["waypoints"] = None
                        say(f"{label} {i + 1}/{len(pairs)}: Algorithm 2 published no path")
                records.append(rec)
                if on_record is not None:
                    on_record(i, rec)
                say(f"{label} {i + 1}/{len(pairs)}: {'reached' if rec['reached'] else 'missed'}"
                    f" in {rec['pushes']} pushes, final error {rec['final_error'] * 1e3:.0f} mm,"
                    f" {rec['pushes_in_zone']} pushes in the zone, mean sigma-hat along the path"
                    f" {rec['mean_uncertainty'] * 1e3:.1f} mm ({ep.wall_time:.0f} s)")
    finally:
        launcher.stop_all()
    return records
