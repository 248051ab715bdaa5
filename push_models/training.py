"""Training and evaluation of the forward models: the one training path (pure).

:func:`train_model` ``(kind, transitions, TrainingConfig, validation)`` trains every kind of
model (E-MDN, GP, Box2D's fitted frictions, the analytic model, the hybrid) and calibrates the
learned ones; push_train, trainer_node, the experiments, the study and the demo all call it.

Inputs everywhere are transitions ``(states [n, 3], actions [n, 3], next_states [n, 3])``
(world-frame states ``[x, y, theta]``, box-frame actions ``[s, alpha, L]``,
push_common.geometry), as numpy arrays or tensors. The models learn the box-frame change
``push_common.geometry.state_delta_box(states, next_states)``.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import torch

from push_common.geometry import state_delta_box, wrap_angle
from push_models.base import ForwardModel
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.emdn_trainer import fit_emdn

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
    if np.any(a[:, 2] <= 0):
        raise ValueError(f"actions: a push length (column 3) is <= 0: {a[a[:, 2] <= 0][0]}")
    return np.column_stack([s, a]), state_delta_box(s, n)


# --- the one training path ---------------------------------------------------------------------
#: The kinds of model :func:`train_model` trains.
KINDS = ("emdn", "gp", "box2d", "analytic", "hybrid")
#: The place field's candidate growths with the push length, (L / L_ref)^q
#: (TrainingConfig.place_field_lengths): none; the variance in proportion to the length (a
#: random walk along the stroke); the standard deviation in proportion to it.
LENGTH_POWERS = (0.0, 1.0, 2.0)
#: Validation rows needed to calibrate on them; with fewer, cross-validation (calibration module).
HOLDOUT_MIN = 20


@dataclass
class TrainingConfig:
    """How :func:`train_model` trains a model of any kind (None: the kind's default).

    Attributes:
        epochs: E-MDN epochs (emdn, hybrid's residual; the paper's 3000), GP iterations (gp),
            fit simulations after the grid (box2d), optimiser steps (analytic).
        seed: seeds initialisation, shuffling, the cross-validation folds.
        members, hidden, batch_size, adversarial, prior_scale, yaw_harmonics: the E-MDN's
            (emdn, hybrid).
        calibrate: fit the sigma scales (learned models: emdn, gp, hybrid).
        calibration_method: "coverage" or "mle" (push_models.calibration).
        cv_folds: folds of the cross-validated calibration (>= 2).
        fold_workers: processes that train the cross-validation's folds at once (1: one after
            the other, in this process). Each fold trains with this process's torch thread
            count, so the folds' models, and what is fitted from them, are the same with any
            number of workers.
        physics_steps: most Adam steps of the hybrid's analytic fit after its grid (it stops earlier
            once its loss no longer falls: QuasiStaticPushModel.fit's tol; None:
            QuasiStaticPushModel.fit's default; the analytic kind alone takes ``epochs``).
        model_config: a whole EMDNConfig / GPConfig / Box2DConfig / QuasiStaticConfig to start
            from instead of the fields above (its box size is replaced by the data's).
        place_field: (hybrid) fit a variance over the table from out-of-fold errors
            (push_models.place_field), so that a region where the world is noisier shows in
            every push's sigma-hat there; costs ``cv_folds`` more trainings when the
            calibration does not already cross-validate. With it comes the doubt where the
            training data have no pushes (push_models.place_field.DataCoverage), added to the
            total and the epistemic variance.
        place_field_lengths: (with place_field) let the field grow with the push length,
            (L / L_ref)^q, q one of :data:`LENGTH_POWERS` chosen with its bandwidth by the
            held-out likelihood (push_models.place_field; not in the paper).
    """

    epochs: Optional[int] = None
    seed: int = 0
    members: Optional[int] = None
    hidden: Optional[tuple] = None
    batch_size: Optional[int] = None
    adversarial: bool = True
    prior_scale: Optional[float] = None
    yaw_harmonics: Optional[tuple] = None
    calibrate: bool = True
    calibration_method: str = "coverage"
    cv_folds: int = 5
    fold_workers: int = 1
    physics_steps: Optional[int] = None
    model_config: Optional[object] = None
    place_field: bool = False
    place_field_lengths: bool = False

    def __post_init__(self):
        if self.cv_folds < 2:
            raise ValueError(f"TrainingConfig.cv_folds must be >= 2, got {self.cv_folds}")
        if isinstance(self.fold_workers, bool) or int(self.fold_workers) != self.fold_workers \
                or self.fold_workers < 1:
            raise ValueError(f"TrainingConfig.fold_workers must be a whole number >= 1, got "
                             f"{self.fold_workers!r}")
        if self.place_field_lengths and not self.place_field:
            raise ValueError("TrainingConfig.place_field_lengths needs place_field")
        if self.hidden is not None:
            self.hidden = tuple(int(h) for h in self.hidden)
        if self.yaw_harmonics is not None:
            self.yaw_harmonics = tuple(self.yaw_harmonics)


def _emdn_config(cfg: TrainingConfig, data, **extra) -> EMDNConfig:
    base = cfg.model_config if isinstance(cfg.model_config, EMDNConfig) else EMDNConfig()
    kw = {"seed": cfg.seed, "adversarial": cfg.adversarial, "box_size": data.box_size}
    for name, field_name in (("epochs", "epochs"), ("members", "n_members"),
                             ("hidden", "hidden"), ("batch_size", "batch_size"),
                             ("prior_scale", "prior_scale"),
                             ("yaw_harmonics", "yaw_harmonics")):
        value = getattr(cfg, name)
        if value is not None:
            kw[field_name] = value
    kw.update(extra)
    return dataclasses.replace(base, **kw)


def _fit(kind: str, data, cfg: TrainingConfig, progress: Progress = None):
    """(model, history) of ``kind`` fitted on transitions ``data``, uncalibrated."""
    inputs, targets = data.inputs(), data.targets()
    if kind == "emdn":
        model = EnsembleMDN(_emdn_config(cfg, data))
        history = fit_emdn(model, inputs, targets, progress=progress)
        model.metadata = {"epochs": model.config.epochs, "seed": cfg.seed,
                          "steps": history["steps"],
                          "final_train_nll": (history["epoch_nll"][-1]
                                              if history["epoch_nll"] else None)}
    elif kind == "gp":
        from push_models.gp import GaussianProcessModel, GPConfig
        base = cfg.model_config if isinstance(cfg.model_config, GPConfig) else GPConfig()
        kw = {"seed": cfg.seed, "box_size": data.box_size}
        if cfg.epochs is not None:
            kw["training_iters"] = cfg.epochs
        model = GaussianProcessModel(dataclasses.replace(base, **kw))
        history = model.fit(inputs, targets, progress=progress)
        model.metadata = {"sparse": history["sparse"], "seed": cfg.seed,
                          "final_loss": history["loss"][-1] if history["loss"] else None,
                          "hyperparameters": history["hyperparameters"]}
    elif kind == "box2d":
        from push_models.box2d_fit import fit_box2d
        from push_models.box2d_model import Box2DConfig
        base = (cfg.model_config if isinstance(cfg.model_config, Box2DConfig)
                else Box2DConfig.from_world_config())
        base = dataclasses.replace(base, box_size=(*data.box_size, base.box_size[2]),
                                   pusher_radius=data.pusher_radius)
        kw = {} if cfg.epochs is None else {"max_evals": cfg.epochs}
        model = fit_box2d(inputs, targets, base, **kw)
        history = model.metadata["fit"]
    elif kind in ("analytic", "hybrid"):
        from push_models.quasistatic import QuasiStaticConfig, QuasiStaticPushModel
        base = (cfg.model_config if isinstance(cfg.model_config, QuasiStaticConfig)
                else QuasiStaticConfig())
        analytic = QuasiStaticPushModel(dataclasses.replace(
            base, box_size=tuple(data.box_size), pusher_radius=data.pusher_radius))
        steps = cfg.physics_steps if kind == "hybrid" else cfg.epochs
        fit = analytic.fit(inputs, targets, **({} if steps is None else {"steps": steps}))
        analytic.metadata = {"fit": fit}
        if kind == "analytic":
            model, history = analytic, fit
        else:
            from push_models.hybrid import HybridModel
            model = HybridModel(analytic, EnsembleMDN(_emdn_config(cfg, data)))
            with torch.no_grad():
                a = analytic.delta(torch.as_tensor(data.actions, dtype=torch.float64)).numpy()
            residual = targets - a
            residual[:, 2] = wrap_angle(residual[:, 2])
            history = fit_emdn(model.residual, inputs, residual, progress=progress,
                               jacobian=model.feature_jacobian if cfg.adversarial else None)
            history["analytic"] = fit
            model.metadata = {"analytic_fit": fit, "epochs": model.config.epochs,
                              "seed": cfg.seed}
    else:
        raise ValueError(f"unknown model kind {kind!r}: one of {KINDS}")
    return model, history


@dataclass
class HeldOut:
    """Predictions of rows a model did not train on (box frame, [n, 3] each): the target, the
    mean, the variance and, for a hybrid, the analytic part and the unweighted residual."""

    target: np.ndarray
    mean: np.ndarray
    var: np.ndarray
    base: Optional[np.ndarray] = None
    residual: Optional[np.ndarray] = None
    states: Optional[np.ndarray] = None
    actions: Optional[np.ndarray] = None

    @classmethod
    def of(cls, model, rows) -> "HeldOut":
        s = torch.as_tensor(rows.states, dtype=torch.float32)
        a = torch.as_tensor(rows.actions, dtype=torch.float32)
        y = rows.targets()
        with torch.no_grad():
            if getattr(model, "model_type", "") == "hybrid":
                base, m, v, _ = model.parts(s, a)
                base, m = base.double().numpy(), m.double().numpy()
                return cls(y, base + model.residual_weight.double().numpy() * m,
                           v.double().numpy(), base, m, np.asarray(rows.states, dtype=float),
                           np.asarray(rows.actions, dtype=float))
            mean, var, _ = model.predict_delta(s, a)
        return cls(y, mean.double().numpy(), var.double().numpy(),
                   states=np.asarray(rows.states, dtype=float),
                   actions=np.asarray(rows.actions, dtype=float))

    @classmethod
    def concat(cls, parts) -> "HeldOut":
        parts = list(parts)
        cat = (lambda name: None if getattr(parts[0], name) is None
               else np.concatenate([getattr(p, name) for p in parts]))
        return cls(*(cat(f) for f in ("target", "mean", "var", "base", "residual", "states",
                                      "actions")))

    def weighted(self, weight) -> "HeldOut":
        """The hybrid's predictions with the residual's ``weight`` [3] instead."""
        return HeldOut(self.target, self.base + np.asarray(weight) * self.residual, self.var,
                       self.base, self.residual, self.states, self.actions)

    def with_variance_of(self, part) -> "HeldOut":
        """The predictions with the variance (raw) of ``part``, a place field or a data
        coverage (push_models.place_field), added to theirs (a field that grows with the
        push length reads the rows' lengths)."""
        lengths = None if self.actions is None else torch.as_tensor(self.actions[:, 2])
        add = part.variance(torch.as_tensor(self.states[:, :2]), lengths).double().numpy()
        return dataclasses.replace(self, var=self.var + add)

    def errors(self) -> np.ndarray:
        """[n, 3] raw standardised errors (y - mean) / sigma, the angle wrapped."""
        err = self.target - self.mean
        err[:, 2] = wrap_angle(err[:, 2])
        return err / np.sqrt(np.clip(self.var, 1e-30, None))


def residual_weight(held: HeldOut, z: float = 2.0) -> np.ndarray:
    """[3] the weight of a hybrid's residual per dimension (push_models.hybrid): the
    least-squares weight of its held-out predictions against the analytic model's held-out
    error, clipped to [0, 1], kept only where it lowers the held-out squared error by more than
    ``z`` standard errors of that improvement (rows paired), else 0: with a few dozen pushes a
    correction that merely fits noise is dropped, and physics alone carries the mean."""
    need = held.target - held.base
    need[:, 2] = wrap_angle(need[:, 2])
    r = held.residual
    n = len(r)
    den = np.sum(r * r, axis=0)
    w = np.clip(np.where(den > 0, np.sum(need * r, axis=0) / np.where(den > 0, den, 1.0), 0.0),
                0.0, 1.0)
    gain = need ** 2 - (need - w * r) ** 2                      # [n, 3] per-row improvement
    se = gain.std(axis=0, ddof=1) / np.sqrt(n) if n > 1 else np.full(3, np.inf)
    return np.where(gain.mean(axis=0) > z * se, w, 0.0)


def out_of_fold(kind: str, data, cfg: TrainingConfig) -> HeldOut:
    """Every row's prediction by a model trained without its fold: ``cfg.cv_folds`` folds,
    seeded and stable (Transitions.split_index), each model uncalibrated."""
    k = min(cfg.cv_folds, len(data))
    part = data.split_index(tuple([1.0 / k] * k), seed=cfg.seed + 7919)
    folds = [(data.select(part == i), data.select(part != i)) for i in range(k)]
    folds = [(rows, kept) for rows, kept in folds if len(rows) and len(kept) >= 2]
    workers = min(int(cfg.fold_workers), len(folds))
    if workers <= 1:
        held = [_held_out_fold(kind, rows, kept, cfg) for rows, kept in folds]
    else:
        import concurrent.futures as cf
        import multiprocessing
        threads = torch.get_num_threads()
        with cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                    initializer=torch.set_num_threads,
                                    initargs=(threads,)) as pool:
            held = list(pool.map(_held_out_fold, [kind] * len(folds), *zip(*folds),
                                 [cfg] * len(folds)))
    return HeldOut.concat(held) if held else HeldOut(*(np.zeros((0, 3)),) * 3)


def _held_out_fold(kind: str, rows, kept, cfg: TrainingConfig) -> HeldOut:
    """One fold of :func:`out_of_fold`: ``rows`` predicted by a model trained on ``kept``."""
    model, _ = _fit(kind, kept, cfg)
    return HeldOut.of(model, rows)


def train_model(kind: str, data, config: Optional[TrainingConfig] = None, validation=None,
                progress: Progress = None):
    """Train a model of ``kind`` (:data:`KINDS`) on transitions ``data``
    (push_models.dataset.Transitions: its box size and pusher radius are the model's): the
    one path push_train, trainer_node, the experiments, the study and the demo take.

    A learned model (emdn, gp, hybrid) with ``config.calibrate`` has its sigma calibrated
    (push_models.calibration): on ``validation`` when it has at least HOLDOUT_MIN rows; else
    (a few dozen real pushes) by k-fold cross-validation over ``data`` and ``validation``
    together, and the model kept is trained on all of them. ``history["calibration"]`` says
    which, or why none (too few rows).

    Returns:
        (model, history): ``history`` of the fit, plus ``n_transitions``, ``trained_on`` and
        ``calibration``; the model's ``metadata`` holds the counts, the kind's fit record and
        the calibration.
    """
    from push_models.calibration import MIN_ROWS, calibrate_on_errors
    cfg = config if config is not None else TrainingConfig()
    if kind not in KINDS:
        raise ValueError(f"unknown model kind {kind!r}: one of {KINDS}")
    learned = kind in ("emdn", "gp", "hybrid")
    n_val = 0 if validation is None else len(validation)
    # rows the model did not see: the validation part, or cross-validation while it is small
    use_cv = learned and (cfg.calibrate or kind == "hybrid") and n_val < HOLDOUT_MIN
    train = data + validation if use_cv and n_val else data
    if len(train) < 2:
        raise ValueError(f"{kind}: only {len(train)} training transitions, need >= 2")
    t0 = time.perf_counter()
    model, history = _fit(kind, train, cfg, progress)
    record, weight = None, None
    held, how = None, {}
    if use_cv:
        held = out_of_fold(kind, train, cfg)
        how = {"how": f"{cfg.cv_folds}-fold cross-validation over {len(train)} transitions "
                      f"({n_val} validation rows: fewer than {HOLDOUT_MIN})",
               "folds": cfg.cv_folds}
    elif learned and n_val:
        held = HeldOut.of(model, validation)
        how = {"how": f"{n_val} held-out validation transitions"}
    if kind == "hybrid" and held is not None and len(held.target):
        weight = residual_weight(held)
        model.set_residual_weight(weight)
        held = held.weighted(weight)
        history["residual_weight"] = weight.tolist()
    place = None
    if kind == "hybrid" and cfg.place_field:
        place = _fit_place(model, train, cfg, held if use_cv else None)
        place["coverage"] = _fit_coverage(model, train)
        history["place_field"] = place
        if held is not None and len(held.target):
            for part in (model.place, model.coverage):
                if part is not None:
                    held = held.with_variance_of(part)
    if learned and cfg.calibrate:
        if held is not None and len(held.target) >= MIN_ROWS:
            record = calibrate_on_errors(model, held.errors(), cfg.calibration_method, how)
        else:
            n = 0 if held is None else len(held.target)
            record = {"skipped": f"only {n} held-out transitions (need >= {MIN_ROWS})"}
    history = dict(history) if isinstance(history, dict) else {"fit": history}
    history.update(n_transitions=len(train), trained_on="training + validation" if use_cv and
                   n_val else "training", calibration=record,
                   train_seconds=time.perf_counter() - t0)
    model.metadata = dict(getattr(model, "metadata", {}) or {}, n_transitions=len(train),
                          kind=kind, box_size=list(data.box_size), calibration=record)
    if weight is not None:
        model.metadata["residual_weight"] = {"weight": weight.tolist(), **how}
    if place is not None:
        model.metadata["place_field"] = place
    return model, history


def _fit_place(model, train, cfg: TrainingConfig, held: Optional[HeldOut]) -> dict:
    """Fit and set the hybrid ``model``'s place field (push_models.place_field) on out-of-fold
    errors over ``train``: ``held`` when the calibration's cross-validation made them, else
    ``cfg.cv_folds`` trainings here. Returns the field's record."""
    from push_models.place_field import fit_place_field
    if held is None:
        held = out_of_fold("hybrid", train, cfg)
        if len(held.target):
            held = held.weighted(model.residual_weight.double().numpy())
    if not len(held.target):
        model.set_place_field(None)
        return {"skipped": "no out-of-fold rows"}
    err = held.target - held.mean
    field, record = fit_place_field(held.states[:, :2], err, held.var,
                                    lengths=held.actions[:, 2],
                                    powers=LENGTH_POWERS if cfg.place_field_lengths else (0.0,))
    model.set_place_field(field)
    record["how"] = f"{cfg.cv_folds}-fold out-of-fold errors over {len(train)} transitions"
    return record


def _fit_coverage(model, train) -> dict:
    """Fit and set the hybrid ``model``'s doubt where the training data have no pushes
    (push_models.place_field.DataCoverage) from the analytic model's errors on ``train`` and
    the model's variance there (the place field's included). Returns its record."""
    from push_models.place_field import fit_coverage
    s = torch.as_tensor(train.states, dtype=torch.float32)
    a = torch.as_tensor(train.actions, dtype=torch.float32)
    model.set_coverage(None)
    with torch.no_grad():
        base, _, var, _ = model.parts(s, a)
    err = train.targets() - base.double().numpy()
    coverage, record = fit_coverage(train.states[:, :2], err, var.double().numpy(),
                                    cover=model.place)
    model.set_coverage(coverage)
    return record


def train_emdn(states, actions, next_states, config: Optional[EMDNConfig] = None,
               progress: Progress = None, box_size=None):
    """:func:`train_model` of an E-MDN with ``config`` on arrays [n, 3] each (tests and
    benches), uncalibrated; ``box_size`` (default the config's)."""
    config = config if config is not None else EMDNConfig()
    data = _arrays(states, actions, next_states, box_size or config.box_size)
    return train_model("emdn", data, TrainingConfig(seed=config.seed, model_config=config,
                                                    calibrate=False, epochs=config.epochs,
                                                    adversarial=config.adversarial),
                       progress=progress)


def train_gp(states, actions, next_states, config=None, progress: Progress = None,
             box_size=None):
    """:func:`train_model` of a GP (a push_models.gp.GPConfig, default GPConfig()) on arrays
    [n, 3] each, uncalibrated."""
    from push_models.gp import GPConfig
    config = config if config is not None else GPConfig()
    data = _arrays(states, actions, next_states, box_size or config.box_size)
    return train_model("gp", data, TrainingConfig(seed=config.seed, model_config=config,
                                                  calibrate=False,
                                                  epochs=config.training_iters),
                       progress=progress)


def _arrays(states, actions, next_states, box_size):
    from push_models.dataset import Transitions
    s, a, n = (_as_rows(k, v) for k, v in
               (("states", states), ("actions", actions), ("next_states", next_states)))
    transitions_to_xy(s, a, n)   # the checks
    k = len(s)
    return Transitions(s, a, n, np.full(k, "arrays"), np.arange(k), np.arange(k, dtype=np.uint64),
                       box_size=tuple(box_size)[:2])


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
