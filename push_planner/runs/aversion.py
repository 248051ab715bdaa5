"""What uncertainty aversion buys in the planar world: scenario, planners and measures (pure).

The planar world's unpredictable zone (push_common.world_config, ``world_config("planar")``)
redraws its friction for every push, so a push whose box touches it has an outcome no model can
predict (the spread of the same push is 8x the spread outside it). A model trained on pushes
there says so with a larger sigma-hat. This module holds what the experiments need to ask
whether planning around that sigma-hat pays:

* :func:`crossing_pairs`: start/goal pairs whose straight line crosses the zone;
* :data:`PLANNERS`: the planners compared, each a parameter file under ``config/``
  (:data:`STUDY_PLANNERS` the study's four);
* :func:`run_measures`: one run's numbers (success, pushes, final error, outcomes outside the
  model's 2-sigma prediction, pushes in the zone);
* :func:`summarise` and :func:`study_markdown`: the table over pairs, with confidence intervals.

Shapes: K pushes of a run; poses [K + 1, 3] (start, then after each push), actions [K, 3].
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from push_common.geometry import wrap_angle
from push_common.world_config import world_config

WORLD = "planar"
#: Where a box lying in the zone counts: its 4 x 3 foot pads (world.py), any of them inside.
PAD_GRID = (4, 3)
#: The start and goal of Experiments 3 and 4 and the demo: the straight line crosses the zone
#: 4-6 cm above its middle. Exactly through the middle, the ways round above and below cost the
#: same, and MPPI's weighted mean of samples that go both ways is the straight line.
DEMO_START, DEMO_GOAL = (-0.35, 0.06, 0.0), (0.35, 0.04, 0.0)
#: Success: within these of the goal inside the push budget (the issue's definition).
POSITION_TOLERANCE, ANGLE_TOLERANCE = 0.02, 0.2
#: Outcome outside the model's 2-sigma prediction: the (x, y) Mahalanobis distance > 2. A
#: calibrated Gaussian prediction has 1 - exp(-2) = 13.5 % of its outcomes there.
OUTSIDE_RADIUS = 2.0
EXPECTED_OUTSIDE = math.exp(-OUTSIDE_RADIUS ** 2 / 2.0)


@dataclass(frozen=True)
class Planner:
    """One planner of the comparison: a label and the parameter files of its nodes."""

    key: str
    label: str
    params_file: str           # config/<file>: mppi_node (and path_optimizer_node) parameters
    path_optimiser: bool       # Algorithm 2 runs first (path_optimizer_node is started)


PLANNERS = (
    Planner("gamma0", "gamma = 0 (Algorithm 1 without aversion)", "planar_gamma0.yaml", False),
    Planner("averse", "Algorithm 1, gamma > 0", "planar_averse.yaml", False),
    Planner("alg2", "Algorithm 2, then Algorithm 1 (gamma = 0)", "planar_alg2.yaml", True),
    Planner("averse_h2", "Algorithm 1, gamma > 0, the paper's horizon T = 2",
            "planar_averse_h2.yaml", False),
    Planner("alg2_smooth", "Algorithm 2 with a smoothness term, then Algorithm 1 (gamma = 0)",
            "planar_alg2_smooth.yaml", True),
    Planner("alg2_averse", "Algorithm 2, then Algorithm 1 with gamma > 0 (both)",
            "planar_alg2_averse.yaml", True),
    Planner("alg2_footprint", "Algorithm 2 with the box's footprint, then Algorithm 1 "
            "(gamma = 0)", "planar_alg2_footprint.yaml", True),
    Planner("alg2_length", "Algorithm 2 with the path's length in its cost, then Algorithm 1 "
            "(gamma = 0)", "planar_alg2_length.yaml", True),
    Planner("alg2_variance", "Algorithm 2 with the integral of sigma-hat squared along the "
            "path, then Algorithm 1 (gamma = 0)", "planar_alg2_variance.yaml", True),
    Planner("alg2_footprint_averse", "Algorithm 2 with the box's footprint, then Algorithm 1 "
            "with gamma > 0", "planar_alg2_footprint_averse.yaml", True),
)
#: The study's four planners (issue: gamma = 0, averse Algorithm 1, Algorithm 2, and both).
STUDY_PLANNERS = ("gamma0", "averse", "alg2", "alg2_averse")


def zone_rectangles(world: str = WORLD) -> list:
    """The unpredictable zones of ``world`` as (x0, x1, y0, y1) in m."""
    return [(z.region.x[0], z.region.x[1], z.region.y[0], z.region.y[1])
            for z in world_config(world).surface.zones]


def workspace(world: str = WORLD) -> tuple:
    """(x0, x1, y0, y1) of the box workspace the collector uses in ``world`` (m)."""
    w = world_config(world).box_workspace
    return (w.x[0], w.x[1], w.y[0], w.y[1])


def nearest_pair(pairs, others) -> float:
    """How near a pair of ``pairs`` comes to a pair of ``others`` (m): the smallest, over both
    lists' pairs, of the larger of the start-to-start and goal-to-goal distances (0 where a
    pair is in both)."""
    if not len(pairs) or not len(others):
        return math.inf
    a = np.asarray([[s[:2], g[:2]] for s, g in pairs], float)     # [n, 2, 2]
    b = np.asarray([[s[:2], g[:2]] for s, g in others], float)
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)               # [n, m, 2]
    return float(d.max(axis=-1).min())


def _segment_hits_rectangle(p, q, rect, samples: int = 200) -> bool:
    t = np.linspace(0.0, 1.0, samples)[:, None]
    pts = np.asarray(p)[None, :2] * (1 - t) + np.asarray(q)[None, :2] * t
    x0, x1, y0, y1 = rect
    return bool(np.any((pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0)
                       & (pts[:, 1] <= y1)))


def crossing_pairs(n: int, seed: int = 0, world: str = WORLD, margin: float = 0.10) -> list:
    """``n`` (start, goal) pairs, each [3] (yaw 0), whose straight line crosses the zone.

    Starts lie ``margin`` m or more left of the zone and goals as far right (every other pair
    the other way round), both inside the collector's workspace less the box's half length, so
    that the straight line runs through the middle of the zone and a way around it exists on
    both sides.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    zones = zone_rectangles(world)
    if not zones:
        raise ValueError(f"world {world!r} has no unpredictable zone")
    zx0, zx1, zy0, zy1 = zones[0]
    wx0, wx1, _, _ = workspace(world)
    half = world_config(world).box_size[0] / 2.0
    rng = np.random.default_rng(seed)
    pairs = []
    while len(pairs) < n:
        left = np.array([rng.uniform(wx0 + half, zx0 - margin),
                         rng.uniform(zy0 + 0.3 * (zy1 - zy0), zy1 - 0.3 * (zy1 - zy0)), 0.0])
        right = np.array([rng.uniform(zx1 + margin, wx1 - half),
                          rng.uniform(zy0 + 0.3 * (zy1 - zy0), zy1 - 0.3 * (zy1 - zy0)), 0.0])
        start, goal = (left, right) if len(pairs) % 2 == 0 else (right, left)
        if _segment_hits_rectangle(start, goal, zones[0]):
            pairs.append((start, goal))
    return pairs


def pads_in_zone(poses, world: str = WORLD) -> np.ndarray:
    """[K] whether any foot pad of the box at each pose [K, 3] lies in a zone."""
    return pads_in(poses, zone_rectangles(world), world)


def pads_in(poses, rectangles: Sequence, world: str = WORLD) -> np.ndarray:
    """[K] whether any foot pad of ``world``'s box at each pose [K, 3] lies in one of
    ``rectangles`` (x0, x1, y0, y1)."""
    cfg = world_config(world)
    a, b = cfg.box_size[0] / 2.0, cfg.box_size[1] / 2.0
    nx, ny = PAD_GRID
    px = (np.arange(nx) + 0.5) / nx * 2 * a - a
    py = (np.arange(ny) + 0.5) / ny * 2 * b - b
    local = np.stack(np.meshgrid(px, py), -1).reshape(-1, 2)                # [P, 2]
    p = np.atleast_2d(np.asarray(poses, float))
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    wx = p[:, None, 0] + c[:, None] * local[None, :, 0] - s[:, None] * local[None, :, 1]
    wy = p[:, None, 1] + s[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
    inside = np.zeros(p.shape[0], bool)
    for x0, x1, y0, y1 in rectangles:
        inside |= np.any((wx >= x0) & (wx <= x1) & (wy >= y0) & (wy <= y1), axis=1)
    return inside


def unseen_rectangles(world_cfg) -> list:
    """The unseen regions of a WorldConfig (push_common.world_config.UnseenRegion) as
    (x0, x1, y0, y1) in m."""
    return [(*u.region.x, *u.region.y) for u in world_cfg.surface.unseen]


def leave_out_unseen(data, world_cfg, world: str = WORLD):
    """(the transitions of ``data`` (push_models.dataset.Transitions) whose box has no foot pad
    in an unseen region of ``world_cfg`` before or after its push, the number set aside): the
    training data of a world with UnseenRegion. ``data`` itself when it has none. Unlike
    Transitions.lesion (Experiment 1: by the start's centre) it goes by the box's foot pads at
    both ends, the test :func:`unseen_measures` counts a run's pushes with."""
    rects = unseen_rectangles(world_cfg)
    if not rects or not len(data):
        return data, 0
    out = pads_in(data.states, rects, world) | pads_in(data.next_states, rects, world)
    return data.select(np.flatnonzero(~out)), int(out.sum())


def unseen_measures(run: dict, rects: Sequence, world: str = WORLD) -> dict:
    """A run's pushes into the unseen regions ``rects`` (its box had a foot pad in one before
    or after the push) and how many of their outcomes fell outside the model's 2-sigma
    prediction (the run's ``mahalanobis``, one per executed push)."""
    p = np.atleast_2d(np.asarray(run["poses"], float))
    k = p.shape[0] - 1
    if k < 1:
        return {"pushes_in_unseen": 0, "outside_2sigma_in_unseen": 0}
    inside = pads_in(p, rects, world)
    push_in = inside[:-1] | inside[1:]
    dist = np.asarray(run.get("mahalanobis", []), float)
    outside = (int(np.sum(dist[push_in[:len(dist)]] > OUTSIDE_RADIUS))
               if len(dist) == k else None)
    return {"pushes_in_unseen": int(push_in.sum()), "outside_2sigma_in_unseen": outside}


#: A push counts as near a hazard when the box centre lay this close to a hole (m) before or
#: after it: about the box's half width, so that one surprise can take the box in.
HAZARD_RADIUS = 0.05


def hole_rectangles(world_cfg) -> list:
    """The holes of a WorldConfig as (x0, x1, y0, y1) in m."""
    return [(*h.region.x, *h.region.y) for h in world_cfg.surface.holes]


def near_hazard(poses, holes: Sequence, radius: float = HAZARD_RADIUS) -> np.ndarray:
    """[K] whether each box centre of ``poses`` [K, 3] lies within ``radius`` of a hole
    (x0, x1, y0, y1)."""
    p = np.atleast_2d(np.asarray(poses, float))
    out = np.zeros(p.shape[0], bool)
    for x0, x1, y0, y1 in holes:
        dx = np.maximum(np.maximum(x0 - p[:, 0], p[:, 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - p[:, 1], p[:, 1] - y1), 0.0)
        out |= np.hypot(dx, dy) <= radius
    return out


def hazard_refusal(world_cfg, margin: float = 0.10) -> Optional[str]:
    """Why the holes or unseen regions of ``world_cfg`` do not suit :func:`crossing_pairs`
    (None when they do): a hole that a box at a start or goal of the distribution (any such
    pose, yaw 0, plus HAZARD_RADIUS) would touch, or an unseen region such a box would."""
    holes = hole_rectangles(world_cfg)
    unseen = unseen_rectangles(world_cfg)
    if not holes and not unseen:
        return None
    zones = [(z.region.x[0], z.region.x[1], z.region.y[0], z.region.y[1])
             for z in world_cfg.surface.zones]
    if not zones:
        return "the world has holes or unseen regions but no unpredictable zone to cross"
    zx0, zx1, zy0, zy1 = zones[0]
    w = world_cfg.box_workspace
    a, b = world_cfg.half_extents
    half = world_cfg.box_size[0] / 2.0
    ylo, yhi = zy0 + 0.3 * (zy1 - zy0), zy1 - 0.3 * (zy1 - zy0)
    ends = [(w.x[0] + half, zx0 - margin), (zx1 + margin, w.x[1] - half)]
    for kind, rects, grow in (("hole", holes, HAZARD_RADIUS), ("unseen region", unseen, 0.0)):
        for k, (hx0, hx1, hy0, hy1) in enumerate(rects):
            for ex0, ex1 in ends:
                if (hx0 < ex1 + a + grow and ex0 - a - grow < hx1
                        and hy0 < yhi + b + grow and ylo - b - grow < hy1):
                    return (f"{kind} {k} (x {hx0:.3f}..{hx1:.3f}, y {hy0:.3f}..{hy1:.3f}) lies "
                            f"within {grow * 100:.0f} cm of a box at a start or goal of the "
                            f"pairs (x {ex0:.3f}..{ex1:.3f}, y {ylo:.3f}..{yhi:.3f}): move it")
    return None


def outside_prediction(model, before, actions, after, radius: float = OUTSIDE_RADIUS):
    """[K] whether each push's outcome fell outside the model's ``radius``-sigma prediction of
    the box position ((x, y) Mahalanobis distance with the predicted per-axis sigma), and the
    distances [K]."""
    import torch
    b = np.atleast_2d(np.asarray(before, float))
    if b.shape[0] == 0:
        return np.zeros(0, bool), np.zeros(0)
    with torch.no_grad():
        p = model.predict(torch.as_tensor(b, dtype=torch.float32),
                          torch.as_tensor(np.atleast_2d(actions), dtype=torch.float32))
    mean = np.asarray(p.mean, float)[:, :2]
    sig = np.maximum(np.asarray(p.sigma, float)[:, :2], 1e-12)
    d = np.sqrt((((np.atleast_2d(after)[:, :2] - mean) / sig) ** 2).sum(1))
    return d > radius, d


def run_measures(poses, actions, goal, model=None, budget: Optional[int] = None,
                 world: str = WORLD, holes: Sequence = ()) -> dict:
    """One run's measures. ``poses`` [K + 1, 3] (start and after every executed push),
    ``actions`` [K, 3] the pushes executed, ``goal`` [3]; ``model`` (a ForwardModel) for the
    outcomes outside its 2-sigma prediction.

    Returns a JSON-ready dict: ``success`` (within POSITION_TOLERANCE and ANGLE_TOLERANCE at some
    pose), ``success_position`` (within POSITION_TOLERANCE, whatever the yaw),
    ``pushes_to_success`` (first such pose's index, else None), ``final_error`` (m) and
    ``final_angle_error`` (rad) at the last pose, ``pushes``, ``pushes_in_zone`` (pushes whose
    box touched the zone at their start or end), ``outside_2sigma`` and ``n_predicted`` (pushes
    whose outcome fell outside the model's prediction, of those checked); with ``holes``
    (x0, x1, y0, y1), ``pushes_near_hazard`` (pushes whose box centre lay within HAZARD_RADIUS
    of one at their start or end).
    """
    p = np.atleast_2d(np.asarray(poses, float))
    g = np.asarray(goal, float)
    pos = np.hypot(p[:, 0] - g[0], p[:, 1] - g[1])
    ang = np.abs(wrap_angle(p[:, 2] - g[2]))
    ok = (pos <= POSITION_TOLERANCE) & (ang <= ANGLE_TOLERANCE)
    first = int(np.argmax(ok)) if ok.any() else None
    near = pos <= POSITION_TOLERANCE
    zone = pads_in_zone(p, world)
    k = p.shape[0] - 1
    out = {"success": bool(ok.any()), "pushes_to_success": first, "pushes": k,
           "success_position": bool(near.any()),
           "final_error": float(pos[-1]), "final_angle_error": float(ang[-1]),
           "pushes_in_zone": int(np.sum(zone[:-1] | zone[1:])) if k else 0}
    if holes:
        hz = near_hazard(p, holes)
        out["pushes_near_hazard"] = int(np.sum(hz[:-1] | hz[1:])) if k else 0
    if model is not None and k:
        outside, dist = outside_prediction(model, p[:-1], actions, p[1:])
        out.update(outside_2sigma=int(outside.sum()), n_predicted=int(outside.size),
                   mahalanobis=[float(v) for v in dist])
    if budget is not None:
        out["budget"] = int(budget)
    return out


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def bootstrap_interval(values, stat=np.mean, n_boot: int = 2000, seed: int = 0):
    """95 % percentile bootstrap interval of ``stat`` over ``values`` (None if empty)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return None
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    s = np.array([stat(v[i]) for i in idx])
    return (float(np.percentile(s, 2.5)), float(np.percentile(s, 97.5)))


def summarise(runs: Sequence[dict]) -> dict:
    """Measures of one planner over its runs (each a :func:`run_measures` dict)."""
    n = len(runs)
    succ = [r for r in runs if r["success"]]
    final = np.array([r["final_error"] for r in runs], float)
    pushes_ok = [r["pushes_to_success"] for r in succ]
    out_n = sum(r.get("outside_2sigma", 0) for r in runs)
    pred_n = sum(r.get("n_predicted", 0) for r in runs)
    pushes = sum(r["pushes"] for r in runs)
    zone = sum(r["pushes_in_zone"] for r in runs)
    return {
        "runs": n, "successes": len(succ), "success_rate": len(succ) / n if n else float("nan"),
        "success_ci": wilson_interval(len(succ), n),
        "lost": sum(bool(r.get("lost", False)) for r in runs),
        "position_successes": sum(r["success_position"] for r in runs),
        "pushes_to_success_mean": float(np.mean(pushes_ok)) if pushes_ok else None,
        "pushes_to_success_ci": bootstrap_interval(pushes_ok),
        "final_error_mean": float(final.mean()) if n else None,
        "final_error_ci": bootstrap_interval(final),
        "final_error_p90": float(np.percentile(final, 90)) if n else None,
        "final_error_p90_ci": bootstrap_interval(final, lambda v: np.percentile(v, 90)),
        "outside_2sigma": out_n, "predicted": pred_n,
        "outside_2sigma_rate": out_n / pred_n if pred_n else None,
        "outside_2sigma_ci": wilson_interval(out_n, pred_n) if pred_n else None,
        "pushes": pushes, "pushes_in_zone": zone,
        "zone_fraction": zone / pushes if pushes else None,
        "pushes_in_zone_per_run": zone / n if n else None,
        "pushes_near_hazard_per_run": (sum(r["pushes_near_hazard"] for r in runs) / n
                                       if n and all("pushes_near_hazard" in r for r in runs)
                                       else None),
        **_unseen_summary(runs),
    }


def _unseen_summary(runs: Sequence[dict]) -> dict:
    """The pushes into the unseen region per run and the share of their outcomes outside 2
    sigma, when the runs carry :func:`unseen_measures`."""
    if not runs or not all("pushes_in_unseen" in r for r in runs):
        return {}
    n_in = sum(r["pushes_in_unseen"] for r in runs)
    known = [r for r in runs if r.get("outside_2sigma_in_unseen") is not None]
    out = sum(r["outside_2sigma_in_unseen"] for r in known)
    n_known = sum(r["pushes_in_unseen"] for r in known)
    return {"pushes_in_unseen": n_in, "pushes_in_unseen_per_run": n_in / len(runs),
            "outside_2sigma_in_unseen": out, "predicted_in_unseen": n_known,
            "outside_2sigma_in_unseen_rate": out / n_known if n_known else None}


def _ci(ci, scale: float = 1.0, fmt: str = "{:.1f}") -> str:
    if ci is None:
        return ""
    return f" [{fmt.format(ci[0] * scale)}, {fmt.format(ci[1] * scale)}]"


def study_markdown(summaries: dict, labels: dict, setup: str) -> str:
    """The study's table: one row per planner (``summaries``: key -> :func:`summarise`)."""
    hazard = any(s.get("pushes_near_hazard_per_run") is not None for s in summaries.values())
    unseen = all("pushes_in_unseen_per_run" in s for s in summaries.values()) and summaries
    md = ["# What uncertainty aversion buys", "", setup, "",
          "| planner | success (95 % CI) | boxes lost | within 2 cm, any yaw | pushes to success | "
          "final error, mean (mm) | final error, 90th pct. (mm) | outcomes outside 2 sigma | "
          "pushes in the zone per run |" + (" pushes near the hole per run |" if hazard else "")
          + (" pushes into the unseen region per run (outside 2 sigma there) |" if unseen
             else ""),
          "|---|---|---|---|---|---|---|---|---|" + ("---|" if hazard else "")
          + ("---|" if unseen else "")]
    for key, s in summaries.items():
        pts = ("-" if s["pushes_to_success_mean"] is None else
               f"{s['pushes_to_success_mean']:.1f}{_ci(s['pushes_to_success_ci'])}")
        out = ("-" if s["outside_2sigma_rate"] is None else
               f"{100 * s['outside_2sigma_rate']:.1f} %{_ci(s['outside_2sigma_ci'], 100)} "
               f"({s['outside_2sigma']}/{s['predicted']})")
        md.append(f"| {labels[key]} | {s['successes']}/{s['runs']} "
                  f"({100 * s['success_rate']:.0f} %{_ci(s['success_ci'], 100, '{:.0f}')}) | "
                  f"{s['lost']}/{s['runs']} | {s['position_successes']}/{s['runs']} | {pts} | "
                  f"{1e3 * s['final_error_mean']:.1f}"
                  f"{_ci(s['final_error_ci'], 1e3)} | {1e3 * s['final_error_p90']:.1f}"
                  f"{_ci(s['final_error_p90_ci'], 1e3)} | {out} | "
                  f"{s['pushes_in_zone_per_run']:.1f} ({100 * s['zone_fraction']:.0f} % of "
                  "pushes) |" + (f" {s['pushes_near_hazard_per_run']:.1f} |" if hazard else "")
                  + (f" {s['pushes_in_unseen_per_run']:.1f} ("
                     + ("-" if s["outside_2sigma_in_unseen_rate"] is None else
                        f"{100 * s['outside_2sigma_in_unseen_rate']:.0f} %, "
                        f"{s['outside_2sigma_in_unseen']}/{s['predicted_in_unseen']}")
                     + ") |" if unseen else ""))
    md += ["", f"Success: within {POSITION_TOLERANCE * 100:.0f} cm and {ANGLE_TOLERANCE} rad of "
           "the goal at some pose inside the push budget (95 % Wilson interval). Boxes lost: runs "
           "in which a push sent the box off the table or into a hole (the run ends there). "
           "Final error: "
           "position error after the last executed push, whatever its status (95 % bootstrap "
           "intervals over pairs). Outside 2 "
           "sigma: the push's outcome lies more than 2 predicted sigmas from the predicted "
           f"position ((x, y) Mahalanobis distance; {100 * EXPECTED_OUTSIDE:.1f} % for a "
           "calibrated Gaussian prediction). In the zone: pushes whose box had a foot pad in the "
           "zone before or after the push."
           + (f" Near the hole: pushes whose box centre lay within {HAZARD_RADIUS * 100:.0f} cm "
              "of a hole before or after the push." if hazard else "")
           + (" Into the unseen region: pushes whose box had a foot pad in a region the "
              "training data leave out, before or after the push." if unseen else "")]
    return "\n".join(md) + "\n"
