"""Experiment 1 lesions with the target x_{t+1} in the world frame (absolute) instead of
the box-frame change. Heat map = mean over action/yaw samples of sqrt(var_x + var_y) of the raw
model output (total and epistemic).

Run: python -m bench.exp1_checks.world_frame_target '{"centre": [0.60, 0.68, -0.30, -0.18]}' 1000
"""
import json
import sys

import numpy as np
import torch

from push_models.dataset import read_transitions
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.emdn_trainer import fit_emdn
from push_models.gp import GaussianProcessModel as GPModel
from push_models.gp import GPConfig
from push_planner.runs.experiments import TABLE_X, TABLE_Y
from push_planner.runs.heatmap_cli import region_ratio
from push_planner.runs.launching import ROOT

torch.manual_seed(0)
lesions = json.loads(sys.argv[1])
epochs = int(sys.argv[2])
data, _ = read_transitions([ROOT / 'data' / 'exp1'])
rng = np.random.default_rng(0)
R, A = 30, 32
xs = np.linspace(*TABLE_X, R)
ys = np.linspace(*TABLE_Y, R)
acts = np.column_stack([rng.uniform(0, 4, A), rng.uniform(-1.2, 1.2, A),   # [s, alpha, L]
                        rng.uniform(0.01, 0.07, A)])
yaws = rng.uniform(-np.pi, np.pi, A)
gx, gy = np.meshgrid(xs, ys, indexing="xy")
S = np.repeat(np.column_stack([gx.ravel(), gy.ravel()]), A, 0)
S = np.column_stack([S, np.tile(yaws, R * R)])
U = np.tile(acts, (R * R, 1))
for name, reg in lesions.items():
    kept, removed = data.lesion([tuple(reg)])
    X = kept.inputs()
    Y = kept.next_states.copy()
    for kind in ("emdn", "gp"):
        if kind == "emdn":
            m = EnsembleMDN(EMDNConfig(epochs=epochs))
            fit_emdn(m, X, Y)
        else:
            m = GPModel(GPConfig())
            m.fit(X, Y)
        _, var, epi = m.predict_delta(torch.tensor(S), torch.tensor(U))
        out = []
        for lab, v in (("total", var), ("epistemic", epi)):
            v = v.double().numpy()
            sig = np.sqrt(v[:, 0] + v[:, 1]).reshape(R * R, A).mean(1).reshape(R, R)
            r = region_ratio(sig, xs, ys, [tuple(reg)])
            out.append(f"{lab} {r['mean_inside']*1e3:.1f}/{r['mean_outside']*1e3:.1f}"
                       f"={r['ratio']:.2f}")
        print(name, reg, removed, kind, *out, flush=True)
