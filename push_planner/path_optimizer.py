"""Low-uncertainty path optimisation, the paper's Algorithm 2 (STOMP-like; pure).

Shapes: T waypoints (start and goal included), N samples per iteration, [..., 2] points
``(x, y)`` in the world frame, metres.

The problem (Eq. sigma_cost)::

    minimise    S(tau) = alpha * sum_i sigma(x_i)      subject to  x_min <= x_i <= x_max

over the interior waypoints ``x_1 .. x_{T-2}`` of a path whose ends are the start and the goal.
``sigma`` is an uncertainty heat map (:class:`Heatmap`, bilinear) or any callable
``xy [..., 2] -> sigma [...]``. One iteration::

    dx[n, i]  ~ N(0, noise_std^2 I_2)                 i = 1 .. T-2,  n = 1 .. N
    x[n, i]   = clip(x_i + dx[n, i])                  (state constraints)
    S[n]      = cost of sample path n
    w[n]      = weights(S)                            Eq. pi_weight (push_planner.path_integral)
    x_i       = clip(x_i + sum_n w[n] (x[n, i] - x_i))   Eq. pi_delta_x, effective perturbation

Choices where the paper leaves room (each a :class:`PathOptimizerConfig` field):

* Stopping: the paper's ``while S >= eps`` compares a cost with the threshold of a cost *change*;
  implemented as: stop when ``|S_prev - S| < epsilon`` for ``patience`` consecutive iterations
  (default 1), or after ``max_iterations``. ``S`` is the cost of the updated path.
* Cost scale: ``cost_scaling="mean"`` is the algorithm's loop, ``alpha / P * sum`` over the P
  points checked; ``"sum"`` is Eq. sigma_cost, ``alpha * sum``. The scale changes nothing in the
  normalised weighting; it matters for ``epsilon`` and for the plain-softmax weighting.
  ``"length"`` (not in the paper) is ``alpha * integral of sigma ds`` along the polyline: each
  checked point of a segment weighs the segment's length over k + 1 (the goal weighs nothing).
  With the paper's scales a path's cost is its points' sigma whatever its length, so a detour
  round a region costs nothing for its length; with ``"length"`` a detour pays off only where
  the sigma-hat it avoids exceeds the sigma-hat of the extra way it takes (the box meets
  sigma-hat once per push, and a longer way takes more pushes).
  ``"variance"`` (not in the paper) is ``alpha * integral of sigma^2 ds``, weighed as
  ``"length"``: a push of scalar sigma-hat s surprises the box by s^2 in expectation (squared
  metres), and the pushes along a way of length l number about l over the push length, so it
  is the path's expected sum of squared surprises. A region k times as uncertain as the rest
  weighs k^2 times as much per metre: a surprise that loses the box or costs pushes grows
  faster than linearly with its size, and a map's ratio of 1.5 (what a general-push model
  shows) is 2.25 here. No parameter; its costs are sigma-hat's square, so its ``epsilon`` is
  about sigma-hat times the length's (config/planar_alg2_variance.yaml).
* Noise: the paper draws ``N(0, I)``; in metres that is larger than most workspaces, so the
  standard deviation is ``noise_std`` (``noise_std=1`` is the paper's literal choice).
* Weights: ``weighting="path"`` gives each sample one weight from its whole path cost (the
  brief's and Eq. pi_weight's ``S(tau_n)``). ``"cost_to_go"`` is STOMP's per-waypoint form,
  ``w[n, i]`` from the cost of sample n from waypoint i to the goal; it credits each waypoint's
  perturbation with less of the other waypoints' noise and converges in fewer iterations.
  Temperature as in push_planner.mppi: ``"normalised"`` (h (S - S_min) / (S_max - S_min), the
  default, with PI^2's typical h = 10) or ``"softmax"`` (S / h).
* Cost terms: the sum of push_planner.critics' :class:`UncertaintyCost` (Eq. sigma_cost) and,
  with ``smoothness_weight`` > 0, :class:`SmoothnessCost`.
* Smoothness (``smoothness_weight`` > 0, default 0 = the paper): adds
  ``smoothness_weight * sum_i |x_{i+1} - 2 x_i + x_{i-1}|^2`` (squared second differences,
  m^2) to S. Without it nothing in the cost holds the waypoints apart or in order: they may
  bunch up in low-uncertainty spots, zig-zag, and leave gaps that a tracking controller has to
  cross blindly. With it the path stays evenly spaced and smooth at the price of higher
  uncertainty where a bend is needed.
* Densified check (``densify`` = k > 0): sigma is also evaluated at k evenly spaced points inside
  every segment, so a segment that jumps across a high-uncertainty region is charged for it
  (with k = 0 only the waypoints are, as in the paper, and two waypoints may straddle a
  narrow ridge). P = T + (T - 1) k points per path.
* Order (``ordered``, default on): nothing in the paper's cost holds the waypoints in order,
  so they drift to low-uncertainty spots and bunch up there (the path then is a set of points,
  not a path: a tracking controller visits clusters near the start and beyond the goal). With
  ``ordered`` every sampled path and every updated path is resampled at T points evenly spaced
  by arc length along its polyline after its waypoints are put in the order of their
  projections on the start-goal line (:func:`order_path`: a loop or a zig-zag that turns back
  is undone): the waypoints stay in order from start to goal, evenly spaced and moving on
  towards the goal, and the cost still only sees sigma (a detour round a region costs no
  length unless ``cost_scaling`` is ``"length"`` or ``"variance"``). ``ordered=False`` is the
  paper's literal algorithm.
* Kinematic constraint (``max_spacing`` > 0): a sampled path whose waypoints lie more than
  ``max_spacing`` apart (along the path, after resampling; each segment, without) is infeasible
  (weight zero), and an update that would break it is shortened by halving until it holds (or
  dropped). It bounds the detour: T - 1 segments of at most ``max_spacing``.
* The result: ``best_waypoints`` is the lowest-cost path seen, the straight line included, so
  it is never worse than the straight line in the optimiser's own cost.
* Non-finite costs (e.g. a :class:`Heatmap` with ``outside="inf"``) get weight zero; if every
  sample is non-finite the iteration makes no update.
* Hazards (``hazards``, not in the paper): where the box is lost (a hole in the table). Every
  checked point (waypoints and densified points) inside one, grown by ``hazard_margin``, adds
  ``hazard_cost`` times (1 + its depth inside, 0 at the edge and 1 in the middle) to the sigma
  it is charged, so a path round the hole beats one across it
  whatever the heat map says there (mppi_node charges its predicted states the same way: a
  waypoint in a hole is one MPPI will not reach). A finite cost, not an infinite one, so that
  samples that cross less of a hazard still weigh more than those that cross more of it; the
  depth term makes the cost change as a point moves out, so the stopping rule on the cost's
  change does not end the search while the path is still in the hole.
* Footprint (path_optimizer_node's ``footprint`` = r > 0, not in the paper, which plans the box
  as a point): the heat map is dilated by a disk of radius r (:meth:`Heatmap.dilated`: each
  cell takes the largest sigma-hat within r of it), so a path keeps the box's parts, not only
  its centre, r away from uncertainty (the planar box's foot pads reach 6.9 cm from its centre,
  and MPPI follows a path to within a few cm).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence, Union

import numpy as np
import torch

from push_planner.config import PathOptimizerConfig
from push_planner.critics import Critic, Rollouts, SmoothnessCost, UncertaintyCost, total_terms
from push_planner.path_integral import path_integral_weights

logger = logging.getLogger(__name__)

CostFn = Callable[[np.ndarray], np.ndarray]
_OUTSIDE = ("edge", "inf")


class Heatmap:
    """An uncertainty heat map on a rectilinear grid with bilinear lookup.

    Args:
        grid: [H, W] sigma values; ``grid[j, i]`` is the value at ``(xs[i], ys[j])`` (rows are y).
        xs: [W] strictly increasing x coordinates (m), W >= 2.
        ys: [H] strictly increasing y coordinates (m), H >= 2.
        outside: what a point outside ``[xs[0], xs[-1]] x [ys[0], ys[-1]]`` gets: ``"edge"``
            (default) the value at the nearest point of the map's border (clamped coordinates:
            no data beyond the map, so no claim that it is better or worse than the border), or
            ``"inf"`` (+inf: the optimiser gives such samples weight zero).
    """

    def __init__(self, grid, xs, ys, outside: str = "edge"):
        g = np.asarray(grid, dtype=float)
        x = np.asarray(xs, dtype=float).reshape(-1)
        y = np.asarray(ys, dtype=float).reshape(-1)
        if x.size < 2 or y.size < 2:
            raise ValueError(f"xs and ys need at least 2 values each, got {x.size} and {y.size}")
        if g.shape != (y.size, x.size):
            raise ValueError(f"grid must be [len(ys), len(xs)] = [{y.size}, {x.size}], "
                             f"got {list(g.shape)}")
        if not (np.all(np.diff(x) > 0) and np.all(np.diff(y) > 0)):
            raise ValueError("xs and ys must be strictly increasing")
        if not (np.isfinite(g).all() and np.isfinite(x).all() and np.isfinite(y).all()):
            raise ValueError("grid, xs and ys must be finite")
        if outside not in _OUTSIDE:
            raise ValueError(f"outside must be one of {_OUTSIDE}, got {outside!r}")
        self.grid, self.xs, self.ys, self.outside = g, x, y, outside

    @classmethod
    def from_function(cls, fn: CostFn, xs, ys, outside: str = "edge") -> "Heatmap":
        """Sample ``fn(xy [H, W, 2]) -> [H, W]`` on the grid ``xs`` x ``ys``."""
        x = np.asarray(xs, dtype=float)
        y = np.asarray(ys, dtype=float)
        X, Y = np.meshgrid(x, y)
        return cls(np.asarray(fn(np.stack([X, Y], -1)), dtype=float), x, y, outside)

    def dilated(self, radius: float) -> "Heatmap":
        """This map with every cell the largest value of the cells within ``radius`` m of it
        (a disk in cell units of each axis; beyond the map's border the border's values, as
        ``outside="edge"`` reads them). ``radius`` 0: the same values. ValueError when it is
        negative or not finite."""
        r = float(radius)
        if not (np.isfinite(r) and r >= 0.0):
            raise ValueError(f"the footprint radius must be a finite number >= 0 m, got {radius!r}")
        dx, dy = float(np.min(np.diff(self.xs))), float(np.min(np.diff(self.ys)))
        kx, ky = int(np.floor(r / dx + 1e-9)), int(np.floor(r / dy + 1e-9))
        padded = np.pad(self.grid, ((ky, ky), (kx, kx)), mode="edge")
        H, W = self.grid.shape
        out = self.grid.copy()
        for j in range(-ky, ky + 1):
            for i in range(-kx, kx + 1):
                if (i * dx) ** 2 + (j * dy) ** 2 <= r * r * (1 + 1e-9):
                    np.maximum(out, padded[ky + j:ky + j + H, kx + i:kx + i + W], out=out)
        return Heatmap(out, self.xs, self.ys, self.outside)

    def __call__(self, xy) -> np.ndarray:
        """Bilinear sigma at points ``xy`` [..., 2] -> [...] (float64)."""
        p = np.asarray(xy, dtype=float)
        if p.shape[-1:] != (2,):
            raise ValueError(f"points must be [..., 2], got shape {list(p.shape)}")
        xs, ys, g = self.xs, self.ys, self.grid
        x = np.clip(p[..., 0], xs[0], xs[-1])
        y = np.clip(p[..., 1], ys[0], ys[-1])
        i = np.clip(np.searchsorted(xs, x, side="right") - 1, 0, xs.size - 2)
        j = np.clip(np.searchsorted(ys, y, side="right") - 1, 0, ys.size - 2)
        tx = (x - xs[i]) / (xs[i + 1] - xs[i])
        ty = (y - ys[j]) / (ys[j + 1] - ys[j])
        v = ((1 - tx) * (1 - ty) * g[j, i] + tx * (1 - ty) * g[j, i + 1]
             + (1 - tx) * ty * g[j + 1, i] + tx * ty * g[j + 1, i + 1])
        if self.outside == "inf":
            out = ((p[..., 0] < xs[0]) | (p[..., 0] > xs[-1])
                   | (p[..., 1] < ys[0]) | (p[..., 1] > ys[-1]))
            v = np.where(out, np.inf, v)
        return v


def heatmap_from_model(model, workspace: Sequence[float], cell_size: float,
                       num_actions: int = 32, seed: int = 0, through_centre: bool = False,
                       max_rows: int = 65536, outside: str = "edge",
                       footprint: float = 0.0) -> Heatmap:
    """The paper's Monte Carlo heat map over ``workspace`` [x_min, x_max, y_min, y_max] (m), as
    Experiment 1 builds it: push_models.heatmap.uncertainty_heatmap (cells of about
    ``cell_size`` m, each cell's centre; mean sigma-hat over ``num_actions`` random actions and
    box yaws, the same samples in every cell; ``through_centre``: the pushes pass through the box
    centre, as the data of the planar experiments did).

    ``footprint`` > 0: the map dilated by a disk of that radius (m; :meth:`Heatmap.dilated`).
    A cell whose uncertainty is not finite gets the largest finite cell's value. Raises
    ValueError if no cell is finite (a model that answers NaN or inf everywhere gives no path to
    optimise).
    """
    from push_models.heatmap import uncertainty_heatmap

    x0, x1, y0, y1 = (float(v) for v in workspace)
    if not cell_size > 0.0:
        raise ValueError(f"cell_size must be > 0 m, got {cell_size!r}")
    res = (max(1, int(round((x1 - x0) / cell_size))), max(1, int(round((y1 - y0) / cell_size))))
    grid, xs, ys = uncertainty_heatmap(model, (x0, x1), (y0, y1), res, theta=None,
                                       n_actions=num_actions, rng=np.random.default_rng(seed),
                                       max_rows=max_rows, through_centre=through_centre)
    finite = np.isfinite(grid)
    if not finite.any():
        raise ValueError(f"the heat map has no finite cell ({grid.size} cells): the model "
                         "answered no finite uncertainty")
    if not finite.all():  # unknown cells are taken to be as uncertain as the worst known one
        grid = np.where(finite, grid, grid[finite].max())
    return Heatmap(grid, xs, ys, outside).dilated(footprint)


@dataclass
class PathResult:
    """What :func:`optimise_path` returns.

    Attributes:
        waypoints: [T, 2] the optimised path (row 0 = start, row T-1 = goal).
        cost_history: cost of the path before the first iteration and after each one.
        iterations: iterations run.
        converged: True if it stopped on the epsilon criterion, False at the iteration cap.
        best_waypoints: [T, 2] the lowest-cost path seen (the noisy updates need not be
            monotone; ``waypoints`` is the algorithm's final path).
    """

    waypoints: np.ndarray
    cost_history: list = field(default_factory=list)
    iterations: int = 0
    converged: bool = False
    best_waypoints: Optional[np.ndarray] = None

    @property
    def initial_cost(self) -> float:
        return float(self.cost_history[0])

    @property
    def cost(self) -> float:
        return float(self.cost_history[-1])

    @property
    def best_cost(self) -> float:
        """The cost of ``best_waypoints``: never above :attr:`initial_cost`."""
        return float(min(self.cost_history))


def weights(costs: np.ndarray, config: PathOptimizerConfig) -> np.ndarray:
    """Eq. pi_weight along axis 0 of ``costs`` [N, ...] with the config's temperature (float64;
    non-finite costs get weight 0, a column without a finite cost all-zero weights)."""
    return path_integral_weights(torch.from_numpy(np.ascontiguousarray(costs, dtype=float)),
                                 config.temperature, config.temperature_mode).numpy()


def _points(paths: np.ndarray, densify: int) -> np.ndarray:
    """[..., T, 2] waypoints -> [..., T-1, k+1, 2] points per segment start (k = densify),
    plus the last waypoint appended by the caller."""
    a = paths[..., :-1, :]
    d = paths[..., 1:, :] - a
    f = np.arange(densify + 1, dtype=float) / (densify + 1)             # [k+1]
    return a[..., :, None, :] + f[:, None] * d[..., :, None, :]


def path_critics(config: PathOptimizerConfig, num_points: int) -> list[Critic]:
    """The cost terms of a path checked at ``num_points`` points: the uncertainty (alpha, or
    alpha / P for ``cost_scaling="mean"``; for ``"length"`` and ``"variance"`` the points'
    sigma, or its square, come weighted by their lengths) and, if its weight is > 0, the
    smoothness."""
    scale = config.alpha / num_points if config.cost_scaling == "mean" else config.alpha
    out: list[Critic] = [UncertaintyCost(scale)]
    if config.smoothness_weight > 0.0:
        out.append(SmoothnessCost(config.smoothness_weight))
    return out


def hazard_depth(xy: np.ndarray, rectangles) -> np.ndarray:
    """[...] how deep the points xy [..., 2] lie inside ``rectangles`` [(x0, x1, y0, y1), ...]:
    the distance to the nearest side over half the shorter side (0 at the edge, 1 at the
    middle), the deepest over the rectangles; -1 outside every one."""
    xy = np.asarray(xy, float)
    b = np.asarray(rectangles, float).reshape(-1, 4)
    x, y = xy[..., 0:1], xy[..., 1:2]
    inward = np.minimum(np.minimum(x - b[:, 0], b[:, 1] - x),
                        np.minimum(y - b[:, 2], b[:, 3] - y))          # [..., R], < 0 outside
    half = 0.5 * np.minimum(b[:, 1] - b[:, 0], b[:, 3] - b[:, 2])
    depth = np.where(inward >= 0.0, inward / half, -1.0)
    return depth.max(-1)


def in_rectangles(xy: np.ndarray, rectangles) -> np.ndarray:
    """[...] bool: the points xy [..., 2] lie in one of ``rectangles`` [(x0, x1, y0, y1), ...]."""
    if len(rectangles) == 0:
        return np.zeros(np.shape(xy)[:-1], bool)
    return hazard_depth(xy, rectangles) >= 0.0


def _charged(sigma: CostFn, config: PathOptimizerConfig) -> CostFn:
    """``sigma`` plus, at every point inside a (grown) hazard, hazard_cost times (1 + its
    depth): the count of points inside tells paths apart, the depth lets an update that moves
    a point towards the edge lower the cost (module docstring)."""
    if not config.hazards or config.hazard_cost <= 0.0:
        return sigma
    rects, cost = config.hazard_rectangles(), config.hazard_cost

    def charged(xy):
        depth = hazard_depth(xy, rects)
        return (np.asarray(sigma(xy), dtype=float)
                + np.where(depth >= 0.0, cost * (1.0 + depth), 0.0))
    return charged


def path_costs(paths: np.ndarray, sigma: CostFn, config: PathOptimizerConfig,
               per_waypoint: bool = False) -> np.ndarray:
    """Cost S of paths [..., T, 2] -> [...] (or [..., T] per-waypoint terms that sum to S).

    Per-waypoint term i: alpha-scaled sigma at waypoint i and the densified points of segment
    i -> i+1 (each with hazard_cost added inside a hazard), plus the smoothness term centred on
    waypoint i.
    """
    T = paths.shape[-2]
    k = config.densify
    sigma = _charged(sigma, config)
    seg = np.asarray(sigma(_points(paths, k)), dtype=float)              # [..., T-1, k+1]
    last = np.asarray(sigma(paths[..., -1, :]), dtype=float)             # [...]
    if config.cost_scaling in ("length", "variance"):
        # integral of sigma (or sigma^2) ds: a point stands for 1 / (k + 1) of its segment,
        # the goal for none
        if config.cost_scaling == "variance":
            seg = seg * seg
        ds = np.linalg.norm(np.diff(paths, axis=-2), axis=-1) / (k + 1)  # [..., T-1]
        seg = seg * ds[..., None]
        last = np.zeros_like(last)
    at_waypoint = np.concatenate([seg.sum(-1), last[..., None]], -1)     # [..., T]
    # The critics read step-major arrays: waypoints first.
    r = Rollouts(states=np.moveaxis(paths, -2, 0), sigma=np.moveaxis(at_waypoint, -1, 0))
    terms = np.moveaxis(total_terms(path_critics(config, T + (T - 1) * k), r), 0, -1)
    return terms if per_waypoint else terms.sum(-1)


def resample_path(paths: np.ndarray) -> np.ndarray:
    """Paths [..., T, 2] resampled at T points evenly spaced by arc length along each polyline
    (the ends kept; a path of zero length stays as it is)."""
    p = np.asarray(paths, dtype=float)
    flat = p.reshape(-1, *p.shape[-2:])
    T = flat.shape[1]
    seg = np.linalg.norm(np.diff(flat, axis=1), axis=-1)                 # [B, T-1]
    cum = np.concatenate([np.zeros((flat.shape[0], 1)), np.cumsum(seg, 1)], 1)   # [B, T]
    out = flat.copy()
    for b in range(flat.shape[0]):
        total = cum[b, -1]
        if not total > 0.0:
            continue
        s = np.linspace(0.0, total, T)
        out[b, :, 0] = np.interp(s, cum[b], flat[b, :, 0])
        out[b, :, 1] = np.interp(s, cum[b], flat[b, :, 1])
        out[b, 0], out[b, -1] = flat[b, 0], flat[b, -1]
    return out.reshape(p.shape)


def spacing(paths: np.ndarray) -> np.ndarray:
    """Largest distance between consecutive waypoints of paths [..., T, 2] -> [...]."""
    return np.linalg.norm(np.diff(np.asarray(paths, float), axis=-2), axis=-1).max(-1)


def _direction(start, goal) -> np.ndarray:
    d = np.asarray(goal, float) - np.asarray(start, float)
    return d / max(float(np.hypot(*d)), 1e-12)


def moves_on(paths: np.ndarray, start, goal) -> np.ndarray:
    """[...] whether every waypoint of paths [..., T, 2] projects on the line from ``start`` to
    ``goal`` no behind the one before it (no loop, no turning back)."""
    proj = np.asarray(paths, float) @ _direction(start, goal)            # [..., T]
    return np.all(np.diff(proj, axis=-1) >= -1e-9, axis=-1)


def order_path(paths: np.ndarray, start, goal) -> np.ndarray:
    """Paths [..., T, 2] with their interior waypoints moved into the band between the lines
    through ``start`` and ``goal`` perpendicular to the start-goal line (along that line) and
    sorted by their projection on it, then resampled at equal arc length
    (:func:`resample_path`): in order, evenly spaced, never turning back (:func:`moves_on`)."""
    p = np.array(paths, dtype=float)
    a = np.asarray(start, float)
    d = _direction(start, goal)
    length = float((np.asarray(goal, float) - a) @ d)
    proj = (p[..., 1:-1, :] - a) @ d                                     # [..., T-2]
    clipped = np.clip(proj, 0.0, length)
    p[..., 1:-1, :] += (clipped - proj)[..., None] * d
    idx = np.argsort(clipped, axis=-1, kind="stable")
    p[..., 1:-1, :] = np.take_along_axis(p[..., 1:-1, :], idx[..., None], axis=-2)
    return resample_path(p)


def optimise_path(start_xy, goal_xy, sigma: Union[Heatmap, CostFn],
                  config: Optional[PathOptimizerConfig] = None,
                  rng: Optional[np.random.Generator] = None) -> PathResult:
    """Algorithm 2: a low-uncertainty path of T waypoints from ``start_xy`` to ``goal_xy``.

    Args:
        start_xy, goal_xy: (x, y) in metres, inside ``[x_min, x_max]``; they stay fixed.
        sigma: a :class:`Heatmap` or any callable ``xy [..., 2] -> sigma [...]``.
        config: :class:`PathOptimizerConfig` (default one if None).
        rng: numpy Generator for the perturbations; default ``default_rng(0)``.
    Returns:
        :class:`PathResult`.
    """
    c = (config if config is not None else PathOptimizerConfig()).validate()
    if not callable(sigma):
        raise TypeError(f"sigma must be a Heatmap or a callable xy -> sigma, "
                        f"got {type(sigma).__name__}")
    if rng is None:
        rng = np.random.default_rng(0)
    elif not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    lo, hi = np.asarray(c.x_min), np.asarray(c.x_max)
    ends = []
    for name, p in (("start_xy", start_xy), ("goal_xy", goal_xy)):
        a = np.asarray(p, dtype=float).reshape(-1)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"{name} must be 2 finite numbers (x, y), got {p!r}")
        if np.any(a < lo) or np.any(a > hi):
            raise ValueError(f"{name}={a.tolist()} is outside the bounds x_min={c.x_min} "
                             f"x_max={c.x_max}")
        ends.append(a)
    T, N = c.num_waypoints, c.num_samples
    wp = np.linspace(ends[0], ends[1], T)                                # [T, 2]
    limit = c.max_spacing if c.max_spacing > 0.0 else np.inf
    if spacing(wp) > limit:
        raise ValueError(f"start and goal are {np.hypot(*(ends[1] - ends[0])):.3f} m apart: "
                         f"more than {T - 1} segments of max_spacing {c.max_spacing} m")

    def constrained(paths):
        return order_path(paths, ends[0], ends[1]) if c.ordered else paths

    def feasible(paths):
        return spacing(paths) <= limit

    cost = float(path_costs(wp, sigma, c))
    history = [cost]
    best = wp.copy()
    calm = 0
    converged = False
    for _ in range(c.max_iterations):
        noisy = np.broadcast_to(wp, (N, T, 2)).copy()
        noisy[:, 1:-1] += rng.standard_normal((N, T - 2, 2)) * c.noise_std
        np.clip(noisy[:, 1:-1], lo, hi, out=noisy[:, 1:-1])
        noisy = constrained(noisy)
        ok = feasible(noisy)                                             # [N]
        delta = noisy[:, 1:-1] - wp[1:-1]                                # effective [N, T-2, 2]
        if c.weighting == "path":
            costs = np.where(ok, path_costs(noisy, sigma, c), np.inf)
            w = weights(costs, c)
            step = np.einsum("n,nik->ik", w, delta)
        else:
            terms = path_costs(noisy, sigma, c, per_waypoint=True)       # [N, T]
            to_go = np.cumsum(terms[:, ::-1], 1)[:, ::-1]                # cost from i to goal
            to_go = np.where(ok[:, None], to_go, np.inf)
            w = weights(to_go[:, 1:-1], c)                              # [N, T-2]
            step = np.einsum("ni,nik->ik", w, delta)
        for _halving in range(8):
            moved = wp.copy()
            moved[1:-1] = np.clip(wp[1:-1] + step, lo, hi)
            moved = constrained(moved)
            if bool(feasible(moved)):
                wp = moved
                break
            step = step / 2.0
        new = float(path_costs(wp, sigma, c))
        if new < min(history):
            best = wp.copy()
        history.append(new)
        if abs(cost - new) < c.epsilon:
            calm += 1
            if calm >= c.patience:
                converged = True
                cost = new
                break
        else:
            calm = 0
        cost = new
    iterations = len(history) - 1
    logger.debug("optimise_path: %d iterations, cost %.6g -> %.6g, converged=%s",
                 iterations, history[0], history[-1], converged)
    return PathResult(waypoints=wp, cost_history=history, iterations=iterations,
                      converged=converged, best_waypoints=best)
