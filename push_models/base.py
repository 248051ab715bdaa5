"""The one forward-model interface that the planner, the model server and the tools use (pure).

Legend for shapes (STYLE 6): N rows, M ensemble members, K mixture components, nx = 3 state
``[x, y, theta]`` (world frame, m, m, rad), nu = 3 action ``[direction_x, direction_y, contact]``
(box frame, see push_sim.geometry).

Scalar uncertainty (the sigma-hat of the paper's cost, defined once here and in
msg_docs/PredictPush.md)::

    uncertainty = sqrt(sigma_x^2 + sigma_y^2 + (angle_length_scale * sigma_theta)^2)   [metres]

that is, the square root of the trace of the predictive covariance of the next state, with the
angle turned into a length by ``angle_length_scale`` (metres per radian, default 0.1 m/rad, about
half a box diagonal: a rotation of 1 rad moves the box corners about that far).
"""
from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

DEFAULT_ANGLE_LENGTH_SCALE = 0.1  # m / rad


@dataclass
class Prediction:
    """A batch of predictions; every field is a tensor (or an ndarray from ``predict_numpy``).

    Attributes:
        mean: [N, 3] predicted next state (world frame), theta wrapped to (-pi, pi].
        sigma: [N, 3] total predictive standard deviation of the next state (m, m, rad).
        sigma_epistemic: [N, 3] the part of sigma due to lack of data;
            sigma^2 = sigma_epistemic^2 + sigma_aleatoric^2.
        uncertainty: [N] scalar sigma-hat (metres, see module docstring).
    """

    mean: Any
    sigma: Any
    sigma_epistemic: Any
    uncertainty: Any


def scalar_uncertainty(sigma: torch.Tensor, angle_length_scale: float = DEFAULT_ANGLE_LENGTH_SCALE
                       ) -> torch.Tensor:
    """[..., 3] standard deviations -> [...] scalar uncertainty in metres (module docstring)."""
    scale = sigma.new_tensor([1.0, 1.0, angle_length_scale])
    return torch.sqrt(((sigma * scale) ** 2).sum(-1))


def wrap_angle_t(theta: torch.Tensor) -> torch.Tensor:
    """Wrap a tensor of angles to (-pi, pi]."""
    wrapped = torch.remainder(theta + torch.pi, 2.0 * torch.pi) - torch.pi
    return torch.where(wrapped == -torch.pi, torch.full_like(wrapped, torch.pi), wrapped)


def delta_box_to_world(states: torch.Tensor, delta_mean: torch.Tensor, delta_var: torch.Tensor):
    """Turn box-frame deltas into world-frame next states.

    Args:
        states: [..., 3] current states (world).
        delta_mean: [..., 3] predicted change (dx, dy in the box frame of ``states``, dtheta).
        delta_var: [..., 3] per-dimension variances of that change (box frame).
    Returns:
        next_state [..., 3] (world, theta wrapped) and its per-dimension variance [..., 3] in the
        world frame (the diagonal of R diag(var_xy) R^T; theta's variance is unchanged).
    """
    c, s = torch.cos(states[..., 2]), torch.sin(states[..., 2])
    dx, dy = delta_mean[..., 0], delta_mean[..., 1]
    nx = states[..., 0] + c * dx - s * dy
    ny = states[..., 1] + s * dx + c * dy
    nth = wrap_angle_t(states[..., 2] + delta_mean[..., 2])
    vx, vy = delta_var[..., 0], delta_var[..., 1]
    wvx = c * c * vx + s * s * vy
    wvy = s * s * vx + c * c * vy
    return (torch.stack([nx, ny, nth], -1), torch.stack([wvx, wvy, delta_var[..., 2]], -1))


class ForwardModel(abc.ABC):
    """A forward model of pushing: where does action u send the box from state x, how sure is it.

    Subclasses implement :meth:`predict` on torch tensors, vectorised over N with no Python loop
    over rows or ensemble members.
    """

    #: Short type name stored in model files ("emdn", "gp", "physics").
    model_type: str = "abstract"
    angle_length_scale: float = DEFAULT_ANGLE_LENGTH_SCALE

    @abc.abstractmethod
    def predict(self, states: torch.Tensor, actions: torch.Tensor) -> Prediction:
        """Predict the next state.

        Args:
            states: [N, 3] float tensor, world frame.
            actions: [N, 3] float tensor, box frame (direction need not be unit; it is used as given
                by learned models and normalised by the physics model).
        Returns:
            :class:`Prediction` of tensors with the dtype of ``states``.
        """

    def predict_numpy(self, states, actions) -> Prediction:
        """:meth:`predict` for array-likes [N, 3]; returns float64 ndarrays."""
        s = torch.as_tensor(np.asarray(states, dtype=np.float32).reshape(-1, 3))
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32).reshape(-1, 3))
        with torch.no_grad():
            p = self.predict(s, a)
        return Prediction(*(t.detach().cpu().numpy().astype(np.float64)
                            for t in (p.mean, p.sigma, p.sigma_epistemic, p.uncertainty)))

    def describe(self) -> dict:
        """JSON-serialisable description (type, config, training metadata)."""
        return {"type": self.model_type, "angle_length_scale": self.angle_length_scale}
