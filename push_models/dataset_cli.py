"""push_dataset: inspect, lesion, export and plot the push transitions of rosbag2 bags.

    push_dataset info   BAG... [--table XMIN,XMAX,YMIN,YMAX] [--cell M] [--json]
    push_dataset lesion BAG... --region XMIN,XMAX,YMIN,YMAX [--region ...] --out FILE.npz
    push_dataset export BAG... --out FILE.npz|FILE.csv
    push_dataset plot   BAG... --out coverage.png [--region ...] [--table ...]
    push_dataset import-mit DIR_OR_FILE... --out BAG [--box-size SX SY] [--pusher-radius R]
                 (MIT Push trials into a bag of this project's PushResults: push_models.mit_push)

BAG is a bag directory, a .mcap/.db3 file, or a folder of bags (scripts/collect.sh --workers K).
A bad bag gives one error line naming it; the others are still used and the exit status is 1.
Exit status: 0 all bags read, 1 a bag (or more) left out or partly unreadable, 2 bad usage.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from push_models.dataset import (
    INPUT_COLUMNS,
    DatasetError,
    Transitions,
    coverage,
    parse_region,
    read_transitions,
)

PROG = "push_dataset"


def _region(text: str):
    try:
        return parse_region(text)
    except DatasetError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(__doc__.split("\n")[2:]))
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def bags(sp):
        sp.add_argument("bags", nargs="+", metavar="BAG")
        sp.add_argument("--topic", default="/push_result", help="PushResult topic")

    info = sub.add_parser("info", help="topics, counts, transitions, skips, coverage")
    bags(info)
    info.add_argument("--table", type=_region, help="bounds for the coverage grid")
    info.add_argument("--cell", type=float, default=0.05, help="coverage grid cell, m")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")

    lesion = sub.add_parser("lesion", help="drop transitions starting in regions, save .npz")
    bags(lesion)
    lesion.add_argument("--region", type=_region, action="append", required=True,
                        metavar="XMIN,XMAX,YMIN,YMAX")
    lesion.add_argument("--out", required=True, help="output .npz")

    export = sub.add_parser("export", help="save the transitions as .npz or .csv")
    bags(export)
    export.add_argument("--out", required=True, help="output .npz or .csv")

    mit = sub.add_parser("import-mit", help="MIT Push trials (JSON) into a rosbag2 bag; "
                         "`push_dataset import-mit --help` for its options", add_help=False)
    mit.add_argument("rest", nargs=argparse.REMAINDER)

    plot = sub.add_parser("plot", help="start (green) and end (red) positions on the table")
    bags(plot)
    plot.add_argument("--out", required=True, help="output image (.png, .pdf, .svg)")
    plot.add_argument("--region", type=_region, action="append", default=[],
                      metavar="XMIN,XMAX,YMIN,YMAX", help="lesioned region to draw")
    plot.add_argument("--table", type=_region, help="table outline to draw")
    return p


def _err(text: str) -> None:
    print(f"{PROG}: error: {text}", file=sys.stderr)


def _read(args):
    transitions, report = read_transitions(args.bags, topic=args.topic)
    for line in report.errors:
        _err(line)
    if report.left_out:
        print(f"{PROG}: left out: {', '.join(report.left_out)}", file=sys.stderr)
    return transitions, report


def _info(args, t: Transitions, report) -> None:
    cov = coverage(t, cell=args.cell, bounds=args.table)
    if args.json:
        out = {"bags": [{"path": b.path, "closed": b.closed, "storage": b.storage,
                         "topics": {k: {"type": v[0], "count": v[1]} for k, v in b.topics.items()},
                         "push_results": b.results, "transitions": b.transitions,
                         "skipped": dict(b.skipped), "errors": b.errors, "notes": b.notes}
                        for b in report.bags],
               "transitions": len(t), "skipped": dict(report.skipped), "coverage": cov}
        print(json.dumps(out, indent=2))
        return
    for line in report.lines():
        print(line)
    print(f"total: {len(t)} transitions from {len(report.bags)} bag(s); skipped "
          f"{sum(report.skipped.values())}"
          + (f" ({', '.join(f'{k} {v}' for k, v in sorted(report.skipped.items()))})"
             if report.skipped else ""))
    if not len(t):
        return
    for name in ("x", "y", "theta"):
        c = cov[name]
        print(f"  state {name}: min {c['min']:.3f} max {c['max']:.3f} mean {c['mean']:.3f}")
    cells = cov["cells"]
    b = cells["bounds"]
    print(f"  start cells of {cells['cell']:g} m over x [{b[0]:.3f}, {b[1]:.3f}] y [{b[2]:.3f}, "
          f"{b[3]:.3f}]: {cells['occupied']}/{cells['total']} occupied "
          f"({100 * cells['fraction']:.0f}%)")
    print(f"  box {cov['box_size'][0]:g} x {cov['box_size'][1]:g} m")
    print(f"  pushes per face (-x, -y, +x, +y): {cov['faces']}; contact quarters: "
          f"{cov['contact_quarters']}")
    a, L = cov["angle_deg"], cov["push_length"]
    print(f"  angle off the face normal: {a['min']:.0f} to {a['max']:.0f} deg (mean |angle| "
          f"{a['abs_mean']:.0f}); push lengths {100 * L['min']:.1f}-{100 * L['max']:.1f} cm "
          f"(mean {100 * L['mean']:.1f})")


def _plot(args, t: Transitions) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(6, 6))
    if args.table:
        x0, x1, y0, y1 = args.table
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="k", lw=1.5,
                               label="table"))
    for i, (x0, x1, y0, y1) in enumerate(args.region):
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fc="0.85", ec="0.5", hatch="//",
                               label="lesioned" if i == 0 else None))
    if len(t):
        s, n = t.states, t.next_states
        ax.quiver(s[:, 0], s[:, 1], n[:, 0] - s[:, 0], n[:, 1] - s[:, 1], angles="xy",
                  scale_units="xy", scale=1.0, width=0.002, color="0.4", alpha=0.7)
        ax.plot(s[:, 0], s[:, 1], "x", color="green", ms=4, label="start")
        ax.plot(n[:, 0], n[:, 1], "x", color="red", ms=4, label="after push")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.set_title(f"{len(t)} pushes")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["import-mit"]:
        from push_models.mit_push import import_main
        return import_main(argv[1:])
    args = _parser().parse_args(argv)
    # The report carries every problem and is printed below; the library's warnings would
    # repeat them.
    logging.getLogger("push_models.dataset").setLevel(logging.ERROR)
    out = Path(args.out) if getattr(args, "out", None) else None
    if out is not None:
        if not out.parent.is_dir():
            _err(f"{out}: folder {out.parent} does not exist")
            return 2
        if args.command in ("lesion", "export") and out.suffix not in (
                (".npz",) if args.command == "lesion" else (".npz", ".csv")):
            _err(f"{out}: expected {'.npz' if args.command == 'lesion' else '.npz or .csv'}")
            return 2
    try:
        t, report = _read(args)
    except DatasetError as exc:
        _err(str(exc))
        return 1
    meta = {"bags": [b.path for b in report.bags], "left_out": report.left_out,
            "skipped": dict(report.skipped)}
    if args.command == "info":
        _info(args, t, report)
    elif args.command == "lesion":
        kept, removed = t.lesion(args.region)
        kept.save_npz(out, {**meta, "regions": args.region, "removed": removed})
        print(f"lesion: kept {len(kept)} of {len(t)} transitions, removed {removed} starting "
              f"in {len(args.region)} region(s); wrote {out}")
    elif args.command == "export":
        if out.suffix == ".csv":
            t.save_csv(out)
        else:
            t.save_npz(out, meta)
        print(f"export: {len(t)} transitions ({', '.join(INPUT_COLUMNS)} -> targets) to {out}")
    elif args.command == "plot":
        _plot(args, t)
        print(f"plot: {len(t)} pushes to {out}")
    return 1 if report.errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
