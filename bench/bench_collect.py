"""Data-collection throughput: successful pushes per minute of wall time for 1 and 2 workers, and
bag size per 1000 pushes (extrapolated), through scripts/collect.sh with the real simulation.

    python bench/bench_collect.py [--pushes 40] [--workers 1 2] [--storage mcap]
                                  [--compression none|zstd] [--worlds baxter planar]
                                  [--keep DIR] [--json FILE]

For each world and worker count it runs ``scripts/collect.sh --pushes P --workers K --world W``
once and reports (with both worlds, also the planar world's rate over the Baxter world's):
  * end-to-end: P / (wall time of the whole script, start-up and shutdown included);
  * collecting: P / (time from the first collector starting to push to the last one finishing),
    from the collectors' logs (the sustained rate a long collection approaches);
  * bag MB per 1000 pushes: total size of the bags / P * 1000;
  * per topic: messages per push (how much /box/pose dominates the size).
Prints a table and, with --json FILE, writes the numbers.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import write_json

ROOT = Path(__file__).resolve().parents[1]
STAMP = re.compile(r"^\[\w+\] \[(\d+\.\d+)\] \[collector\]: (.*)$")


def _collector_window(log: Path) -> tuple[float, float]:
    """(time of 'simulation found; starting', time of 'collected ...') in a collector log."""
    start = end = None
    for line in log.read_text(errors="replace").splitlines():
        m = STAMP.match(line)
        if not m:
            continue
        if m.group(2).startswith("simulation found") and start is None:
            start = float(m.group(1))
        elif m.group(2).startswith("collected "):
            end = float(m.group(1))
    if start is None or end is None:
        raise RuntimeError(f"{log}: no start or end line")
    return start, end


def run(pushes: int, workers: int, storage: str, out: Path, domain: int,
        compression: str = "none", world: str = "baxter") -> dict:
    cmd = ["bash", str(ROOT / "scripts" / "collect.sh"), "--pushes", str(pushes), "--workers",
           str(workers), "--storage", storage, "--compression", compression, "--out", str(out),
           "--seed", "1", "--domain", str(domain), "--world", world]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    windows = [_collector_window(p) for p in sorted((out / "logs").glob("*_collector.log"))]
    collecting = max(e for _, e in windows) - min(s for s, _ in windows)
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file() and f.suffix in
               (".mcap", ".db3", ".yaml"))
    info = subprocess.run([str(ROOT / "install/push_planner/lib/push_planner/push_dataset"),
                           "info", str(out), "--json"], capture_output=True, text=True,
                          timeout=300, check=True)
    data = json.loads(info.stdout)
    topics: dict = {}
    for bag in data["bags"]:
        for name, t in bag["topics"].items():
            topics[name] = topics.get(name, 0) + t["count"]
    return {"world": world, "workers": workers, "pushes": pushes,
            "transitions": data["transitions"],
            "wall_s": wall, "collecting_s": collecting,
            "pushes_per_min_end_to_end": 60.0 * pushes / wall,
            "pushes_per_min_collecting": 60.0 * pushes / collecting,
            "bag_bytes": size, "bag_mb_per_1000_pushes": size / pushes * 1000 / 1e6,
            "messages_per_push": {k: v / pushes for k, v in sorted(topics.items())},
            "skipped": data["skipped"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pushes", type=int, default=40)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    p.add_argument("--compression", choices=("none", "zstd"), default="none")
    p.add_argument("--worlds", nargs="+", choices=("baxter", "planar"), default=["baxter"])
    p.add_argument("--keep", type=Path, help="keep the bags under this (new) folder")
    p.add_argument("--json", type=Path, help="write the results here")
    args = p.parse_args(argv)
    base = args.keep or Path(tempfile.mkdtemp(prefix="bench_collect_"))
    base.mkdir(parents=True, exist_ok=True)
    domain = 60 + os.getpid() % 30
    results = []
    for world in args.worlds:
        for k in args.workers:
            r = run(args.pushes, k, args.storage, base / f"{world}_workers_{k}", domain,
                    args.compression, world)
            results.append(r)
            print(f"{world} world, workers {k}: {r['pushes']} pushes "
                  f"({r['transitions']} transitions) in "
                  f"{r['wall_s']:.1f} s wall ({r['pushes_per_min_end_to_end']:.1f}/min end to "
                  f"end, {r['pushes_per_min_collecting']:.1f}/min while collecting); bags "
                  f"{r['bag_bytes'] / 1e6:.2f} MB = {r['bag_mb_per_1000_pushes']:.2f} MB per "
                  f"1000 pushes; messages per push {r['messages_per_push']}", flush=True)
    for k in args.workers:
        rate = {r["world"]: r["pushes_per_min_collecting"] for r in results
                if r["workers"] == k}
        if "baxter" in rate and "planar" in rate:
            print(f"workers {k}: planar / Baxter pushes per minute while collecting: "
                  f"{rate['planar'] / rate['baxter']:.1f}x (target >= 10x)", flush=True)
    if args.json:
        write_json(args.json, results)
    if not args.keep:
        subprocess.run(["rm", "-rf", str(base)], check=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
