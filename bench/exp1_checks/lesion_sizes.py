"""Experiment 1 with other lesions and epoch counts: the E-MDN and GP heat-map ratio inside /
outside each lesion (total and epistemic), on the data that scripts/experiments.sh exp1 collected.

Run: python -m bench.exp1_checks.lesion_sizes '{"lowthird": [0.55, 0.72, -0.5, -0.33]}' [EPOCHS]
(. scripts/env.sh first; data from data/exp1).
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from push_models.dataset import read_transitions
from push_planner.runs import experiments as E
from push_planner.runs.heatmap_cli import region_ratio
from push_planner.runs.launching import ROOT

lesions = json.loads(sys.argv[1])
epochs = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
args = argparse.Namespace(seed=0, epochs=epochs, resolution=30, actions=32)
data, _ = read_transitions([ROOT / 'data' / 'exp1'])
print(len(data), 'pushes', flush=True)
tmp = tempfile.mkdtemp(prefix='exp1_checks_')
for name, region in lesions.items():
    kept, removed = data.lesion([tuple(region)])
    for kind in ("emdn", "gp"):
        t = time.time()
        model = E.train_on(kind, kept, args, Path(tmp) / f'{kind}_{name}.pt')
        out = []
        for comp in ("total", "epistemic"):
            grid, xs, ys = E.heatmap(model, args, comp)
            r = region_ratio(grid, xs, ys, [tuple(region)])
            out.append(f"{comp} {r['mean_inside'] * 1e3:.1f}/{r['mean_outside'] * 1e3:.1f}"
                       f"={r['ratio']:.2f}")
        print(name, region, removed, kind, *out, f"{time.time()-t:.0f}s", flush=True)
