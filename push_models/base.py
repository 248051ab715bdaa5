"""The one forward-model interface that the planner, the model server and the tools use (pure).

Legend for shapes: N rows, M ensemble members, K mixture components, nx = 3 state
``[x, y, theta]`` (world frame, m, m, rad), nu = 3 action ``[direction_x, direction_y, contact]``
(box frame, see push_common.geometry).

Scalar uncertainty (the sigma-hat of the paper's cost, defined once here and in
msg_docs/PredictPush.md)::

    uncertainty = sqrt(sigma_x^2 + sigma_y^2 + (angle_length_scale * sigma_theta)^2)   [metres]

that is, the square root of the trace of the predictive covariance of the next state, with the
angle turned into a length by ``angle_length_scale`` (metres per radian, default 0.1 m/rad, about
half a box diagonal: a rotation of 1 rad moves the box corners about that far).

Calibration (push_models.calibration): a learned model may carry ``calibration``, a variance
scale [3] per dimension of the box-frame change (dx, dy, dtheta) fitted on held-out transitions.
Its predictions then multiply both parts of the box-frame variance, aleatoric and epistemic, by
that scale (the mean is unchanged), so sigma, sigma_epistemic and the scalar uncertainty are
all calibrated and ``sigma^2 = sigma_epistemic^2 + sigma_aleatoric^2`` still holds.

Devices: a model runs where :attr:`ForwardModel.device` says. The E-MDN can be moved to a GPU
(``supports_device``, :meth:`ForwardModel.to`); the GP, the Box2D and the pybullet models run on
the CPU only. :func:`resolve_device` turns a requested ``"cpu"``, ``"cuda"`` or ``"cuda:N"`` into
the device that is there (a CUDA request without a GPU falls back to the CPU, with the reason),
and :func:`place_model` puts a model on it where the model can go.
"""
from __future__ import annotations

import abc
import dataclasses
import math
import re
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

from push_common.geometry import apply_delta_box, rotation

DEFAULT_ANGLE_LENGTH_SCALE = 0.1  # m / rad
#: What a device request may say (a ROS parameter's string).
DEVICE_PATTERN = re.compile(r"cpu|cuda(:[0-9]+)?")
CPU = torch.device("cpu")


def check_device_name(requested: str) -> str:
    """``requested`` if it is 'cpu', 'cuda' or 'cuda:N'; ValueError otherwise."""
    if not isinstance(requested, str) or not DEVICE_PATTERN.fullmatch(requested):
        raise ValueError(f"device must be 'cpu', 'cuda' or 'cuda:N', got {requested!r}")
    return requested


def resolve_device(requested) -> tuple[torch.device, str]:
    """The device to run on for ``requested`` ('cpu', 'cuda', 'cuda:N' or a torch.device), and
    why it is not the one requested ('' when it is). A CUDA request on a machine without a
    usable GPU (or without that GPU) falls back to the CPU."""
    if isinstance(requested, torch.device):
        requested = str(requested)
    check_device_name(requested)
    device = torch.device(requested)
    if device.type == "cpu":
        return CPU, ""
    if not torch.cuda.is_available():
        return CPU, (f"device '{requested}' requested but no GPU is usable here "
                     "(torch.cuda.is_available() is False): running on the CPU")
    index = 0 if device.index is None else device.index
    count = torch.cuda.device_count()
    if index >= count:
        return CPU, (f"device '{requested}' requested but this machine has {count} GPU(s): "
                     "running on the CPU")
    return torch.device("cuda", index), ""


def place_model(model, requested) -> tuple[torch.device, str]:
    """Put ``model`` on the device ``requested`` where it can go (:func:`resolve_device`):
    (the device it now runs on, a warning or ''). A model that runs on the CPU only stays
    there and says so."""
    device, note = resolve_device(requested)
    if device.type != "cpu" and not getattr(model, "supports_device", False):
        kind = getattr(model, "model_type", type(model).__name__)
        return CPU, f"the {kind} model runs on the CPU only ({device} requested)"
    model.to(device)
    return device, note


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


# Small constant tensors per (dtype, device, value): an op with a Python scalar costs about a
# microsecond more than one with a 0-dim tensor, and these helpers sit on the MPPI hot path.
_CONSTANTS: dict = {}


def _const(key, dtype, device, make):
    k = (key, dtype, device)
    t = _CONSTANTS.get(k)
    if t is None:
        t = _CONSTANTS[k] = torch.as_tensor(make(), dtype=dtype, device=device)
    return t


def scalar_uncertainty(sigma: torch.Tensor, angle_length_scale: float = DEFAULT_ANGLE_LENGTH_SCALE
                       ) -> torch.Tensor:
    """[..., 3] standard deviations -> [...] scalar uncertainty in metres (module docstring)."""
    L = float(angle_length_scale)
    w = _const(("unc", L), sigma.dtype, sigma.device, lambda: [1.0, 1.0, L * L])
    return torch.sqrt(torch.matmul(sigma * sigma, w))


def wrap_angle_t(theta: torch.Tensor) -> torch.Tensor:
    """Wrap a tensor of angles to (-pi, pi]."""
    pi = _const("pi", theta.dtype, theta.device, lambda: math.pi)
    two_pi = _const("2pi", theta.dtype, theta.device, lambda: 2.0 * math.pi)
    wrapped = torch.remainder(theta + pi, two_pi) - pi
    # remainder maps +pi to -pi; the convention keeps +pi.
    return torch.where(wrapped == -pi, pi, wrapped)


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
    x, y, th = states.unbind(-1)
    c, s = torch.cos(th), torch.sin(th)
    dx, dy, dth = delta_mean.unbind(-1)
    nx = torch.addcmul(x, c, dx).addcmul_(s, dy, value=-1.0)
    ny = torch.addcmul(y, s, dx).addcmul_(c, dy)
    nth = wrap_angle_t(th + dth)
    vx, vy, vth = delta_var.unbind(-1)
    c2, s2 = c * c, s * s
    wvx = torch.addcmul(c2 * vx, s2, vy)
    wvy = torch.addcmul(s2 * vx, c2, vy)
    return torch.stack((nx, ny, nth), -1), torch.stack((wvx, wvy, vth.expand_as(wvx)), -1)


def training_tensors(inputs, targets, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """Check and convert a model's training arrays: inputs [n, 6] h = [x_t, u_t], targets [n, 3]
    box-frame deltas, n >= 2, all finite. Raises ValueError naming the shapes given."""
    X = torch.as_tensor(np.asarray(inputs, dtype=dtype))
    Y = torch.as_tensor(np.asarray(targets, dtype=dtype))
    if X.dim() != 2 or X.shape[1] != 6 or Y.dim() != 2 or Y.shape[1] != 3 \
            or X.shape[0] != Y.shape[0] or X.shape[0] < 2:
        raise ValueError(f"fit expects inputs [n, 6] and targets [n, 3] with n >= 2, got "
                         f"{tuple(X.shape)} and {tuple(Y.shape)}")
    if not (torch.isfinite(X).all() and torch.isfinite(Y).all()):
        raise ValueError("fit: inputs/targets contain NaN or inf")
    return X, Y


def set_torch_threads() -> int:
    """Set torch's intra-op threads from ``PUSH_TORCH_THREADS`` (default 1) and return it.

    The nodes' batches are small (MPPI: 150 rows per call) and share the machine with the
    simulation: one thread is fastest there, and a second one mostly waits for the other core.
    """
    import os
    n = max(1, int(os.environ.get("PUSH_TORCH_THREADS", "1")))
    torch.set_num_threads(n)
    return n


class ForwardModel(abc.ABC):
    """A forward model of pushing: where does action u send the box from state x, how sure is it.

    Subclasses implement :meth:`predict` on torch tensors, vectorised over N with no Python loop
    over rows or ensemble members.
    """

    #: Short type name stored in model files ("emdn", "gp", "physics").
    model_type: str = "abstract"
    angle_length_scale: float = DEFAULT_ANGLE_LENGTH_SCALE
    #: The config dataclass of the model (a ``validate()`` method, an ``angle_length_scale``).
    config_class: type = object

    def _take_config(self, config, default=None) -> None:
        """Adopt ``config`` (None: ``default`` or ``config_class()``) after checking its type and
        values; sets ``config``, ``angle_length_scale`` and an empty ``metadata``."""
        if config is None:
            config = default if default is not None else self.config_class()
        if not isinstance(config, self.config_class):
            raise TypeError(f"config must be a {self.config_class.__name__}, "
                            f"got {type(config).__name__}")
        config.validate()
        self.config = config
        self.angle_length_scale = float(config.angle_length_scale)
        self.metadata: dict = {}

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

    #: Whether :meth:`to` can move the model off the CPU (the E-MDN).
    supports_device: bool = False

    @property
    def device(self) -> torch.device:
        """Where the model computes; :meth:`predict` takes and returns tensors there."""
        return CPU

    def to(self, device) -> "ForwardModel":
        """Move the model to ``device`` in place (as torch.nn.Module.to) and return it. Models
        without ``supports_device`` run on the CPU only: any other device is a ValueError."""
        if torch.device(device).type != "cpu":
            raise ValueError(f"the {self.model_type} model runs on the CPU only, "
                             f"not on {device}")
        return self

    def predict_numpy(self, states, actions) -> Prediction:
        """:meth:`predict` for array-likes [N, 3]; returns float64 ndarrays."""
        s = torch.as_tensor(np.asarray(states, dtype=np.float32).reshape(-1, 3),
                            device=self.device)
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32).reshape(-1, 3),
                            device=self.device)
        with torch.no_grad():
            p = self.predict(s, a)
        return Prediction(*(t.detach().cpu().numpy().astype(np.float64)
                            for t in (p.mean, p.sigma, p.sigma_epistemic, p.uncertainty)))

    #: Variance scale [3] (float64 tensor) of the box-frame change applied by the predictions,
    #: or None: uncalibrated (module docstring). Set it through :meth:`set_calibration`.
    calibration: Optional[torch.Tensor] = None
    #: Whether :meth:`set_calibration` is implemented (the learned models).
    supports_calibration: bool = False

    def set_calibration(self, var_scale) -> None:
        """Scale the predictive variance per box-frame dimension by ``var_scale`` [3] (> 0),
        or remove the calibration with None. Learned models implement it."""
        raise TypeError(f"{type(self).__name__} ({self.model_type}) takes no calibration")

    def describe(self) -> dict:
        """JSON-serialisable description (type, config, training metadata, calibration)."""
        d = {"type": self.model_type, "angle_length_scale": self.angle_length_scale}
        if self.calibration is not None:
            d["calibration"] = {"var_scale": [float(v) for v in self.calibration]}
        return d


def box_half_extents(model, default=(0.08, 0.05)) -> tuple[float, float]:
    """(a, b) of the box a model was built for (its config's ``box_size``, or its own
    ``box_size``), else ``default`` (the simulated worlds' box)."""
    size = getattr(getattr(model, "config", None), "box_size", None)
    if size is None:
        size = getattr(model, "box_size", None)
    if size is None:
        return tuple(default)
    return (float(size[0]) / 2.0, float(size[1]) / 2.0)


def check_config(config, checks) -> None:
    """Raise ValueError for the first failed ``(field, ok, expected)`` check of a config
    dataclass, naming the class, the field, its value and what was expected."""
    for name, ok, expected in checks:
        if not ok:
            raise ValueError(f"{type(config).__name__}.{name}={getattr(config, name)!r}: "
                             f"expected {expected}")


def config_from_dict(cls, d: dict):
    """``cls(**d)`` for a config dataclass, refusing unknown keys with the known ones listed."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown fields {sorted(unknown)}; known {sorted(names)}")
    return cls(**d)


def check_var_scale(var_scale) -> Optional[torch.Tensor]:
    """None, or ``var_scale`` as a float64 tensor [3] of finite numbers > 0 (ValueError naming
    what was given otherwise)."""
    if var_scale is None:
        return None
    v = torch.as_tensor(np.asarray(var_scale, dtype=np.float64)).reshape(-1).clone()
    if v.numel() != 3 or not bool(torch.isfinite(v).all()) or bool((v <= 0).any()):
        raise ValueError(f"calibration var_scale must be 3 finite numbers > 0 (dx, dy, dtheta), "
                         f"got {v.tolist()}")
    return v


def check_predict_rows(states, actions) -> None:
    """What every ForwardModel.predict takes: torch tensors states [N, 3] and actions [N, 3]."""
    if not (isinstance(states, torch.Tensor) and isinstance(actions, torch.Tensor)):
        raise TypeError(f"predict expects torch tensors, got {type(states).__name__} and "
                        f"{type(actions).__name__} (use predict_numpy for arrays)")
    if states.dim() != 2 or states.shape[1] != 3 or actions.shape != states.shape:
        raise ValueError(f"predict expects states [N, 3] and actions [N, 3], got "
                         f"{tuple(states.shape)} and {tuple(actions.shape)}")


@dataclasses.dataclass
class EngineConfig:
    """What the physics-engine models (push_models.box2d_model, push_models.physics) share: the
    nominal box, friction numbers, pusher and stroke, and the engine's stepping. Each row's push
    length is its action's L (at most ``max_push_length``, which bounds how far a simulated box
    can travel).

    Lengths in metres, masses kg, times s, friction coefficients dimensionless. Subclasses add
    their engine's own fields and checks (:meth:`checks`) and may change the defaults.
    """

    box_size: tuple = (0.16, 0.10, 0.08)
    box_mass: float = 0.4
    box_friction: float = 0.4
    pusher_friction: float = 0.3
    pusher_radius: float = 0.01
    max_push_length: float = 0.08
    standoff: float = 0.02
    pusher_speed: float = 0.05
    time_step: float = 1.0 / 240.0
    settle_time: float = 0.3
    angle_length_scale: float = DEFAULT_ANGLE_LENGTH_SCALE

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if isinstance(getattr(self, f.name), (list, tuple)):
                setattr(self, f.name, tuple(float(v) for v in getattr(self, f.name)))
        self.validate()

    def checks(self) -> list:
        """``(field, ok, expected)`` of the shared fields; subclasses extend the list."""
        return [
            ("box_size", len(self.box_size) == 3 and all(v > 0 for v in self.box_size),
             "three sizes > 0"),
            ("box_mass", self.box_mass > 0, "> 0"),
            ("box_friction", self.box_friction > 0, "> 0"),
            ("pusher_friction", self.pusher_friction >= 0, ">= 0"),
            ("pusher_radius", 0 < self.pusher_radius < min(self.box_size[:2]) / 2,
             "> 0 and below half the smaller box side"),
            ("max_push_length", self.max_push_length > 0, "> 0 (the longest push asked of it)"),
            ("standoff", self.standoff >= 0, ">= 0"),
            ("pusher_speed", self.pusher_speed > 0, "> 0"),
            ("time_step", 0 < self.time_step <= 0.05, "in (0, 0.05]"),
            ("settle_time", self.settle_time >= 0, ">= 0"),
            ("angle_length_scale", self.angle_length_scale > 0, "> 0"),
        ]

    def validate(self) -> None:
        """Raise ValueError naming the class, the bad field, its value and what was expected."""
        check_config(self, self.checks())

    def to_dict(self) -> dict:
        """The fields as JSON values (tuples as lists), as model files store them."""
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict):
        return config_from_dict(cls, d)


class EngineModel(ForwardModel):
    """A forward model that runs a physics engine with an :class:`EngineConfig` (Box2D,
    pybullet): its model file holds the config and no tensors.

    Subclasses implement ``predict_delta_numpy(states [N, 3], actions [N, 3]) -> (mean, var)``,
    the box-frame change and its variance (float64 arrays); :meth:`predict` turns them into
    world-frame next states and sigmas.
    """

    config_class = EngineConfig
    #: Whether the variance is the spread of sampled engine parameters (epistemic), or noise
    #: the engine cannot tell apart (aleatoric; epistemic sigma 0).
    epistemic_variance: bool = False

    def predict(self, states: torch.Tensor, actions: torch.Tensor) -> Prediction:
        """Next states (ForwardModel). states, actions [N, 3] tensors; runs on the CPU."""
        check_predict_rows(states, actions)
        s = states.detach().cpu().double().numpy()
        bad = ~np.all(np.isfinite(s), axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"states must be finite: row {i} is {s[i].tolist()} "
                             f"({int(bad.sum())} such rows)")
        mean, var = self.predict_delta_numpy(s, actions.detach().cpu().double().numpy())
        nxt = apply_delta_box(s, mean)
        R = rotation(s[:, 2])
        wvar = np.column_stack([R[:, 0, 0] ** 2 * var[:, 0] + R[:, 0, 1] ** 2 * var[:, 1],
                                R[:, 1, 0] ** 2 * var[:, 0] + R[:, 1, 1] ** 2 * var[:, 1],
                                var[:, 2]])
        sigma = torch.as_tensor(np.sqrt(wvar), dtype=states.dtype, device=states.device)
        epistemic = sigma.clone() if self.epistemic_variance else torch.zeros_like(sigma)
        return Prediction(torch.as_tensor(nxt, dtype=states.dtype, device=states.device), sigma,
                          epistemic, scalar_uncertainty(sigma, self.angle_length_scale))

    def state_for_save(self):
        return self.config.to_dict(), {}

    @classmethod
    def from_saved(cls, config: dict, tensors: dict):
        return cls(cls.config_class.from_dict(config))

    def describe(self) -> dict:
        d = super().describe()
        d.update(config=self.config.to_dict(), metadata=self.metadata)
        return d
