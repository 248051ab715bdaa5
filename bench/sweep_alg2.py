"""The recorded sweep of how MPPI follows Algorithm 2's path: mppi_node's ``waypoint_lookahead``
(how far ahead of the box the waypoint it aims at lies) and path_optimizer_node's ``patience``
(calm iterations before the search stops), on start/goal pairs disjoint from the study's.

Episodes through the graph, as the study runs them (push_planner.runs.parallel: sim_node,
executor_node, path_optimizer_node and mppi_node, each graph in a ROS domain of its own,
``--workers`` at once), with the Algorithm 2 planner file ``--params`` (default
config/planar_alg2.yaml) and each (look-ahead, patience) over it, in a study world
(``--study-world``, default the unmapped hazard world), planning with ``--model``. The pairs are
push_planner.runs.aversion.crossing_pairs of ``--pair-seed`` (default 100, the recorded sweeps'),
checked against the first 100 pairs of every study seed (bench/sweep_aversion.py's check); the
episode of pair i has world seed 1000 pair_seed + i and planner seed pair_seed.

The rule, fixed before any run and written into the result: among the settings, the most
successes; of those, the fewest boxes lost; in a world with an unseen region (the unseen study
world), of those the fewest pushes into it per run; of those, the fewest pushes to success (mean
over the reached episodes). Per setting: success, boxes lost, pushes to success, final error,
pushes in the zone, near the holes and into the unseen region.

Run: ``python bench/sweep_alg2.py --model FILE [--lookaheads 0 0.07 0.14 0.21] [--patiences 1
10] [--pairs 20] [--workers 2] [--json out.json] [--markdown out.md]``
"""
from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import write_json
from bench.sweep_aversion import (
    outcome_cells,
    outcome_columns,
    refuse_study_pairs,
    table_head,
)
from push_common import provenance

LOG = logging.getLogger("sweep_alg2")
RULE = ("the most successes; of those, the fewest boxes lost; of those, the fewest pushes to "
        "success (mean over the reached episodes)")
RULE_UNSEEN = ("the most successes; of those, the fewest boxes lost; of those, the fewest pushes "
               "into the unseen region per run; of those, the fewest pushes to success (mean "
               "over the reached episodes)")


def choose(rows: list, unseen: bool = False) -> int:
    """Index of the row the rule (:data:`RULE`, with ``unseen`` :data:`RULE_UNSEEN`) chooses;
    the first of equals."""
    def key(i):
        s = rows[i]["summary"]
        pushes = s["pushes_to_success_mean"]
        into = s["pushes_in_unseen_per_run"] if unseen else 0.0
        return (-s["successes"], s["lost"], into, np.inf if pushes is None else pushes, i)
    return min(range(len(rows)), key=key)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="model file to plan with (push_train's)")
    p.add_argument("--params", default="planar_alg2",
                   help="config/<name>.yaml of the Algorithm 2 planner")
    p.add_argument("--lookaheads", type=float, nargs="+", default=[0.0, 0.07, 0.14, 0.21],
                   help="mppi_node waypoint_lookahead values (m)")
    p.add_argument("--patiences", type=int, nargs="+", default=[1, 10],
                   help="path_optimizer_node patience values")
    p.add_argument("--study-world", default="hazard_unmapped",
                   help="the study world (push_planner.runs.experiments.STUDY_WORLDS)")
    p.add_argument("--pairs", type=int, default=20)
    p.add_argument("--pair-seed", type=int, default=100)
    p.add_argument("--budget", type=int, default=60, help="push budget (the study's: 60)")
    p.add_argument("--workers", type=int, default=2, help="graphs at once")
    p.add_argument("--out", type=Path, default=Path("results/sweep_alg2"),
                   help="folder for the graphs' logs")
    p.add_argument("--json", type=Path)
    p.add_argument("--markdown", type=Path)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from push_planner.runs import aversion, parallel
    from push_planner.runs.experiments import (
        STUDY_WORLDS,
        episode_params,
        study_episodes,
        study_world,
    )
    if args.study_world not in STUDY_WORLDS:
        raise SystemExit(f"unknown --study-world {args.study_world!r}: "
                         f"{', '.join(STUDY_WORLDS)}")
    if min(args.lookaheads) < 0:
        raise SystemExit(f"--lookaheads must be >= 0, got {args.lookaheads}")
    if min(args.patiences) < 1:
        raise SystemExit(f"--patiences must be >= 1, got {args.patiences}")
    params_file = f"{args.params}.yaml"
    if not (Path(__file__).resolve().parents[1] / "config" / params_file).is_file():
        raise SystemExit(f"no config/{params_file}")
    try:
        parallel.check_workers(args.workers)
        cfg, sim_params, hazards = study_world(args.study_world)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    pairs = aversion.crossing_pairs(args.pairs, args.pair_seed)
    refuse_study_pairs(pairs)
    if not Path(args.model).is_file():
        raise SystemExit(f"--model {args.model}: no such file")
    provenance.current().add_data([args.model])
    provenance.current().add_seeds(pair_seed=args.pair_seed)
    from push_models.base import set_torch_threads
    from push_models.io import load_model
    from push_planner.runs.planar_runs import heatmap
    set_torch_threads()
    model = load_model(args.model)
    heat = heatmap(model, 30, 32, 0, through_centre=False)    # the study's path measures
    common = dict(episode_params(args.budget, hazards), seed=args.pair_seed)
    settings = [(la, pa) for pa in args.patiences for la in args.lookaheads]
    chunks = []
    parts = max(1, -(-args.workers // len(settings)))   # split only where workers would idle
    for la, pa in settings:
        name = f"lookahead{la:g}_patience{pa}"
        eps = study_episodes(name, args.pair_seed, pairs)
        for k, part in enumerate(parallel.split(eps, parts)):
            chunks.append(parallel.Chunk(
                name, params_file, True, dict(common, waypoint_lookahead=float(la)), sim_params,
                str(args.out / "logs" / name / f"part{k}"), str(args.model),
                tuple(np.asarray(a) for a in heat), tuple(part), {"patience": int(pa)}))
    LOG.info("sweep: %d settings x %d pairs = %d episodes on %d graphs at once", len(settings),
             len(pairs), len(settings) * len(pairs), args.workers)
    t0 = time.monotonic()
    results = parallel.run_chunks(chunks, args.workers,
                                  progress=lambda done, total, line: LOG.info("sweep: %s", line))
    unseen = aversion.unseen_rectangles(cfg)
    rows = []
    for la, pa in settings:
        name = f"lookahead{la:g}_patience{pa}"
        runs = [r for c, recs in zip(chunks, results) if c.planner == name for r in recs]
        for r in runs if unseen else ():
            r.update(aversion.unseen_measures(r, unseen))
        rows.append({"waypoint_lookahead": la, "patience": pa, "runs": runs,
                     "summary": aversion.summarise(runs)})
    best = choose(rows, bool(unseen))
    rule = RULE_UNSEEN if unseen else RULE
    holes = aversion.hole_rectangles(cfg)
    out = {"params": args.params, "model": provenance.relative(Path(args.model)),
           "study_world": args.study_world, "holes": hazards,
           "world_holes": sim_params.get("holes", []),
           "pairs": [[list(map(float, a)), list(map(float, b))] for a, b in pairs],
           "pair_seed": args.pair_seed, "budget": args.budget, "rule": rule, "unseen": unseen,
           "chosen": {"waypoint_lookahead": rows[best]["waypoint_lookahead"],
                      "patience": rows[best]["patience"]},
           "seconds": round(time.monotonic() - t0, 1), "rows": rows}
    write_json(args.json, out)
    for r in rows:
        s = r["summary"]
        LOG.info("look-ahead %.2f m, patience %d: success %d/%d, lost %d, pushes to success %s",
                 r["waypoint_lookahead"], r["patience"], s["successes"], s["runs"], s["lost"],
                 "-" if s["pushes_to_success_mean"] is None else
                 f"{s['pushes_to_success_mean']:.1f}")
    LOG.info("the rule chooses look-ahead %.2f m, patience %d", rows[best]["waypoint_lookahead"],
             rows[best]["patience"])
    if args.markdown:
        columns = outcome_columns(bool(holes), bool(unseen), unseen_rate=False)
        md = [f"# Algorithm 2's follower: config/{params_file}, {len(pairs)} pairs (seed "
              f"{args.pair_seed}), the {args.study_world} study world, budget {args.budget}, "
              f"model {out['model']}", "",
              *table_head("| waypoint_lookahead (m) | patience |", columns)]
        md += [f"| {r['waypoint_lookahead']:g} | {r['patience']} |"
               + outcome_cells(r["summary"], bool(holes), bool(unseen), unseen_rate=False)
               for r in rows]
        md += ["", f"The rule (fixed before the runs): {rule}. Chosen: look-ahead "
                   f"{rows[best]['waypoint_lookahead']:g} m, patience {rows[best]['patience']}."]
        provenance.write_markdown(args.markdown, "\n".join(md) + "\n",
                                  provenance.current().record())
    return 0


if __name__ == "__main__":
    sys.exit(main())
