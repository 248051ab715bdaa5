"""Model predictive path integral control with exploration decay: the paper's Algorithm 1 (pure).

Shapes (STYLE 6): N samples, T horizon, nx = 3 state ``[x, y, theta]`` (world frame, m, m, rad),
nu = 3 action ``[direction_x, direction_y, contact]`` (box frame, push_sim.geometry).

One control step (:meth:`MPPI.step`), with the paper's symbols::

    eta = eta_init
    for l in 0..L:                                   # L + 1 iterations; L = 0 is one, no decay
        eps[n, t] ~ N(0, I_3)
        du[n, t]  = eta * eps[n, t] / (sqrt(rho) * sqrt(dt))                       Eq. del_u
        v[n, t]   = proj(u[t] + du[n, t])            # the sampled, valid action
        x[n, 0]   = x_init
        for t in 0..T-1:                             # one model call on all N rows per t
            x[n, t+1], sigma[n, t] = mu(x[n, t], v[n, t]), sigma(x[n, t], v[n, t])
        S[n] = sum_{t=0}^{T-1} r(x[n, t], v[n, t], sigma[n, t]) + phi(x[n, T])   Eq. cost_to_go
        w[n] = weights(S)                                                       Eq. pi_weight
        u[t] = proj(u[t] + sum_n w[n] (v[n, t] - u[t]))                         Eq. pi_delta_u
        eta  = eta_decay * eta
    send u[0]; u[t] = u[t+1] for t < T-1; u[T-1] = u_init

with Eq. mppi_cost ``r = gamma sigma + e^T Q e + v^T R v`` and Eq. mppi_final_cost
``phi = e_T^T Q e_T``, ``e = x - x_goal`` with the orientation error wrapped to (-pi, pi].

Index mapping and the sigma that enters r
    The paper's loops run ``i = 1..T-1`` over a trajectory whose actions are numbered
    ``u_1..u_T`` and then send ``u_0``; those indices do not agree with each other. Here the
    action sequence is ``u[0..T-1]`` (row 0 is the one sent), the states are ``x[0..T]``
    (``x[0]`` = the measured state) and ``sigma[t]`` is the model's scalar uncertainty of the
    transition *from* ``x[t]`` *under* ``v[t]`` (the paper's ``sigma_{i+1} = sigma(x_i, u_i +
    du)``), charged in the same running cost ``r_t`` as that action. Every sampled action's
    uncertainty therefore counts, the last one included; the paper's ``sigma_0 = sigma(x_0, 0)``
    would be the same for every sample and would not change the weights, so it is left out.
    The running state cost of ``x[0]`` is the same for every sample too; it is added to the
    reported costs (:attr:`MPPI.last_costs`) but plays no part in the weights.

Projection ``proj`` (actions stay valid)
    The direction is re-normalised to unit length and the contact clipped to [0, 1], for every
    sampled action and again for the updated sequence. The update uses the *effective*
    perturbation ``v - u`` (after projection), so it averages actions the model actually
    evaluated; since the weights sum to one it equals the weighted mean of the sampled actions.
    That mean's direction can be shorter than one (directions that disagree) and is re-normalised;
    a tie-breaker of 1e-12 times the previous direction is added first, so an exactly vanishing
    mean keeps the previous direction (and no NaN appears). The mean contact is a convex
    combination of values in [0, 1] and stays there (clipped against rounding).

Temperature (the paper's h and lambda)
    Eq. pi_weight is a softmax with temperature lambda; the experiments give ``h`` (1 and 2) and
    no lambda. Two mappings are offered (:attr:`MPPIConfig.temperature_mode`):

    * ``"normalised"`` (default): PI^2 / STOMP's form (Theodorou 2010; Kalakrishnan 2011)
      ``w_n ∝ exp(-h (S_n - S_min) / (S_max - S_min))``, i.e. lambda = (S_max - S_min) / h.
    * ``"softmax"``: plain ``w_n ∝ exp(-S_n / lambda)`` with lambda = h.

    The default is the normalised form because it makes the paper's numbers work whatever the
    cost's units: with Q = diag(1.5, 1.5, 0.01), 5 cm pushes and T = 2 the samples' costs
    spread over about 0.2 at 0.25 m from the goal and 0.07 at 0.05 m, so plain lambda = h = 1
    gives best-to-worst weight ratios of e^0.2 = 1.2 down to 1.07: almost uniform weights, and
    the closer to the goal the more the update is noise (on the analytic model it stalls about
    7 cm from the goal). The normalised form keeps a best-to-worst ratio of e^h at every scale,
    which is what h = 1 or 2 suggests (the "sensitivity" h of PI^2, typically 1-10). With
    Experiment 3's gamma = 115 and sigma-hat in metres the uncertainty costs are of order one,
    where the plain form would also be usable; tests cover both modes.

Excluded actions
    :meth:`MPPI.exclude_action` registers an action that failed (e.g. no IK solution). Samples
    whose *first* action lies within ``exclusion_radius`` (Euclidean, in the [dir_x, dir_y,
    contact] space) of an excluded action get weight zero; if every sample is excluded the
    exclusion is ignored for that iteration. If the chosen ``u[0]`` still lies within the radius
    (a weighted mean can), the lowest-cost non-excluded sample's first action of the last
    iteration is sent instead. Exclusions hold until :meth:`MPPI.clear_excluded_actions` or
    :meth:`MPPI.reset`.

Speed
    All N samples go through the model in one call per horizon step. The perturbations of all
    L + 1 iterations are drawn in one ``randn``; rollouts, costs and weights live in buffers
    allocated once; the loop runs under ``torch.inference_mode`` and makes no host sync. The
    buffers are numpy arrays with torch views on the same memory: for small N * T (the paper's
    N = 150, T = 2) the per-iteration arithmetic runs in numpy, whose per-call overhead is lower,
    for large N * T in torch (:attr:`MPPIConfig.backend`; crossover measured at N * T of about
    1000-1500 on the 2-core bench machine); the model always gets torch tensors. If the
    model has ``predict_mean_uncertainty(states, actions) -> (mean [N, 3], uncertainty [N])``
    (a lean path without the Prediction dataclass and the per-dimension sigmas) it is used,
    otherwise ``predict`` and its ``mean`` and ``uncertainty`` fields.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from typing import Callable, Optional, Sequence, Union

import numpy as np
import torch

from push_models.base import ForwardModel, wrap_angle_t
from push_sim.geometry import centre_contact

logger = logging.getLogger(__name__)

#: ``(states [N, 3], actions [N, 3]) -> (mean next state [N, 3], scalar uncertainty [N])``.
DynamicsFn = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]

TEMPERATURE_MODES = ("normalised", "softmax")
_DTYPES = {"float32": torch.float32, "float64": torch.float64}
_NP_DTYPES = {"float32": np.float32, "float64": np.float64}
_BACKENDS = ("auto", "torch", "numpy")
CONTACT_MODES = ("free", "centre")
#: "auto" uses numpy for the planner's arithmetic up to this many N * T (bench/bench_mppi.py).
_NUMPY_MAX_ELEMENTS = 1000
_MIN_DIRECTION_NORM = 1e-6
_TIE_BREAK = 1e-12


def _as_triple(name: str, value) -> tuple[float, float, float]:
    try:
        t = tuple(float(v) for v in value)
    except TypeError:
        raise TypeError(f"{name} must be a sequence of 3 numbers, got {value!r}") from None
    if len(t) != 3 or not all(math.isfinite(v) for v in t):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return t


@dataclass
class MPPIConfig:
    """Parameters of :class:`MPPI`; the defaults are the paper's Experiment 2.

    Attributes:
        q_diag: diagonal of Q (state cost weights for x, y, theta), each >= 0.
        r_diag: diagonal of R (action cost weights for dir_x, dir_y, contact), each >= 0.
        gamma: weight of the uncertainty sigma-hat in the running cost, >= 0 (1/m). A
            :class:`GammaSchedule` given to :class:`MPPI` overrides it.
        horizon: T, actions per rollout, >= 1.
        num_samples: N, sampled rollouts per iteration, >= 1.
        decay_steps: L; each control step runs L + 1 iterations, eta decaying after each, >= 0.
        temperature: the paper's h, > 0 (see the module docstring, "Temperature").
        temperature_mode: "normalised" (lambda = (S_max - S_min) / h) or "softmax" (lambda = h).
        rho: exploration scale, > 0; perturbations are eta * eps / (sqrt(rho) * sqrt(dt)).
        dt: the time step Delta t of Eq. del_u, > 0 (s).
        eta_init: eta at the first iteration of every control step, > 0.
        eta_decay: factor applied to eta after each iteration, in (0, 1].
        u_init: the action that fills new sequence slots (and the initial sequence); its direction
            must not be zero, its contact in [0, 1]. Stored projected (unit direction).
        exclusion_radius: radius around excluded actions, > 0 (action-space units).
        seed: seed of the generator built when none is passed to :class:`MPPI` (None: 0).
        dtype: "float32" or "float64", the dtype of states and actions given to the model.
        backend: where the planner's own arithmetic runs: "torch", "numpy" (lower per-call
            overhead, better for small N * T), or "auto" (numpy up to N * T = 1000). The model
            always gets torch tensors; both backends give the same numbers to rounding.
        contact_mode: "free" (the contact is sampled and optimised like the direction) or
            "centre": every action's contact is the one whose push line passes through the box
            centre for its direction (push_sim.geometry.centre_contact), so only the direction
            is planned. "centre" is how the paper's simulation pushed ("at its CoR") and how the
            planar experiments' data were collected; a model that has only seen such pushes is
            asked about no other.
        box_half_extents: (a, b) of the box in m, for ``contact_mode="centre"``.
    """

    q_diag: tuple[float, float, float] = (1.5, 1.5, 0.01)
    r_diag: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gamma: float = 0.0
    horizon: int = 2
    num_samples: int = 150
    decay_steps: int = 20
    temperature: float = 1.0
    temperature_mode: str = "normalised"
    rho: float = 1.0
    dt: float = 0.05
    eta_init: float = 1.0
    eta_decay: float = 0.99
    u_init: tuple[float, float, float] = (1.0, 0.0, 0.5)
    exclusion_radius: float = 0.1
    seed: Optional[int] = 0
    dtype: str = "float32"
    backend: str = "auto"
    contact_mode: str = "free"
    box_half_extents: tuple[float, float] = (0.08, 0.05)

    def __post_init__(self):
        self.validate()

    def validate(self) -> "MPPIConfig":
        """Check every field; raise ValueError/TypeError naming the bad value. Returns self."""
        self.q_diag = _as_triple("q_diag", self.q_diag)
        self.r_diag = _as_triple("r_diag", self.r_diag)
        self.u_init = _as_triple("u_init", self.u_init)
        if min(self.q_diag) < 0.0:
            raise ValueError(f"q_diag entries must be >= 0, got {self.q_diag}")
        if min(self.r_diag) < 0.0:
            raise ValueError(f"r_diag entries must be >= 0, got {self.r_diag}")
        for name in ("horizon", "num_samples", "decay_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise TypeError(f"{name} must be an int, got {v!r}")
            setattr(self, name, int(v))
        if self.horizon < 1:
            raise ValueError(f"horizon (T) must be >= 1, got {self.horizon}")
        if self.num_samples < 1:
            raise ValueError(f"num_samples (N) must be >= 1, got {self.num_samples}")
        if self.decay_steps < 0:
            raise ValueError(f"decay_steps (L) must be >= 0, got {self.decay_steps}")
        for name in ("gamma", "temperature", "rho", "dt", "eta_init", "eta_decay",
                     "exclusion_radius"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise TypeError(f"{name} must be a number, got {v!r}")
            if not math.isfinite(float(v)):
                raise ValueError(f"{name} must be finite, got {v!r}")
            setattr(self, name, float(v))
        if self.gamma < 0.0:
            raise ValueError(f"gamma must be >= 0, got {self.gamma}")
        for name in ("temperature", "rho", "dt", "eta_init", "exclusion_radius"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 < self.eta_decay <= 1.0:
            raise ValueError(f"eta_decay must be in (0, 1], got {self.eta_decay}")
        if self.temperature_mode not in TEMPERATURE_MODES:
            raise ValueError(f"temperature_mode must be one of {TEMPERATURE_MODES}, "
                             f"got {self.temperature_mode!r}")
        if math.hypot(self.u_init[0], self.u_init[1]) < _MIN_DIRECTION_NORM:
            raise ValueError(f"u_init's direction must not be zero, got {self.u_init}")
        if not 0.0 <= self.u_init[2] <= 1.0:
            raise ValueError(f"u_init's contact must be in [0, 1], got {self.u_init[2]}")
        n = math.hypot(self.u_init[0], self.u_init[1])
        self.u_init = (self.u_init[0] / n, self.u_init[1] / n, self.u_init[2])
        if self.seed is not None and (isinstance(self.seed, bool)
                                      or not isinstance(self.seed, (int, np.integer))):
            raise TypeError(f"seed must be an int or None, got {self.seed!r}")
        if self.dtype not in _DTYPES:
            raise ValueError(f"dtype must be one of {tuple(_DTYPES)}, got {self.dtype!r}")
        if self.backend not in _BACKENDS:
            raise ValueError(f"backend must be one of {_BACKENDS}, got {self.backend!r}")
        if self.contact_mode not in CONTACT_MODES:
            raise ValueError(f"contact_mode must be one of {CONTACT_MODES}, "
                             f"got {self.contact_mode!r}")
        try:
            he = tuple(float(v) for v in self.box_half_extents)
        except TypeError:
            raise TypeError(f"box_half_extents must be (a, b), got "
                            f"{self.box_half_extents!r}") from None
        if len(he) != 2 or not all(math.isfinite(v) and v > 0.0 for v in he):
            raise ValueError(f"box_half_extents must be two finite numbers > 0 (m), got "
                             f"{self.box_half_extents!r}")
        self.box_half_extents = he
        return self

    @property
    def noise_scale(self) -> float:
        """1 / (sqrt(rho) sqrt(dt)): the perturbation's standard deviation at eta = 1."""
        return 1.0 / (math.sqrt(self.rho) * math.sqrt(self.dt))

    def eta_schedule(self) -> np.ndarray:
        """[L + 1] eta of each iteration of one control step: eta_init * eta_decay ** l."""
        return self.eta_init * self.eta_decay ** np.arange(self.decay_steps + 1, dtype=float)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def experiment2(cls, **overrides) -> "MPPIConfig":
        """The paper's Experiment 2 (the defaults)."""
        return cls(**overrides)

    @classmethod
    def experiment3(cls, **overrides) -> "MPPIConfig":
        """The paper's Experiment 3 (use with ``GammaSchedule(gamma=115, pushes=150)``)."""
        kw = dict(q_diag=(0.5, 0.5, 0.5), temperature=2.0, rho=2.0, horizon=2, dt=0.05,
                  num_samples=10, decay_steps=0, gamma=115.0)
        kw.update(overrides)
        return cls(**kw)


@dataclass(frozen=True)
class GammaSchedule:
    """Uncertainty weight by push count: ``gamma`` for the first ``pushes`` pushes, then 0.

    Experiment 3 is ``GammaSchedule(gamma=115, pushes=150)``. ``pushes=None`` keeps gamma for
    ever. Push k (0-based, as counted by :attr:`MPPI.push_count`) gets ``self(k)``.
    """

    gamma: float
    pushes: Optional[int] = None

    def __post_init__(self):
        if not (isinstance(self.gamma, (int, float)) and math.isfinite(self.gamma)
                and self.gamma >= 0.0):
            raise ValueError(f"GammaSchedule.gamma must be a finite number >= 0, "
                             f"got {self.gamma!r}")
        if self.pushes is not None and (isinstance(self.pushes, bool)
                                        or not isinstance(self.pushes, int) or self.pushes < 0):
            raise ValueError(f"GammaSchedule.pushes must be an int >= 0 or None, "
                             f"got {self.pushes!r}")

    def __call__(self, push_index: int) -> float:
        if self.pushes is None or push_index < self.pushes:
            return float(self.gamma)
        return 0.0


def path_integral_weights(costs: torch.Tensor, temperature: float,
                          mode: str = "normalised") -> torch.Tensor:
    """Eq. pi_weight: [N] costs -> [N] weights that sum to one (module docstring, Temperature).

    ``"normalised"``: softmax(-h (S - S_min) / (S_max - S_min)); all-equal costs give uniform
    weights. ``"softmax"``: softmax(-S / h).
    """
    if mode == "normalised":
        lo, hi = torch.aminmax(costs)
        span = (hi - lo).clamp_min_(torch.finfo(costs.dtype).tiny).mul_(-1.0 / temperature)
        return torch.softmax(torch.sub(costs, lo).div_(span), 0)
    if mode == "softmax":
        return torch.softmax(costs * (-1.0 / temperature), 0)
    raise ValueError(f"mode must be one of {TEMPERATURE_MODES}, got {mode!r}")


def state_error(states: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """``states - goal`` [..., 3] with the orientation error wrapped to (-pi, pi]."""
    err = states - goal
    return torch.cat([err[..., :2], wrap_angle_t(err[..., 2:3])], -1)


def project_actions_(actions: torch.Tensor) -> torch.Tensor:
    """In place on [..., 3]: unit direction (zero stays zero), contact clipped to [0, 1]."""
    d = actions[..., :2]
    d.div_(torch.linalg.vector_norm(d, dim=-1, keepdim=True).clamp_min_(1e-12))
    actions[..., 2].clamp_(0.0, 1.0)
    return actions


def as_dynamics(model: Union[ForwardModel, DynamicsFn]) -> DynamicsFn:
    """The planner's view of a model: ``(states [N, 3], actions [N, 3]) -> (mean, uncertainty)``.

    Uses ``model.predict_mean_uncertainty`` when it exists (the lean path), else ``predict``. A
    plain callable is taken to be such a function already (e.g. a service client's).
    """
    lean = getattr(model, "predict_mean_uncertainty", None)
    if callable(lean):
        return lean
    if isinstance(model, ForwardModel):
        def dynamics(states, actions):
            p = model.predict(states, actions)
            return p.mean, p.uncertainty
        return dynamics
    if callable(model):
        return model
    raise TypeError(f"model must be a ForwardModel or a callable, got {type(model).__name__}")


class MPPI:
    """The paper's Algorithm 1, vectorised over the N samples (module docstring).

    Args:
        model: a :class:`ForwardModel` or a :data:`DynamicsFn`.
        config: :class:`MPPIConfig` (default: Experiment 2).
        generator: the torch.Generator that draws the perturbations (STYLE 9); default a new one
            seeded with ``config.seed``. Same generator state, same model: same actions.
        gamma_schedule: if given, gamma of push k is ``gamma_schedule(k)`` instead of
            ``config.gamma``.

    After :meth:`step` (or :meth:`plan`) the last iteration's samples are available through
    :attr:`last_actions` [N, T, 3], :attr:`last_rollouts` [N, T + 1, 3], :attr:`last_costs` [N],
    :attr:`last_weights` [N], :attr:`last_uncertainty` [N, T] (copies, made on access), and the
    plan itself through :meth:`planned_rollout`.
    """

    def __init__(self, model: Union[ForwardModel, DynamicsFn], config: Optional[MPPIConfig] = None,
                 *, generator: Optional[torch.Generator] = None,
                 gamma_schedule: Optional[GammaSchedule] = None):
        self._dynamics = as_dynamics(model)
        self.model = model
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(f"generator must be a torch.Generator, got {type(generator).__name__}")
        self.gamma_schedule = gamma_schedule
        self.push_count = 0
        self._excluded: Optional[torch.Tensor] = None
        self._config: Optional[MPPIConfig] = None
        self._u_seq: Optional[torch.Tensor] = None
        cfg = MPPIConfig() if config is None else config
        self.generator = generator if generator is not None else torch.Generator().manual_seed(
            0 if cfg.seed is None else int(cfg.seed))
        self.set_config(cfg)

    # -- configuration ------------------------------------------------------------------------
    @property
    def config(self) -> MPPIConfig:
        return self._config

    def set_config(self, config: MPPIConfig) -> None:
        """Adopt a new (validated) config; the action sequence is kept (cut or padded with
        ``u_init`` to the new horizon); buffers are reallocated; the generator is kept."""
        if not isinstance(config, MPPIConfig):
            raise TypeError(f"config must be an MPPIConfig, got {type(config).__name__}")
        config.validate()
        self._config = config
        dt = _DTYPES[config.dtype]
        T, N, L = config.horizon, config.num_samples, config.decay_steps
        with torch.inference_mode():
            self._u_init = torch.tensor(config.u_init, dtype=dt)
            old = self._u_seq
            self._u_seq = self._u_init.repeat(T, 1)
            if old is not None:
                k = min(T, old.shape[0])
                self._u_seq[:k] = old[:k].to(dt)
            self._q = torch.tensor(config.q_diag, dtype=dt)
            self._r = torch.tensor(config.r_diag, dtype=dt)
            self._use_r = any(v != 0.0 for v in config.r_diag)
            self._scales = [float(e) * config.noise_scale for e in config.eta_schedule()]
            # Buffers are numpy arrays with torch views on the same memory, so each operation can
            # use the library with the lower per-call overhead (see _optimise_numpy).
            npdt = _NP_DTYPES[config.dtype]
            # Time-major layouts: every model call gets contiguous [N, 3] rows.
            self._np = {
                "noise": np.empty((L + 1, T, N, 3), npdt), "v": np.empty((T, N, 3), npdt),
                "traj": np.zeros((T + 1, N, 3), npdt), "unc": np.zeros((T, N), npdt),
                "err": np.empty((T, N, 3), npdt), "norm": np.empty((T, N), npdt),
                "u": self._u_seq.numpy(), "q": self._q.numpy(), "r": self._r.numpy(),
            }
            self._noise = torch.from_numpy(self._np["noise"])
            self._v = torch.from_numpy(self._np["v"])
            self._traj = torch.from_numpy(self._np["traj"])
            self._unc = torch.from_numpy(self._np["unc"])
            self._err = torch.from_numpy(self._np["err"])
            self._costs = np.zeros(N, npdt)
            self._weights = np.full(N, 1.0 / N, npdt)
            self._use_numpy = (config.backend == "numpy" or (
                config.backend == "auto" and N * T <= _NUMPY_MAX_ELEMENTS))
            if self._excluded is not None:
                self._excluded = self._excluded.to(dt)
        self._dtype = dt
        self._c0 = 0.0
        self._last_state: Optional[torch.Tensor] = None
        self._last_plan: Optional[torch.Tensor] = None

    # -- state --------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None) -> None:
        """Start a new episode: sequence back to u_init, push count 0, exclusions cleared; with
        ``seed`` the generator is re-seeded (same seed, same episode)."""
        with torch.inference_mode():
            self._u_seq.copy_(self._u_init.expand_as(self._u_seq))
        self.push_count = 0
        self._excluded = None
        self._last_state = None
        self._last_plan = None
        if seed is not None:
            self.generator.manual_seed(int(seed))

    @property
    def action_sequence(self) -> np.ndarray:
        """[T, 3] the current nominal action sequence (a copy)."""
        return self._u_seq.numpy().astype(np.float64)

    def current_gamma(self) -> float:
        """The gamma the next step uses (schedule at :attr:`push_count`, else config.gamma)."""
        if self.gamma_schedule is not None:
            return self.gamma_schedule(self.push_count)
        return self._config.gamma

    def exclude_action(self, action: Sequence[float]) -> None:
        """Give zero weight to samples whose first action is within ``exclusion_radius`` of
        ``action`` [3] (module docstring, "Excluded actions")."""
        a = torch.as_tensor(np.asarray(action, dtype=float).reshape(-1), dtype=self._dtype)
        if a.shape != (3,) or not torch.isfinite(a).all():
            raise ValueError(f"excluded action must be 3 finite numbers, got {action!r}")
        a = a.reshape(1, 3)
        self._excluded = a if self._excluded is None else torch.cat([self._excluded, a])

    def clear_excluded_actions(self) -> None:
        self._excluded = None

    @property
    def excluded_actions(self) -> np.ndarray:
        """[K, 3] the excluded actions (K may be 0)."""
        if self._excluded is None:
            return np.zeros((0, 3))
        return self._excluded.numpy().astype(np.float64)

    # -- control ------------------------------------------------------------------------------
    def _to_state(self, name, value) -> torch.Tensor:
        a = np.asarray(value, dtype=float).reshape(-1)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ValueError(f"{name} must be 3 finite numbers [x, y, theta], got {value!r}")
        return torch.as_tensor(a, dtype=self._dtype)

    def plan(self, state: Sequence[float], goal: Sequence[float]) -> np.ndarray:
        """Run the L + 1 iterations from ``state`` [3] towards ``goal`` [3] without shifting.

        Returns the optimised sequence [T, 3] (float64 copy).
        """
        x0 = self._to_state("state", state)
        g = self._to_state("goal", goal)
        with torch.inference_mode():
            if self._use_numpy:
                self._optimise_numpy(x0, g, self.current_gamma())
            else:
                self._optimise(x0, g, self.current_gamma())
            self._last_state = x0
            self._last_plan = self._u_seq.clone()
        return self._u_seq.numpy().astype(np.float64)

    def step(self, state: Sequence[float], goal: Sequence[float]) -> np.ndarray:
        """One control step: :meth:`plan`, take ``u[0]``, shift the sequence and append u_init.

        Returns the action to send [3] (float64: unit direction, contact in [0, 1]); counts one
        push in :attr:`push_count` (the gamma schedule's clock).
        """
        self.plan(state, goal)
        with torch.inference_mode():
            u0 = self._u_seq[0].clone()
            if self._excluded is not None:
                u0 = self._avoid_excluded(u0)
                self._last_plan[0] = u0
            self._u_seq[:-1] = self._u_seq[1:].clone()
            self._u_seq[-1] = self._u_init
        self.push_count += 1
        return u0.numpy().astype(np.float64)

    def retract_push(self) -> None:
        """The push of the last :meth:`step` was not sent: it does not count on the gamma
        schedule's clock (the shifted sequence stays as the warm start)."""
        self.push_count = max(0, self.push_count - 1)

    def _avoid_excluded(self, u0: torch.Tensor) -> torch.Tensor:
        r = self._config.exclusion_radius
        if float(torch.cdist(u0.view(1, 3), self._excluded).min()) >= r:
            return u0
        first = self._v[0]                                               # [N, 3]
        ok = torch.cdist(first, self._excluded).min(1).values >= r
        if not bool(ok.any()):
            logger.warning("every sample is within %.3g of an excluded action; sending u[0]", r)
            return u0
        costs = torch.as_tensor(_as_numpy(self._costs))
        idx = int(torch.where(ok, costs, torch.full_like(costs, math.inf)).argmin())
        logger.info("u[0] %s is within %.3g of an excluded action; sending sample %d instead",
                    u0.tolist(), r, idx)
        return first[idx].clone()

    def _centre_contact_(self, actions: np.ndarray) -> None:
        """In place on numpy [..., 3] with unit directions: contact := the through-centre one."""
        flat = actions.reshape(-1, 3)
        flat[:, 2] = centre_contact(flat[:, :2], self._config.box_half_extents)

    def _optimise(self, x0: torch.Tensor, goal: torch.Tensor, gamma: float) -> None:
        """The L + 1 iterations in torch (module docstring); leaves the last iteration's samples,
        rollouts, uncertainties, costs and weights in the buffers."""
        cfg = self._config
        T = cfg.horizon
        h = cfg.temperature
        mode = cfg.temperature_mode
        f = self._dynamics
        u, v, traj, unc, err = self._u_seq, self._v, self._traj, self._unc, self._err
        noise = self._noise                                               # [L+1, T, N, 3]
        torch.randn(noise.shape, generator=self.generator, out=noise)   # eps, all iterations
        scales = self._scales                                   # eta_l / (sqrt(rho) sqrt(dt))
        traj[0].copy_(x0.expand_as(traj[0]))
        e0 = state_error(x0, goal)
        self._c0 = float((e0 * e0 * self._q).sum())
        q = self._q
        r = self._r if self._use_r else None
        g_vec = torch.full((T,), gamma, dtype=self._dtype) if gamma != 0.0 else None
        err_th = err[..., 2]
        v_dir = v[..., :2]
        v_con = v[..., 2]
        u_view = u.unsqueeze(1)                                           # [T, 1, 3]
        excluded = self._excluded
        radius = cfg.exclusion_radius
        two_pi = 2.0 * math.pi
        centre = cfg.contact_mode == "centre"
        v_np = self._np["v"]
        for l in range(cfg.decay_steps + 1):
            # Samples v = proj(u + du): unit direction, contact in [0, 1].  [T, N, 3]
            torch.add(u_view, noise[l], alpha=scales[l], out=v)
            v_dir.div_(torch.linalg.vector_norm(v_dir, dim=-1, keepdim=True).clamp_min_(1e-12))
            v_con.clamp_(0.0, 1.0)
            if centre:
                self._centre_contact_(v_np)
            # Rollouts through the model's mean, one call per horizon step on all N rows.
            for t in range(T):
                mean, sig = f(traj[t], v[t])
                traj[t + 1].copy_(mean)
                unc[t].copy_(sig)
            # S = sum_{t=1..T} e_t^T Q e_t + gamma sum_t sigma_t + sum_t v_t^T R v_t  (+ c0),
            # the angle error wrapped as e - 2 pi round(e / 2 pi).
            torch.sub(traj[1:], goal, out=err)
            err_th.add_(torch.mul(err_th, 1.0 / two_pi).round_(), alpha=-two_pi)
            err.mul_(err)
            costs = torch.mv(err.sum(0), q)
            if g_vec is not None:
                costs.add_(torch.mv(unc.t(), g_vec))
            if r is not None:
                costs.add_(torch.mv((v * v).sum(0), r))
            if excluded is None:
                w = path_integral_weights(costs, h, mode)
            else:
                mask = torch.cdist(v[0], excluded).min(1).values < radius
                mask &= ~mask.all()
                w = _masked_weights(costs, mask, h, mode)
            self._costs = costs
            self._weights = w
            # u = proj(u + sum_n w_n (v_n - u)) = proj(sum_n w_n v_n); a vanishing mean
            # direction falls back to the previous one (the tie-breaker term).
            new = torch.matmul(w, v)                                      # [T, 3]
            nd = new[:, :2].add_(u[:, :2], alpha=_TIE_BREAK)
            nd.div_(torch.linalg.vector_norm(nd, dim=-1, keepdim=True))
            new[:, 2].clamp_(0.0, 1.0)
            u.copy_(new)
            if centre:
                self._centre_contact_(self._np["u"])

    def _optimise_numpy(self, x0: torch.Tensor, goal: torch.Tensor, gamma: float) -> None:
        """:meth:`_optimise` with the arithmetic in numpy on the shared buffers (same maths)."""
        cfg = self._config
        T = cfg.horizon
        h = cfg.temperature
        normalised = cfg.temperature_mode == "normalised"
        f = self._dynamics
        b = self._np
        u, v, traj, unc, err, nrm = b["u"], b["v"], b["traj"], b["unc"], b["err"], b["norm"]
        noise = b["noise"]
        torch.randn(self._noise.shape, generator=self.generator, out=self._noise)
        scales = self._scales
        gn = goal.numpy()
        traj[0] = x0.numpy()
        e0 = state_error(x0, goal)
        self._c0 = float((e0 * e0 * self._q).sum())
        q = b["q"]
        r = b["r"] if self._use_r else None
        g_vec = np.full(T, gamma, dtype=v.dtype) if gamma != 0.0 else None
        err_th = err[..., 2]
        vx, vy, v_con = v[..., 0], v[..., 1], v[..., 2]
        v_dir = v[..., :2]
        nrm3 = nrm[..., None]
        u_view = u[:, None, :]
        k_buf = np.empty_like(err_th)
        tv, tt, tu = self._v, self._traj, self._unc
        excluded = None if self._excluded is None else self._excluded.numpy()
        radius = cfg.exclusion_radius
        two_pi = 2.0 * math.pi
        tiny = np.finfo(v.dtype).tiny
        centre = cfg.contact_mode == "centre"
        for l in range(cfg.decay_steps + 1):
            np.multiply(noise[l], scales[l], out=v)
            v += u_view
            np.hypot(vx, vy, out=nrm)
            np.maximum(nrm, 1e-12, out=nrm)
            np.divide(v_dir, nrm3, out=v_dir)
            np.maximum(v_con, 0.0, out=v_con)       # np.clip costs ~5 us of Python per call
            np.minimum(v_con, 1.0, out=v_con)
            if centre:
                self._centre_contact_(v)
            for t in range(T):
                mean, sig = f(tt[t], tv[t])
                tt[t + 1].copy_(mean)
                tu[t].copy_(sig)
            np.subtract(traj[1:], gn, out=err)
            np.multiply(err_th, 1.0 / two_pi, out=k_buf)
            np.rint(k_buf, out=k_buf)
            k_buf *= two_pi
            err_th -= k_buf
            np.multiply(err, err, out=err)
            costs = err.sum(0) @ q
            if g_vec is not None:
                costs += g_vec @ unc
            if r is not None:
                costs += (v * v).sum(0) @ r
            if excluded is None:
                finite = None
                lo, hi = costs.min(), costs.max()
            else:
                d = np.sqrt(((v[0, :, None, :] - excluded[None]) ** 2).sum(-1)).min(1)
                mask = d < radius
                if mask.all():
                    mask[:] = False
                finite = ~mask
                lo, hi = costs[finite].min(), costs[finite].max()
            if normalised:
                z = (costs - lo) * (-h / max(float(hi - lo), tiny))
            else:
                z = (costs - lo) * (-1.0 / h)
            w = np.exp(z, out=z)
            if finite is not None:
                w[~finite] = 0.0
            w /= w.sum()
            self._costs = costs
            self._weights = w
            new = w @ v                                                   # [T, 3]
            nd = new[:, :2]
            nd += _TIE_BREAK * u[:, :2]
            nd /= np.hypot(nd[:, 0], nd[:, 1])[:, None]
            u[...] = new
            np.minimum(np.maximum(u[:, 2], 0.0, out=u[:, 2]), 1.0, out=u[:, 2])
            if centre:
                self._centre_contact_(u)

    # -- what the last step computed (copies, for visualisation and logging) -------------------
    @property
    def last_actions(self) -> np.ndarray:
        """[N, T, 3] the sampled (projected) actions of the last iteration."""
        return self._v.numpy().transpose(1, 0, 2).astype(np.float64)

    @property
    def last_rollouts(self) -> np.ndarray:
        """[N, T + 1, 3] the sampled rollouts of the last iteration (row 0 = the start state)."""
        return self._traj.numpy().transpose(1, 0, 2).astype(np.float64)

    @property
    def last_uncertainty(self) -> np.ndarray:
        """[N, T] sigma-hat of every sampled transition of the last iteration."""
        return self._unc.numpy().T.astype(np.float64)

    @property
    def last_costs(self) -> np.ndarray:
        """[N] cost-to-go S of each sample of the last iteration (x_0's state cost included)."""
        return _as_numpy(self._costs).astype(np.float64) + self._c0

    @property
    def last_weights(self) -> np.ndarray:
        """[N] the weights of the last iteration."""
        return _as_numpy(self._weights).astype(np.float64)

    def planned_rollout(self) -> tuple[np.ndarray, np.ndarray]:
        """The plan of the last step through the model: (states [T + 1, 3], sigma-hat [T]).

        ``uncertainty[0]`` is the predicted uncertainty of the action that :meth:`step` returned.
        Costs T model calls on one row; nothing is computed until asked.
        """
        if self._last_plan is None:
            raise RuntimeError("planned_rollout() needs a step() or plan() first")
        with torch.inference_mode():
            x = self._last_state.view(1, 3)
            states, sig = [x], []
            for t in range(self._last_plan.shape[0]):
                x, s = self._dynamics(x, self._last_plan[t].view(1, 3))
                states.append(x.reshape(1, 3))
                sig.append(s.reshape(1))
            return (torch.cat(states).numpy().astype(np.float64),
                    torch.cat(sig).numpy().astype(np.float64))

    def chosen_uncertainty(self) -> float:
        """Predicted sigma-hat of the action the last :meth:`step` returned (one model call)."""
        if self._last_plan is None:
            raise RuntimeError("chosen_uncertainty() needs a step() or plan() first")
        with torch.inference_mode():
            _, s = self._dynamics(self._last_state.view(1, 3), self._last_plan[0].view(1, 3))
            return float(s.reshape(-1)[0])


def _as_numpy(x) -> np.ndarray:
    return x.numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def _masked_weights(costs: torch.Tensor, mask: torch.Tensor, h: float, mode: str) -> torch.Tensor:
    """Weights as :func:`path_integral_weights` over the samples not in ``mask``; masked ones 0."""
    if mode == "normalised":
        lo = costs.masked_fill(mask, math.inf).min()
        hi = costs.masked_fill(mask, -math.inf).max()
        span = (hi - lo).clamp_min_(torch.finfo(costs.dtype).tiny)
        z = (costs - lo).div_(span).mul_(-h)
    else:
        z = costs * (-1.0 / h)
    return torch.softmax(z.masked_fill_(mask, -math.inf), 0)
