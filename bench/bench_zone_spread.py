"""How far the same push spreads in the planar world, in the zone and on the plain table, against
the sigma-hat a model gives it.

Each push (a perimeter coordinate s, an angle alpha off the face normal and a length L) is
repeated ``--repeats`` times from the same pose through push_sim.direct (the executor's push
planning and the world's physics, no ROS graph); the world's spread is the standard deviation of
the outcomes, per dimension and in the planner's scalar metric (push_models.base.
scalar_uncertainty: sqrt(sd_x^2 + sd_y^2 + (l sd_theta)^2), l the model's angle length scale).
Beside it, the model's sigma-hat for the push (the scalar that MPPI's running cost weighs,
gamma * sigma-hat) and, for a hybrid with a place field, the part the field and the data
coverage add at the start. Then ``--random-actions`` random general pushes (any contact, up to 70
deg off the normal, 1-7 cm), each repeated the same way at every place: the world's mean spread
over general pushes in the zone against off it, the ratio any sigma-hat that tracks the world
could show on a heat map of general pushes. Last, the model's RMS errors on ``--random`` random
general pushes off the zone (its mean's accuracy there).

It measures why a sigma-hat penalty buys little in this world: the world's spread grows with
the push's length in the zone and hardly varies off it, while a model's sigma-hat is set by its
own error floor off the zone and rises little with the length.

Run: ``python bench/bench_zone_spread.py --model FILE [--repeats 12] [--random-actions 20]
[--random 80] [--json out.json] [--markdown out.md]``
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import write_json
from push_common import provenance

#: (label, box start x, y) of the places compared: the zone's middle and the plain table left
#: and right of it, where the crossing pairs start and end.
PLACES = (("in the zone", 0.0, 0.05), ("plain table, left", -0.35, 0.05),
          ("plain table, right", 0.35, -0.05))
#: (s, alpha) of the pushes repeated: through the middle of a long face, and off-centre at
#: 0.5 rad.
PUSHES = ((0.1, 0.0), (0.3, 0.5))
LENGTHS = (0.01, 0.03, 0.07)


def model_sigma(model, pose, action) -> tuple[float, float]:
    """(sigma-hat, the place field's part or nan) of ``action`` from ``pose``, in m."""
    import torch
    st = torch.tensor(np.array([pose]), dtype=torch.float64)
    ac = torch.tensor(np.array([action]), dtype=torch.float64)
    total = float(model.predict(st, ac).uncertainty[0])
    added = getattr(model, "added_uncertainty", None)
    place = None if added is None else added(st, ac)
    return total, (math.nan if place is None else float(place[0]))


def repeated(world, kin, ws, plan, model, label, x, y, action, repeats: int) -> dict:
    """The world's spread of ``action`` repeated from (x, y, 0) and the model's sigma-hat."""
    import torch

    from push_models.base import scalar_uncertainty
    from push_sim.direct import push_once
    outs, pose = [], None
    for _ in range(repeats):
        world.reset_box(np.array([x, y, 0.0]))
        pose = world.box_pose()
        _, after = push_once(world, kin, ws, action, plan)
        d = after - pose
        d[2] = math.remainder(d[2], 2 * math.pi)
        outs.append(d)
    o = np.array(outs)
    sd = o.std(axis=0)
    total, place = model_sigma(model, pose, action)
    scale = model.angle_length_scale
    return {"place": label, "x": x, "y": y, "s": float(action[0]), "alpha": float(action[1]),
            "length": float(action[2]), "moved": float(np.linalg.norm(o[:, :2].mean(0))),
            "world_sd": sd.tolist(),
            "world_spread": float(scalar_uncertainty(torch.tensor(sd), scale)),
            "sigma_hat": total, "place_part": place}


def spread_rows(world, kin, ws, plan, model, repeats: int) -> list:
    rows = []
    for label, x, y in PLACES:
        for s, alpha in PUSHES:
            for length in LENGTHS:
                r = repeated(world, kin, ws, plan, model, label, x, y,
                             np.array([s, alpha, length]), repeats)
                rows.append(r)
                print(f"{label:<20} s {s:.1f} alpha {alpha:.1f} L {100 * length:.0f} cm: world "
                      f"spread {1e3 * r['world_spread']:5.2f} mm (yaw "
                      f"{math.degrees(r['world_sd'][2]):.2f} deg), sigma-hat "
                      f"{1e3 * r['sigma_hat']:5.2f} mm"
                      + ("" if math.isnan(r["place_part"]) else
                         f" (place part {1e3 * r['place_part']:.2f})"), flush=True)
    return rows


def random_action_rows(world, kin, ws, plan, model, n: int, repeats: int, seed: int) -> list:
    """``n`` random general pushes, each repeated at every place of PLACES."""
    rng = np.random.default_rng(seed + 1)
    actions = np.column_stack([rng.uniform(0, 1, n), rng.uniform(-1.22, 1.22, n),
                               rng.uniform(0.01, 0.07, n)])
    rows = [repeated(world, kin, ws, plan, model, label, x, y, a, repeats)
            for a in actions for label, x, y in PLACES]
    for label, _, _ in PLACES:
        mine = [r for r in rows if r["place"] == label]
        print(f"{label:<20} {n} random pushes: mean world spread "
              f"{1e3 * np.mean([r['world_spread'] for r in mine]):.2f} mm, mean sigma-hat "
              f"{1e3 * np.mean([r['sigma_hat'] for r in mine]):.2f} mm", flush=True)
    return rows


def random_errors(world, kin, ws, plan, model, n: int, seed: int) -> dict:
    """RMS position (m) and yaw (rad) errors of ``model`` on ``n`` random general pushes whose
    start keeps the box off the zone (|x| >= 0.2 m), and its mean sigma per dimension
    (push_models.training.evaluate, world frame)."""
    from push_models.training import evaluate
    from push_sim.direct import push_once
    rng = np.random.default_rng(seed)
    states, actions, afters = [], [], []
    for k in range(n):
        x = rng.uniform(0.2, 0.45) * (1 if k % 2 else -1)
        start = np.array([x, rng.uniform(-0.35, 0.35), rng.uniform(-math.pi, math.pi)])
        action = np.array([rng.uniform(0, 1), rng.uniform(-1.2, 1.2), rng.uniform(0.01, 0.07)])
        world.reset_box(start)
        states.append(world.box_pose())
        actions.append(action)
        afters.append(push_once(world, kin, ws, action, plan)[1])
    m = evaluate(model, np.array(states), np.array(actions), np.array(afters))["world"]
    return {"pushes": n, "rms_position": float(math.hypot(*m["rmse"][:2])),
            "rms_yaw": float(m["rmse"][2]), "mean_sigma": m["mean_sigma"]}


def markdown(out: dict) -> str:
    lines = [f"# The same push, repeated: the world's spread against the model's sigma-hat "
             f"(model {out['model']}, {out['repeats']} repeats, world seed {out['world_seed']})",
             "", "| place | s | alpha (rad) | L (cm) | moved (mm) | world's spread (mm) | "
             "world's yaw sd (deg) | sigma-hat (mm) | its place part (mm) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in out["rows"]:
        lines.append(f"| {r['place']} | {r['s']:.1f} | {r['alpha']:.1f} | "
                     f"{100 * r['length']:.0f} | {1e3 * r['moved']:.1f} | "
                     f"{1e3 * r['world_spread']:.2f} | {math.degrees(r['world_sd'][2]):.2f} | "
                     f"{1e3 * r['sigma_hat']:.2f} | "
                     + ("-" if math.isnan(r["place_part"]) else f"{1e3 * r['place_part']:.2f}")
                     + " |")
    rand = out.get("random_actions") or []
    if rand:
        zone = [r for r in rand if r["place"] == PLACES[0][0]]
        plain = [r for r in rand if r["place"] != PLACES[0][0]]
        wz, wp = (float(np.mean([r["world_spread"] for r in g])) for g in (zone, plain))
        sz, sp = (float(np.mean([r["sigma_hat"] for r in g])) for g in (zone, plain))
        lines += ["", f"{len(zone)} random general pushes, each repeated {out['repeats']} times "
                  f"at every place: the world's mean spread {1e3 * wz:.2f} mm in the zone, "
                  f"{1e3 * wp:.2f} mm off it (**{wz / wp:.2f}x**); the model's mean sigma-hat "
                  f"{1e3 * sz:.2f} and {1e3 * sp:.2f} mm ({sz / sp:.2f}x)."]
    e = out["random"]
    lines += ["", f"Off the zone ({e['pushes']} random general pushes, |x| >= 0.2 m): the model's "
              f"RMS position error {1e3 * e['rms_position']:.2f} mm, yaw "
              f"{math.degrees(e['rms_yaw']):.2f} deg; its mean sigma (x, y, theta) "
              f"{1e3 * e['mean_sigma'][0]:.2f} mm, {1e3 * e['mean_sigma'][1]:.2f} mm, "
              f"{math.degrees(e['mean_sigma'][2]):.2f} deg."]
    ratio = {}
    for length in LENGTHS:
        rs = [r for r in out["rows"] if r["length"] == length]
        zone = np.mean([r["world_spread"] for r in rs if r["place"] == PLACES[0][0]])
        plain = np.mean([r["world_spread"] for r in rs if r["place"] != PLACES[0][0]])
        szone = np.mean([r["sigma_hat"] for r in rs if r["place"] == PLACES[0][0]])
        splain = np.mean([r["sigma_hat"] for r in rs if r["place"] != PLACES[0][0]])
        ratio[length] = (zone / plain, szone / splain)
    lines += ["", "Zone against plain table, per length: " + "; ".join(
        f"{100 * k:.0f} cm: the world {v[0]:.1f}x, sigma-hat {v[1]:.2f}x"
        for k, v in ratio.items()) + "."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="model file (push_train's)")
    p.add_argument("--repeats", type=int, default=12)
    p.add_argument("--random-actions", type=int, default=20,
                   help="random general pushes repeated at every place (0: none)")
    p.add_argument("--random", type=int, default=80, help="random pushes off the zone")
    p.add_argument("--world-seed", type=int, default=3)
    p.add_argument("--json", type=Path)
    p.add_argument("--markdown", type=Path)
    args = p.parse_args(argv)
    if args.repeats < 2 or args.random < 1 or args.random_actions < 0:
        raise SystemExit("--repeats must be >= 2, --random >= 1 and --random-actions >= 0")
    from push_common.world_config import world_config
    from push_models.base import set_torch_threads
    from push_models.io import load_model
    from push_planner.runs import aversion
    from push_sim.direct import kinematics_for, plan_config_for
    from push_sim.world import PushWorld
    set_torch_threads()
    provenance.current().add_data([args.model])
    provenance.current().add_seeds(world_seed=args.world_seed)
    model = load_model(args.model)
    with PushWorld(world_config(aversion.WORLD), seed=args.world_seed) as world:
        kin, ws = kinematics_for(world)
        plan = plan_config_for(world)
        try:
            rows = spread_rows(world, kin, ws, plan, model, args.repeats)
            rand_rows = random_action_rows(world, kin, ws, plan, model, args.random_actions,
                                           args.repeats, args.world_seed)
            rand = random_errors(world, kin, ws, plan, model, args.random, args.world_seed)
        finally:
            kin.close()
    out = {"model": provenance.relative(Path(args.model)), "repeats": args.repeats,
           "world_seed": args.world_seed, "angle_length_scale": model.angle_length_scale,
           "rows": rows, "random_actions": rand_rows, "random": rand}
    md = markdown(out)
    print(md)
    write_json(args.json, out)
    if args.markdown:
        provenance.write_markdown(args.markdown, md, provenance.current().record())
    return 0


if __name__ == "__main__":
    sys.exit(main())
