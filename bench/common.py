"""What the benchmark scripts share: timing a call and writing the JSON they hand to
bench/report.py. Imported as ``bench.common`` (each script puts the repository root on
sys.path first, so that ``python bench/<script>.py`` and ``python -m bench.<script>`` both work).
"""
from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

from push_common import provenance

# A benchmark's run starts when it imports this module (each does, first thing): the tree's
# state and the wall time in its provenance are those of the whole run, not of the moment its
# result is written.
provenance.current()


def median_call_seconds(fn, min_repeats: int = 5, budget_s: float = 2.0,
                        max_repeats: int = 2000) -> tuple[float, int, float]:
    """(median, repeats, min) seconds of ``fn()`` after one warm-up call: at least
    ``min_repeats`` calls, more while ``budget_s`` lasts, at most ``max_repeats``."""
    fn()
    times = []
    t_end = time.perf_counter() + budget_s
    while len(times) < min_repeats or (time.perf_counter() < t_end and len(times) < max_repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), len(times), min(times)


def write_json(path, data, indent: int = 2) -> None:
    """Write ``data`` to ``path`` (if one is given) with the run's provenance as its first key
    (push_common.provenance; a list is stored under "rows"), and say so."""
    if path:
        body = data if isinstance(data, dict) else {"rows": data}
        provenance.write_json(path, body, provenance.current().record(), indent=indent)
        print(f"wrote {path}")


def load_json(path):
    """What :func:`write_json` wrote, without its provenance (a list comes back as a list)."""
    data = json.loads(Path(path).read_text())
    if isinstance(data, dict):
        data.pop("provenance", None)
        if set(data) == {"rows"}:
            return data["rows"]
    return data
