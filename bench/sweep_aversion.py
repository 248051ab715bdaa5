"""The recorded sweep that chooses the averse planner's gamma and horizon in the planar world.

Episodes in-process (push_sim.direct: the executor's push planning and the world's physics; the
planner is push_planner.mppi.MPPI with the parameter file's settings and gamma schedule, as
mppi_node runs it), general pushes planned with a model file (the hybrid of the demo or the
study). The start/goal pairs are push_planner.runs.aversion.crossing_pairs of ``--pair-seed``
(default 100): the study and the demo draw theirs from seeds 0-2 and the fixed demo pair, so the
sweep's pairs are other draws of the same distribution (disjoint with probability 1; the script
checks that no pair has both its start and its goal within 1 mm of those of one of the first
100 pairs of a study seed).

Per (gamma, horizon, MPPI's temperature h: ``--temperatures``, default the parameter
file's): success (within 2 cm and 0.2 rad inside the push budget), boxes lost,
pushes to success, final error, pushes in the zone. The table is a result file (JSON with
provenance, and Markdown): the planner files quote it.

With ``--hazard`` the world is the planar hazard world (a hole beside the zone,
push_common.world_config.PLANAR_HAZARD_HOLE) and the planner knows the hole (MPPIConfig.hazards);
with ``--hazard-unmapped`` the same world, its hole on no planner's map (the study world
``hazard_unmapped``: only a box that falls in tells of it).
With ``--unseen`` the runs are measured against the planar unseen world's region
(PLANAR_UNSEEN_SURFACE: the pushes into it and their outcomes outside 2 sigma; the physics is the
planar world's, the region is what the model's training data left out).

``--uncertainty epistemic`` is a trial beyond the paper: the sigma-hat in the running cost is the
model's epistemic part alone (Prediction.sigma_epistemic, through ``predict``, not the lean
path) instead of the total (the paper's Eq. ensemble_variance). It asks whether weighing only the
lack of data keeps the box out of a region without data; the planner nodes weigh the total.
``--uncertainty place`` (a trial too, for a hybrid with a place field) weighs the part of the
variance that the place field and the data coverage add at the push's start (what held-out
errors show at a place beyond the model's own, push_models.place_field), not the network's
variance, which follows the push more than the place.

Run: ``python bench/sweep_aversion.py --model FILE [--gammas 0 5 20 100] [--horizons 2 8]
[--temperatures 1 10] [--pairs 10] [--hazard | --hazard-unmapped | --unseen]
[--uncertainty total|epistemic] [--json out.json] [--markdown out.md] [--figure out.png]``
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import write_json
from push_common import provenance

LOG = logging.getLogger("sweep_aversion")
STUDY_SEEDS = (0, 1, 2)
#: Pairs of each study seed the sweep's are checked against: more than any study draws (the
#: first n of a seed's draw are the same whatever n, push_planner.runs.aversion.crossing_pairs)
STUDY_PAIRS_CHECKED = 100
#: A sweep pair whose start and goal both lie this near (m) a study pair's is that pair
SAME_PAIR = 0.001


def episode(world, kin, ws, plan, mppi, start, goal, budget: int, model=None,
            unseen=()) -> dict:
    """One in-process episode: reset to ``start``, push towards ``goal`` until reached, lost or
    the budget is used up. Returns the aversion measures with ``lost`` (and, in a world with
    holes, the pushes near them; with ``model``, the outcomes outside its 2 sigma; with
    ``unseen`` rectangles, the pushes into them)."""
    from push_planner.runs import aversion
    from push_sim.collection import STATUS_BOX_OFF_TABLE, STATUS_SUCCESS
    from push_sim.direct import push_once
    world.reset_box(start)
    mppi.reset(seed=0)
    x = world.box_pose()
    poses, actions, lost = [x.copy()], [], False
    for _ in range(budget):
        a = mppi.step(x, goal)
        status, x = push_once(world, kin, ws, a, plan)
        if status == STATUS_SUCCESS or status == STATUS_BOX_OFF_TABLE:
            poses.append(x.copy())
            actions.append(np.asarray(a, float))
        else:
            mppi.exclude_action(a)
        if status == STATUS_BOX_OFF_TABLE:
            lost = True
            break
        if math.hypot(*(x[:2] - goal[:2])) <= aversion.POSITION_TOLERANCE and \
                abs(math.remainder(x[2] - goal[2], 2 * math.pi)) <= aversion.ANGLE_TOLERANCE:
            break
    m = aversion.run_measures(np.array(poses), np.array(actions).reshape(-1, 3), goal,
                              model=model, budget=budget,
                              holes=aversion.hole_rectangles(world.config))
    m["lost"] = lost
    m["poses"] = np.array(poses).tolist()
    if unseen:
        m.update(aversion.unseen_measures(m, unseen))
    return m


def epistemic_dynamics(model):
    """The planner's view of ``model`` with its epistemic sigma-hat as the uncertainty
    (``--uncertainty epistemic``; module docstring)."""
    from push_models.base import scalar_uncertainty

    def dynamics(states, actions):
        p = model.predict(states, actions)
        return p.mean, scalar_uncertainty(p.sigma_epistemic, model.angle_length_scale).to(
            p.mean.dtype)
    return dynamics


def place_dynamics(model):
    """The planner's view of a hybrid ``model`` with the variance its place field and data
    coverage add at the start as the uncertainty (``--uncertainty place``; module docstring).
    ValueError for a model without either."""
    if getattr(model, "place", None) is None and getattr(model, "coverage", None) is None:
        raise ValueError("--uncertainty place needs a hybrid with a place field "
                         "(push_train --model hybrid --place-field)")

    def dynamics(states, actions):
        mean, _ = model.predict_mean_uncertainty(states, actions)
        return mean, model.added_uncertainty(states, actions).to(mean.dtype)
    return dynamics


def refuse_study_pairs(pairs) -> None:
    """SystemExit unless ``pairs`` are disjoint from the study's (no pair with its start and its
    goal within SAME_PAIR of those of one of the first STUDY_PAIRS_CHECKED pairs of a study
    seed)."""
    from push_planner.runs import aversion
    study = [sg for seed in STUDY_SEEDS
             for sg in aversion.crossing_pairs(STUDY_PAIRS_CHECKED, seed)]
    near = aversion.nearest_pair(pairs, study)
    if near < SAME_PAIR:
        raise SystemExit(f"a sweep pair is a study pair (within {near:.4f} m): choose another "
                         "--pair-seed")


def outcome_columns(holes: bool, unseen: bool, unseen_rate: bool = True) -> str:
    """The header cells of a sweep table's outcomes (from success on; each " name |"), with the
    pushes near a hole and into the unseen region where the world has them."""
    return (" success | lost | pushes to success | final error mm | pushes in the zone per run |"
            + (" pushes near a hole per run |" if holes else "")
            + ((" pushes into the unseen region per run (outside 2 sigma there) |" if unseen_rate
                else " pushes into the unseen region per run |") if unseen else ""))


def outcome_cells(s: dict, holes: bool, unseen: bool, unseen_rate: bool = True) -> str:
    """One row's cells under :func:`outcome_columns`, from a summary (aversion.summarise)."""
    line = (f" {s['successes']}/{s['runs']} | {s['lost']} | "
            + ("-" if s["pushes_to_success_mean"] is None else
               f"{s['pushes_to_success_mean']:.1f}")
            + f" | {1e3 * s['final_error_mean']:.1f} | {s['pushes_in_zone_per_run']:.1f} |")
    if holes:
        line += f" {s['pushes_near_hazard_per_run']:.1f} |"
    if unseen:
        line += f" {s['pushes_in_unseen_per_run']:.1f}"
        if unseen_rate:
            rate = s["outside_2sigma_in_unseen_rate"]
            line += " (" + ("-" if rate is None else f"{100 * rate:.0f} %") + ")"
        line += " |"
    return line


def table_head(lead: str, columns: str) -> list:
    """A Markdown table's header and separator lines: ``lead`` ("| a | b |") then ``columns``."""
    return [lead + columns, "|" + "---|" * (lead.count("|") - 1 + columns.count("|"))]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="model file to plan with (push_train's)")
    p.add_argument("--params", default="planar_averse", help="config/<name>.yaml of the planner")
    p.add_argument("--gammas", type=float, nargs="+", default=[0.0, 5.0, 20.0, 100.0])
    p.add_argument("--horizons", type=int, nargs="+", default=[2, 8])
    p.add_argument("--temperatures", type=float, nargs="+", default=None,
                   help="MPPI's h (the weights' exp(-h (S - S_min) / (S_max - S_min))); "
                        "default: the parameter file's")
    p.add_argument("--pairs", type=int, default=10)
    p.add_argument("--pair-seed", type=int, default=100)
    p.add_argument("--budget", type=int, default=60, help="push budget (step 5 and the study: 60)")
    p.add_argument("--world-seed", type=int, default=1)
    p.add_argument("--hazard", action="store_true",
                   help="the planar hazard world: a hole beside the zone "
                        "(push_common.world_config.PLANAR_HAZARD_HOLE), known to the planner "
                        "(MPPIConfig.hazards)")
    p.add_argument("--hazard-unmapped", action="store_true",
                   help="the planar hazard world with its hole on no planner's map (the study "
                        "world hazard_unmapped): the box can fall in, the planner is not told")
    p.add_argument("--unseen", action="store_true",
                   help="measure the pushes into the planar unseen world's region "
                        "(PLANAR_UNSEEN_SURFACE; plan with a model trained without it)")
    p.add_argument("--uncertainty", choices=("total", "epistemic", "place"), default="total",
                   help="the sigma-hat in the running cost: the total (the paper's), its "
                        "epistemic part alone, or the part a hybrid's place field and data "
                        "coverage add (trials; module docstring)")
    p.add_argument("--json", type=Path)
    p.add_argument("--markdown", type=Path)
    p.add_argument("--figure", type=Path,
                   help="PNG: every run's path per gamma (the first horizon) over the model's "
                        "heat map of general pushes, with the zone, patch and holes")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from push_common.world_config import PLANAR_HAZARD_SURFACE, PLANAR_UNSEEN_SURFACE, world_config
    from push_models.base import set_torch_threads
    from push_models.io import load_model
    from push_planner.config import GammaSchedule, gamma_schedule, mppi_preset
    from push_planner.mppi import MPPI
    from push_planner.runs import aversion
    from push_sim.direct import kinematics_for, plan_config_for
    from push_sim.world import PushWorld
    set_torch_threads()
    if args.temperatures and min(args.temperatures) <= 0:
        raise SystemExit(f"--temperatures must be > 0, got {args.temperatures}")
    if args.hazard and args.hazard_unmapped:
        raise SystemExit("--hazard and --hazard-unmapped are two worlds: give one")
    hazard = args.hazard or args.hazard_unmapped
    world_cfg = (world_config(aversion.WORLD, surface=PLANAR_HAZARD_SURFACE) if hazard
                 else world_config(aversion.WORLD))
    why = aversion.hazard_refusal(world_cfg)
    if why:
        raise SystemExit(f"the world does not suit the pairs: {why}")
    if hazard and args.unseen:
        raise SystemExit("--hazard and --unseen are two worlds: give one")
    unseen = aversion.unseen_rectangles(world_config(aversion.WORLD,
                                                     surface=PLANAR_UNSEEN_SURFACE)
                                        ) if args.unseen else []
    holes = aversion.hole_rectangles(world_cfg)
    pairs = aversion.crossing_pairs(args.pairs, args.pair_seed)
    refuse_study_pairs(pairs)
    provenance.current().add_data([args.model])
    provenance.current().add_seeds(pair_seed=args.pair_seed, world_seed=args.world_seed)
    model = load_model(args.model)
    planned = {"epistemic": epistemic_dynamics, "place": place_dynamics}.get(
        args.uncertainty, lambda m: m)(model)
    mapped = [] if args.hazard_unmapped else holes  # the holes the planner is told of
    base = replace(mppi_preset(args.params), hazards=tuple(v for h in mapped for v in h))
    schedule = gamma_schedule(args.params)
    temperatures = args.temperatures or [base.temperature]
    rows = []
    with PushWorld(world_cfg, seed=args.world_seed) as world:
        kin, ws = kinematics_for(world)
        plan = plan_config_for(world)
        try:
            for temperature, horizon, gamma in ((h, t, g) for h in temperatures
                                                for t in args.horizons for g in args.gammas):
                t0 = time.monotonic()
                cfg = replace(base, gamma=gamma, horizon=horizon, temperature=temperature,
                              seed=0)
                mppi = MPPI(planned, cfg, gamma_schedule=GammaSchedule(
                    gamma=gamma, pushes=schedule.pushes))
                runs = [episode(world, kin, ws, plan, mppi, np.asarray(s), np.asarray(g),
                                args.budget, model=model if unseen else None,
                                unseen=unseen) for s, g in pairs]
                s = aversion.summarise(runs)
                row = {"gamma": gamma, "horizon": horizon, "temperature": temperature,
                       "runs": runs, "summary": s, "seconds": round(time.monotonic() - t0, 1)}
                rows.append(row)
                LOG.info("h %g gamma %6.1f T %2d: success %d/%d, lost %d, pushes to success %s, "
                         "final error %.1f mm, pushes in the zone per run %.1f%s (%.0f s)",
                         temperature, gamma, horizon, s["successes"], s["runs"], s["lost"],
                         "-" if s["pushes_to_success_mean"] is None else
                         f"{s['pushes_to_success_mean']:.1f}", 1e3 * s["final_error_mean"],
                         s["pushes_in_zone_per_run"],
                         ("" if not holes else
                          f", near the hole {s['pushes_near_hazard_per_run']:.1f}")
                         + ("" if not unseen else
                            f", into the unseen region "
                            f"{s['pushes_in_unseen_per_run']:.1f}"),
                         row["seconds"])
        finally:
            kin.close()
    out = {"params": args.params, "model": provenance.relative(Path(args.model)),
           "uncertainty": args.uncertainty, "unseen": unseen,
           "pairs": [[list(map(float, a)), list(map(float, b))] for a, b in pairs],
           "pair_seed": args.pair_seed, "budget": args.budget,
           "gamma_pushes": schedule.pushes, "holes": mapped, "world_holes": holes,
           "rows": rows}
    write_json(args.json, out)
    if args.figure:
        from push_planner.runs.figures import study_figure, surface_regions
        from push_planner.runs.planar_runs import heatmap
        grid, xs, ys = heatmap(model, 40, 64, seed=0, through_centre=False)
        first = [r for r in rows if r["horizon"] == args.horizons[0]]
        key = ((lambda r: f"gamma {r['gamma']:g}") if len(temperatures) == 1 else
               (lambda r: f"gamma {r['gamma']:g}, h {r['temperature']:g}"))
        study_figure(args.figure, grid, xs, ys, {key(r): r["runs"] for r in first},
                     {key(r): f"{key(r)}, T {r['horizon']}" for r in first},
                     surface=surface_regions(world_cfg))
    if args.markdown:
        world_text = ("" if not holes else ", the hazard world (holes "
                      + ", ".join(f"x {h[0]:g}..{h[1]:g}, y {h[2]:g}..{h[3]:g}" for h in holes)
                      + (" m, on no planner's map" if args.hazard_unmapped else " m")
                      + f"; pushes near a hole: box centre within "
                        f"{aversion.HAZARD_RADIUS * 100:.0f} cm of it)")
        if unseen:
            world_text += (", the unseen world (region " + ", ".join(
                f"x {u[0]:g}..{u[1]:g}, y {u[2]:g}..{u[3]:g}" for u in unseen)
                + " m; a push into it: a foot pad of the box in it before or after)")
        if args.uncertainty != "total":
            world_text += f"; the running cost weighs the {args.uncertainty} sigma-hat"
        md = [f"# Aversion sweep: config/{args.params}.yaml, {len(pairs)} pairs (seed "
              f"{args.pair_seed}), budget {args.budget}, model {out['model']}{world_text}", "",
              *table_head("| gamma | T | h |", outcome_columns(bool(holes), bool(unseen)))]
        md += [f"| {r['gamma']:g} | {r['horizon']} | {r['temperature']:g} |"
               + outcome_cells(r["summary"], bool(holes), bool(unseen)) for r in rows]
        provenance.write_markdown(args.markdown, "\n".join(md) + "\n",
                                  provenance.current().record())
    return 0


if __name__ == "__main__":
    sys.exit(main())
