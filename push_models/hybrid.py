"""The hybrid forward model: the analytic pushing model plus an E-MDN that learns what it misses
(pure).

Physics carries the mean where data are few; the ensemble carries the rest and the
uncertainty::

    delta(x, u)      = a(u) + w * r(x, u)      box-frame change of the push u = [s, alpha, L]
    a(u)             = push_models.quasistatic: quasi-static point pushing with an ellipsoidal
                       limit surface, its pusher friction and limit-surface length fitted on the
                       training pushes (two numbers: it cannot overfit 20 pushes)
    r(x, u)          = the mean of an E-MDN (push_models.emdn: M members, randomized priors,
                       adversarial training) fitted to the residuals y - a(u) of the same pushes
    w                = the residual's weight per dimension (dx, dy, dtheta) in [0, 1], fitted on
                       pushes the ensemble did not see (out-of-fold or validation: the least-
                       squares weight of the residual's prediction against the physics' error,
                       clipped to [0, 1]); 0 where the ensemble's correction does not predict
                       the physics' error on new pushes (20 real pushes), up to 1 where it does
                       (hundreds): so the residual never makes the mean worse than physics alone
                       on held-out pushes
    var(x, u)        = the E-MDN's total variance (aleatoric + epistemic), plus the place
                       field's v(x, y) (times (L / L_ref)^q where it grows with the push
                       length) where one is fitted (push_models.place_field: the
                       variance held-out errors show at a place beyond the model's own, so a
                       noisy region is seen by every push there, not only by the pushes it was
                       trained on); sigma_epistemic the ensemble's epistemic part: the
                       physics' error where the data are, and the ensemble's disagreement
                       where they are not; with the place field comes the doubt where the
                       training data have no pushes (push_models.place_field.DataCoverage:
                       up to the analytic model's own mean squared error), added to both
                       the total and the epistemic variance

So with no data near a push, r tends to the members' spread round a small correction and the
mean stays the analytic one; a calibration (push_models.calibration) scales the E-MDN's variance
as it does a plain E-MDN's.

Training (push_models.training.train_model, kind "hybrid"): the analytic model is fitted first,
then the ensemble on ``y - a(u)`` with push_models.emdn_trainer.fit_emdn and the analytic
model's Jacobian with respect to the network's inputs (:meth:`HybridModel.feature_jacobian`), so
that its adversarial examples are the whole model's (emdn_trainer module docstring).

The analytic part sees the action only (the table is uniform to it); the residual sees the state
too, so it can learn where on the table the world differs.

Shapes: N rows, states [N, 3] (world), actions [N, 3] (s, alpha, L).
"""
from __future__ import annotations

from typing import Optional

import torch

from push_models.base import (
    ForwardModel,
    Prediction,
    check_predict_rows,
    check_var_scale,
    delta_box_to_world,
    scalar_uncertainty,
)
from push_models.emdn import EMDNConfig, EnsembleMDN, _world_mean_t
from push_models.features import push_contact_t
from push_models.place_field import DataCoverage, PlaceField
from push_models.quasistatic import QuasiStaticConfig, QuasiStaticPushModel

#: Key prefix of the residual ensemble's tensors in a model file.
RESIDUAL = "residual."
#: Key of the place field's values in a model file.
PLACE = "place.values"
#: Key of the data coverage's known part in a model file.
COVERAGE = "coverage.known"


class HybridModel(ForwardModel):
    """Analytic mean plus a learned residual and its uncertainty (module docstring).

    Args:
        analytic: the fitted :class:`QuasiStaticPushModel`.
        residual: the :class:`EnsembleMDN` of the residuals (its box size must be the analytic
            model's).
    """

    model_type = "hybrid"
    supports_calibration = True
    supports_device = False

    def __init__(self, analytic: Optional[QuasiStaticPushModel] = None,
                 residual: Optional[EnsembleMDN] = None):
        self.analytic = analytic if analytic is not None else QuasiStaticPushModel()
        if residual is None:
            residual = EnsembleMDN(EMDNConfig(box_size=self.analytic.config.box_size[:2]))
        if not isinstance(self.analytic, QuasiStaticPushModel) or \
                not isinstance(residual, EnsembleMDN):
            raise TypeError(f"HybridModel takes a QuasiStaticPushModel and an EnsembleMDN, got "
                            f"{type(self.analytic).__name__} and {type(residual).__name__}")
        a, r = tuple(self.analytic.config.box_size[:2]), tuple(residual.config.box_size)
        if any(abs(x - y) > 1e-9 for x, y in zip(a, r)):
            raise ValueError(f"HybridModel: the analytic model's box {a} and the residual's "
                             f"{r} differ")
        self.residual = residual
        self.angle_length_scale = residual.angle_length_scale
        self.set_residual_weight(torch.ones(3))
        self.place: Optional[PlaceField] = None
        self._place_grid = None
        self.coverage: Optional[DataCoverage] = None
        self._coverage_grid = None
        self._stacked = None
        self.metadata: dict = {}

    def set_place_field(self, field: Optional[PlaceField]) -> None:
        """Add ``field``'s variance over the table to every prediction's (None: no field)."""
        if field is not None and not isinstance(field, PlaceField):
            raise TypeError(f"set_place_field takes a PlaceField or None, got "
                            f"{type(field).__name__}")
        self.place = field
        self._refresh_place()

    def set_coverage(self, coverage: Optional[DataCoverage]) -> None:
        """Add ``coverage``'s doubt where the training data have no pushes to every
        prediction's total and epistemic variance (None: none)."""
        if coverage is not None and not isinstance(coverage, DataCoverage):
            raise TypeError(f"set_coverage takes a DataCoverage or None, got "
                            f"{type(coverage).__name__}")
        self.coverage = coverage
        self._refresh_place()

    def _refresh_place(self) -> None:
        """The place field's and the coverage's grids times the calibration's scale (they are
        part of the model's variance), formed once per change rather than per prediction."""
        scale = self.residual.calibration
        self._place_grid = None if self.place is None else self.place.scaled(scale)
        self._coverage_grid = None if self.coverage is None else self.coverage.scaled(scale)
        # the place field and the doubt as one table on the coverage's grid when it holds the
        # field's (push_models.training fits it so): one read for the total variance
        self._stacked = None
        if self.coverage is not None and (self.place is None or (
                self.place.length_power == 0.0 and self.coverage.holds(self.place))):
            self._stacked = self.coverage.stacked(self.place, self._place_grid,
                                                  self._coverage_grid)

    def _added_variance(self, states: torch.Tensor,
                        actions: Optional[torch.Tensor] = None) -> Optional[torch.Tensor]:
        """[3, N] the place field's and the doubt's variance at ``states``, calibrated, for the
        pushes ``actions`` (a field that grows with the push length reads their L; None: a
        push of its reference length); None without either."""
        if self._stacked is not None:
            return self.coverage.sample_stacked(states, self._stacked, self._coverage_grid[1])
        add = None if self.place is None else self.place.sample(states, self._place_grid)
        if add is not None and actions is not None:
            f = self.place.length_factor(actions[:, 2])
            if f is not None:
                add = add * f
        if self.coverage is not None:
            cv = self.coverage.sample(states, self._coverage_grid)
            add = cv if add is None else add + cv
        return add

    def added_uncertainty(self, states: torch.Tensor,
                          actions: Optional[torch.Tensor] = None) -> Optional[torch.Tensor]:
        """[N] the scalar sigma-hat (m, push_models.base.scalar_uncertainty) of the variance the
        place field and the data coverage add at ``states`` [N, 3], calibrated: the part of the
        uncertainty that belongs to the place, whatever the push (a field that grows with the
        push length: for ``actions`` [N, 3], or at its reference length without them); None
        without either."""
        from push_models.base import scalar_uncertainty
        r = self.residual
        add = self._added_variance(r._input(states),
                                   None if actions is None else r._input(actions))
        if add is None:
            return None
        return scalar_uncertainty(add.clamp_min(0.0).sqrt().t(), self.angle_length_scale)

    def coverage_variance(self, states: torch.Tensor) -> Optional[torch.Tensor]:
        """[N, 3] the doubt where the data have no pushes at ``states``, calibrated; None
        without a coverage."""
        if self.coverage is None:
            return None
        return self.coverage.sample(states, self._coverage_grid).t()

    def set_residual_weight(self, weight) -> None:
        """The residual's weight per box-frame dimension (dx, dy, dtheta), each in [0, 1]."""
        w = torch.as_tensor(weight, dtype=torch.float32).reshape(-1).clone()
        if w.numel() != 3 or not bool(torch.isfinite(w).all()) or bool((w < 0).any()) or \
                bool((w > 1).any()):
            raise ValueError(f"residual_weight must be 3 numbers in [0, 1], got {w.tolist()}")
        self.residual_weight = w
        self._weight_col = w.view(3, 1)
        self._weighted = bool((w > 0).any())

    def parts(self, states: torch.Tensor, actions: torch.Tensor):
        """(analytic change [N, 3], residual mean [N, 3], var [N, 3], var_epistemic [N, 3]),
        box frame, float32, before the residual's weight."""
        with torch.no_grad():
            a = self.analytic.fast_delta(actions.float())
            m, v, e = self.residual.predict_delta(states, actions)
            add = self._added_variance(states, actions)
            if add is not None:
                v = v + add.t()
            cv = self.coverage_variance(states)
            if cv is not None:
                e = e + cv
            return a, m, v, e

    @property
    def config(self):
        """The residual's config (box size, network); the analytic one is ``analytic.config``."""
        return self.residual.config

    @property
    def calibration(self):
        return self.residual.calibration

    def set_calibration(self, var_scale) -> None:
        """Scale the residual ensemble's variances (the model's whole uncertainty)."""
        self.residual.set_calibration(check_var_scale(var_scale))
        self._refresh_place()

    # ------------------------------------------------------------------ prediction
    def predict_delta(self, states: torch.Tensor, actions: torch.Tensor):
        """Box-frame (mean [N, 3], var [N, 3], var_epistemic [N, 3]) float32: the analytic
        change plus the weighted residual mean; the residual's variances."""
        a, m, v, e = self.parts(states, actions)
        return a + self.residual_weight * m, v, e

    def predict_mean_uncertainty(self, states: torch.Tensor, actions: torch.Tensor):
        """MPPI's lean path: (next state [N, 3] world, sigma-hat [N] m), the E-MDN's own lean
        path plus one table look-up of the analytic change (push_models.quasistatic)."""
        r = self.residual
        with torch.no_grad():
            st, ac = r._input(states), r._input(actions)
            m, var, _ = r._combine_t(st, ac)                                # [3, N]
            add = self._added_variance(st, ac)
            if add is not None:
                var = var + add
            mean = self.analytic.fast_delta(ac).t()
            if self._weighted:
                mean = torch.addcmul(mean, self._weight_col, m)
            unc = torch.mm(r._unc_weights, var).sqrt_().view(-1)
            return _world_mean_t(st, mean)[0], unc

    def predict(self, states: torch.Tensor, actions: torch.Tensor) -> Prediction:
        """Next states and uncertainties (ForwardModel). states, actions [N, 3]."""
        check_predict_rows(states, actions)
        mean, var, epi = self.predict_delta(states, actions)
        st = states.float()
        nxt, wvar = delta_box_to_world(st, mean, var)
        _, wepi = delta_box_to_world(st, mean, epi)
        sig = wvar.clamp_min(0.0).sqrt()
        dt = states.dtype
        return Prediction(nxt.to(dt), sig.to(dt), wepi.clamp_min(0.0).sqrt().to(dt),
                          scalar_uncertainty(sig, self.angle_length_scale).to(dt))

    # ------------------------------------------------------------------ training support
    def feature_jacobian(self, features: torch.Tensor) -> torch.Tensor:
        """d a / d h [n, 3, F] of the analytic change with respect to the network's inputs
        ``h = [x, y, theta, cx, cy, dx, dy, L, yaw terms...]`` (raw units; zero for the state
        and its yaw terms, which the analytic model does not see). The features are read as a
        push on the face their contact point lies on (its tangential position and the
        direction's angle to its normal), so that the Jacobian is defined off the outline too,
        as FGSM steps need."""
        h = torch.as_tensor(features, dtype=torch.float64).detach()
        n = h.shape[0]
        feats = h[:, 3:8].clone().requires_grad_(True)       # the action's; yaw terms: 0
        delta = self.analytic.delta(self._actions_of(feats))
        jac = torch.zeros(n, 3, h.shape[1], dtype=torch.float64)
        for k in range(3):
            g, = torch.autograd.grad(delta[:, k].sum(), feats, retain_graph=k < 2)
            jac[:, k, 3:8] = g
        return jac

    def _actions_of(self, feats: torch.Tensor) -> torch.Tensor:
        """[cx, cy, dx, dy, L] [n, 5] -> actions [n, 3] on the faces the points are nearest,
        differentiably (the face itself is fixed per row)."""
        a, b = (float(v) for v in self.analytic.half_extents)
        p, d, length = feats[:, :2], feats[:, 2:4], feats[:, 4]
        # the face: the side whose line the point is closest to (in units of the half sizes)
        with torch.no_grad():
            u = torch.stack((-p[:, 0] / a, -p[:, 1] / b, p[:, 0] / a, p[:, 1] / b), -1)
            face = u.argmax(-1)
            probe = torch.stack((face.double() + 0.5, torch.zeros_like(length),
                                 torch.ones_like(length)), -1)
            c = push_contact_t(probe, (a, b))
            corner0 = c.point - c.half_length.unsqueeze(-1) * c.tangent
        contact = ((p - corner0) * c.tangent).sum(-1) / (2.0 * c.half_length)
        n = c.normal
        alpha = torch.atan2(n[:, 0] * d[:, 1] - n[:, 1] * d[:, 0],
                            n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1])
        return torch.stack((face.double() + contact.clamp(0.0, 1.0 - 1e-9), alpha, length), -1)

    # ------------------------------------------------------------------ persistence
    def state_for_save(self):
        """(config dict, tensors dict) for push_models.io: both parts' configs, the residual's
        tensors under RESIDUAL."""
        rc, rt = self.residual.state_for_save()
        tensors = {RESIDUAL + k: v for k, v in rt.items()}
        tensors["residual_weight"] = self.residual_weight.clone()
        config = {"analytic": self.analytic.config.to_dict(), "residual": rc}
        if self.place is not None:
            config["place"] = self.place.to_dict()
            tensors[PLACE] = self.place.values.clone()
        if self.coverage is not None:
            config["coverage"] = self.coverage.to_dict()
            tensors[COVERAGE] = self.coverage.known.clone()
        return config, tensors

    @classmethod
    def from_saved(cls, config: dict, tensors: dict) -> "HybridModel":
        analytic = QuasiStaticPushModel(QuasiStaticConfig.from_dict(config["analytic"]))
        residual = EnsembleMDN.from_saved(
            config["residual"], {k[len(RESIDUAL):]: v for k, v in tensors.items()
                                 if k.startswith(RESIDUAL)})
        model = cls(analytic, residual)
        model.set_residual_weight(tensors["residual_weight"])
        if config.get("place") is not None:
            if PLACE not in tensors:
                raise ValueError(f"hybrid model file: a place field is described but its "
                                 f"values ({PLACE!r}) are missing")
            model.set_place_field(PlaceField.from_saved(config["place"], tensors[PLACE]))
        if config.get("coverage") is not None:
            if COVERAGE not in tensors:
                raise ValueError(f"hybrid model file: a data coverage is described but its "
                                 f"grid ({COVERAGE!r}) is missing")
            model.set_coverage(DataCoverage.from_saved(config["coverage"], tensors[COVERAGE]))
        return model

    def describe(self) -> dict:
        d = super().describe()
        d.update(analytic=self.analytic.describe(), residual=self.residual.describe(),
                 residual_weight=[float(v) for v in self.residual_weight],
                 place=None if self.place is None else self.place.describe(),
                 coverage=None if self.coverage is None else self.coverage.describe(),
                 metadata=self.metadata)
        return d
