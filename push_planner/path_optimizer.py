"""Low-uncertainty path optimisation, the paper's Algorithm 2 (STOMP-like; pure numpy).

Shapes (STYLE 6): T waypoints (start and goal included), N samples per iteration, [..., 2] points
``(x, y)`` in the world frame, metres.

The problem (Eq. sigma_cost)::

    minimise    S(tau) = alpha * sum_i sigma(x_i)      subject to  x_min <= x_i <= x_max

over the interior waypoints ``x_1 .. x_{T-2}`` of a path whose ends are the start and the goal.
``sigma`` is an uncertainty heat map (:class:`Heatmap`, bilinear) or any callable
``xy [..., 2] -> sigma [...]``. One iteration::

    dx[n, i]  ~ N(0, noise_std^2 I_2)                 i = 1 .. T-2,  n = 1 .. N
    x[n, i]   = clip(x_i + dx[n, i])                  (state constraints)
    S[n]      = cost of sample path n
    w[n]      = weights(S)                            Eq. pi_weight
    x_i       = clip(x_i + sum_n w[n] (x[n, i] - x_i))   Eq. pi_delta_x, effective perturbation

Choices where the paper leaves room (each a :class:`PathOptimizerConfig` field):

* Stopping: the paper's ``while S >= eps`` compares a cost with the threshold of a cost *change*;
  implemented as: stop when ``|S_prev - S| < epsilon`` for ``patience`` consecutive iterations
  (default 1), or after ``max_iterations``. ``S`` is the cost of the updated path.
* Cost scale: ``cost_scaling="mean"`` is the algorithm's loop, ``alpha / P * sum`` over the P
  points checked; ``"sum"`` is Eq. sigma_cost, ``alpha * sum``. The scale changes nothing in the
  normalised weighting; it matters for ``epsilon`` and for the plain-softmax weighting.
* Noise: the paper draws ``N(0, I)``; in metres that is larger than most workspaces, so the
  standard deviation is ``noise_std`` (``noise_std=1`` is the paper's literal choice).
* Weights: ``weighting="path"`` gives each sample one weight from its whole path cost (the
  brief's and Eq. pi_weight's ``S(tau_n)``). ``"cost_to_go"`` is STOMP's per-waypoint form,
  ``w[n, i]`` from the cost of sample n from waypoint i to the goal; it credits each waypoint's
  perturbation with less of the other waypoints' noise and converges in fewer iterations.
  Temperature as in push_planner.mppi: ``"normalised"`` (h (S - S_min) / (S_max - S_min), the
  default, with PI^2's typical h = 10) or ``"softmax"`` (S / h).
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
* Non-finite costs (e.g. a :class:`Heatmap` with ``outside="inf"``) get weight zero; if every
  sample is non-finite the iteration makes no update.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional, Sequence, Union

import numpy as np

logger = logging.getLogger(__name__)

CostFn = Callable[[np.ndarray], np.ndarray]
_OUTSIDE = ("edge", "inf")
_SCALINGS = ("mean", "sum")
_WEIGHTINGS = ("path", "cost_to_go")
_TEMPERATURE_MODES = ("normalised", "softmax")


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

    @property
    def lower(self) -> np.ndarray:
        """[2] (x, y) of the map's lower-left corner."""
        return np.array([self.xs[0], self.ys[0]])

    @property
    def upper(self) -> np.ndarray:
        """[2] (x, y) of the map's upper-right corner."""
        return np.array([self.xs[-1], self.ys[-1]])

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
                       max_rows: int = 65536, outside: str = "edge") -> Heatmap:
    """The paper's Monte Carlo heat map over ``workspace`` [x_min, x_max, y_min, y_max] (m), as
    Experiment 1 builds it: push_models.heatmap.uncertainty_heatmap (cells of about
    ``cell_size`` m, each cell's centre; mean sigma-hat over ``num_actions`` random actions and
    box yaws, the same samples in every cell; ``through_centre``: the pushes pass through the box
    centre, as the data of the planar experiments did).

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
    return Heatmap(grid, xs, ys, outside)


@dataclass
class PathOptimizerConfig:
    """Parameters of :func:`optimise_path` (module docstring for the choices).

    Attributes:
        num_waypoints: T, waypoints including start and goal (>= 3).
        num_samples: N, sampled paths per iteration (>= 1).
        alpha: the positive constant multiplying the cost.
        noise_std: standard deviation of the waypoint perturbations (m, > 0).
        epsilon: threshold of the cost change that stops the optimisation (>= 0).
        patience: consecutive iterations under epsilon before stopping (>= 1).
        max_iterations: iteration cap (>= 0).
        x_min, x_max: (x, y) workspace bounds (m), x_min < x_max.
        smoothness_weight: weight of the squared second differences (>= 0; 0 = the paper).
        temperature: h (> 0).
        temperature_mode: "normalised" or "softmax" (as in push_planner.mppi).
        weighting: "path" or "cost_to_go".
        cost_scaling: "mean" (alpha / P sum) or "sum" (alpha sum).
        densify: extra sigma checks inside each segment (>= 0).
    """

    num_waypoints: int = 20
    num_samples: int = 30
    alpha: float = 1.0
    noise_std: float = 0.05
    epsilon: float = 1e-6
    patience: int = 1
    max_iterations: int = 300
    x_min: tuple[float, float] = (-1.0, -1.0)
    x_max: tuple[float, float] = (1.0, 1.0)
    smoothness_weight: float = 0.0
    temperature: float = 10.0
    temperature_mode: str = "normalised"
    weighting: str = "path"
    cost_scaling: str = "mean"
    densify: int = 0

    def __post_init__(self):
        self.validate()

    def validate(self) -> "PathOptimizerConfig":
        """Raise ValueError/TypeError naming the bad field and value; return self."""
        for name, lo in (("num_waypoints", 3), ("num_samples", 1), ("patience", 1),
                         ("max_iterations", 0), ("densify", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise TypeError(f"{name} must be an int, got {v!r}")
            if v < lo:
                raise ValueError(f"{name} must be >= {lo}, got {v}")
            setattr(self, name, int(v))
        for name in ("alpha", "noise_std", "temperature", "epsilon", "smoothness_weight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(float(v)):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
            setattr(self, name, float(v))
        for name in ("alpha", "noise_std", "temperature"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("epsilon", "smoothness_weight"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("x_min", "x_max"):
            v = tuple(float(c) for c in getattr(self, name))
            if len(v) != 2 or not all(math.isfinite(c) for c in v):
                raise ValueError(f"{name} must be 2 finite numbers (x, y), got {v!r}")
            setattr(self, name, v)
        if not (self.x_min[0] < self.x_max[0] and self.x_min[1] < self.x_max[1]):
            raise ValueError(f"x_min must be below x_max in x and y, got x_min={self.x_min} "
                             f"x_max={self.x_max}")
        for name, allowed in (("temperature_mode", _TEMPERATURE_MODES),
                              ("weighting", _WEIGHTINGS), ("cost_scaling", _SCALINGS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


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

    @property
    def best_cost(self) -> float:
        return float(min(self.cost_history))


def weights_numpy(costs: np.ndarray, temperature: float, mode: str = "normalised",
                  axis: int = 0) -> np.ndarray:
    """Eq. pi_weight along ``axis`` of ``costs`` (numpy twin of mppi.path_integral_weights).

    Non-finite costs get weight 0; a slice with no finite cost gets all-zero weights.
    """
    S = np.asarray(costs, dtype=float)
    finite = np.isfinite(S)
    lo = np.where(finite, S, np.inf).min(axis=axis, keepdims=True)
    with np.errstate(invalid="ignore", over="ignore"):
        if mode == "normalised":
            hi = np.where(finite, S, -np.inf).max(axis=axis, keepdims=True)
            span = np.maximum(hi - lo, np.finfo(float).tiny)
            z = -temperature * (S - lo) / span
        elif mode == "softmax":
            z = -(S - lo) / temperature
        else:
            raise ValueError(f"mode must be one of {_TEMPERATURE_MODES}, got {mode!r}")
        e = np.where(finite, np.exp(np.where(finite, z, 0.0)), 0.0)
    total = e.sum(axis=axis, keepdims=True)
    return e / np.where(total > 0, total, 1.0)


def _points(paths: np.ndarray, densify: int) -> np.ndarray:
    """[..., T, 2] waypoints -> [..., T-1, k+1, 2] points per segment start (k = densify),
    plus the last waypoint appended by the caller."""
    a = paths[..., :-1, :]
    d = paths[..., 1:, :] - a
    f = np.arange(densify + 1, dtype=float) / (densify + 1)             # [k+1]
    return a[..., :, None, :] + f[:, None] * d[..., :, None, :]


def path_costs(paths: np.ndarray, sigma: CostFn, config: PathOptimizerConfig,
               per_waypoint: bool = False) -> np.ndarray:
    """Cost S of paths [..., T, 2] -> [...] (or [..., T] per-waypoint terms that sum to S).

    Per-waypoint term i: alpha-scaled sigma at waypoint i and the densified points of segment
    i -> i+1, plus the smoothness term centred on waypoint i.
    """
    c = config
    T = paths.shape[-2]
    k = c.densify
    P = T + (T - 1) * k
    scale = c.alpha / P if c.cost_scaling == "mean" else c.alpha
    seg = np.asarray(sigma(_points(paths, k)), dtype=float)              # [..., T-1, k+1]
    last = np.asarray(sigma(paths[..., -1, :]), dtype=float)             # [...]
    terms = np.concatenate([seg.sum(-1), last[..., None]], -1) * scale   # [..., T]
    if c.smoothness_weight > 0.0:
        dd = paths[..., 2:, :] - 2.0 * paths[..., 1:-1, :] + paths[..., :-2, :]
        sm = c.smoothness_weight * (dd * dd).sum(-1)                     # [..., T-2]
        terms = terms.copy()
        terms[..., 1:-1] += sm
    return terms if per_waypoint else terms.sum(-1)


def optimise_path(start_xy, goal_xy, sigma: Union[Heatmap, CostFn],
                  config: Optional[PathOptimizerConfig] = None,
                  rng: Optional[np.random.Generator] = None) -> PathResult:
    """Algorithm 2: a low-uncertainty path of T waypoints from ``start_xy`` to ``goal_xy``.

    Args:
        start_xy, goal_xy: (x, y) in metres, inside ``[x_min, x_max]``; they stay fixed.
        sigma: a :class:`Heatmap` or any callable ``xy [..., 2] -> sigma [...]``.
        config: :class:`PathOptimizerConfig` (default one if None).
        rng: numpy Generator for the perturbations (STYLE 9); default ``default_rng(0)``.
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
    cost = float(path_costs(wp, sigma, c))
    history = [cost]
    best = wp.copy()
    calm = 0
    converged = False
    it = 0
    for it in range(1, c.max_iterations + 1):
        noisy = np.broadcast_to(wp, (N, T, 2)).copy()
        noisy[:, 1:-1] += rng.standard_normal((N, T - 2, 2)) * c.noise_std
        np.clip(noisy[:, 1:-1], lo, hi, out=noisy[:, 1:-1])
        delta = noisy[:, 1:-1] - wp[1:-1]                                # effective [N, T-2, 2]
        if c.weighting == "path":
            w = weights_numpy(path_costs(noisy, sigma, c), c.temperature, c.temperature_mode)
            step = np.einsum("n,nik->ik", w, delta)
        else:
            terms = path_costs(noisy, sigma, c, per_waypoint=True)       # [N, T]
            to_go = np.cumsum(terms[:, ::-1], 1)[:, ::-1]                # cost from i to goal
            w = weights_numpy(to_go[:, 1:-1], c.temperature, c.temperature_mode)  # [N, T-2]
            step = np.einsum("ni,nik->ik", w, delta)
        wp[1:-1] = np.clip(wp[1:-1] + step, lo, hi)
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
    logger.debug("optimise_path: %d iterations, cost %.6g -> %.6g, converged=%s",
                 it, history[0], history[-1], converged)
    return PathResult(waypoints=wp, cost_history=history, iterations=it,
                      converged=converged, best_waypoints=best)
