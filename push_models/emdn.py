"""Ensemble of mixture density networks (E-MDN), the paper's learned forward model (pure).

Each of the M members is an MLP on ``h = [x_t, phi(u_t)]`` (8 inputs: state x, y, theta in the
world frame and the action's features cx, cy, dx, dy, L in the box frame: the contact point,
the unit push direction and the push length of the general push ``u = [s, alpha, L]``,
push_common.geometry.action_features; the paper's 6 inputs ``[x, u]`` with ``u = [px, py, a]``
are the special case of a direction and a contact position on an implied face, which the
features hold as well, continuously round the whole outline) with tanh hidden layers and
a Bishop mixture-density head: per row, K diagonal Gaussian components over the 3-d target,
softmax mixing weights ``pi_k`` (shared by the three output dimensions, as in the paper's
Eq. mixture) and exponential standard deviations. The target is the change of state expressed
in the box frame of the start state (push_common.geometry.state_delta_box), angle wrapped.

Ensemble combination (paper Eq. ensemble_mean / ensemble_variance, Lakshminarayanan et al.)::

    member m:   mu_m  = sum_k pi_k mu_k
                var_m = sum_k pi_k (sigma_k^2 + mu_k^2) - mu_m^2      (mixture moments)
    ensemble:   mu    = 1/M sum_m mu_m
                var   = 1/M sum_m (var_m + mu_m^2) - mu^2
                      = aleatoric + epistemic  with
                aleatoric = 1/M sum_m var_m,   epistemic = 1/M sum_m (mu_m - mu)^2.

The code evaluates the right-hand decomposition (the same number as the paper's form, without
its float32 cancellation). ``Prediction.sigma_epistemic`` is ``sqrt(epistemic)``. A calibration
(:meth:`EnsembleMDN.set_calibration`, push_models.calibration) multiplies aleatoric and
epistemic variance alike per box-frame dimension; it is folded into the 1/M weight of the member
average, so it costs nothing per prediction. The members' own moments stay raw.

Randomized prior functions (Osband, Aslanides & Cassirer, NeurIPS 2018), ``prior_scale`` =
beta > 0 (default 1)::

    mu_mk(h) = f_mk(h) + beta * p_m(h)        for every component k of member m

with p_m a fixed, untrained random network per member (8 -> ``prior_width`` ReLU units -> 3,
in normalised units, about unit variance on the data), drawn from the seed after the member
weights and stored in the model file. Why: the tanh members saturate to near-constant outputs
away from the data and so agree with each other there, which keeps the epistemic part flat (a
served E-MDN answered 1.5x its in-data sigma-hat 50 m from any data). On the data each f_m
learns to cancel its own p_m; away from it the f_m saturate while the piecewise-linear p_m keep
growing, differently per member, so the epistemic sigma grows with the distance from the data
and never saturates. The hidden biases of p_m have std PRIOR_BIAS_STD = 3 (Osband's networks use
the usual small ones): most ReLU kinks then lie outside the data, p_m is close to linear on it
and cheap to cancel. With biases of std 1 beta = 1 cost 23 % RMSE on the low-noise synthetic
task of test/unit/test_models_emdn.py; with 3 it costs 1-4 %. The prior is part of the loss (its
input gradient enters the FGSM step) but has no parameters; at inference it adds M * P rows to
the first matmul, one ReLU and one batched matmul.

Measured (``python -m bench.bench_epistemic --epochs 3000 --seed S --variants none prior=1
prior=2 relu``, planar world, 400 pushes of which 279 / 298 train and 70 / 75 held out, seeds
0 / 1; M = 10, 3 x 20, K = 1, batch 5, 3000 epochs; epistemic sigma relative to its in-data
median, mean over 8 lines leaving the convex hull of the data; in-data sigmas of seed 0)::

                    0.3 m out    1 m out    in-data epi/total  RMSE x, y (mm)       NLL
    none (paper)    1.86 / 1.81  3.5 / 3.4  5.4 / 8.8 mm       4.0, 4.0 / 3.2, 3.0  -3.22 / -3.04
    prior beta = 1  2.06 / 2.09  4.6 / 4.5  6.6 / 10.8 mm      3.7, 4.1 / 3.6, 3.1  -3.24 / -3.26
    prior beta = 2  2.44 / 2.48  6.8 / 6.9  7.8 / 11.1 mm      3.7, 4.7 / 3.8, 3.9  -3.11 / -3.15
    relu, no prior  2.04 / 1.99  5.0 / 4.4  4.4 / 7.3 mm       3.1, 3.7 / 2.8, 2.8  -3.34 / -3.36

(50 m out: none 6.5x, the prior and relu 170-380x.) beta = 1 is the default: it reaches the
2x target at 0.3 m with held-out RMSE and NLL on a par with the plain ensemble; beta = 2 grows
faster but costs 10-20 % RMSE and 0.1 nats. Non-saturating ReLU members (``activation="relu"``)
were as good at 0.3 m and more accurate on this data, but their log-sigma head is unbounded far
out as well (its exp grows without limit) and they are not the paper's network.

All members are trained and evaluated in one batched computation: weights are stacked as
``[M, in, out]`` tensors inside one flat parameter buffer and every layer is one
``torch.bmm``/``baddbmm``. Training (push_models.emdn_trainer.fit_emdn: the trainer depends on
the model, never the model on its trainer) uses hand-written
gradients (checked against autograd in test/unit/test_models_emdn.py), Adam on the flat buffer
and no autograd graph, because at the paper's setting (326 transitions, batch 5, 3000
epochs) it takes about 200 000 sequential optimiser steps of tiny tensors, where per-op
overhead dominates (bench/bench_emdn_step.py compares a step with autograd's). Loss per
member and step, as in Lakshminarayanan et al.::

    NLL(h) + NLL(h_adv),   h_adv = h + eps * sign(d NLL / d h)      (fast gradient sign)

with ``h`` the normalised input (each feature divided by its training std), so ``eps`` is a
fraction of each feature's scale. Each member draws its own shuffling of the data every epoch
(no bootstrap); members differ by initialisation and shuffling.

Performance (bench/bench_emdn_step.py and bench/bench_models.py print the figures; the machine
is shared, so they vary with its load):

* Training: one optimiser step of all M members is about 70 small torch ops and no autograd
  graph; the Python loop is over steps only, never over members or rows. ``fit_emdn`` runs on one
  thread: two OpenMP threads on these tiny tensors are slower, and several times slower when
  another process holds the other core.
* Inference: the normalisation is folded into the first and last layers, activations are kept
  feature-major ([M, H, N]: bias adds along contiguous memory, no slow strided inner-dim-3
  ops), the first layer of all members is one matmul with the bias as a column, large N runs in
  blocks of 1024 rows (cache), and the world-frame conversion works on rows.

Shapes: N rows, M members, K components, B batch, nx = nu = 3; the network's inputs are the
N_INPUTS = 8 features (:func:`push_models.features.model_inputs_t`), plus two per
``yaw_harmonics`` frequency (``EnsembleMDN.n_inputs`` in all).
"""
from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from push_models.base import (
    CPU,
    DEFAULT_ANGLE_LENGTH_SCALE,
    ForwardModel,
    Prediction,
    check_config,
    check_predict_rows,
    check_var_scale,
    config_from_dict,
    scalar_uncertainty,
    wrap_angle_t,
)
from push_models.features import action_features_t, model_inputs_t, yaw_harmonics_t

_LOG = logging.getLogger(__name__)

N_INPUTS = 8   # [x, y, theta] + the action's features [cx, cy, dx, dy, L]
N_OUTPUTS = 3
_ACTIVATIONS = ("tanh", "relu")
_CHUNK_ROWS = 1024  # rows per block of the inference path for large N
PRIOR_BIAS_STD = 3.0  # std of the prior networks' hidden biases (pre-activation units)


@dataclass
class EMDNConfig:
    """Hyper-parameters of an :class:`EnsembleMDN` (defaults: the paper's Experiment 1, plus
    randomized prior functions with beta = 1, which the paper does not have: module docstring).

    Attributes:
        n_members: M, ensemble size (>= 1).
        hidden: hidden layer widths, e.g. (20, 20, 20) = 3 layers of 20 (each >= 1, at least one).
        n_mixtures: K, Gaussian components per member (>= 1).
        activation: "tanh" (paper) or "relu".
        lr: Adam learning rate (> 0).
        batch_size: rows per member per optimiser step (>= 1).
        epochs: passes over the data (>= 0).
        adversarial: add the fast-gradient-sign adversarial loss term.
        adversarial_eps: its step, a fraction of each input feature's std (>= 0).
        seed: seeds initialisation and shuffling (used when no generator is passed).
        min_sigma: floor added to every component's standard deviation, in units of the
            target's training std (> 0; keeps the NLL bounded).
        angle_length_scale: metres per radian in the scalar uncertainty (base module).
        prior_scale: beta of the randomized prior functions (module docstring), in units of
            the target's training std; 0 turns them off, the paper's plain ensemble (>= 0).
            Model files from before this option load with 0.
        prior_width: hidden ReLU units of each member's prior network (>= 1).
        box_size: (size_x, size_y) of the pushed box, m: where the action's contact point lies
            (set by the trainer from the data's box).
        yaw_harmonics: frequencies k (distinct integers >= 1) whose sin(k theta) and
            cos(k theta) of the box's world yaw join the network's inputs (not in the paper;
            () = its inputs, and what model files from before this option load with). The
            raw theta is an angle the network sees as a line; a table whose behaviour repeats
            with the box's yaw (k = 4: every 90 deg, as pybullet's box-on-table friction does,
            README "Forward models") needs its period spelt out.
    """

    n_members: int = 10
    hidden: tuple = (20, 20, 20)
    n_mixtures: int = 1
    activation: str = "tanh"
    lr: float = 1e-3
    batch_size: int = 5
    epochs: int = 3000
    adversarial: bool = True
    adversarial_eps: float = 0.005
    seed: int = 0
    min_sigma: float = 1e-3
    angle_length_scale: float = DEFAULT_ANGLE_LENGTH_SCALE
    prior_scale: float = 1.0
    prior_width: int = 20
    box_size: tuple = (0.16, 0.10)
    yaw_harmonics: tuple = ()

    def __post_init__(self):
        self.hidden = tuple(int(h) for h in self.hidden)
        self.box_size = tuple(float(v) for v in self.box_size)
        self.yaw_harmonics = tuple(self.yaw_harmonics)
        self.validate()

    @property
    def half_extents(self) -> tuple[float, float]:
        return (self.box_size[0] / 2.0, self.box_size[1] / 2.0)

    def validate(self) -> None:
        """Raise ValueError naming the bad field and value."""
        checks = [
            ("n_members", self.n_members >= 1, ">= 1"),
            ("hidden", len(self.hidden) >= 1 and all(h >= 1 for h in self.hidden),
             "a non-empty tuple of widths >= 1"),
            ("n_mixtures", self.n_mixtures >= 1, ">= 1"),
            ("activation", self.activation in _ACTIVATIONS, f"one of {_ACTIVATIONS}"),
            ("lr", self.lr > 0, "> 0"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("epochs", self.epochs >= 0, ">= 0"),
            ("adversarial_eps", self.adversarial_eps >= 0, ">= 0"),
            ("min_sigma", self.min_sigma > 0, "> 0"),
            ("angle_length_scale", self.angle_length_scale > 0, "> 0"),
            ("prior_scale", self.prior_scale >= 0 and math.isfinite(self.prior_scale),
             "a finite number >= 0"),
            ("prior_width", self.prior_width >= 1, ">= 1"),
            ("box_size", len(self.box_size) == 2 and all(v > 0 for v in self.box_size),
             "two sizes > 0 (m)"),
            ("yaw_harmonics", all(isinstance(k, int) and not isinstance(k, bool) and k >= 1
                                  for k in self.yaw_harmonics)
             and len(set(self.yaw_harmonics)) == len(self.yaw_harmonics),
             "distinct integers >= 1"),
        ]
        check_config(self, checks)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        d["box_size"] = list(self.box_size)
        d["yaw_harmonics"] = list(self.yaw_harmonics)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "EMDNConfig":
        return config_from_dict(cls, d)


class EnsembleMDN(ForwardModel):
    """E-MDN forward model (module docstring). Untrained instances predict with identity
    normalisation and random weights (useful for latency benchmarks).

    Args:
        config: hyper-parameters; default :class:`EMDNConfig()`.
        generator: torch.Generator for the initial weights; default seeded by ``config.seed``.
    """

    model_type = "emdn"
    supports_calibration = True
    supports_device = True

    def __init__(self, config: Optional[EMDNConfig] = None,
                 generator: Optional[torch.Generator] = None):
        self.config = config if config is not None else EMDNConfig()
        if not isinstance(self.config, EMDNConfig):
            raise TypeError(f"config must be an EMDNConfig, got {type(self.config).__name__}")
        self.config.validate()
        self.angle_length_scale = float(self.config.angle_length_scale)
        self.metadata: dict = {}
        self.calibration = None
        c = self.config
        K = c.n_mixtures
        self.n_out = 6 * K + (K if K > 1 else 0)
        self.n_inputs = N_INPUTS + 2 * len(c.yaw_harmonics)
        self.widths = (self.n_inputs,) + tuple(c.hidden) + (self.n_out,)
        M = c.n_members
        sizes = []
        for fan_in, fan_out in zip(self.widths[:-1], self.widths[1:]):
            sizes += [M * fan_in * fan_out, M * fan_out]
        self.flat = torch.zeros(sum(sizes), dtype=torch.float32)
        self._device = CPU
        self.weights, self.biases = self._views(self.flat)
        if generator is None:
            generator = torch.Generator().manual_seed(int(c.seed))
        with torch.no_grad():
            for W, b in zip(self.weights, self.biases):
                bound = 1.0 / math.sqrt(W.shape[1])  # nn.Linear's default init
                W.copy_(torch.rand(W.shape, generator=generator) * (2 * bound) - bound)
                b.copy_(torch.rand(b.shape, generator=generator) * (2 * bound) - bound)
        self.prior_flat = self._draw_prior(generator) if c.prior_scale > 0 else None
        self.x_mean = torch.zeros(self.n_inputs)
        self.x_std = torch.ones(self.n_inputs)
        self.y_mean = torch.zeros(N_OUTPUTS)
        self.y_std = torch.ones(N_OUTPUTS)
        self.refresh_inference()

    # ------------------------------------------------------------------ device
    @property
    def device(self) -> torch.device:
        return self._device

    def to(self, device) -> "EnsembleMDN":
        """Move the weights, the prior networks, the normalisation and the inference copies to
        ``device`` (e.g. a GPU) in place; returns self. Predictions then take inputs on any
        device, compute there and return tensors there. Training runs on the CPU (``fit_emdn``
        moves the model there and back)."""
        device = torch.device(device)
        if device == self.device:
            return self
        self.flat = self.flat.to(device)
        self._device = self.flat.device
        self.weights, self.biases = self._views(self.flat)
        if self.prior_flat is not None:
            self.prior_flat = self.prior_flat.to(device)
        self.x_mean, self.x_std, self.y_mean, self.y_std = (
            t.to(device) for t in (self.x_mean, self.x_std, self.y_mean, self.y_std))
        self.refresh_inference()
        return self

    # ------------------------------------------------------------------ parameters
    def _views(self, flat: torch.Tensor):
        """Split a flat buffer into per-layer [M, in, out] weight and [M, 1, out] bias views."""
        M = self.config.n_members
        weights, biases, i = [], [], 0
        for fan_in, fan_out in zip(self.widths[:-1], self.widths[1:]):
            n = M * fan_in * fan_out
            weights.append(flat[i:i + n].view(M, fan_in, fan_out))
            i += n
            biases.append(flat[i:i + M * fan_out].view(M, 1, fan_out))
            i += M * fan_out
        return weights, biases

    def _draw_prior(self, generator: torch.Generator) -> torch.Tensor:
        """Fixed random prior networks, flat: W1 [M, F, P] ~ N(0, 2/F) (He; F = n_inputs),
        b1 [M, 1, P] ~ N(0, PRIOR_BIAS_STD^2), W2 [M, P, 3] ~ N(0, 2 / (P (2 +
        PRIOR_BIAS_STD^2))): on normalised data (|h|^2 ~ F, so w.h ~ N(0, 2)) each output has
        about unit variance, and
        ``prior_scale`` is in target stds. The wide biases put most ReLU kinks outside the
        data (module docstring)."""
        M, P = self.config.n_members, self.config.prior_width
        W1 = torch.randn(M, self.n_inputs, P, generator=generator) * math.sqrt(
            2.0 / self.n_inputs)
        b1 = torch.randn(M, 1, P, generator=generator) * PRIOR_BIAS_STD
        W2 = torch.randn(M, P, N_OUTPUTS, generator=generator) * math.sqrt(
            2.0 / (P * (2.0 + PRIOR_BIAS_STD ** 2)))
        return torch.cat((W1.reshape(-1), b1.reshape(-1), W2.reshape(-1)))

    def prior_views(self):
        """(W1 [M, F, P], b1 [M, 1, P], W2 [M, P, 3]) views of the prior networks, or None."""
        if self.prior_flat is None:
            return None
        M, P = self.config.n_members, self.config.prior_width
        n1, nb = M * self.n_inputs * P, M * P
        f = self.prior_flat
        return (f[:n1].view(M, self.n_inputs, P), f[n1:n1 + nb].view(M, 1, P),
                f[n1 + nb:].view(M, P, N_OUTPUTS))

    def set_normalisation(self, x_mean, x_std, y_mean, y_std) -> None:
        """Set input [F] (F = n_inputs) and target [3] normalisation (mean, std > 0) and
        refresh caches."""
        vals = [torch.as_tensor(np.asarray(v, dtype=np.float32)).reshape(-1).clone()
                for v in (x_mean, x_std, y_mean, y_std)]
        for name, v, n in zip(("x_mean", "x_std", "y_mean", "y_std"), vals,
                              (self.n_inputs, self.n_inputs, N_OUTPUTS, N_OUTPUTS)):
            if v.numel() != n or not torch.isfinite(v).all():
                raise ValueError(f"{name} must be {n} finite numbers, got {v.tolist()}")
        if (vals[1] <= 0).any() or (vals[3] <= 0).any():
            raise ValueError(f"std must be > 0, got x_std={vals[1].tolist()} "
                             f"y_std={vals[3].tolist()}")
        self.x_mean, self.x_std, self.y_mean, self.y_std = (v.to(self.device) for v in vals)
        self.refresh_inference()

    def refresh_inference(self) -> None:
        """Build the inference copies of the weights, in feature-major layout. Called by
        ``__init__``, ``fit_emdn`` and ``set_normalisation``; call it after editing ``flat`` by
        hand.

        Activations run as [M, H, N] (features x rows per member), which makes every bias add
        broadcast along contiguous memory. The input normalisation is folded into the first
        layer, which is one matmul for all members side by side (``[M*H1, 9] @ [h, 1]^T``, the
        bias as a ninth column); the target de-normalisation is folded into the last layer
        (mean rows scaled by y_std and shifted by y_mean, log-sigma rows shifted by log y_std),
        so the network emits raw-unit moments.
        """
        c = self.config
        M, K = c.n_members, c.n_mixtures
        with torch.no_grad():
            def fold_first(W0, b0):
                """Normalisation folded into a first layer: [M*H, 9] rows (weights, bias)."""
                Wn = W0 / self.x_std.view(1, -1, 1)                          # [M, F, H]
                bn = b0 - torch.bmm((self.x_mean / self.x_std).expand(M, 1, -1), W0)
                return torch.cat((Wn.transpose(1, 2).reshape(-1, self.n_inputs),
                                  bn.reshape(-1, 1)), 1)

            first = [fold_first(self.weights[0], self.biases[0])]
            prior = self.prior_views()
            self._prior_rows = 0
            if prior is not None:
                # The prior's first layer rides in the same matmul (rows after the members');
                # its output, times beta and y_std (raw units), is added to every component's mean.
                W1, b1, W2 = prior
                first.append(fold_first(W1, b1))
                self._prior_rows = M * c.prior_width
                scale = (float(c.prior_scale) * self.y_std).view(1, 1, 3)
                self._prior_w2 = (W2 * scale).transpose(1, 2).repeat(1, K, 1).contiguous()
            self._w_first = torch.cat(first, 0).contiguous()   # [M*H1 (+ M*P), 9]
            self._ones = {}                                   # N -> [N, 1] ones (read-only)
            self._w_mid = [w.transpose(1, 2).contiguous() for w in self.weights[1:-1]]
            self._b_mid = [b.transpose(1, 2).contiguous() for b in self.biases[1:-1]]
            WL = self.weights[-1].transpose(1, 2).clone()                # [M, n_out, H]
            bL = self.biases[-1].transpose(1, 2).clone()                 # [M, n_out, 1]
            off = K if K > 1 else 0
            ys = self.y_std.repeat(K).view(-1, 1)
            WL[:, off:off + 3 * K] *= ys
            bL[:, off:off + 3 * K] = bL[:, off:off + 3 * K] * ys + self.y_mean.repeat(K).view(-1, 1)
            bL[:, off + 3 * K:] += torch.log(ys)
            self._w_last, self._b_last = WL.contiguous(), bL.contiguous()
            self._sigma_floor = (c.min_sigma * self.y_std).view(3, 1).contiguous()
            L = float(self.angle_length_scale)
            dev = self.device
            self._unc_weights = torch.tensor([[1.0, 1.0, L * L]], device=dev)   # [1, 3]
            self._inv_m = torch.tensor(1.0 / M, device=dev)
            # member variances are averaged with weight 1/M, times the calibration if any
            self._var_w = self._inv_m if self.calibration is None else \
                (self.calibration.to(dev, torch.float32) / M).view(3, 1).contiguous()
        self._act_ = torch.Tensor.tanh_ if c.activation == "tanh" else torch.Tensor.relu_

    # ------------------------------------------------------------------ differentiable reference
    def member_outputs(self, h_norm: torch.Tensor):
        """Differentiable member outputs in normalised target units (reference path).

        Args:
            h_norm: [M, N, 8] (or [N, 8], shared by all members) normalised inputs.
        Returns:
            log_pi [M, N, K], mu [M, N, K, 3] (with the prior's beta p_m(h), if any), sigma
            [M, N, K, 3].
        """
        c = self.config
        M, K = c.n_members, c.n_mixtures
        a = h_norm if h_norm.dim() == 3 else h_norm.unsqueeze(0).expand(M, -1, -1)
        act = torch.tanh if c.activation == "tanh" else torch.relu
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            a = torch.baddbmm(b, a, W)
            if i < len(self.weights) - 1:
                a = act(a)
        N = a.shape[1]
        if K > 1:
            log_pi = torch.log_softmax(a[..., :K], -1)
            rest = a[..., K:]
        else:
            log_pi = a.new_zeros(M, N, 1)
            rest = a
        mu = rest[..., :3 * K].reshape(M, N, K, 3)
        prior = self.prior_views()
        if prior is not None:
            h = h_norm if h_norm.dim() == 3 else h_norm.unsqueeze(0).expand(M, -1, -1)
            W1, b1, W2 = (t.to(h.dtype) for t in prior)
            mu = mu + c.prior_scale * torch.bmm(torch.relu(torch.baddbmm(b1, h, W1)),
                                                W2).unsqueeze(2)
        sigma = torch.exp(rest[..., 3 * K:]).reshape(M, N, K, 3) + c.min_sigma
        return log_pi, mu, sigma

    def member_nll(self, h_norm: torch.Tensor, y_norm: torch.Tensor) -> torch.Tensor:
        """Differentiable mean NLL per member (normalised units, no 2*pi constant): [M].

        Args: h_norm [M, B, 8] or [B, 8]; y_norm [M, B, 3] or [B, 3].
        """
        log_pi, mu, sigma = self.member_outputs(h_norm)
        y = y_norm if y_norm.dim() == 3 else y_norm.unsqueeze(0).expand(mu.shape[0], -1, -1)
        z = (y.unsqueeze(2) - mu) / sigma
        log_n = (-0.5 * z * z - torch.log(sigma)).sum(-1)                 # [M, B, K]
        return -torch.logsumexp(log_pi + log_n, -1).mean(-1)

    def normalise_inputs(self, h: torch.Tensor) -> torch.Tensor:
        """[..., 8] raw network inputs (:meth:`network_inputs`) -> normalised."""
        return (h - self.x_mean) / self.x_std

    def network_inputs(self, inputs) -> torch.Tensor:
        """Raw inputs [n, 6] ``[x, y, theta, s, alpha, L]`` (states then actions) -> the
        network's [n, F] ``[x, y, theta, cx, cy, dx, dy, L]`` and the yaw harmonics' terms
        (F = n_inputs; float32)."""
        h = torch.as_tensor(inputs, dtype=torch.float32)
        return model_inputs_t(h[:, :3], h[:, 3:], self.config.half_extents,
                              self.config.yaw_harmonics)

    def normalise_targets(self, y: torch.Tensor) -> torch.Tensor:
        """[..., 3] raw box-frame deltas -> normalised."""
        return (y - self.y_mean) / self.y_std

    # ------------------------------------------------------------------ inference
    def _moments_t(self, states, actions):
        """Member moments in feature-major layout: mean [M, 3, N], var [M, 3, N]."""
        c = self.config
        M, K = c.n_members, c.n_mixtures
        N = states.shape[0]
        act_ = self._act_
        ones = self._ones.get(N)
        if ones is None:
            ones = torch.ones(N, 1, device=self.device)
            if len(self._ones) < 8:
                self._ones[N] = ones
        # first layer of all members at once, bias folded in as a column: [M*H1, 9] @ [9, N]
        if c.yaw_harmonics:
            h_t = torch.cat((states, action_features_t(actions, c.half_extents),
                             yaw_harmonics_t(states[:, 2], c.yaw_harmonics), ones), 1).t()
        else:
            h_t = torch.cat((states, action_features_t(actions, c.half_extents), ones), 1).t()
        first = torch.mm(self._w_first, h_t)
        n_main = M * self.widths[1]
        a = act_(first[:n_main].view(M, self.widths[1], N))
        for W, b in zip(self._w_mid, self._b_mid):
            a = act_(torch.baddbmm(b, W, a))
        out = torch.baddbmm(self._b_last, self._w_last, a)                  # [M, n_out, N]
        if self._prior_rows:
            ap = first[n_main:].view(M, self.config.prior_width, N).relu_()
            off = K if K > 1 else 0
            out[:, off:off + 3 * K] += torch.bmm(self._prior_w2, ap)
        if K == 1:
            s = torch.exp(out[:, 3:]).add_(self._sigma_floor)
            return out[:, :3], s.mul_(s)
        pi = torch.softmax(out[:, :K], 1).unsqueeze(2)                      # [M, K, 1, N]
        mu_k = out[:, K:4 * K].reshape(M, K, 3, N)
        s = torch.exp(out[:, 4 * K:]).reshape(M, K, 3, N) + self._sigma_floor
        mu = (pi * mu_k).sum(1)
        var = (pi * (s * s + (mu_k - mu.unsqueeze(1)) ** 2)).sum(1)
        return mu, var

    def _combine_t(self, states, actions):
        """Ensemble moments [3, N]: mean, total var, epistemic var (box-frame delta).

        Large batches go through in blocks of _CHUNK_ROWS rows so that the [M, H, rows]
        activations stay in cache (faster at N = 40 000 than one block: bench/bench_models.py).
        """
        N = states.shape[0]
        if N > 2 * _CHUNK_ROWS and self.device.type == "cpu":
            out = torch.empty(3, 3, N)
            for i in range(0, N, _CHUNK_ROWS):
                j = min(i + _CHUNK_ROWS, N)
                for dst, src in zip(out, self._combine_block_t(states[i:j], actions[i:j])):
                    dst[:, i:j] = src
            return out[0], out[1], out[2]
        return self._combine_block_t(states, actions)

    def _combine_block_t(self, states, actions):
        mu, var = self._moments_t(states, actions)
        var_w = self._var_w
        mean = mu.sum(0).mul_(self._inv_m)
        d = mu - mean
        epi = d.mul_(d).sum(0).mul_(var_w)
        return mean, var.sum(0).mul_(var_w).add_(epi), epi

    def _input(self, rows: torch.Tensor) -> torch.Tensor:
        """[N, 3] rows as float32 on the model's device (no copy when they are already)."""
        if rows.device != self._device:
            rows = rows.to(self._device)
        return rows.float()

    def set_calibration(self, var_scale) -> None:
        """Multiply the ensemble's aleatoric and epistemic box-frame variances by ``var_scale``
        [3] (dx, dy, dtheta; > 0), or None for the raw ensemble (push_models.calibration).
        The members' own moments stay raw."""
        self.calibration = check_var_scale(var_scale)
        self.refresh_inference()

    def predict_delta(self, states: torch.Tensor, actions: torch.Tensor):
        """Fused inference in the box frame, no dataclass, no autograd.

        Args: states [N, 3], actions [N, 3] float tensors.
        Returns: (mean [N, 3], var [N, 3], var_epistemic [N, 3]) of the box-frame state change
        (dx, dy metres along the start box's axes, dtheta rad), float32 (transposed views of
        [3, N] tensors).
        """
        with torch.no_grad():
            mean, var, epi = self._combine_t(self._input(states), self._input(actions))
            return mean.t(), var.t(), epi.t()

    def predict_mean_uncertainty(self, states: torch.Tensor, actions: torch.Tensor):
        """The two things an MPPI rollout needs, with the least work.

        Args: states [N, 3], actions [N, 3] float tensors.
        Returns: next_state [N, 3] (world, theta wrapped) and uncertainty [N] (metres), float32,
        equal to float rounding to ``predict(...).mean`` and ``.uncertainty`` (the trace of the
        xy covariance does not depend on the frame, so no world variances are formed).
        """
        with torch.no_grad():
            st = self._input(states)
            mean, var, _ = self._combine_t(st, self._input(actions))
            unc = torch.mm(self._unc_weights, var).sqrt_().view(-1)
            return _world_mean_t(st, mean)[0], unc

    def predict(self, states: torch.Tensor, actions: torch.Tensor) -> Prediction:
        """Next states and uncertainties (ForwardModel). states, actions [N, 3]."""
        check_predict_rows(states, actions)
        with torch.no_grad():
            st = self._input(states)
            mean, var, epi = self._combine_t(st, self._input(actions))
            nxt, c, s = _world_mean_t(st, mean)
            sig, sig_e = _world_var_t(c.mul_(c), s.mul_(s), torch.stack((var, epi))).sqrt_()
            unc = scalar_uncertainty(sig, self.angle_length_scale)
            dt = states.dtype
            return Prediction(nxt.to(dt), sig.to(dt), sig_e.to(dt), unc.to(dt))

    # ------------------------------------------------------------------ persistence
    def state_for_save(self):
        """(config dict, tensors dict) for push_models.io."""
        tensors = {"flat": self.flat.cpu().clone(), "x_mean": self.x_mean.cpu(),
                   "x_std": self.x_std.cpu(), "y_mean": self.y_mean.cpu(),
                   "y_std": self.y_std.cpu()}
        if self.prior_flat is not None:
            tensors["prior_flat"] = self.prior_flat.cpu().clone()
        return self.config.to_dict(), tensors

    @classmethod
    def from_saved(cls, config: dict, tensors: dict) -> "EnsembleMDN":
        """Inverse of :meth:`state_for_save`; raises ValueError on inconsistent contents.
        A config without ``prior_scale`` (a file from before the prior functions) is a model
        without them, whatever today's default."""
        config = dict(config)
        config.setdefault("prior_scale", 0.0)
        model = cls(EMDNConfig.from_dict(config))
        flat = tensors["flat"]
        if flat.shape != model.flat.shape:
            raise ValueError(f"emdn weights: {tuple(flat.shape)} numbers, the config needs "
                             f"{tuple(model.flat.shape)}")
        model.flat.copy_(flat.to(torch.float32))
        if model.prior_flat is not None:
            prior = tensors.get("prior_flat")
            if prior is None or prior.shape != model.prior_flat.shape:
                raise ValueError(f"emdn prior networks: the config has prior_scale="
                                 f"{model.config.prior_scale} and needs "
                                 f"{tuple(model.prior_flat.shape)} numbers, the file has "
                                 f"{None if prior is None else tuple(prior.shape)}")
            model.prior_flat.copy_(prior.to(torch.float32))
        model.set_normalisation(tensors["x_mean"], tensors["x_std"], tensors["y_mean"],
                                tensors["y_std"])
        return model

    def describe(self) -> dict:
        d = super().describe()
        d.update(config=self.config.to_dict(), metadata=self.metadata)
        return d


def _world_mean_t(states, mean_t):
    """states [N, 3] and box-frame delta means [3, N] -> world next states [N, 3], cos, sin.

    The same arithmetic as base.delta_box_to_world, on rows of the [3, N] layout.
    """
    x, y, th = states.unbind(1)
    c, s = torch.cos(th), torch.sin(th)
    dx, dy, dth = mean_t.unbind(0)
    nx = torch.addcmul(x, c, dx).addcmul_(s, dy, value=-1.0)
    ny = torch.addcmul(y, s, dx).addcmul_(c, dy)
    return torch.stack((nx, ny, wrap_angle_t(th + dth)), 1), c, s


def _world_var_t(c2, s2, var_t):
    """cos^2, sin^2 [N] and box-frame variances [..., 3, N] -> world variances [..., N, 3]
    (the diagonal of R diag(v) R^T; the angle's variance is unchanged)."""
    vx, vy, vt = var_t.unbind(-2)
    return torch.stack((torch.addcmul(c2 * vx, s2, vy), torch.addcmul(s2 * vx, c2, vy), vt), -1)
