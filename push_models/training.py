"""Training and evaluation of the learned forward models on transition arrays (pure).

Inputs everywhere are transitions ``(states [n, 3], actions [n, 3], next_states [n, 3])``
(world-frame states ``[x, y, theta]``, box-frame actions ``[direction_x, direction_y,
contact]``), as numpy arrays or tensors. The models learn the box-frame change
``push_common.geometry.state_delta_box(states, next_states)``.
"""
from __future__ import annotations

import logging
import math
from typing import Callable, Optional

import numpy as np
import torch

from push_common.geometry import state_delta_box, wrap_angle
from push_models.base import ForwardModel
from push_models.emdn import EMDNConfig, EnsembleMDN

# push_models.gp (gpytorch) is imported by train_gp only: E-MDN users do not pay its import.

_LOG = logging.getLogger(__name__)

Progress = Optional[Callable[[int, float], None]]


def _as_rows(name: str, a) -> np.ndarray:
    if isinstance(a, torch.Tensor):
        a = a.detach().cpu().numpy()
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be [n, 3], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def transitions_to_xy(states, actions, next_states):
    """Transitions -> model inputs h [n, 6] and box-frame targets [n, 3] (float64)."""
    s, a, n = (_as_rows(k, v) for k, v in
               (("states", states), ("actions", actions), ("next_states", next_states)))
    if not (len(s) == len(a) == len(n)):
        raise ValueError(f"states, actions, next_states must have the same length, got "
                         f"{len(s)}, {len(a)}, {len(n)}")
    if len(s) < 2:
        raise ValueError(f"need at least 2 transitions, got {len(s)}")
    if np.any(np.linalg.norm(a[:, :2], axis=1) < 1e-9):
        raise ValueError("actions: a push direction is zero")
    return np.column_stack([s, a]), state_delta_box(s, n)


def train_emdn(states, actions, next_states, config: Optional[EMDNConfig] = None,
               progress: Progress = None, generator: Optional[torch.Generator] = None):
    """Train an :class:`EnsembleMDN` on transitions.

    Args:
        states, actions, next_states: [n, 3] each.
        config: hyper-parameters (default: the paper's Experiment 1).
        progress: ``progress(epoch, mean_nll)`` after each epoch.
        generator: torch.Generator for the shuffling (default seeded by config.seed).
    Returns:
        (model, history); history as :meth:`EnsembleMDN.fit` plus ``n_transitions``. The
        model's ``metadata`` holds the counts, epochs, seed and final loss.
    """
    config = config if config is not None else EMDNConfig()
    h, y = transitions_to_xy(states, actions, next_states)
    model = EnsembleMDN(config)
    history = model.fit(h, y, progress=progress, generator=generator)
    history["n_transitions"] = len(h)
    model.metadata = {
        "n_transitions": len(h), "epochs": config.epochs, "seed": config.seed,
        "steps": history["steps"], "train_seconds": history["train_seconds"],
        "final_train_nll": history["epoch_nll"][-1] if history["epoch_nll"] else None,
    }
    return model, history


def train_gp(states, actions, next_states, config=None, progress: Progress = None):
    """Fit a push_models.gp.GaussianProcessModel on transitions (exact or SVGP by size).

    Args:
        config: a push_models.gp.GPConfig (default GPConfig()).
    Returns:
        (model, history); history as GaussianProcessModel.fit plus ``n_transitions``.
    """
    from push_models.gp import GaussianProcessModel, GPConfig
    config = config if config is not None else GPConfig()
    h, y = transitions_to_xy(states, actions, next_states)
    model = GaussianProcessModel(config)
    history = model.fit(h, y, progress=progress)
    history["n_transitions"] = len(h)
    model.metadata = {
        "n_transitions": len(h), "sparse": history["sparse"], "seed": config.seed,
        "train_seconds": history["train_seconds"],
        "final_loss": history["loss"][-1] if history["loss"] else None,
        "hyperparameters": history["hyperparameters"],
    }
    return model, history


def _metrics(err: np.ndarray, sigma: np.ndarray) -> dict:
    """err, sigma [n, 3] -> RMSE, mean Gaussian NLL and coverage per dimension and overall."""
    rmse = np.sqrt(np.mean(err ** 2, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.abs(err) / sigma
        nll = 0.5 * z ** 2 + np.log(sigma) + 0.5 * math.log(2 * math.pi)
    nll = np.where(sigma > 0, nll, np.inf)
    z = np.where(sigma > 0, z, np.where(err == 0, 0.0, np.inf))
    w1, w2 = z <= 1.0, z <= 2.0
    return {
        "rmse": rmse.tolist(),
        "nll": np.mean(nll, axis=0).tolist(),
        "within_1sigma": np.mean(w1, axis=0).tolist(),
        "within_2sigma": np.mean(w2, axis=0).tolist(),
        "within_1sigma_all": float(np.mean(w1)),
        "within_2sigma_all": float(np.mean(w2)),
        "mean_sigma": np.mean(sigma, axis=0).tolist(),
    }


def evaluate(model: ForwardModel, states, actions, next_states) -> dict:
    """Held-out metrics of a forward model (ideal calibration: 68 % / 95 % within 1 / 2 sigma).

    Returns:
        JSON-ready dict: ``n``; ``delta``: metrics in the box-frame-delta space (the models'
        target; dimensions dx, dy, dtheta), present when the model has ``predict_delta``;
        ``world``: metrics of the next state in the world frame (x, y, theta with the angle
        error wrapped; per-dimension sigma as predicted); ``mean_uncertainty`` (metres).
        Each metrics dict has ``rmse`` [3], ``nll`` [3] (mean Gaussian negative log
        likelihood, nats), ``within_1sigma`` [3], ``within_2sigma`` [3],
        ``within_1sigma_all``, ``within_2sigma_all`` and ``mean_sigma`` [3]. A zero sigma
        (a deterministic model) gives an infinite NLL. A calibrated model is evaluated as it
        predicts, calibrated (``with push_models.calibration.uncalibrated(model):`` for raw).
    """
    h, y = transitions_to_xy(states, actions, next_states)
    s = torch.as_tensor(h[:, :3], dtype=torch.float32)
    a = torch.as_tensor(h[:, 3:], dtype=torch.float32)
    nxt = _as_rows("next_states", next_states)
    out = {"n": len(h)}
    with torch.no_grad():
        if hasattr(model, "predict_delta"):
            mean, var, _ = model.predict_delta(s, a)
            mean = mean.double().numpy()
            err = mean - y
            err[:, 2] = wrap_angle(err[:, 2])
            out["delta"] = _metrics(err, np.sqrt(np.clip(var.double().numpy(), 0, None)))
        p = model.predict(s, a)
    err = p.mean.double().numpy() - nxt
    err[:, 2] = wrap_angle(err[:, 2])
    out["world"] = _metrics(err, p.sigma.double().numpy())
    out["mean_uncertainty"] = float(p.uncertainty.double().mean())
    return out
