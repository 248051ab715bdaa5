"""The paper's uncertainty heat-map: mean predicted uncertainty per box position (pure).

For each cell of a grid of box positions, the scalar uncertainty (base module) is averaged
over ``n_actions`` Monte-Carlo random pushes (push_common.geometry ``[s, alpha, L]``: s ~ U[0, 4),
alpha ~ U[-max_angle, max_angle], L ~ U[length_range]; or pushes through the centre), i.e. the
action is marginalised out, as for the paper's Fig. "ensembleResults".
By default every cell uses the same action (and yaw) samples, common random numbers: the
differences between cells are then the model's, not the Monte-Carlo draw's (with a fresh draw
per cell, 32 actions leave a cell-to-cell noise of several per cent of the mean).
``component="epistemic"`` maps the part of the uncertainty due to lack of data alone
(``Prediction.sigma_epistemic``) instead of the total sigma-hat.
All cells and actions go through the model as one batch (split into chunks of at most
``max_rows`` rows only to bound memory), with no Python loop over cells.
"""
from __future__ import annotations

from typing import Optional, Union

import numpy as np
import torch

from push_common.geometry import centre_angle
from push_models.base import (
    DEFAULT_ANGLE_LENGTH_SCALE,
    ForwardModel,
    box_half_extents,
    scalar_uncertainty,
)
from push_models.dataset import in_regions


def uncertainty_heatmap(model: ForwardModel, x_range, y_range, resolution: Union[int, tuple] = 50,
                        theta: Optional[float] = 0.0, n_actions: int = 32,
                        rng: Optional[np.random.Generator] = None, max_rows: int = 1 << 17,
                        common_samples: bool = True, component: str = "total",
                        through_centre: bool = False, half_extents=None,
                        max_angle: float = 1.2217, length_range=(0.01, 0.07)):
    """Mean scalar uncertainty over random actions on a grid of box positions.

    Args:
        model: any ForwardModel.
        x_range, y_range: (low, high) in metres (world frame).
        resolution: cells per axis, an int or (n_x, n_y) (each >= 1).
        theta: box yaw for every sample (rad), or None to draw it ~ U(-pi, pi) per sample
            (marginalising the orientation too).
        n_actions: Monte-Carlo actions per cell (>= 1).
        rng: numpy Generator (default: seed 0).
        max_rows: largest batch handed to ``model.predict`` at once.
        common_samples: the same ``n_actions`` (action, yaw) samples in every cell (default);
            False draws them afresh per cell.
        component: "total" (sigma-hat, the paper's) or "epistemic" (lack-of-data part only).
        through_centre: each sampled push's line passes through the box centre (its angle
            from push_common.geometry.centre_angle with ``half_extents`` (a, b), m; default
            the model's box), the actions of data collected that way; default: alpha ~
            U[-max_angle, max_angle].
        max_angle: rad; length_range: (low, high) m of the sampled pushes (the collection's
            defaults).
    Returns:
        grid [H, W] float64 (row i is y = ys[i], column j is x = xs[j]; metres), xs [W], ys [H]
        (cell centres).
    """
    nx, ny = (resolution, resolution) if np.isscalar(resolution) else tuple(resolution)
    nx, ny = int(nx), int(ny)
    if nx < 1 or ny < 1:
        raise ValueError(f"resolution must be >= 1 per axis, got {resolution!r}")
    if n_actions < 1:
        raise ValueError(f"n_actions must be >= 1, got {n_actions}")
    if not (x_range[1] > x_range[0] and y_range[1] > y_range[0]):
        raise ValueError(f"ranges must be (low, high) with low < high, got {x_range}, {y_range}")
    if component not in ("total", "epistemic"):
        raise ValueError(f"component must be 'total' or 'epistemic', got {component!r}")
    rng = rng if rng is not None else np.random.default_rng(0)
    dx = (x_range[1] - x_range[0]) / nx
    dy = (y_range[1] - y_range[0]) / ny
    xs = x_range[0] + dx * (np.arange(nx) + 0.5)
    ys = y_range[0] + dy * (np.arange(ny) + 0.5)
    gx, gy = np.meshgrid(xs, ys)                                           # [H, W]
    n_rows = nx * ny * n_actions
    cell_xy = np.repeat(np.column_stack([gx.ravel(), gy.ravel()]), n_actions, axis=0)
    n_draw = n_actions if common_samples else n_rows
    th = rng.uniform(-np.pi, np.pi, n_draw) if theta is None else np.full(n_draw, float(theta))
    actions = np.column_stack([rng.uniform(0.0, 4.0, n_draw),
                               rng.uniform(-max_angle, max_angle, n_draw),
                               rng.uniform(length_range[0], length_range[1], n_draw)])
    if through_centre:
        half = box_half_extents(model) if half_extents is None else half_extents
        actions[:, 1] = centre_angle(actions[:, 0], half)
    if common_samples:
        th, actions = np.tile(th, nx * ny), np.tile(actions, (nx * ny, 1))
    states = torch.as_tensor(np.column_stack([cell_xy, th]), dtype=torch.float32)
    actions = torch.as_tensor(actions, dtype=torch.float32)
    unc = torch.empty(n_rows, dtype=torch.float64)
    with torch.no_grad():
        for start in range(0, n_rows, max_rows):
            sl = slice(start, start + max_rows)
            pred = model.predict(states[sl], actions[sl])
            if component == "total":
                unc[sl] = pred.uncertainty.double()
            else:
                unc[sl] = scalar_uncertainty(torch.as_tensor(pred.sigma_epistemic).double(),
                                             getattr(model, "angle_length_scale",
                                                     DEFAULT_ANGLE_LENGTH_SCALE))
    grid = unc.view(ny, nx, n_actions).mean(-1).numpy()
    return grid, xs, ys


def region_ratio(grid, xs, ys, regions) -> dict:
    """Mean uncertainty inside the regions, outside them, and their ratio."""
    X, Y = np.meshgrid(xs, ys)
    inside = in_regions(np.stack([X.ravel(), Y.ravel()], -1), regions).reshape(grid.shape)
    mi = float(grid[inside].mean()) if inside.any() else float("nan")
    mo = float(grid[~inside].mean()) if (~inside).any() else float("nan")
    return {"mean_inside": mi, "mean_outside": mo, "ratio": mi / mo if mo > 0 else float("nan")}
