"""Post-hoc calibration of a learned forward model's predictive sigma (pure).

Trained on the training part of the data, the E-MDN and the GP come out over-confident on
held-out pushes (before this module: E-MDN 57 % of outcomes within 1 sigma and 79 % within 2,
GP 67 % / 87 %, against 68 % / 95 % for a calibrated Gaussian). A calibration keeps the model
and its mean and rescales its predictive variance: one variance scale ``c_d`` per dimension d
of the box-frame change (dx, dy, dtheta, the models' own target), fitted on transitions that
training did not see, stored in the model file (push_models.io) and applied by the model's
predictions to the aleatoric
and the epistemic variance alike (push_models.base), so sigma, sigma_epistemic and the scalar
sigma-hat all follow and their ratios stay as trained.

Which transitions (push_models.training.train_model): the validation part when it has at
least ``training.HOLDOUT_MIN`` rows; with fewer (a few dozen real pushes), k-fold
cross-validation over the training and validation rows together: k models each trained without
one fold give every row an out-of-fold error, the scales are fitted on all of them
(:func:`calibrate_on_errors`), and the model kept is trained on every row.

Fitting rule (``method="coverage"``, the default). With ``z = (y - mu) / sigma`` the raw
standardised errors of one dimension on the validation rows and ``F(t)`` the fraction of them
with ``|z| <= t``, the sigma scale ``s = sqrt(c)`` minimises the squared coverage error at the
two levels that are reported and that the planner's 1- and 2-sigma reasoning rests on::

    s = argmin_s  (F(1 s) - 0.6827)^2 + (F(2 s) - 0.9545)^2

(F is a step function: the loss is evaluated on every interval between the points where it
changes, and the middle of the best one is taken). For Gaussian errors this is the exact scale
(both terms vanish together); for heavy-tailed errors no single scale can match both levels and
the rule shares the miss between them.

Why not the Gaussian maximum-likelihood scale ``s = sqrt(mean z^2)`` (``method="mle"``, kept
for comparison)? The outcomes of this world are heavy-tailed: pushes in the unpredictable zone
spread about 8x more than elsewhere (bench/bench_zones.py), and a model that does not widen its
sigma fully there (the GP's noise is one number per dimension) leaves a few per cent of |z| at
5-10. Those dominate mean z^2: with 10 % of the errors 8x wider, the MLE scale covers 92 %
within 1 sigma (and 95 % within 2), the coverage rule 70 % / 91 %; with Laplace errors the MLE
gives 76 % / 94 %, the rule 71 % / 92 %. Matching the 68 % quantile alone (a coverage-matching
quantile) gives 68 % / 90 % in both cases: it spends the whole miss on 2 sigma. The measured
comparison on both worlds is printed by ``python -m bench.bench_epistemic --part calibration``.

Shapes: n rows, 3 dimensions (dx, dy, dtheta of the box-frame change).
"""
from __future__ import annotations

import contextlib
import logging
import math
from typing import Iterator, Optional

import numpy as np
import torch

from push_common.geometry import wrap_angle
from push_models.base import ForwardModel

_LOG = logging.getLogger(__name__)

METHODS = ("coverage", "mle")
LEVELS = (1.0, 2.0)                                             # in sigmas
TARGETS = tuple(math.erf(level / math.sqrt(2.0)) for level in LEVELS)  # 0.6827, 0.9545
DIMENSIONS = ("dx", "dy", "dtheta")
MIN_ROWS = 10  # fewer validation rows than this cannot place a 95 % quantile


@contextlib.contextmanager
def uncalibrated(model: ForwardModel) -> Iterator[ForwardModel]:
    """``with uncalibrated(model):`` the model predicts its raw sigma; the calibration (if any)
    is put back afterwards, also on an exception."""
    saved = getattr(model, "calibration", None)
    if saved is None:
        yield model
        return
    model.set_calibration(None)
    try:
        yield model
    finally:
        model.set_calibration(saved)


def standardised_errors(model: ForwardModel, states, actions, next_states) -> np.ndarray:
    """[n, 3] signed ``(y - mu) / sigma`` of the box-frame change (dx, dy, dtheta with the
    angle error wrapped) as the model predicts it now (calibrated if it carries a calibration).

    Args: states, actions, next_states [n, 3] (world frame; actions in the box frame).
    Raises:
        TypeError: the model has no box-frame prediction (``predict_delta``).
        ValueError: a predicted sigma is zero or not finite (a deterministic model).
    """
    from push_models.training import transitions_to_xy
    if not hasattr(model, "predict_delta"):
        raise TypeError(f"{type(model).__name__} has no predict_delta: cannot calibrate it")
    h, y = transitions_to_xy(states, actions, next_states)
    s = torch.as_tensor(h[:, :3], dtype=torch.float32)
    a = torch.as_tensor(h[:, 3:], dtype=torch.float32)
    with torch.no_grad():
        mean, var, _ = model.predict_delta(s, a)
    err = mean.double().numpy() - y
    err[:, 2] = wrap_angle(err[:, 2])
    sigma = np.sqrt(np.clip(var.double().numpy(), 0.0, None))
    bad = ~(np.isfinite(sigma) & (sigma > 0))
    if bad.any():
        raise ValueError(f"standardised_errors: {int(bad.sum())} of {sigma.size} predicted "
                         f"sigmas are zero or not finite ({type(model).__name__})")
    return err / sigma


def coverage(z) -> dict:
    """Fractions of |z| [n, 3] within 1 and 2 (per dimension and over all): JSON-ready dict with
    ``within_1sigma`` [3], ``within_2sigma`` [3], ``within_1sigma_all``, ``within_2sigma_all``."""
    a = np.abs(np.asarray(z, dtype=np.float64))
    w1, w2 = a <= LEVELS[0], a <= LEVELS[1]
    return {"within_1sigma": w1.mean(0).tolist(), "within_2sigma": w2.mean(0).tolist(),
            "within_1sigma_all": float(w1.mean()), "within_2sigma_all": float(w2.mean())}


def fit_sigma_scale(z, method: str = "coverage") -> float:
    """The sigma scale s for one dimension's standardised errors z [n] (module docstring):
    ``coverage`` (default) or ``mle``. Raises ValueError for an unknown method, fewer than 2
    values or non-finite ones."""
    if method not in METHODS:
        raise ValueError(f"unknown calibration method {method!r}; the methods are {METHODS}")
    a = np.sort(np.abs(np.asarray(z, dtype=np.float64).reshape(-1)))
    if a.size < 2 or not np.all(np.isfinite(a)):
        raise ValueError(f"fit_sigma_scale needs >= 2 finite errors, got {a.size} "
                         f"({int(np.sum(~np.isfinite(a)))} not finite)")
    if a[-1] == 0.0:
        return 1.0  # every error is zero: nothing to scale by
    if method == "mle":
        return float(np.sqrt(np.mean(a * a)))
    # F(l s) changes only where l s equals some |z_i|: the loss is constant between the
    # candidates a_i / l, so evaluate it once per interval (at its middle) and take the best.
    cuts = np.unique(np.concatenate([a / level for level in LEVELS]))
    cuts = cuts[cuts > 0]
    mids = np.concatenate([[cuts[0] / 2], (cuts[:-1] + cuts[1:]) / 2, [cuts[-1] * 2]])
    loss = np.zeros_like(mids)
    for level, target in zip(LEVELS, TARGETS):
        frac = np.searchsorted(a, level * mids, side="right") / a.size
        loss += (frac - target) ** 2
    best = np.flatnonzero(loss <= loss.min() + 1e-12)
    return float(mids[best[len(best) // 2]])


def calibrate(model: ForwardModel, val_states, val_actions, val_next_states,
              method: str = "coverage") -> dict:
    """Fit the model's variance scales on validation transitions and set them in place.

    The scales are fitted on the model's raw (uncalibrated) errors, so calling it again
    replaces a previous calibration rather than compounding it.

    Args:
        model: a learned model with ``supports_calibration`` (EnsembleMDN, GaussianProcessModel).
        val_states, val_actions, val_next_states: [n, 3] each, n >= MIN_ROWS, transitions
            the model was not trained on.
        method: "coverage" (default) or "mle" (module docstring).
    Returns:
        JSON-ready record, also stored as ``model.metadata["calibration"]``: ``method``, ``n``,
        ``dimensions``, ``sigma_scale`` [3], ``var_scale`` [3] (= sigma_scale^2), and the
        validation coverage in the box frame ``raw`` and ``calibrated`` (see :func:`coverage`).
    Raises:
        TypeError: the model takes no calibration (physics, box2d).
        ValueError: fewer than MIN_ROWS rows, bad arrays, an unknown method.
    """
    if not getattr(model, "supports_calibration", False):
        raise TypeError(f"{type(model).__name__} ({model.model_type}) takes no calibration")
    n = len(np.asarray(val_states))
    if n < MIN_ROWS:
        raise ValueError(f"calibrate needs >= {MIN_ROWS} validation transitions, got {n}")
    with uncalibrated(model):
        z = standardised_errors(model, val_states, val_actions, val_next_states)
    return calibrate_on_errors(model, z, method, {"how": "held-out validation transitions"})


def calibrate_on_errors(model: ForwardModel, z, method: str = "coverage",
                        how: Optional[dict] = None) -> dict:
    """Set the model's variance scales from raw standardised errors ``z`` [n, 3] (box frame,
    :func:`standardised_errors` of held-out rows: a validation part, or the out-of-fold errors
    of cross-validation, push_models.training). Returns the record :func:`calibrate`
    describes, with ``how`` merged in."""
    if not getattr(model, "supports_calibration", False):
        raise TypeError(f"{type(model).__name__} ({model.model_type}) takes no calibration")
    if method not in METHODS:
        raise ValueError(f"unknown calibration method {method!r}; the methods are {METHODS}")
    z = np.asarray(z, dtype=float).reshape(-1, 3)
    n = len(z)
    if n < MIN_ROWS:
        raise ValueError(f"calibration needs >= {MIN_ROWS} held-out errors, got {n}")
    sigma_scale = np.array([fit_sigma_scale(z[:, d], method) for d in range(3)])
    sigma_scale = np.clip(sigma_scale, 1e-6, 1e6)
    model.set_calibration(sigma_scale ** 2)
    record = {"method": method, "n": int(n), "dimensions": list(DIMENSIONS),
              "sigma_scale": sigma_scale.tolist(), "var_scale": (sigma_scale ** 2).tolist(),
              "raw": coverage(z), "calibrated": coverage(z / sigma_scale)}
    record.update(how or {})
    meta = getattr(model, "metadata", None)
    if isinstance(meta, dict):
        meta["calibration"] = record
    _LOG.info("calibrated %s on %d rows (%s): sigma x %s; within 1/2 sigma %.1f/%.1f %% -> "
              "%.1f/%.1f %%", model.model_type, n, method, np.round(sigma_scale, 3).tolist(),
              100 * record["raw"]["within_1sigma_all"], 100 * record["raw"]["within_2sigma_all"],
              100 * record["calibrated"]["within_1sigma_all"],
              100 * record["calibrated"]["within_2sigma_all"])
    return record
