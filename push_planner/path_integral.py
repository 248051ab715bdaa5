"""The path-integral weights of Eq. pi_weight, shared by MPPI (Algorithm 1) and the path
optimiser (Algorithm 2) (pure torch).

Eq. pi_weight turns the costs ``S_n`` of N sampled trajectories into weights that sum to one::

    w_n = exp(-S_n / lambda) / sum_l exp(-S_l / lambda)

The paper gives the sensitivity ``h`` (1 and 2 in its experiments), not lambda. Two mappings
(the ``temperature_mode`` of MPPIConfig and PathOptimizerConfig):

* ``"normalised"``: PI^2 / STOMP's form (Theodorou 2010; Kalakrishnan 2011),
  ``w_n ∝ exp(-h (S_n - S_min) / (S_max - S_min))``, i.e. lambda = (S_max - S_min) / h. The
  best-to-worst weight ratio is e^h whatever the cost's units and scale; all-equal costs give
  uniform weights.
* ``"softmax"``: the plain form, ``w_n ∝ exp(-S_n / lambda)`` with lambda = h.

Both are computed as ``exp(z_n) / sum exp(z)`` with ``z_n = -(S_n - S_min) * c`` and
``c = h / (S_max - S_min)`` or ``1 / h``: subtracting ``S_min`` changes nothing in the maths and
keeps the exponentials in range.

Samples that must not count
    * ``mask`` (True = excluded), e.g. MPPI's samples whose first action is an excluded one:
      weight 0, and ``S_min``, ``S_max`` are taken over the other samples. Where the mask would
      leave no sample with a finite cost, it is ignored (better an update from every sample than
      none).
    * Non-finite costs (NaN, +-inf; e.g. a path leaving a heat map with ``outside="inf"``):
      weight 0. Where no sample has a finite cost every weight is 0, so that a weighted update
      ``sum_n w_n delta_n`` is zero: nothing to learn from.
"""
from __future__ import annotations

import math
from typing import Optional, Union

import torch

from push_planner.config import TEMPERATURE_MODES


def path_integral_weights(costs: torch.Tensor, temperature: float, mode: str = "normalised",
                          mask: Optional[torch.Tensor] = None, dim: int = 0) -> torch.Tensor:
    """Eq. pi_weight along ``dim`` of ``costs`` (module docstring).

    Args:
        costs: [..., N, ...] cost of each sample (floating point); the samples lie along ``dim``
            and every other index is an independent set of samples.
        temperature: h (> 0).
        mode: ``"normalised"`` or ``"softmax"``.
        mask: bool, the shape of ``costs``: True excludes that sample (weight 0).
        dim: the samples' dimension.
    Returns:
        weights, the shape and dtype of ``costs``: >= 0, summing to one along ``dim`` (or all 0
        where no sample has a finite cost).
    """
    if mode not in TEMPERATURE_MODES:
        raise ValueError(f"mode must be one of {TEMPERATURE_MODES}, got {mode!r}")
    if mask is None:
        lo, hi = torch.aminmax(costs, dim=dim, keepdim=True)
        span = hi - lo
        # One host read tells whether every cost is finite (NaN and inf spread to the sum);
        # with one set of samples (MPPI's case) it is the span, then used as a plain number.
        one_set = span.numel() == 1
        read = float(span) if one_set else float(span.sum())
        if math.isfinite(read):
            return torch.softmax(_exponent(costs, lo, read if one_set else span, temperature,
                                           mode), dim)
        valid = torch.isfinite(costs)
    else:
        finite = torch.isfinite(costs)
        valid = finite & ~mask
        valid = torch.where(valid.any(dim, keepdim=True), valid, finite)
    lo = costs.masked_fill(~valid, math.inf).amin(dim, keepdim=True)
    hi = costs.masked_fill(~valid, -math.inf).amax(dim, keepdim=True)
    z = _exponent(costs, lo, hi - lo, temperature, mode).masked_fill_(~valid, -math.inf)
    # A set without a valid sample has z = -inf everywhere, whose softmax is NaN: weights 0.
    return torch.softmax(z, dim).nan_to_num_(0.0)


def _exponent(costs: torch.Tensor, lo: torch.Tensor, span: Union[torch.Tensor, float],
              h: float, mode: str) -> torch.Tensor:
    """z = -(S - S_min) * c (module docstring) as a new tensor; a tensor ``span`` = S_max - S_min
    is overwritten. Normalised: ``(S - S_min) / span`` lies in [0, 1] before the factor -h, so
    nothing overflows however small the span (all-equal costs: z = 0, uniform weights)."""
    z = costs - lo
    if mode == "softmax":
        return z.mul_(-1.0 / h)
    tiny = torch.finfo(costs.dtype).tiny
    span = span.clamp_min_(tiny) if isinstance(span, torch.Tensor) else max(span, tiny)
    return z.div_(span).mul_(-h)
