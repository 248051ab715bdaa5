"""Model predictive path integral control with exploration decay: the paper's Algorithm 1 (pure).

Shapes: N samples, T horizon, nx = 3 state ``[x, y, theta]`` (world frame, m, m, rad),
nu = 3 action ``[s, alpha, L]`` (the general point push of push_common.geometry: the contact's
perimeter coordinate, the angle off the face's inward normal, the push length; box frame).

One control step (:meth:`MPPI.step`), with the paper's symbols::

    eta = eta_init
    for l in 0..L:                                   # L + 1 iterations; L = 0 is one, no decay
        eps[n, t] ~ N(0, I_3)
        du[n, t]  = eta * eps[n, t] / (sqrt(rho) * sqrt(dt)) * action_scale        Eq. del_u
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

Projection ``proj`` (actions stay valid) and the update of s
    Every sampled action and the updated sequence are projected: alpha clipped to
    [-max_push_angle, max_push_angle], L to ``push_length_range``; s is a coordinate round the
    box's outline (the models take it modulo 4) and needs no clipping. alpha and L are updated
    as the paper's Eq. pi_delta_u says, ``u + sum_n w_n (v_n - u)`` with the *effective*
    perturbations ``v - u`` (after projection), so the update averages actions the model
    actually evaluated (since the weights sum to one it is the weighted mean of the samples,
    inside the clipped ranges). s lives on a circle: its update is the weighted *circular*
    mean of the samples, ``s = (2 / pi) atan2(sum_n w_n sin(pi s_n / 2), sum_n w_n cos(pi s_n /
    2))`` modulo 4, which agrees with the linear mean for samples close together and, for
    samples spread round the box (the perturbation of s is wide: the planner must be able to
    reach any face from its warm start in one control step, as the paper's unit directions
    reached any direction), picks the side the weights favour instead of averaging opposite
    faces into the one in between. A vanishing resultant keeps the previous s. With
    ``contact_mode "centre"`` every alpha is set to push_common.geometry.centre_angle of its s.

Temperature (the paper's h and lambda)
    Eq. pi_weight is a softmax with temperature lambda; the experiments give ``h`` (1 and 2) and
    no lambda. The weights are push_planner.path_integral's, with the two mappings of
    :attr:`MPPIConfig.temperature_mode`: ``"normalised"`` (default; lambda = (S_max - S_min) / h,
    PI^2's form) and ``"softmax"`` (lambda = h).

    The default is the normalised form because it makes the paper's numbers work whatever the
    cost's units: with Q = diag(1.5, 1.5, 0.01), 5 cm pushes and T = 2 the samples' costs
    spread over about 0.2 at 0.25 m from the goal and 0.07 at 0.05 m, so plain lambda = h = 1
    gives best-to-worst weight ratios of e^0.2 = 1.2 down to 1.07: almost uniform weights, and
    the closer to the goal the more the update is noise (on the analytic model it stalls about
    7 cm from the goal). The normalised form keeps a best-to-worst ratio of e^h at every scale,
    which is what h = 1 or 2 suggests (the "sensitivity" h of PI^2, typically 1-10). With
    Experiment 3's gamma = 115 and sigma-hat in metres the uncertainty costs are of order one,
    where the plain form would also be usable; tests cover both modes.

Cost terms
    ``S`` is the sum of push_planner.critics' :class:`GoalCost` (Q), :class:`UncertaintyCost`
    (gamma; left out when gamma is 0) and :class:`ActionCost` (R; left out when R is 0).

Excluded actions
    :meth:`MPPI.exclude_action` registers an action that failed (e.g. no IK solution). Samples
    whose *first* action lies within ``exclusion_radius`` of an excluded action get weight
    zero; the distance is :func:`action_distance` (s compared round the outline, alpha in rad,
    L in units of 5 cm). If every sample is excluded the exclusion is ignored for that
    iteration. If the chosen ``u[0]`` still lies within the radius (a weighted mean can), the
    lowest-cost non-excluded sample's first action of the last iteration is sent instead.
    Exclusions hold until :meth:`MPPI.clear_excluded_actions` or :meth:`MPPI.reset`.

Vectorisation
    All N samples go through the model in one call per horizon step. The perturbations of all
    L + 1 iterations are drawn in one ``randn``; rollouts and samples live in buffers allocated
    once; the loop runs under ``torch.inference_mode``. If the model has
    ``predict_mean_uncertainty(states, actions) -> (mean [N, 3], uncertainty [N])`` (a lean path
    without the Prediction dataclass and the per-dimension sigmas) it is used, otherwise
    ``predict`` and its ``mean`` and ``uncertainty`` fields. The arithmetic runs in torch only
    (a numpy backend for small N * T did not pay: bench/RESULTS.md, "Recorded measurements").

Device
    ``MPPI(..., device="cuda")`` keeps the buffers, the generator and the cost weights on that
    device (push_models.base.resolve_device: without a GPU it falls back to the CPU and logs
    why). A model that can move there (the E-MDN) is moved in place, as torch.nn.Module.to
    would; a CPU-only model (GP, Box2D, physics, the model service) gets the rows copied to the
    CPU and its answers copied back at every call, and a plain callable is given tensors on the
    device and must answer there. The inputs and outputs of :meth:`step` and :meth:`plan` stay
    numpy on the host. The same seed draws other numbers on a GPU than on the CPU, so plans
    agree across devices in distribution, not number for number.
"""
from __future__ import annotations

import logging
import math
from typing import Callable, Optional, Sequence, Union

import numpy as np
import torch

from push_models.base import ForwardModel, resolve_device
from push_models.features import push_contact_t
from push_planner.config import GammaSchedule, MPPIConfig, grown_hazards
from push_planner.critics import (
    ActionCost,
    Critic,
    GoalCost,
    HazardCost,
    Rollouts,
    UncertaintyCost,
    total_cost,
)
from push_planner.path_integral import path_integral_weights

logger = logging.getLogger(__name__)

#: ``(states [N, 3], actions [N, 3]) -> (mean next state [N, 3], scalar uncertainty [N])``.
DynamicsFn = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]

_DTYPES = {"float32": torch.float32, "float64": torch.float64}
#: Metres of push length that count as one unit in :func:`action_distance`.
LENGTH_UNIT = 0.05
#: Radians per unit of s: the outline's perimeter coordinate as an angle (4 faces = 2 pi).
_QUARTER = math.pi / 2.0


def action_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Distances [N, K] between actions a [N, 3] and b [K, 3] (s, alpha, L): s compared round
    the outline (the shorter way, in faces), alpha in rad, L in units of LENGTH_UNIT."""
    ds = torch.remainder(a[:, None, 0] - b[None, :, 0] + 2.0, 4.0) - 2.0
    da = a[:, None, 1] - b[None, :, 1]
    dl = (a[:, None, 2] - b[None, :, 2]) / LENGTH_UNIT
    return torch.sqrt(ds * ds + da * da + dl * dl)


def centre_angles_(actions: torch.Tensor, half_extents) -> None:
    """In place on [..., 3]: alpha := the angle whose push line passes through the box centre
    from each action's contact (push_common.geometry.centre_angle, in torch)."""
    flat = actions.view(-1, 3)
    c = push_contact_t(flat, half_extents)
    p, n = c.point, c.normal
    # the angle from the inward normal n to the direction -p (towards the centre)
    flat[:, 1] = torch.atan2(-(n[:, 0] * p[:, 1] - n[:, 1] * p[:, 0]),
                             -(n[:, 0] * p[:, 0] + n[:, 1] * p[:, 1]))


def as_dynamics(model: Union[ForwardModel, DynamicsFn],
                device: Optional[torch.device] = None) -> DynamicsFn:
    """The planner's view of a model: ``(states [N, 3], actions [N, 3]) -> (mean, uncertainty)``.

    Uses ``model.predict_mean_uncertainty`` when it exists (the lean path), else ``predict``. A
    plain callable is taken to be such a function already (e.g. a service client's). With
    ``device`` (not the CPU), a ForwardModel is moved there if it can go, and otherwise its
    rows go to the CPU and its answers come back (module docstring, "Device").
    """
    if isinstance(model, ForwardModel) and device is not None and device != model.device:
        if model.supports_device:
            model.to(device)
        else:
            return _across_devices(as_dynamics(model), model.device, device)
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


def _across_devices(dynamics: DynamicsFn, model_device: torch.device,
                    device: torch.device) -> DynamicsFn:
    """``dynamics`` of a model on ``model_device`` called with rows on ``device``."""
    def call(states, actions):
        mean, sig = dynamics(states.to(model_device), actions.to(model_device))
        return mean.to(device), sig.to(device)
    return call


class MPPI:
    """The paper's Algorithm 1, vectorised over the N samples (module docstring).

    Args:
        model: a :class:`ForwardModel` or a :data:`DynamicsFn`.
        config: :class:`MPPIConfig` (default: Experiment 2).
        generator: the torch.Generator that draws the perturbations; default a new one
            seeded with ``config.seed``. Same generator state, same model: same actions.
        gamma_schedule: if given, gamma of push k is ``gamma_schedule(k)`` instead of
            ``config.gamma``.
        device: where the planner computes: "cpu" (default), "cuda" or "cuda:N" (module
            docstring, "Device"); :attr:`device` is where it does (the CPU without a GPU).

    After :meth:`step` (or :meth:`plan`) the last iteration's samples are available through
    :attr:`last_actions` [N, T, 3], :attr:`last_rollouts` [N, T + 1, 3], :attr:`last_costs` [N],
    :attr:`last_weights` [N], :attr:`last_uncertainty` [N, T] (copies, made on access), and the
    plan itself through :meth:`planned_rollout`.
    """

    def __init__(self, model: Union[ForwardModel, DynamicsFn], config: Optional[MPPIConfig] = None,
                 *, generator: Optional[torch.Generator] = None,
                 gamma_schedule: Optional[GammaSchedule] = None,
                 device: Union[str, torch.device] = "cpu"):
        self.device, self.device_note = resolve_device(device)
        if self.device_note:
            logger.warning("MPPI: %s", self.device_note)
        self.set_model(model)
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(f"generator must be a torch.Generator, got {type(generator).__name__}")
        if generator is not None and torch.device(generator.device).type != self.device.type:
            raise ValueError(f"the generator is on {generator.device}, the planner on "
                             f"{self.device}")
        self.gamma_schedule = gamma_schedule
        self.push_count = 0
        self._excluded: Optional[torch.Tensor] = None
        self._config: Optional[MPPIConfig] = None
        self._u_seq: Optional[torch.Tensor] = None
        cfg = MPPIConfig() if config is None else config
        self.generator = generator if generator is not None else torch.Generator(
            self.device).manual_seed(0 if cfg.seed is None else int(cfg.seed))
        self.set_config(cfg)

    # -- configuration ------------------------------------------------------------------------
    @property
    def config(self) -> MPPIConfig:
        return self._config

    def set_model(self, model: Union[ForwardModel, DynamicsFn]) -> None:
        """Plan with ``model`` from the next step on; the warm start, the generator, the push
        count and the excluded actions are kept (a hot swap changes nothing else). A model that
        can move to :attr:`device` is moved there; :attr:`model_note` says when one cannot."""
        self._dynamics = as_dynamics(model, self.device)  # moves the model if it can
        stays = isinstance(model, ForwardModel) and model.device != self.device
        self.model_note = (f"the {model.model_type} model runs on the CPU only: its rows are "
                           f"copied from and to {self.device} at every call" if stays else "")

    def set_config(self, config: MPPIConfig) -> None:
        """Adopt a new (validated) config; the action sequence (the warm start) is kept, cut or
        padded with ``u_init`` to the new horizon; buffers are reallocated; the generator, the
        push count and the excluded actions are kept."""
        if not isinstance(config, MPPIConfig):
            raise TypeError(f"config must be an MPPIConfig, got {type(config).__name__}")
        config.validate()
        self._config = config
        dt, dev = _DTYPES[config.dtype], self.device
        T, N, L = config.horizon, config.num_samples, config.decay_steps
        with torch.inference_mode():
            self._u_init = torch.tensor(config.u_init, dtype=dt, device=dev)
            old = self._u_seq
            self._u_seq = self._u_init.repeat(T, 1)
            if old is not None:
                k = min(T, old.shape[0])
                self._u_seq[:k] = old[:k].to(dt)
            self._goal_cost = GoalCost(config.q_diag, dt, dev)
            self._action_cost = (ActionCost(config.r_diag, dt, dev)
                                 if any(v != 0.0 for v in config.r_diag) else None)
            self._hazard_cost = (HazardCost(grown_hazards(config.hazards, config.hazard_margin),
                                            config.hazard_cost, dt, dev)
                                 if config.hazards and config.hazard_cost > 0.0 else None)
            self._scales = [float(e) * config.noise_scale for e in config.eta_schedule()]
            self._unit = torch.tensor(config.action_scale, dtype=dt, device=dev)   # [3]
            self._lo = torch.tensor([-math.inf, -config.max_push_angle,
                                     config.push_length_range[0]], dtype=dt, device=dev)
            self._hi = torch.tensor([math.inf, config.max_push_angle,
                                     config.push_length_range[1]], dtype=dt, device=dev)
            # Time-major layouts: every model call gets contiguous [N, 3] rows.
            self._noise = torch.empty((L + 1, T, N, 3), dtype=dt, device=dev)
            self._v = torch.empty((T, N, 3), dtype=dt, device=dev)
            self._traj = torch.zeros((T + 1, N, 3), dtype=dt, device=dev)
            self._unc = torch.zeros((T, N), dtype=dt, device=dev)
            self._costs = torch.zeros(N, dtype=dt, device=dev)
            self._weights = torch.full((N,), 1.0 / N, dtype=dt, device=dev)
            if self._excluded is not None:
                self._excluded = self._excluded.to(dt)
        self._dtype = dt
        self._c0 = 0.0
        self._last_state: Optional[torch.Tensor] = None
        self._last_plan: Optional[torch.Tensor] = None

    def critics(self, gamma: float) -> list[Critic]:
        """The cost terms whose sum is S (Eq. cost_to_go) when the uncertainty weight is
        ``gamma``: goal, uncertainty (if gamma != 0), action (if R != 0) and hazards (if
        there are any)."""
        out: list[Critic] = [self._goal_cost]
        if gamma != 0.0:
            out.append(UncertaintyCost(gamma))
        if self._action_cost is not None:
            out.append(self._action_cost)
        if self._hazard_cost is not None:
            out.append(self._hazard_cost)
        return out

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
        return _host(self._u_seq)

    def current_gamma(self) -> float:
        """The gamma the next step uses (schedule at :attr:`push_count`, else config.gamma)."""
        if self.gamma_schedule is not None:
            return self.gamma_schedule(self.push_count)
        return self._config.gamma

    def exclude_action(self, action: Sequence[float]) -> None:
        """Give zero weight to samples whose first action is within ``exclusion_radius`` of
        ``action`` [3] (module docstring, "Excluded actions")."""
        a = torch.as_tensor(np.asarray(action, dtype=float).reshape(-1), dtype=self._dtype,
                            device=self.device)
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
        return _host(self._excluded)

    # -- control ------------------------------------------------------------------------------
    def _to_state(self, name, value) -> torch.Tensor:
        a = np.asarray(value, dtype=float).reshape(-1)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ValueError(f"{name} must be 3 finite numbers [x, y, theta], got {value!r}")
        return torch.as_tensor(a, dtype=self._dtype, device=self.device)

    def plan(self, state: Sequence[float], goal: Sequence[float]) -> np.ndarray:
        """Run the L + 1 iterations from ``state`` [3] towards ``goal`` [3] without shifting.

        Returns the optimised sequence [T, 3] (float64 copy).
        """
        x0 = self._to_state("state", state)
        g = self._to_state("goal", goal)
        with torch.inference_mode():
            self._optimise(x0, g, self.current_gamma())
            self._last_state = x0
            self._last_plan = self._u_seq.clone()
        return _host(self._u_seq)

    def step(self, state: Sequence[float], goal: Sequence[float]) -> np.ndarray:
        """One control step: :meth:`plan`, take ``u[0]``, shift the sequence and append u_init.

        Returns the action to send [3] (float64: s in [0, 4), alpha and L in their ranges);
        counts one push in :attr:`push_count` (the gamma schedule's clock).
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
        return _host(u0)

    def retract_push(self) -> None:
        """The push of the last :meth:`step` was not sent: it does not count on the gamma
        schedule's clock (the shifted sequence stays as the warm start)."""
        self.push_count = max(0, self.push_count - 1)

    def _avoid_excluded(self, u0: torch.Tensor) -> torch.Tensor:
        r = self._config.exclusion_radius
        if float(action_distance(u0.view(1, 3), self._excluded).min()) >= r:
            return u0
        first = self._v[0]                                               # [N, 3]
        ok = action_distance(first, self._excluded).min(1).values >= r
        if not bool(ok.any()):
            logger.warning("every sample is within %.3g of an excluded action; sending u[0]", r)
            return u0
        idx = int(self._costs.masked_fill(~ok, math.inf).argmin())
        logger.info("u[0] %s is within %.3g of an excluded action; sending sample %d instead",
                    u0.tolist(), r, idx)
        return first[idx].clone()

    def _optimise(self, x0: torch.Tensor, goal: torch.Tensor, gamma: float) -> None:
        """The L + 1 iterations (module docstring); leaves the last iteration's samples,
        rollouts, uncertainties, costs and weights in the buffers."""
        cfg = self._config
        f = self._dynamics
        u, v, traj, unc = self._u_seq, self._v, self._traj, self._unc
        noise = self._noise                                               # [L+1, T, N, 3]
        torch.randn(noise.shape, generator=self.generator, out=noise)   # eps, all iterations
        traj[0].copy_(x0.expand_as(traj[0]))
        self._c0 = float(self._goal_cost.terms(Rollouts(states=x0.view(1, 3), goal=goal))[0])
        critics = self.critics(gamma)
        samples = Rollouts(states=traj[1:], actions=v, sigma=unc, goal=goal)
        u_view = u.unsqueeze(1)                                           # [T, 1, 3]
        unit, lo, hi = self._unit, self._lo, self._hi
        half = cfg.box_half_extents
        excluded = self._excluded
        centre = cfg.contact_mode == "centre"
        for it, scale in enumerate(self._scales):           # eta_l / (sqrt(rho) sqrt(dt))
            # Samples v = proj(u + du): du per dimension in units of action_scale; alpha and L
            # clipped, s left unwrapped round u.                          [T, N, 3]
            torch.addcmul(u_view, noise[it], unit, value=scale, out=v)
            torch.maximum(v, lo, out=v)
            torch.minimum(v, hi, out=v)
            if centre:
                centre_angles_(v, half)
            # Rollouts through the model's mean, one call per horizon step on all N rows.
            for t in range(cfg.horizon):
                mean, sig = f(traj[t], v[t])
                traj[t + 1].copy_(mean)
                unc[t].copy_(sig)
            costs = total_cost(critics, samples)                          # S less x_0's cost
            mask = (None if excluded is None
                    else action_distance(v[0], excluded).min(1).values < cfg.exclusion_radius)
            w = path_integral_weights(costs, cfg.temperature, cfg.temperature_mode, mask)
            self._costs = costs
            self._weights = w
            # alpha, L: u = proj(u + sum_n w_n (v_n - u)) = proj(sum_n w_n v_n); s: the
            # weighted circular mean round the outline (module docstring).
            new = torch.matmul(w, v)                                      # [T, 3]
            phi = v[..., 0] * _QUARTER                                    # [T, N]
            c, sn = torch.matmul(torch.cos(phi), w), torch.matmul(torch.sin(phi), w)
            resultant = torch.hypot(c, sn)
            s_new = torch.remainder(torch.atan2(sn, c) / _QUARTER, 4.0)
            new[:, 0] = torch.where(resultant > 1e-9, s_new, u[:, 0])
            torch.maximum(new, lo, out=new)
            torch.minimum(new, hi, out=new)
            u.copy_(new)
            if centre:
                centre_angles_(u, half)

    # -- what the last step computed (copies, for visualisation and logging) -------------------
    @property
    def last_actions(self) -> np.ndarray:
        """[N, T, 3] the sampled (projected) actions of the last iteration."""
        return _host(self._v).transpose(1, 0, 2)

    @property
    def last_rollouts(self) -> np.ndarray:
        """[N, T + 1, 3] the sampled rollouts of the last iteration (row 0 = the start state)."""
        return _host(self._traj).transpose(1, 0, 2)

    @property
    def last_uncertainty(self) -> np.ndarray:
        """[N, T] sigma-hat of every sampled transition of the last iteration."""
        return _host(self._unc).T

    @property
    def last_costs(self) -> np.ndarray:
        """[N] cost-to-go S of each sample of the last iteration (x_0's state cost included)."""
        return _host(self._costs) + self._c0

    @property
    def last_weights(self) -> np.ndarray:
        """[N] the weights of the last iteration."""
        return _host(self._weights)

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
            return _host(torch.cat(states)), _host(torch.cat(sig))

    def chosen_prediction(self) -> tuple[np.ndarray, float]:
        """The model's prediction of the action the last :meth:`step` returned (one model
        call): (the next state's mean [3], its sigma-hat)."""
        if self._last_plan is None:
            raise RuntimeError("chosen_prediction() needs a step() or plan() first")
        with torch.inference_mode():
            x, s = self._dynamics(self._last_state.view(1, 3), self._last_plan[0].view(1, 3))
            return _host(x.reshape(3)), float(s.reshape(-1)[0])

    def chosen_uncertainty(self) -> float:
        """Predicted sigma-hat of the action the last :meth:`step` returned (one model call)."""
        return self.chosen_prediction()[1]


def _host(t: torch.Tensor) -> np.ndarray:
    """A float64 numpy copy of ``t`` (from whatever device it is on)."""
    return t.detach().cpu().numpy().astype(np.float64)
