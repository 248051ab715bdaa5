"""A closed-form push model with a synthetic uncertainty field for planner tests and benches (pure).

It is *not* a physics model (push_models.quasistatic is the analytic pushing model): it is the
simplest forward model with the structure the planner relies on, so that MPPI and the path
optimiser can be tested without a trained network.

Motion (one push, action ``u = [s, alpha, L]`` in the box frame, push_common.geometry)::

    d       = the push direction (box frame, unit);  p = the contact point (box frame)
    xy'     = xy + L * R(theta) d                              (world frame)
    theta'  = wrap(theta + rotation_gain * (p x d) / r)        r = the half diagonal

so the box moves the push's length along its direction and turns with the push's torque about
the centre: a push through the centre (``centre_angle``) translates it; pushing the -x face
above the centre along +x (contact near 0) turns it clockwise, below (near 1) anticlockwise;
a push at a corner along the face's normal turns it by about ``rotation_gain`` times the corner's
lever, and an oblique push by more or less.

Uncertainty (per dimension standard deviation of the next state)::

    s(p)   = base_sigma + sum_b peak_b * exp(-|p - c_b|^2 / (2 w_b^2))       [metres]
    p      = (xy + xy') / 2                 the midpoint of the push's displacement
    sigma  = [s, s, s / angle_length_scale]  (so the angle contributes like a length)

``sigma_epistemic`` is the blob part, the aleatoric part is ``base_sigma``. Evaluating the field at
the midpoint makes the uncertainty depend on both the state and the action, as a learned model's
does, rather than on the start state alone (for which every sample of a push from the same state
would be equally uncertain).

Shapes: N rows, states [N, 3], actions [N, 3] (s, alpha, L).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import torch

from push_models.base import ForwardModel, Prediction, scalar_uncertainty, wrap_angle_t
from push_models.features import push_contact_t


@dataclass(frozen=True)
class UncertaintyBlob:
    """One Gaussian bump of the synthetic uncertainty field.

    Attributes:
        center: (x, y) world frame, metres.
        width: standard deviation w of the bump, metres (> 0).
        peak: added standard deviation at the centre, metres (>= 0).
    """

    center: tuple[float, float]
    width: float
    peak: float

    def __post_init__(self):
        if len(self.center) != 2:
            raise ValueError(f"UncertaintyBlob.center must be (x, y), got {self.center!r}")
        if not self.width > 0.0:
            raise ValueError(f"UncertaintyBlob.width must be > 0 m, got {self.width!r}")
        if not self.peak >= 0.0:
            raise ValueError(f"UncertaintyBlob.peak must be >= 0 m, got {self.peak!r}")


class FieldPushModel(ForwardModel):
    """Deterministic push kinematics plus a synthetic uncertainty field (module docstring).

    Args:
        rotation_gain: turn per unit of normalised torque (p x d) / r, radians (>= 0).
        base_sigma: uncertainty everywhere, metres (>= 0).
        blobs: Gaussian bumps of extra uncertainty.
        box_size: (size_x, size_y) of the box, m.
    """

    model_type = "field"

    def __init__(self, rotation_gain: float = 0.2, base_sigma: float = 0.002,
                 blobs: Sequence[UncertaintyBlob] = (), box_size=(0.16, 0.10)):
        if not rotation_gain >= 0.0:
            raise ValueError(f"rotation_gain must be >= 0 rad, got {rotation_gain!r}")
        if not base_sigma >= 0.0:
            raise ValueError(f"base_sigma must be >= 0 m, got {base_sigma!r}")
        if len(box_size) < 2 or not (box_size[0] > 0 and box_size[1] > 0):
            raise ValueError(f"box_size must be (size_x, size_y) > 0 m, got {box_size!r}")
        self.box_size = (float(box_size[0]), float(box_size[1]))
        self.half_extents = (self.box_size[0] / 2.0, self.box_size[1] / 2.0)
        self._inv_r = 1.0 / math.hypot(*self.half_extents)
        self.rotation_gain = float(rotation_gain)
        self.base_sigma = float(base_sigma)
        self.blobs = tuple(blobs)
        for b in self.blobs:
            if not isinstance(b, UncertaintyBlob):
                raise TypeError(f"blobs must be UncertaintyBlob instances, got {type(b).__name__}")
        self._centers = torch.tensor([b.center for b in self.blobs], dtype=torch.float64
                                     ).reshape(-1, 2)
        self._inv2w2 = torch.tensor([1.0 / (2.0 * b.width ** 2) for b in self.blobs],
                                    dtype=torch.float64)
        self._peaks = torch.tensor([b.peak for b in self.blobs], dtype=torch.float64)

    # -- the synthetic field ------------------------------------------------------------------
    def field(self, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Uncertainty field at points ``xy`` [..., 2] -> (total [...], epistemic part [...]), m."""
        if not self.blobs:
            epi = torch.zeros(xy.shape[:-1], dtype=xy.dtype, device=xy.device)
            return epi + self.base_sigma, epi
        c = self._centers.to(xy)
        d2 = ((xy.unsqueeze(-2) - c) ** 2).sum(-1)                       # [..., B]
        epi = (self._peaks.to(xy) * torch.exp(-d2 * self._inv2w2.to(xy))).sum(-1)
        return epi + self.base_sigma, epi

    def field_numpy(self, xy):
        """:meth:`field`'s total for array-likes [..., 2] -> float64 ndarray [...] (metres)."""
        t = torch.as_tensor(xy, dtype=torch.float64)
        return self.field(t)[0].numpy()

    # -- ForwardModel -------------------------------------------------------------------------
    def _motion(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        c = push_contact_t(actions, self.half_extents)
        d, p, length = c.direction, c.point, c.length
        cos, sin = torch.cos(states[:, 2]), torch.sin(states[:, 2])
        dx = length * (cos * d[:, 0] - sin * d[:, 1])
        dy = length * (sin * d[:, 0] + cos * d[:, 1])
        dth = (self.rotation_gain * self._inv_r) * (p[:, 0] * d[:, 1] - p[:, 1] * d[:, 0])
        return torch.stack([states[:, 0] + dx, states[:, 1] + dy,
                            wrap_angle_t(states[:, 2] + dth)], -1)

    def predict_mean_uncertainty(self, states: torch.Tensor, actions: torch.Tensor
                                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """The planner's lean path: (mean [N, 3], scalar uncertainty [N]) in one call."""
        mean = self._motion(states, actions)
        total, _ = self.field(0.5 * (states[:, :2] + mean[:, :2]))
        # scalar_uncertainty of [s, s, s / L] is s * sqrt(3).
        return mean, total * math.sqrt(3.0)

    def predict(self, states: torch.Tensor, actions: torch.Tensor) -> Prediction:
        """See :meth:`ForwardModel.predict`; [N, 3] tensors in, Prediction of tensors out."""
        if states.ndim != 2 or states.shape[-1] != 3 or actions.shape != states.shape:
            raise ValueError(f"states and actions must both be [N, 3], got {tuple(states.shape)} "
                             f"and {tuple(actions.shape)}")
        mean = self._motion(states, actions)
        total, epi = self.field(0.5 * (states[:, :2] + mean[:, :2]))
        scale = mean.new_tensor([1.0, 1.0, 1.0 / self.angle_length_scale])
        sigma = total.unsqueeze(-1) * scale
        sigma_epi = epi.unsqueeze(-1) * scale
        return Prediction(mean=mean, sigma=sigma, sigma_epistemic=sigma_epi,
                          uncertainty=scalar_uncertainty(sigma, self.angle_length_scale))

    def describe(self) -> dict:
        d = super().describe()
        d.update(box_size=list(self.box_size), rotation_gain=self.rotation_gain,
                 base_sigma=self.base_sigma,
                 blobs=[{"center": list(b.center), "width": b.width, "peak": b.peak}
                        for b in self.blobs])
        return d
