"""Spread of push outcomes inside and outside the rough patch: the same push N times from the
same pose, in the pybullet world alone (no nodes).

Run: python -m bench.exp1_checks.rough_patch_spread '{"rough_friction": [0.02, 2.0]}' 10
(the JSON overrides NoiseConfig fields, {} for the defaults; an optional third argument, JSON
too, overrides WorldConfig fields, e.g. '{"pusher_box_friction": 0.05}').
"""
import json
import sys
from dataclasses import replace

import numpy as np

from push_sim.config import NoiseConfig, WorldConfig
from push_sim.geometry import state_delta_box
from push_sim.kinematics import BaxterKinematics, plan_push
from push_sim.world import PushWorld

kw = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
n = int(sys.argv[2]) if len(sys.argv) > 2 else 12
world_kw = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
cfg = WorldConfig(noise=replace(NoiseConfig(), **{k: tuple(v) if isinstance(v, list) else v
                                                  for k, v in kw.items()}), **world_kw)
kin = BaxterKinematics()
patch = cfg.noise.rough_patch
starts = {"inside": [sum(patch.x) / 2, sum(patch.y) / 2, 0.0], "outside": [0.60, -0.42, 0.0]}
actions = [[1.0, 0.0, 0.5], [0.0, 1.0, 0.3]]
with PushWorld(cfg, seed=1) as w:
    names = w.arm_joint_names("right")
    for where, s in starts.items():
        for a in actions:
            d = []
            for _ in range(n):
                w.reset_box(s)
                w.begin_push()
                _, q, _ = w.joint_state(names)
                traj = plan_push(kin, w.box_pose(), a, 0.05, q, cfg.box_size, cfg.table_height)
                w.run_trajectory(names, traj.times, traj.positions, settle_time=1.0)
                d.append(state_delta_box(np.array([s]), np.array([w.box_pose()]))[0])
            d = np.array(d)
            sd = d.std(0)
            print(where, a, "mean dx dy (mm) dth (deg)", np.round(d.mean(0)[:2] * 1e3, 1), round(np.degrees(d.mean(0)[2]), 1),
                  "| std", np.round(sd[:2] * 1e3, 1), round(np.degrees(sd[2]), 1), flush=True)
kin.close()
