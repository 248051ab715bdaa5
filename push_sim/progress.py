"""Progress of a collection across its workers, for a terminal: pushes done of the target, the
rate and the ETA, read from the collectors' logs (their "pushes k/N ok ..." lines, which
collector_node writes every ``log_every`` pushes and at least every ``progress_period`` s).

On a terminal it draws a tqdm bar; otherwise (a log file, CI) it prints one plain line every
``period`` seconds. scripts/collect.sh runs it beside its workers:

    python -m push_sim.progress --total 160 --period 10 LOG...
"""
from __future__ import annotations

import argparse
import re
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Optional, Sequence, TextIO

from push_sim.collection import format_duration

_LINE = re.compile(r"pushes (\d+)/(\d+) ok of (\d+) sent")


def done_in(path: Path) -> int:
    """Successful pushes of the last progress line of one collector log (0 before the first)."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return 0
    found = _LINE.findall(text)
    return int(found[-1][0]) if found else 0


def summary(done: int, total: int, elapsed: float) -> str:
    """``k/N pushes, R/min, ETA m:ss`` (no ETA before the first push)."""
    rate = 60.0 * done / elapsed if elapsed > 0 else 0.0
    eta = (f", ETA {format_duration(60.0 * (total - done) / rate)}" if rate > 0 and done < total
           else "")
    return f"{done}/{total} pushes, {rate:.1f}/min{eta}"


def watch(logs: Sequence[Path], total: int, stop: threading.Event, period: float = 10.0,
          out: TextIO = sys.stdout, prefix: str = "collect", tty: Optional[bool] = None,
          clock: Callable[[], float] = time.monotonic) -> int:
    """Report until ``stop`` is set or ``total`` pushes are done; returns the pushes done."""
    tty = out.isatty() if tty is None else tty
    t0 = clock()
    bar = None
    if tty:
        from tqdm import tqdm
        bar = tqdm(total=total, desc=prefix, unit="push", file=out, dynamic_ncols=True)
    done = 0
    next_line = t0 + period
    while True:
        done = min(sum(done_in(p) for p in logs), total)
        now = clock()
        if bar is not None:
            bar.n = done
            bar.refresh()
        elif now >= next_line or done >= total:
            print(f"[{prefix}] {summary(done, total, now - t0)}", file=out, flush=True)
            next_line = now + period
        if done >= total or stop.wait(min(1.0, period)):
            break
    if bar is not None:
        bar.close()
    return done


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("logs", nargs="+", type=Path, help="collector_node logs, one per worker")
    p.add_argument("--total", type=int, required=True, help="pushes to collect in all")
    p.add_argument("--period", type=float, default=10.0, help="seconds between plain lines")
    p.add_argument("--prefix", default="collect.sh")
    args = p.parse_args(argv)
    if args.total < 1 or args.period <= 0:
        p.error("--total and --period must be positive")
    stop = threading.Event()
    try:
        watch(args.logs, args.total, stop, args.period, prefix=args.prefix)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
