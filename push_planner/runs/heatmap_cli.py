"""push_heatmap: the paper's uncertainty heat map of a forward model.

    push_heatmap --model models/emdn.pt --out results/heatmap [--bags data/run1] [--lesion ...]

For each state on a grid over the table, the mean scalar uncertainty (metres, msg_docs/
PredictPush.md) over Monte Carlo action samples. Writes ``heatmap.npy`` (with ``heatmap_axes.npz``
holding xs and ys) and ``heatmap.png``; with ``--bags`` the PNG shows the data's coverage beside
the map, as in the paper's lesion figure. Prints the mean uncertainty inside and outside the
``--lesion`` rectangles when given.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from push_common import provenance
from push_models.dataset import DatasetError, parse_region, read_transitions
from push_models.heatmap import region_ratio, uncertainty_heatmap

DEFAULT_X = (0.45, 0.85)
DEFAULT_Y = (-0.60, 0.10)



def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="push_heatmap", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="model file (or 'physics')")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--bags", nargs="*", default=[], help="show these bags' coverage beside it")
    p.add_argument("--lesion", nargs="*", default=[], metavar="XMIN,XMAX,YMIN,YMAX",
                   help="draw these rectangles and report the uncertainty inside/outside")
    p.add_argument("--x-range", default=f"{DEFAULT_X[0]},{DEFAULT_X[1]}")
    p.add_argument("--y-range", default=f"{DEFAULT_Y[0]},{DEFAULT_Y[1]}")
    p.add_argument("--resolution", type=int, default=40, help="cells per axis")
    p.add_argument("--actions", type=int, default=32, help="Monte Carlo actions per cell")
    p.add_argument("--theta", default="0", help="box yaw (rad) or 'random' to marginalise it")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--world", choices=("baxter", "planar"), default="baxter",
                   help="whose unpredictable zones and friction patches to draw")
    p.add_argument("--through-centre", action="store_true",
                   help="sample pushes through the box centre (data collected that way)")
    args = p.parse_args(argv)
    try:
        xr = tuple(float(v) for v in args.x_range.split(","))
        yr = tuple(float(v) for v in args.y_range.split(","))
        if len(xr) != 2 or len(yr) != 2 or xr[0] >= xr[1] or yr[0] >= yr[1]:
            raise ValueError(f"--x-range/--y-range must be 'low,high', got {args.x_range!r}, "
                             f"{args.y_range!r}")
        theta = None if args.theta == "random" else float(args.theta)
        regions = [parse_region(r) for r in args.lesion]
        from push_models.io import load_forward_model
        model = load_forward_model(args.model)
        grid, xs, ys = uncertainty_heatmap(model, xr, yr, args.resolution, theta=theta,
                                           n_actions=args.actions,
                                           rng=np.random.default_rng(args.seed),
                                           through_centre=args.through_centre)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        np.save(out / "heatmap.npy", grid)
        np.savez(out / "heatmap_axes.npz", xs=xs, ys=ys)
        data = None
        if args.bags:
            data, _ = read_transitions(args.bags)
        from push_planner.runs.figures import lesion_figure, surface_regions
        row = {"grid": grid, "xs": xs, "ys": ys, "regions": regions, "title": Path(args.model).name,
               "states": data.states if data is not None else np.zeros((0, 3)),
               "next_states": data.next_states if data is not None else np.zeros((0, 3))}
        lesion_figure(out / "heatmap.png", [row], surface=surface_regions(args.world))
        summary = {"model": provenance.relative(args.model), "mean": float(grid.mean()),
                   "max": float(grid.max()), "min": float(grid.min())}
        if regions:
            summary.update(region_ratio(grid, xs, ys, regions))
        run = provenance.current()
        run.add_seeds(seed=args.seed)
        if Path(args.model).exists():
            run.add_data([args.model])
        run.add_data(args.bags or [])
        provenance.write_json(out / "heatmap.json", summary, run.record())
        print(json.dumps(summary))
        print(f"wrote {out / 'heatmap.npy'}, {out / 'heatmap.png'}")
        return 0
    except (DatasetError, ValueError, OSError) as exc:
        print(f"push_heatmap: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
