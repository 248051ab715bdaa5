"""Fitting the Box2D baseline to data: a few physical parameters of push_models.box2d_model's
Box2DModel (box-table friction, torque factor, ...) identified by bounded Nelder-Mead on the
position and angle error of its predictions, and the residual sigma set from what is left.
"""
from __future__ import annotations

import dataclasses
import logging
from typing import Optional, Sequence

import numpy as np

from push_common.geometry import wrap_angle
from push_models.base import training_tensors
from push_models.box2d_model import Box2DConfig, Box2DModel

_LOG = logging.getLogger(__name__)

#: The parameters fit_box2d may identify.
FIT_PARAMETERS = ("box_friction", "pusher_friction", "torque_scale")


def _nelder_mead(f, x0, step, lo, hi, max_evals: int, tol: float):
    """Minimise f over the box [lo, hi] (points clipped into it) with Nelder-Mead; returns
    (x, f(x), evaluations)."""
    n = len(x0)
    pts = [np.clip(np.asarray(x0, float), lo, hi)]
    for k in range(n):
        p = pts[0].copy()
        p[k] = p[k] + step[k] if p[k] + step[k] <= hi[k] else p[k] - step[k]
        pts.append(np.clip(p, lo, hi))
    vals = [f(p) for p in pts]
    evals = len(pts)
    while evals < max_evals:
        order = np.argsort(vals)
        pts, vals = [pts[i] for i in order], [vals[i] for i in order]
        if vals[-1] - vals[0] <= tol * max(abs(vals[0]), 1e-12):
            break
        centroid = np.mean(pts[:-1], axis=0)
        xr = np.clip(centroid + (centroid - pts[-1]), lo, hi)
        fr = f(xr)
        evals += 1
        if fr < vals[0]:
            xe = np.clip(centroid + 2 * (centroid - pts[-1]), lo, hi)
            fe = f(xe)
            evals += 1
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = np.clip(centroid + 0.5 * (pts[-1] - centroid), lo, hi)
            fc = f(xc)
            evals += 1
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                for k in range(1, n + 1):
                    pts[k] = pts[0] + 0.5 * (pts[k] - pts[0])
                    vals[k] = f(pts[k])
                    evals += 1
    i = int(np.argmin(vals))
    return pts[i], vals[i], evals


def fit_box2d(inputs, targets, config: Optional[Box2DConfig] = None,
              parameters: Sequence[str] = ("pusher_friction", "torque_scale"),
              bounds: Optional[dict] = None, grid_points: int = 5, max_evals: int = 40,
              tol: float = 1e-4) -> Box2DModel:
    """Identify a few physical parameters of the Box2D model on transitions, as one would
    identify a real box, and set its residual sigma.

    A coarse grid over ``bounds`` (``grid_points`` per parameter) picks a start, then
    Nelder-Mead (at most ``max_evals`` more simulations of all rows) refines it, minimising the
    mean of dx^2 + dy^2 + (angle_length_scale * dtheta)^2 (box frame, m^2). ``residual_sigma``
    becomes the per-output RMS residual at the optimum. Only the actions matter (a push is
    invariant under planar motions); the states are checked and otherwise unused. The config's
    box must be the data's (its ``box_size``); ``max_push_length`` is raised to the data's
    longest push when it is shorter.

    At quasi-static pushing speeds the box-table friction barely changes a push (it scales the
    force and the torque limit together, so only the short slide after the pusher stops
    depends on it): the default fits pusher_friction and torque_scale only.

    Args:
        inputs: [n, 6] rows [x, y, theta, s, alpha, L] (push_models.dataset).
        targets: [n, 3] box-frame deltas (dx, dy, dtheta).
        config: starting config (default :meth:`Box2DConfig.from_world_config`).
        parameters: names from :data:`FIT_PARAMETERS`.
        bounds: {name: (low, high)}; defaults box_friction (0.05, 1.5), pusher_friction
            (0.0, 1.5), torque_scale (0.3, 2.0).
    Returns:
        a :class:`Box2DModel` with the fitted config; ``metadata["fit"]`` records the
        parameters, their start and fitted values, the loss, the RMS residuals and the count.
    Raises:
        ValueError: bad shapes, non-finite rows, unknown parameter names or bad bounds.
    """
    X, Y = training_tensors(inputs, targets, np.float64)
    X, Y = X.numpy(), Y.numpy()
    base = config if config is not None else Box2DConfig.from_world_config()
    if not isinstance(base, Box2DConfig):
        raise TypeError(f"config must be a Box2DConfig, got {type(base).__name__}")
    names = tuple(parameters)
    unknown = [p for p in names if p not in FIT_PARAMETERS]
    if not names or unknown or len(set(names)) != len(names):
        raise ValueError(f"fit_box2d: parameters {list(names)}: expected distinct names from "
                         f"{FIT_PARAMETERS}")
    if int(grid_points) < 2 or int(max_evals) < 0:
        raise ValueError(f"fit_box2d: grid_points={grid_points!r} (>= 2), "
                         f"max_evals={max_evals!r} (>= 0) expected")
    default_bounds = {"box_friction": (0.05, 1.5), "pusher_friction": (0.0, 1.5),
                      "torque_scale": (0.3, 2.0)}
    bounds = {**default_bounds, **(bounds or {})}
    lo = np.array([float(bounds[p][0]) for p in names])
    hi = np.array([float(bounds[p][1]) for p in names])
    floor = np.array([1e-3 if p != "pusher_friction" else 0.0 for p in names])
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)
            and np.all(lo >= floor)):
        raise ValueError(f"fit_box2d: bounds {dict((p, bounds[p]) for p in names)}: expected "
                         f"finite low < high, low >= 0 (> 0 for box_friction, torque_scale)")
    longest = float(X[:, 5].max()) if len(X) else 0.0
    model = Box2DModel(dataclasses.replace(
        base, residual_sigma=(0.0, 0.0, 0.0),
        max_push_length=max(base.max_push_length, longest)))
    L = model.angle_length_scale
    actions = X[:, 3:6]
    w = np.array([1.0, 1.0, L * L])

    def residuals(x):
        kw = dict(zip(names, (float(v) for v in x)))
        pred = model.simulate_delta(actions, **kw)
        r = pred - Y
        r[:, 2] = wrap_angle(r[:, 2])
        return r

    def loss(x):
        r = residuals(x)
        return float(np.mean(r * r @ w))

    start = np.array([float(getattr(base, p)) for p in names])
    axes = [np.linspace(lo[k], hi[k], int(grid_points)) for k in range(len(names))]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(names))
    grid_losses = [loss(g) for g in grid]
    x0 = grid[int(np.argmin(grid_losses))]
    step = (hi - lo) / (int(grid_points) - 1) / 2
    x, fx, evals = (x0, min(grid_losses), 0) if max_evals == 0 else \
        _nelder_mead(loss, x0, step, lo, hi, int(max_evals), tol)
    r = residuals(x)
    rms = np.sqrt(np.mean(r * r, axis=0))
    fitted = dict(zip(names, (float(v) for v in x)))
    model = Box2DModel(dataclasses.replace(base, residual_sigma=tuple(float(v) for v in rms),
                                           **fitted))
    model.metadata = {"fit": {
        "parameters": list(names), "start": dict(zip(names, start.tolist())),
        "fitted": fitted, "bounds": {p: [float(lo[k]), float(hi[k])] for k, p in
                                     enumerate(names)},
        "loss_m2": fx, "rms_residual": rms.tolist(), "transitions": int(len(X)),
        "evaluations": int(len(grid) + evals)}}
    _LOG.info("fit_box2d: %s, rms residual %s on %d transitions", fitted, rms.tolist(), len(X))
    return model
