"""What a forward model can reach on the planar world's plain table, and where a model's error
there comes from.

A model that sees a push in the box frame (the analytic model, and a residual that has not
learned the table) meets the world's own variation of one push over the plain table. This bench
measures it by source: general pushes (any face, the contact at least ``CORNER_CLEAR`` from a
corner, up to 70 deg off the normal, 1-7 cm), each pushed from ``--starts`` starts on the plain
table, in four settings:

* **repeat**: the same pose every time, the world's per-push noise on (NoiseConfig): what no
  model can predict;
* **positions**: random plain-table positions at one yaw, the noise off and every tile at one
  friction: what the place itself changes;
* **yaws**: one position, random yaws, the noise off and every tile at one friction: what the
  box's world yaw changes on a uniform table (a property of pybullet's contact friction: with the
  default implicit cone friction it is ~10x smaller than with the pyramid, but not gone; it has a
  90 deg period);
* **all**: random plain positions and yaws, the world as it is (noise, the tiles' layout
  friction): what a box-frame model meets.

For each, the mean over pushes of one push's spread (:func:`deviation`: the standard deviations
of its box-frame outcomes, position sqrt(sd_x^2 + sd_y^2) mm, yaw deg, and the planner's scalar
sqrt(sd_x^2 + sd_y^2 + (l sd_theta)^2) with the model's angle length scale l, push_models.base;
what bench/bench_zone_spread.py calls the world's spread): the RMS error that a model whose mean
is each push's mean outcome would make. Then one push at yaws 0 to 90 deg (the period).

With ``--model FILE``: ``--random`` random general pushes off the zone (|x| >= 0.2 m, any yaw,
any contact), split by where their error comes from: near a corner (the contact within
``CORNER_CLEAR`` of one), on the friction patch's edge (bench.bench_world_models.groups), the
rest; per group the model's RMS position and yaw errors, its RMS scalar error, its mean
sigma-hat, and the group's share of the summed squared scalar error.

Run: ``python bench/bench_plain_floor.py [--model FILE] [--pushes 20] [--starts 6]
[--random 160] [--json out.json] [--markdown out.md]``
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import write_json
from push_common import provenance

#: Contact within this fraction of a face's length from a corner: "near a corner".
CORNER_CLEAR = 0.08
#: Plain-table starts: |x| in this range (m), y in Y_RANGE, clear of the zone and the patch.
X_RANGE = (0.22, 0.38)
Y_RANGE = (-0.15, 0.12)
#: The one position of the "repeat" and "yaws" settings.
PLACE = (0.3, -0.05)
SETTINGS = ("repeat", "positions", "yaws", "all")
SWEEP_YAWS_DEG = (0, 15, 30, 45, 60, 75, 90)
SWEEP_ACTION = (0.3, 0.5, 0.05)


def corner_distance(s) -> np.ndarray:
    """[N] the contact's distance from the nearer corner of its face, as a fraction of the face."""
    c = np.mod(np.asarray(s, dtype=float), 1.0)
    return np.minimum(c, 1.0 - c)


def random_actions(rng, n: int, clear: bool) -> np.ndarray:
    """[n, 3] general pushes (s over the whole outline, alpha within 70 deg, L 1-7 cm); with
    ``clear`` the contact keeps CORNER_CLEAR from the corners."""
    face = rng.integers(0, 4, n)
    lo = CORNER_CLEAR if clear else 0.0
    s = face + rng.uniform(lo, 1.0 - lo, n)
    return np.column_stack([s, rng.uniform(-1.22, 1.22, n), rng.uniform(0.01, 0.07, n)])


def setting_world(name: str, base):
    """The WorldConfig of a setting: 'positions' and 'yaws' quiet and uniform."""
    from push_common.world_config import NoiseConfig
    if name in ("positions", "yaws"):
        mid = 0.5 * sum(base.surface.tile_friction)
        return replace(base, noise=NoiseConfig(enabled=False),
                       surface=replace(base.surface, tile_friction=(mid, mid)))
    return base


def setting_start(name: str, rng, k: int) -> np.ndarray:
    x, y = PLACE
    if name == "repeat":
        return np.array([x, y, 0.3])
    if name == "yaws":
        return np.array([x, y, rng.uniform(-math.pi, math.pi)])
    side = 1.0 if k % 2 else -1.0
    start = np.array([side * rng.uniform(*X_RANGE), rng.uniform(*Y_RANGE), 0.3])
    if name == "all":
        start[2] = rng.uniform(-math.pi, math.pi)
    return start


def deviation(deltas: np.ndarray, scale: float) -> tuple[float, float, float]:
    """(position m, yaw rad, scalar m): the spread of box-frame outcomes [K, 3] of one push: the
    sample standard deviations sd_d per dimension, position sqrt(sd_x^2 + sd_y^2), yaw sd_theta,
    and the planner's scalar of them (push_models.base.scalar_uncertainty, the metric of
    bench/bench_zone_spread.py's world spread). The RMS error of a model whose mean is the
    outcomes' mean."""
    import torch

    from push_models.base import scalar_uncertainty
    sd = np.asarray(deltas, float).std(0, ddof=1)
    return (float(math.hypot(sd[0], sd[1])), float(sd[2]),
            float(scalar_uncertainty(torch.tensor(sd), scale)))


def push_from(world, kin, ws, plan, start, action) -> np.ndarray:
    """The box-frame change [3] of ``action`` from ``start``, or None if the push failed."""
    from push_common.geometry import state_delta_box
    from push_sim.direct import push_once
    world.reset_box(start)
    before = world.box_pose()
    status, after = push_once(world, kin, ws, action, plan)
    if status != 0:
        return None
    return state_delta_box(before[None], after[None])[0]


def floor_rows(base, pushes: int, starts: int, seed: int, scale: float) -> dict:
    """Per setting: the mean deviation over ``pushes`` pushes from ``starts`` starts each."""
    from push_sim.direct import kinematics_for, plan_config_for
    from push_sim.world import PushWorld
    out = {}
    for name in SETTINGS:
        rng = np.random.default_rng(seed)
        actions = random_actions(rng, pushes, clear=True)
        devs, failed = [], 0
        with PushWorld(setting_world(name, base), seed=seed) as world:
            kin, ws = kinematics_for(world)
            plan = plan_config_for(world)
            try:
                for a in actions:
                    got = [push_from(world, kin, ws, plan, setting_start(name, rng, k), a)
                           for k in range(starts)]
                    ok = [g for g in got if g is not None]
                    failed += len(got) - len(ok)
                    if len(ok) >= 2:
                        devs.append(deviation(np.array(ok), scale))
            finally:
                kin.close()
        d = np.array(devs)
        out[name] = {"pushes": len(devs), "failed": failed, "position": float(d[:, 0].mean()),
                     "yaw": float(d[:, 1].mean()), "scalar": float(d[:, 2].mean())}
        print(f"{name:<10} {len(devs)} pushes x {starts}: position "
              f"{1e3 * out[name]['position']:.2f} mm, yaw "
              f"{math.degrees(out[name]['yaw']):.2f} deg, scalar "
              f"{1e3 * out[name]['scalar']:.2f} mm", flush=True)
    return out


def yaw_sweep(base, seed: int) -> list:
    """One push at the yaws of SWEEP_YAWS_DEG (quiet, uniform table): its box-frame change."""
    from push_sim.direct import kinematics_for, plan_config_for
    from push_sim.world import PushWorld
    rows = []
    with PushWorld(setting_world("yaws", base), seed=seed) as world:
        kin, ws = kinematics_for(world)
        plan = plan_config_for(world)
        try:
            for deg in SWEEP_YAWS_DEG:
                d = push_from(world, kin, ws, plan, np.array([*PLACE, math.radians(deg)]),
                              np.array(SWEEP_ACTION))
                rows.append({"yaw_deg": deg, "delta": None if d is None else d.tolist()})
        finally:
            kin.close()
    return rows


def model_groups(world, model, n: int, seed: int, scale: float) -> dict:
    """The model's errors on ``n`` random general pushes off the zone, by group."""
    from bench.bench_world_models import groups
    from push_common.geometry import state_delta_box
    from push_sim.direct import kinematics_for, plan_config_for, push_once
    rng = np.random.default_rng(seed + 7)
    kin, ws = kinematics_for(world)
    plan = plan_config_for(world)
    states, actions, afters = [], [], []
    try:
        for k, a in enumerate(random_actions(rng, n, clear=False)):
            side = 1.0 if k % 2 else -1.0
            world.reset_box(np.array([side * rng.uniform(0.2, 0.45), rng.uniform(-0.35, 0.35),
                                      rng.uniform(-math.pi, math.pi)]))
            before = world.box_pose()
            status, after = push_once(world, kin, ws, a, plan)
            if status == 0:
                states.append(before)
                actions.append(a)
                afters.append(after)
    finally:
        kin.close()
    states, actions, afters = np.array(states), np.array(actions), np.array(afters)
    pred = model.predict_numpy(states, actions)
    e = state_delta_box(pred.mean, afters)
    pos2 = e[:, 0] ** 2 + e[:, 1] ** 2
    yaw2 = e[:, 2] ** 2
    sc2 = pos2 + scale ** 2 * yaw2
    where = groups(world, states)
    label = np.where(corner_distance(actions[:, 0]) < CORNER_CLEAR, "near a corner",
                     np.where(where == "patch edge", "patch edge", "rest"))
    out = {"pushes": int(len(states)), "groups": {}}
    for g in ("near a corner", "patch edge", "rest", "all"):
        m = np.ones(len(states), bool) if g == "all" else label == g
        if not m.any():
            continue
        out["groups"][g] = {"n": int(m.sum()), "rms_position": float(np.sqrt(pos2[m].mean())),
                            "rms_yaw": float(np.sqrt(yaw2[m].mean())),
                            "rms_scalar": float(np.sqrt(sc2[m].mean())),
                            "sigma_hat": float(pred.uncertainty[m].mean()),
                            "share": float(sc2[m].sum() / sc2.sum())}
    return out


def markdown(out: dict) -> str:
    f = out["floor"]
    lines = [f"# The plain table's floor for a box-frame model (planar world, seed "
             f"{out['world_seed']}, angle length scale {out['angle_length_scale']} m/rad)", "",
             f"{out['pushes']} general pushes (contact >= {CORNER_CLEAR:.0%} of the face from a "
             f"corner), each from {out['starts']} starts; the mean over pushes of one push's "
             "outcomes' spread (standard deviations; the RMS error of a model that predicts each "
             "push's mean outcome):", "",
             "| setting | what varies | position (mm) | yaw (deg) | scalar (mm) |",
             "|---|---|---|---|---|"]
    what = {"repeat": "nothing but the world's per-push noise",
            "positions": "the position (noise off, uniform tiles)",
            "yaws": "the world yaw (noise off, uniform tiles)",
            "all": "position and yaw, noise and tiles as they are"}
    for name in SETTINGS:
        if name in f:
            r = f[name]
            lines.append(f"| {name} | {what[name]} | {1e3 * r['position']:.2f} | "
                         f"{math.degrees(r['yaw']):.2f} | {1e3 * r['scalar']:.2f} |")
    sweep = [r for r in out.get("sweep", []) if r["delta"] is not None]
    if sweep:
        d = np.array([r["delta"] for r in sweep])
        lines += ["", f"One push (s, alpha, L) = {SWEEP_ACTION} at yaw "
                  + ", ".join(f"{r['yaw_deg']}" for r in sweep) + " deg (noise off, uniform "
                  "tiles): dx " + " / ".join(f"{1e3 * v:.1f}" for v in d[:, 0]) + " mm, dy "
                  + " / ".join(f"{1e3 * v:.1f}" for v in d[:, 1]) + " mm, dtheta "
                  + " / ".join(f"{math.degrees(v):.1f}" for v in d[:, 2]) + " deg."]
    m = out.get("model_errors")
    if m:
        lines += ["", f"Model {out['model']} on {m['pushes']} random general pushes off the "
                  "zone (any contact, any yaw):", "",
                  "| group | n | RMS position (mm) | RMS yaw (deg) | RMS scalar (mm) | "
                  "mean sigma-hat (mm) | share of squared error |", "|---|---|---|---|---|---|---|"]
        for g, r in m["groups"].items():
            lines.append(f"| {g} | {r['n']} | {1e3 * r['rms_position']:.2f} | "
                         f"{math.degrees(r['rms_yaw']):.2f} | {1e3 * r['rms_scalar']:.2f} | "
                         f"{1e3 * r['sigma_hat']:.2f} | {r['share']:.0%} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", help="model file (push_train's); without it the world alone")
    p.add_argument("--pushes", type=int, default=20)
    p.add_argument("--starts", type=int, default=6)
    p.add_argument("--random", type=int, default=160, help="random pushes off the zone")
    p.add_argument("--world-seed", type=int, default=3)
    p.add_argument("--json", type=Path)
    p.add_argument("--markdown", type=Path)
    args = p.parse_args(argv)
    if args.pushes < 1 or args.starts < 2 or args.random < 1:
        raise SystemExit("--pushes and --random must be >= 1 and --starts >= 2")
    from push_common.world_config import world_config
    from push_models.base import DEFAULT_ANGLE_LENGTH_SCALE, set_torch_threads
    from push_planner.runs import aversion
    set_torch_threads()
    provenance.current().add_seeds(world_seed=args.world_seed)
    model = None
    if args.model:
        from push_models.io import load_model
        provenance.current().add_data([args.model])
        model = load_model(args.model)
    scale = float(model.angle_length_scale) if model is not None else DEFAULT_ANGLE_LENGTH_SCALE
    base = world_config(aversion.WORLD)
    out = {"world_seed": args.world_seed, "angle_length_scale": scale, "pushes": args.pushes,
           "starts": args.starts,
           "floor": floor_rows(base, args.pushes, args.starts, args.world_seed, scale),
           "sweep": yaw_sweep(base, args.world_seed)}
    if model is not None:
        from push_sim.world import PushWorld
        with PushWorld(base, seed=args.world_seed) as world:
            out["model_errors"] = model_groups(world, model, args.random, args.world_seed, scale)
        out["model"] = provenance.relative(Path(args.model))
    md = markdown(out)
    print(md)
    write_json(args.json, out)
    if args.markdown:
        provenance.write_markdown(args.markdown, md, provenance.current().record())
    return 0


if __name__ == "__main__":
    sys.exit(main())
