"""Outcome spread of the same push repeated from one pose, inside an unpredictable zone and
outside it, in the simulated worlds (pybullet, no ROS graph).

For each world and each start pose the box is reset to the pose, ``begin_push`` draws the
push's randomness (zone friction, jitter, contact offset) and the executor's own planner
(push_sim.kinematics.plan_push: Baxter IK, or the gantry) pushes it; the box's end poses are
compared. Spread = sqrt(s_x^2 + s_y^2 + (0.1 m/rad * s_theta)^2) over the repeats (the scalar
sigma-hat convention of push_models.base), also given per component.

Run: python -m bench.bench_zones [--repeats 20] [--worlds planar baxter] [--speeds 0.1 0.3]
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from push_common.world_config import PushPlanConfig, world_config
from push_sim.direct import kinematics_for, plan_config_for, push_once
from push_sim.world import PushWorld

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import write_json

ANGLE_SCALE = 0.1  # m / rad

# (label, start pose, action) per world: a centred push along the box's x, and an off-centre one.
CASES = {
    "planar": [("inside", (0.0, 0.0, 0.0)), ("outside", (-0.32, -0.24, 0.0)),
               ("outside", (0.30, -0.28, 0.0)), ("across the patch edge", (0.0, 0.27, 0.0))],
    "baxter": [("inside", (0.70, -0.26, 0.0)), ("outside", (0.58, -0.42, 0.0)),
               ("outside", (0.58, -0.10, 0.0))],
}
ACTIONS = [(1.0, 0.0, 0.5), (0.0, 1.0, 0.3)]


def spread(poses: np.ndarray) -> dict:
    s = poses.std(axis=0, ddof=1)
    total = math.sqrt(s[0] ** 2 + s[1] ** 2 + (ANGLE_SCALE * s[2]) ** 2)
    return {"spread_mm": 1000 * total, "sx_mm": 1000 * s[0], "sy_mm": 1000 * s[1],
            "stheta_deg": math.degrees(s[2])}


def measure(name: str, repeats: int, speed: float, seed: int = 0) -> list[dict]:
    rows = []
    with PushWorld(world_config(name), seed=seed) as w:
        kin, ws = kinematics_for(w)
        plan_cfg = plan_config_for(w, speed)
        for label, pose in CASES[name]:
            for action in ACTIONS:
                ends, fractions = [], []
                for _ in range(repeats):
                    w.reset_box(pose)
                    _, end = push_once(w, kin, ws, action, plan_cfg)
                    fractions.append(w.noise.zone_fraction)
                    ends.append(end)
                row = {"world": name, "where": label, "pose": list(pose), "action": list(action),
                       "repeats": repeats,
                       "speed": speed, "zone_fraction": float(np.mean(fractions)),
                       "mean_delta": (np.mean(ends, 0) - np.array(pose)).round(4).tolist()}
                row.update(spread(np.array(ends)))
                rows.append(row)
                print(f"{name:7s} {label:22s} {str(pose):20s} action {action} speed {speed:.2f}: "
                      f"spread {row['spread_mm']:5.1f} mm (x {row['sx_mm']:4.1f}, y "
                      f"{row['sy_mm']:4.1f} mm, theta {row['stheta_deg']:4.1f} deg), zone "
                      f"{row['zone_fraction']:.2f}", flush=True)
        kin.close()
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--worlds", nargs="+", default=["planar", "baxter"])
    ap.add_argument("--speeds", nargs="+", type=float, default=[PushPlanConfig().push_speed])
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    rows = []
    t0 = time.time()
    for name in args.worlds:
        for speed in args.speeds:
            rows += measure(name, args.repeats, speed)
    for name in args.worlds:
        for speed in args.speeds:
            sel = [r for r in rows if r["world"] == name and r["speed"] == speed]
            inside = [r["spread_mm"] for r in sel if r["where"] == "inside"]
            outside = [r["spread_mm"] for r in sel if r["where"] == "outside"]
            print(f"{name} speed {speed:.2f} m/s: inside {np.mean(inside):.1f} mm, outside "
                  f"{np.mean(outside):.1f} mm, ratio {np.mean(inside) / np.mean(outside):.1f} "
                  f"(target >= 3 and >= 8 mm)")
    print(f"({time.time() - t0:.0f} s)")
    write_json(args.json, rows, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
