"""The cost terms of MPPI (Algorithm 1) and the path optimiser (Algorithm 2) as small
composable objects, in the manner of nav2 MPPI's critics (pure).

Each critic scores a batch of sampled trajectories held in a :class:`Rollouts`; an algorithm
sums the scores of its critics into the cost ``S`` that Eq. pi_weight weights
(push_planner.path_integral):

* MPPI, Eq. cost_to_go with the running cost of Eq. mppi_cost and the final cost of Eq.
  mppi_final_cost: ``S = GoalCost + UncertaintyCost(gamma) + ActionCost`` (+ ``HazardCost``
  where the table has holes: not in the paper).
* Algorithm 2, Eq. sigma_cost plus an optional smoothness term:
  ``S = UncertaintyCost(alpha or alpha / P) + SmoothnessCost``.

Arrays are step-major: axis 0 is the step (time step or waypoint), the batch axes follow (e.g.
``[T, N, 3]`` for N samples of T steps; a single trajectory ``[T, 3]`` works too). A critic gives
``terms(r) -> [K, ...]`` (one term per step) and ``critic(r) -> [...]`` (their sum over the
steps; MPPI's critics sum over the steps first where that is cheaper). :class:`UncertaintyCost`
and :class:`SmoothnessCost` use only operators that numpy and torch share, so they score either
library's arrays; :class:`GoalCost` and :class:`ActionCost` hold torch weights and score torch
tensors.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import torch

Array = Any  # a numpy array or a torch tensor, as each critic states


@dataclass
class Rollouts:
    """A batch of sampled trajectories, step-major (module docstring); unused fields stay None.

    Attributes:
        states: [K, ..., d]. MPPI: the states ``x_1 .. x_T`` that the actions led to (d = 3,
            ``[x, y, theta]``; ``x_0`` is the same for every sample). Algorithm 2: the waypoints
            ``x_0 .. x_{T-1}`` (d = 2), start and goal included.
        actions: [T, ..., 3] the sampled actions ``v_0 .. v_{T-1}`` (MPPI).
        sigma: [K, ...] the uncertainty charged at each step. MPPI: sigma-hat of the transition
            from ``x_t`` under ``v_t``. Algorithm 2: the heat map's sigma at waypoint i (summed
            with the densified checks of segment i -> i + 1).
        goal: [d] the goal state (MPPI).
    """

    states: Optional[Array] = None
    actions: Optional[Array] = None
    sigma: Optional[Array] = None
    goal: Optional[Array] = None


class Critic:
    """One cost term: :meth:`terms` per step; calling it gives their sum over the steps."""

    def terms(self, r: Rollouts) -> Array:
        raise NotImplementedError

    def __call__(self, r: Rollouts) -> Array:
        return self.terms(r).sum(0)


class GoalCost(Critic):
    """``e^T Q e`` with ``e = x - x_goal`` and the orientation error wrapped to [-pi, pi]: the
    state part of Eq. mppi_cost on ``x_1 .. x_{T-1}`` and the final cost phi of Eq.
    mppi_final_cost on ``x_T`` (the same Q), so the sum over all T states of ``r.states``.

    Args:
        q_diag: the diagonal of Q (x, y, theta), each >= 0.
        dtype, device: those of the states it will score (torch).
    Reads ``r.states`` [K, ..., 3] and ``r.goal`` [3] (torch).
    """

    def __init__(self, q_diag: Sequence[float], dtype: torch.dtype = torch.float64,
                 device: Optional[torch.device] = None):
        self.q = torch.tensor(tuple(q_diag), dtype=dtype, device=device)
        self._scratch: Optional[torch.Tensor] = None  # the error buffer of __call__, reused

    def squared_error(self, r: Rollouts, out: Optional[torch.Tensor] = None) -> torch.Tensor:
        """[K, ..., 3] the element-wise squared error ``e * e`` (into ``out`` if given); the
        angle wrapped as ``e - 2 pi round(e / 2 pi)``."""
        e = torch.sub(r.states, r.goal, out=out)
        th = e[..., 2]
        th.add_(torch.mul(th, 1.0 / (2.0 * math.pi)).round_(), alpha=-2.0 * math.pi)
        return e.mul_(e)

    def terms(self, r: Rollouts) -> torch.Tensor:
        return self.squared_error(r) @ self.q

    def __call__(self, r: Rollouts) -> torch.Tensor:
        # Called once per MPPI iteration on the same shape: the buffer saves an allocation each.
        buf = self._scratch
        if buf is None or buf.shape != r.states.shape or buf.dtype != r.states.dtype:
            self._scratch = torch.empty_like(r.states)
        return self.squared_error(r, self._scratch).sum(0) @ self.q


class ActionCost(Critic):
    """``v^T R v``, the action part of Eq. mppi_cost, for every sampled action.

    Args:
        r_diag: the diagonal of R (s, alpha, L), each >= 0.
        dtype, device: those of the actions it will score (torch).
    Reads ``r.actions`` [T, ..., 3] (torch).
    """

    def __init__(self, r_diag: Sequence[float], dtype: torch.dtype = torch.float64,
                 device: Optional[torch.device] = None):
        self.r = torch.tensor(tuple(r_diag), dtype=dtype, device=device)

    def terms(self, r: Rollouts) -> torch.Tensor:
        return (r.actions * r.actions) @ self.r

    def __call__(self, r: Rollouts) -> torch.Tensor:
        return (r.actions * r.actions).sum(0) @ self.r


class UncertaintyCost(Critic):
    """``weight * sigma`` at every step: gamma sigma-hat of Eq. mppi_cost (MPPI, weight =
    gamma), or the heat-map sigma along the path of Eq. sigma_cost (Algorithm 2, weight = alpha,
    or alpha / P for the mean over the P points checked).

    Reads ``r.sigma`` [K, ...] (numpy or torch).
    """

    def __init__(self, weight: float):
        self.weight = float(weight)

    def terms(self, r: Rollouts) -> Array:
        return r.sigma * self.weight

    def __call__(self, r: Rollouts) -> Array:
        total = r.sigma.sum(0)
        total *= self.weight
        return total


class HazardCost(Critic):
    """``weight`` at every step whose state's (x, y) lies in one of ``rectangles`` (not in the
    paper): where the box would be lost (a hole in the table), which the planner knows as it
    knows the goal. MPPI's states only; reads ``r.states`` [T, ..., 3] (torch).

    Args:
        rectangles: [(x_min, x_max, y_min, y_max), ...] (m), already grown by any margin.
        weight: the cost of one state inside.
    """

    def __init__(self, rectangles: Sequence[Sequence[float]], weight: float,
                 dtype: torch.dtype = torch.float64, device: Optional[torch.device] = None):
        self.bounds = torch.tensor([tuple(r) for r in rectangles], dtype=dtype,
                                   device=device).reshape(-1, 4)
        self.weight = float(weight)

    def inside(self, states) -> torch.Tensor:
        """[T, ...] bool: the state lies in a hazard."""
        x, y = states[..., 0:1], states[..., 1:2]
        b = self.bounds
        hit = (x >= b[:, 0]) & (x <= b[:, 1]) & (y >= b[:, 2]) & (y <= b[:, 3])
        return hit.any(-1)

    def terms(self, r: Rollouts) -> torch.Tensor:
        return self.inside(r.states).to(r.states.dtype) * self.weight


class SmoothnessCost(Critic):
    """``weight * |x_{i+1} - 2 x_i + x_{i-1}|^2``, the squared second difference of the path at
    every interior waypoint i (not in the paper: Algorithm 2's optional term that keeps the
    waypoints evenly spaced and in order).

    Reads ``r.states`` [T, ..., d] (numpy or torch). :meth:`terms` is [T, ...], one per
    waypoint, 0 at the start and the goal.
    """

    def __init__(self, weight: float):
        self.weight = float(weight)

    def terms(self, r: Rollouts) -> Array:
        x = r.states
        dd = x[2:] - 2.0 * x[1:-1] + x[:-2]
        out = x[..., 0] * 0.0                      # [T, ...] zeros of x's library and dtype
        out[1:-1] = (dd * dd).sum(-1) * self.weight
        return out


def total_cost(critics: Sequence[Critic], r: Rollouts) -> Array:
    """``sum_c c(r)``: the cost of every trajectory in ``r`` [...]."""
    total = critics[0](r)
    for c in critics[1:]:
        total += c(r)  # each critic returns a new array
    return total


def total_terms(critics: Sequence[Critic], r: Rollouts) -> Array:
    """``sum_c c.terms(r)``: the per-step cost [K, ...] (all critics' terms of the same K)."""
    total = critics[0].terms(r)
    for c in critics[1:]:
        total = total + c.terms(r)
    return total
