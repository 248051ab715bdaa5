"""Quasi-static point pushing with an ellipsoidal limit surface: the classic analytic push model,
vectorised in torch over N rows, differentiable, with its two parameters fitted from data (pure).

Sources: Goyal, Ruina & Papadopoulos, "Planar sliding with dry friction" (Wear, 1991: the limit
surface); Lynch, Maekawa & Tanie, "Manipulation and active sensing by pushing using tactile
feedback" (IROS 1992: the ellipsoidal approximation, the motion cone and the sticking closed
form below); it is the "analytical model" that Bauza & Rodriguez (2017) and Kloss et al. (2020)
compare learned models against on the MIT Push dataset.

Conventions (push_common.geometry): an action is ``u = [s, alpha, L]``, the box frame has its
origin at the box centre (the centre of mass and of the uniform support pressure), half extents
(a, b). The round pusher (radius r) touches a flat face at the projection of its centre, so it
is modelled as a point moving along the contact point's path: it starts at the contact point of
push_models.features.push_contact_t and travels L along the push direction, in a straight line
in the world (the start box frame). The model's output is the change of the box's pose over the
push, in the start box frame: ``(dx, dy, dtheta)`` (m, m, rad; dtheta is not wrapped).

**Limit surface** (object frame at the centre). The set of friction wrenches ``(fx, fy, m)``
the table can resist is approximated by the ellipsoid ``(fx^2 + fy^2) / f_max^2 + m^2 / m_max^2
= 1``; the twist ``V = [vx, vy, omega]`` of a sliding object is normal to it::

    V  ||  [fx, fy, m / c^2],        c = m_max / f_max      (a length, "limit_surface")

For uniform pressure p = 1 / area over the rectangle and unit friction, ``f_max = 1`` and
``m_max`` is the mean distance of the area from the centre::

    c_uniform = 1 / (4ab) * integral_{-a..a} integral_{-b..b} sqrt(x^2 + y^2) dy dx

computed by the midpoint rule on an n x n grid (:func:`uniform_limit_surface`, n = 400,
relative error below 1e-5; the closed form for comparison is
``(2abd + a^3 ln((b + d) / a) + b^3 ln((a + d) / b)) / (6ab)``, d = sqrt(a^2 + b^2);
a square of side w gives 0.3826 w).

**One contact** at p (box frame) with the pusher moving at v_p (per unit of pusher travel, in
the object frame), Coulomb friction mu_p at the contact, inward normal n and tangent t.
A force f at p gives ``V_f = [f, (p x f) / c^2]`` and the contact point of the object moves at
``vc_f = V_f,xy + omega_f * (-py, px) = A f`` with ``A = I + q q^T / c^2``, q = (-py, px)
(symmetric positive definite). The friction cone (edges ``f_(+-) = n +- mu_p t``) maps to the
"motion cone" (edges ``A f_(+-)``).

* Sticking, v_p inside the motion cone: the contact point moves with the pusher, vc = v_p, so
  ``f = A^-1 v_p`` (Sherman-Morrison) and (Lynch 1992)::

      vx    = ((c^2 + px^2) vpx + px py vpy) / (c^2 + px^2 + py^2)
      vy    = (px py vpx + (c^2 + py^2) vpy) / (c^2 + px^2 + py^2)
      omega = (px vy - py vx) / c^2

  v_p is inside the motion cone exactly when that force is inside the friction cone:
  ``|f . t| <= mu_p (f . n)``.
* Sliding, otherwise: the force lies on the cone edge on the side of ``f . t`` (the pusher
  slides along that side of the face relative to the object), ``f_b = n + sign(f . t) mu_p t``,
  and ``V = kappa V_(f_b)`` with ``kappa = (v_p . n) / (A f_b . n)``, so that the object's contact
  point keeps the pusher's normal velocity. (Where sliding holds, ``A f_b . n > 0``.)
* No force when ``v_p . n <= 0`` (the pusher does not push into the face): no motion.

The code works in the face frame (t, n), right-handed for every face, where the contact point is
``(tau, -h)``: tau its coordinate along the face from the face's centre (m), h the distance of
the face from the box centre (a or b).

**The stroke** is integrated in ``substeps`` = S equal steps of ds = L / S of pusher travel.
Step k: the pusher point is at ``P_k = p_0 + k ds d`` (start frame); the contact point is its
projection on the face line in the current object frame (the model keeps the contact, it does
not track a gap); the pusher's velocity in the object frame is the fixed world direction
rotated by -theta. If the contact's |tau| exceeds the face's half length (by more than a
relative 1e-6), the pusher has slipped off the corner and the box does not move for the rest of
the stroke. The twist of the step start is applied over the step with the rotation at the step's
middle: ``theta += omega ds``, ``xy += R(theta + omega ds / 2) V_xy ds``. Modes are chosen with
``torch.where`` (no Python loop over rows), every denominator on a branch not taken is replaced
by 1 and no square root is taken, so the result is differentiable (autograd) in the action and
in (mu_p, c) wherever no mode switches, without NaN gradients anywhere.
The scheme is first order in 1 / S. Measured (0.09 m square box, mu_p = 0.3, c uniform, 2000
random pushes, s in [0, 4), |alpha| <= 1.2, L in [0.01, 0.06], against S = 1000): S = 20
differs by 0.21 mm / 0.18 deg on average (95th percentile 0.58 mm / 0.59 deg), S = 50 by
0.08 mm / 0.07 deg, S = 100 by 0.04 mm / 0.03 deg; the largest differences (5 mm / 11 deg at
S = 20) are pushes that slip off a corner at another step. While a contact sticks, the pusher's
point on the object drifts by O(L ds omega) (0.2 um for a 2 mm push at S = 100).

Cost: about 35 small torch ops per substep on [N] tensors, so per-op overhead dominates below a
few thousand rows: ``delta`` with S = 20 on one thread takes about 3 ms for N = 150 and
3.5 ms for N = 1000 (float32, this development machine; ``predict`` and
``predict_mean_uncertainty`` add under 0.2 ms).

**Fitting** (:meth:`QuasiStaticPushModel.fit`): (mu_p, c) minimise the mean squared error of
``(dx, dy, angle_length_scale * dtheta)`` (m^2) on training pushes: a geometric grid over
mu_p in [0.02, 1.5] and c in [0.2, 1.2] x c_uniform (16 x 16, all rows x grid points in a few
vectorised calls; the model's current values are one more candidate), then Adam on
``mu_p = softplus(r_mu)``, ``c = c_uniform exp(r_c)`` from the best grid point with a cosine
learning-rate decay, keeping the best iterate. The constant box-frame sigma is then the RMS
residual per dimension (at least 1e-4 m, 1e-4 m, 1e-3 rad). For 300 pushes the grid takes
about 1.2 s and an Adam step 10 ms (one thread); on pushes generated by the model itself with a
little noise it recovers mu_p to 0.001 and c to 0.1 % (test/unit/test_models_quasistatic.py).

**The planner's path: a table** (:class:`DeltaTable`). MPPI calls a model T (L + 1) = 42
times per control step at the paper's setting; at 3 ms a call the integration alone would cost
over 100 ms a step. The change of pose depends only on the push (face, contact, alpha, L) for a
fitted model, so :meth:`QuasiStaticPushModel.predict`, ``predict_delta`` and
``predict_mean_uncertainty`` read it from a table built once per parameter set: the strokes of
every (face, contact, angle) of a grid of 4 x ``TABLE_CONTACTS`` x ``TABLE_ANGLES``, each
integrated over ``max_length`` with the pose recorded at every step (the pose after k steps of
a long stroke is the outcome of the push of length k ds: the quasi-static motion depends only
on the path so far), and interpolated trilinearly in (contact, alpha, L). :meth:`delta` stays
the exact, differentiable integration (fitting, gradients). The table's error against
:meth:`delta` and its cost are measured in test/unit/test_models_quasistatic.py and
bench/bench_mppi.py. Its size (4 x 33 contacts x 65 angles x 21 lengths, 2.2 MB) is where the
error, 0.4 mm and 0.3 deg on average over random pushes (a tenth of the model's own error on
real pushes), meets the cost: a table of 4 x 65 x 129 x 41 (16.5 MB) halves the error but, read
at random places by N = 1000 rows, misses the cache and makes MPPI's step 1.4x the E-MDN's
instead of 1.2x.

**Uncertainty**: deterministic. sigma = ``config.sigma`` (box frame, constant; rotated to the
world as in base.delta_box_to_world), reported as aleatoric: sigma_epistemic = 0 (the model has
no notion of missing data).

Shapes: N rows, S substeps; actions [N, 3], states [N, 3].
"""
from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional

import numpy as np
import torch

from push_models.base import (
    DEFAULT_ANGLE_LENGTH_SCALE,
    ForwardModel,
    Prediction,
    check_config,
    check_predict_rows,
    config_from_dict,
    delta_box_to_world,
    scalar_uncertainty,
    training_tensors,
    wrap_angle_t,
)
from push_models.features import push_contact_t

_LOG = logging.getLogger(__name__)

#: Per-step modes of :class:`Rollout`: no push (the pusher does not move into the face), the
#: contact sticks, the pusher slides toward the face's corner 1 (+tangent) or corner 0, or it
#: has slipped off the face (beyond a corner).
NO_PUSH, STICK, SLIDE_POS, SLIDE_NEG, OFF_FACE = 0, 1, 2, 3, 4
MODE_NAMES = ("no_push", "stick", "slide_pos", "slide_neg", "off_face")
#: Relative slack on the face's half length before the contact counts as off the face.
_OFF_FACE_SLACK = 1e-6
#: The smallest sliding denominator ``A f_b . n`` taken as such (others are on branches not
#: taken and replaced by 1).
_SAFE_DEN = 1e-12
#: Fit defaults: the grid's ranges and size, and the floors of the fitted sigma.
FIT_FRICTION_RANGE = (0.02, 1.5)
FIT_LIMIT_SURFACE_RANGE = (0.2, 1.2)   # x c_uniform
SIGMA_FLOOR = (1e-4, 1e-4, 1e-3)
_GRID_CHUNK_ROWS = 1 << 16              # rows x grid points per vectorised grid call


@functools.lru_cache(maxsize=64)
def uniform_limit_surface(size_x: float, size_y: float, n: int = 400) -> float:
    """c = m_max / f_max (m) of a size_x x size_y rectangle under uniform pressure: the mean
    distance of its area from its centre, by the midpoint rule on an n x n grid (module
    docstring; relative error below 1e-5 at n = 400)."""
    if not (size_x > 0 and size_y > 0 and n >= 1):
        raise ValueError(f"uniform_limit_surface needs sizes > 0 and n >= 1, got "
                         f"{size_x!r}, {size_y!r}, n={n!r}")
    u = (np.arange(n) + 0.5) / n - 0.5
    x, y = np.meshgrid(u * float(size_x), u * float(size_y), indexing="ij")
    return float(np.mean(np.hypot(x, y)))


class Twist(NamedTuple):
    """The object's twist per unit of pusher travel in the face frame (t, n): ``wt`` [N],
    ``wn`` [N] (linear, m/m), ``omega`` [N] (rad/m), and ``stick`` [N] bool, ``side`` [N]
    (+1 / -1: the sign of the sticking force along t, the side of the friction force where
    not sticking)."""

    wt: torch.Tensor
    wn: torch.Tensor
    omega: torch.Tensor
    stick: torch.Tensor
    side: torch.Tensor


def contact_twist(tau, h, vt, vn, pusher_friction, limit_surface) -> Twist:
    """The quasi-static twist of one point contact (module docstring), in the face frame.

    Args:
        tau: [N] contact coordinate along the face tangent from the face's centre (m).
        h: [N] distance of the face from the box centre (m); the contact is (tau, -h).
        vt, vn: [N] pusher velocity along the tangent and the inward normal (object frame).
        pusher_friction: mu_p, float or tensor broadcastable to [N] (>= 0).
        limit_surface: c (m), float or tensor broadcastable to [N] (> 0).
    Returns:
        :class:`Twist` of [N] tensors (whether ``vn > 0`` is the caller's test: the twist
        here is the pusher's as if it pushed).
    """
    mu, c2 = pusher_friction, limit_surface * limit_surface
    tau2, h2 = tau * tau, h * h
    den = c2 + tau2 + h2
    # Lynch's sticking twist, p = (tau, -h): f = A^-1 v
    ft = ((c2 + tau2) * vt - tau * h * vn) / den
    fn = ((c2 + h2) * vn - tau * h * vt) / den
    om_stick = (tau * fn + h * ft) / c2
    stick = ft.abs() <= mu * fn
    # sliding: f_b = (side mu, 1), V = kappa [f_b, (p x f_b) / c^2]; side = sign(f . t) (0 only
    # where f . t = 0, which sticks)
    side = torch.sign(ft)
    k = side * mu
    om_b = (tau + h * k) / c2
    vcn = 1.0 + tau * om_b                               # A f_b . n
    kappa = vn / torch.where(vcn > _SAFE_DEN, vcn, torch.ones_like(vcn))
    return Twist(torch.where(stick, ft, kappa * k), torch.where(stick, fn, kappa),
                 torch.where(stick, om_stick, kappa * om_b), stick, side)


class Rollout(NamedTuple):
    """One integrated stroke per row (module docstring).

    Attributes:
        delta: [N, 3] box-frame change (dx, dy m along the start box's axes, dtheta rad).
        modes: [S, N] int8 per-step mode (NO_PUSH, STICK, SLIDE_POS, SLIDE_NEG, OFF_FACE);
            None from :func:`quasistatic_delta`'s path.
        contact_start: [N] tau of the contact at the touch (m, along the face's tangent from
            its centre, object frame).
        contact_end: [N] tau of the projection of the pusher's final position on the face
            line, in the final object frame (contact_start while the contact sticks, up to
            the integration's drift).
        slipped_off: [N] bool, the pusher left the face beyond a corner.
        poses: [S + 1, N, 3] box pose after each step in the start box frame (x, y, theta),
            or None unless asked for (``record=True``).
    """

    delta: torch.Tensor
    modes: Optional[torch.Tensor]
    contact_start: torch.Tensor
    contact_end: torch.Tensor
    slipped_off: torch.Tensor
    poses: Optional[torch.Tensor] = None


def _check_actions(actions) -> None:
    if not isinstance(actions, torch.Tensor):
        raise TypeError(f"actions must be a torch tensor [N, 3], got {type(actions).__name__}")
    if actions.dim() != 2 or actions.shape[1] != 3 or not actions.is_floating_point():
        raise ValueError(f"actions must be a floating tensor [N, 3] (s, alpha, L), got shape "
                         f"{tuple(actions.shape)} and dtype {actions.dtype}")


def _param(value, like: torch.Tensor):
    """A float parameter stays a float (cheapest); a tensor goes to ``like``'s dtype/device."""
    if isinstance(value, torch.Tensor):
        return value.to(dtype=like.dtype, device=like.device)
    return float(value)


def rollout(actions: torch.Tensor, half_extents, pusher_friction, limit_surface,
            substeps: int = 20, record: bool = False) -> Rollout:
    """Integrate the quasi-static push of every row (module docstring).

    Args:
        actions: [N, 3] floating tensor (s, alpha, L); L <= 0 moves nothing.
        half_extents: (a, b) of the box (m).
        pusher_friction: mu_p (>= 0): a float, or a tensor broadcastable to [N] (autograd).
        limit_surface: c (m, > 0): a float, or a tensor broadcastable to [N] (autograd).
        substeps: S >= 1 equal steps of pusher travel.
        record: also return the box pose after every step (``Rollout.poses``).
    Returns:
        :class:`Rollout`; tensors of the actions' dtype and device.
    """
    return _integrate(actions, half_extents, pusher_friction, limit_surface, substeps,
                      True, record)


def quasistatic_delta(actions: torch.Tensor, half_extents, pusher_friction, limit_surface,
                      substeps: int = 20) -> torch.Tensor:
    """[N, 3] box-frame change of every push: :func:`rollout`'s ``delta`` (arguments as
    there), without the per-step modes (the hot path)."""
    return _integrate(actions, half_extents, pusher_friction, limit_surface, substeps,
                      False, False).delta


def _integrate(actions, half_extents, pusher_friction, limit_surface, substeps, with_modes,
               record) -> Rollout:
    """:func:`rollout`; ``with_modes`` False leaves ``Rollout.modes`` None."""
    _check_actions(actions)
    S = int(substeps)
    if S < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps!r}")
    mu, c = _param(pusher_friction, actions), _param(limit_surface, actions)
    con = push_contact_t(actions, half_extents)
    t, n = con.tangent, con.normal
    tau0 = (con.point * t).sum(-1)
    h = -(con.point * n).sum(-1)
    dt = (con.direction * t).sum(-1)                    # the push direction in the face frame
    dn = (con.direction * n).sum(-1)
    limit = con.half_length * (1.0 + _OFF_FACE_SLACK)
    ds = con.length.clamp_min(0.0) / S                  # L <= 0: no push
    zero = torch.zeros_like(ds)
    x = y = th = zero                                   # box pose in the start face frame
    on_face = torch.ones_like(tau0, dtype=torch.bool)
    modes, poses = [], []
    if record:
        poses.append(torch.stack((x, y, th), -1))
    for k in range(S + 1):
        travel = ds * k
        rx = tau0 + travel * dt - x                     # pusher point relative to the box
        ry = travel * dn - h - y
        cth, sth = torch.cos(th), torch.sin(th)
        tau = cth * rx + sth * ry                       # its projection on the face line
        if k == S:
            break
        on_face = on_face & (tau.abs() <= limit)
        vt = cth * dt + sth * dn                        # the push direction, object frame
        vn = cth * dn - sth * dt
        tw = contact_twist(tau, h, vt, vn, mu, c)
        pushing = on_face & (vn > 0)
        step = torch.where(pushing, ds, zero)
        dth = tw.omega * step
        mid = th + 0.5 * dth
        cm, sm = torch.cos(mid), torch.sin(mid)
        ut, un = tw.wt * step, tw.wn * step
        x = x + cm * ut - sm * un
        y = y + sm * ut + cm * un
        th = th + dth
        if with_modes:
            mode = torch.where(tw.stick, STICK,
                               torch.where(tw.side > 0, SLIDE_POS, SLIDE_NEG))
            mode = torch.where(pushing, mode, torch.where(on_face, NO_PUSH, OFF_FACE))
            modes.append(mode.to(torch.int8))
        if record:
            poses.append(torch.stack((x, y, th), -1))
    # start face frame -> start box frame: (x, y) are along (t, n)
    delta = torch.stack((x * t[:, 0] + y * n[:, 0], x * t[:, 1] + y * n[:, 1], th), -1)
    record_poses = None
    if record:
        pf = torch.stack(poses)                         # [S + 1, N, 3] in the face frame
        record_poses = torch.stack((pf[..., 0] * t[:, 0] + pf[..., 1] * n[:, 0],
                                    pf[..., 0] * t[:, 1] + pf[..., 1] * n[:, 1],
                                    pf[..., 2]), -1)
    return Rollout(delta, torch.stack(modes) if with_modes else None, tau0, tau, ~on_face,
                   record_poses)


def initial_twist(actions: torch.Tensor, half_extents, pusher_friction, limit_surface
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """The twist at the touch (the first substep's) in the box frame, per unit pusher travel.

    Args: as :func:`rollout`.
    Returns:
        ([N, 3] ``(vx, vy, omega)``: m/m, m/m, rad/m, zero where the pusher does not push into
        the face; [N] int8 mode, STICK, SLIDE_POS, SLIDE_NEG or NO_PUSH).
    """
    _check_actions(actions)
    mu, c = _param(pusher_friction, actions), _param(limit_surface, actions)
    con = push_contact_t(actions, half_extents)
    t, n = con.tangent, con.normal
    tau = (con.point * t).sum(-1)
    h = -(con.point * n).sum(-1)
    vt, vn = (con.direction * t).sum(-1), (con.direction * n).sum(-1)
    tw = contact_twist(tau, h, vt, vn, mu, c)
    pushing = (vn > 0).to(vn.dtype)
    wt, wn = tw.wt * pushing, tw.wn * pushing
    twist = torch.stack((wt * t[:, 0] + wn * n[:, 0], wt * t[:, 1] + wn * n[:, 1],
                         tw.omega * pushing), -1)
    mode = torch.where(tw.stick, STICK, torch.where(tw.side > 0, SLIDE_POS, SLIDE_NEG))
    return twist, torch.where(vn > 0, mode, NO_PUSH).to(torch.int8)


# --------------------------------------------------------------------------------- the config
def _floats(v):
    """A list/tuple/array as a tuple of floats where it converts; anything else unchanged."""
    if isinstance(v, (list, tuple, np.ndarray)):
        try:
            return tuple(float(x) for x in v)
        except (TypeError, ValueError):
            return tuple(v)
    return v


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass
class QuasiStaticConfig:
    """Parameters of a :class:`QuasiStaticPushModel` (module docstring for the model).

    Attributes:
        box_size: (sx, sy) of the box (m; a third value, the height, is accepted and unused).
        pusher_radius: m (>= 0); recorded: a round tip touches a face at its centre's
            projection, so the point-contact model does not depend on it.
        pusher_friction: mu_p, the pusher-box Coulomb friction (>= 0).
        limit_surface: c = m_max / f_max (m, > 0); None: the uniform-pressure value of the box
            (:func:`uniform_limit_surface`).
        substeps: S, integration steps per stroke (an integer in [1, 1000]).
        sigma: constant box-frame standard deviation (dx m, dy m, dtheta rad) of the model's
            error (each > 0); :meth:`QuasiStaticPushModel.fit` sets it from the residuals.
        angle_length_scale: metres per radian in the scalar uncertainty (> 0).
    """

    box_size: tuple = (0.16, 0.10)
    pusher_radius: float = 0.01
    pusher_friction: float = 0.3
    limit_surface: Optional[float] = None
    substeps: int = 20
    sigma: tuple = (0.003, 0.003, 0.05)
    angle_length_scale: float = DEFAULT_ANGLE_LENGTH_SCALE

    def __post_init__(self):
        self.box_size = _floats(self.box_size)
        self.sigma = _floats(self.sigma)
        self.validate()

    def checks(self) -> list:
        """``(field, ok, expected)`` of every field (push_models.base.check_config)."""
        box, sigma, c = self.box_size, self.sigma, self.limit_surface
        return [
            ("box_size", isinstance(box, tuple) and len(box) in (2, 3)
             and all(_is_number(v) and v > 0 for v in box),
             "(sx, sy) in metres, finite and > 0 (a third value, the height, is unused)"),
            ("pusher_radius", _is_number(self.pusher_radius) and self.pusher_radius >= 0,
             "a finite number >= 0 (m)"),
            ("pusher_friction", _is_number(self.pusher_friction) and self.pusher_friction >= 0,
             "a finite number >= 0"),
            ("limit_surface", c is None or (_is_number(c) and c > 0),
             "None (uniform pressure) or a finite length > 0 (m)"),
            ("substeps", isinstance(self.substeps, int) and not isinstance(self.substeps, bool)
             and 1 <= self.substeps <= 1000, "an integer in [1, 1000]"),
            ("sigma", isinstance(sigma, tuple) and len(sigma) == 3
             and all(_is_number(v) and v > 0 for v in sigma),
             "three finite values > 0 (dx m, dy m, dtheta rad)"),
            ("angle_length_scale", _is_number(self.angle_length_scale)
             and self.angle_length_scale > 0, "a finite number > 0 (m/rad)"),
        ]

    def validate(self) -> None:
        """Raise ValueError naming the class, the bad field, its value and what was expected."""
        check_config(self, self.checks())

    @property
    def half_extents(self) -> tuple[float, float]:
        return 0.5 * self.box_size[0], 0.5 * self.box_size[1]

    def to_dict(self) -> dict:
        """The fields as JSON values (tuples as lists), as model files store them."""
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "QuasiStaticConfig":
        return config_from_dict(cls, d)


def _softplus_inv(y: float) -> float:
    return y + math.log(-math.expm1(-y))


# --------------------------------------------------------------------------------- the model
#: The table's grid (module docstring): contacts per face, angles over [-pi/2, pi/2], the
#: stroke's steps and its length (m).
TABLE_CONTACTS, TABLE_ANGLES, TABLE_STEPS, TABLE_MAX_LENGTH = 33, 65, 20, 0.08


class DeltaTable:
    """The change of pose of every push, tabulated and interpolated (module docstring).

    Args:
        half_extents: (a, b) m. pusher_friction, limit_surface: the model's parameters.
        max_length: the longest push tabulated (m); longer ones are integrated exactly (with
            ``exact_substeps``, the model's).
    Call with actions [N, 3] -> deltas [N, 3] (the actions' dtype).
    """

    def __init__(self, half_extents, pusher_friction: float, limit_surface: float,
                 max_length: float = TABLE_MAX_LENGTH, contacts: int = TABLE_CONTACTS,
                 angles: int = TABLE_ANGLES, steps: int = TABLE_STEPS,
                 exact_substeps: int = 20):
        self.key = (tuple(float(v) for v in half_extents), float(pusher_friction),
                    float(limit_surface), float(max_length))
        self.half_extents, self.max_length = self.key[0], float(max_length)
        self.n = (int(contacts), int(angles), int(steps) + 1)
        self.exact_substeps = int(exact_substeps)
        nc, na, nl = self.n
        face = torch.arange(4, dtype=torch.float64).view(4, 1, 1)
        contact = torch.linspace(0.0, 1.0 - 1e-9, nc, dtype=torch.float64).view(1, nc, 1)
        alpha = torch.linspace(-math.pi / 2, math.pi / 2, na, dtype=torch.float64).view(1, 1, na)
        grid = torch.stack(torch.broadcast_tensors(face + contact, alpha,
                                                   torch.full_like(alpha, self.max_length)),
                           -1).reshape(-1, 3)
        with torch.no_grad():
            poses = rollout(grid, half_extents, pusher_friction, limit_surface, steps,
                            record=True).poses                          # [nl, rows, 3]
        # [4 * nc * na * nl, 3] in the order (face, contact, angle, length)
        self.values = poses.permute(1, 0, 2).reshape(-1, 3).to(torch.float32).contiguous()
        self._cache = {}

    def _constants(self, dtype, device):
        """(volume [1, 3, 4 nc, na, nl], grid scale [3], grid offset [3]) in ``dtype`` on
        ``device``, made once per (dtype, device)."""
        c = self._cache.get((dtype, device))
        if c is None:
            nc, na, nl = self.n
            # the faces one after another along the contact axis (a row interpolates within
            # its own face: contact < 1 stays short of the next face's)
            volume = (self.values.to(device, dtype).view(4 * nc, na, nl, 3)
                      .permute(3, 0, 1, 2).unsqueeze(0).contiguous())
            # grid_sample's coordinates in [-1, 1] (align_corners) of (L, alpha, row) where
            # row = face * nc + contact * (nc - 1) = face + s4 * (nc - 1)
            scale = torch.tensor([2.0 / self.max_length, 2.0 / math.pi, 2.0 / (4 * nc - 1)],
                                 dtype=dtype, device=device)
            offset = torch.tensor([-1.0, 0.0, -1.0], dtype=dtype, device=device)
            c = self._cache[(dtype, device)] = (volume, scale, offset)
        return c

    def __call__(self, actions: torch.Tensor) -> torch.Tensor:
        nc = self.n[0]
        volume, scale, offset = self._constants(actions.dtype, actions.device)
        s4 = torch.remainder(actions[:, 0], 4.0)
        row = torch.add(s4.floor().clamp_(max=3.0), s4, alpha=nc - 1)
        raw = torch.stack((actions[:, 2].clamp(0.0, self.max_length),
                           actions[:, 1].clamp(-math.pi / 2, math.pi / 2), row), -1)
        grid = torch.addcmul(offset, raw, scale).view(1, 1, 1, -1, 3)
        out = torch.nn.functional.grid_sample(volume, grid, mode="bilinear",
                                              padding_mode="border", align_corners=True)
        out = out.view(3, -1).t()
        longer = actions[:, 2] > self.max_length
        if bool(longer.any()):                    # beyond the table: the exact integration
            exact = quasistatic_delta(actions[longer], self.half_extents, self.key[1],
                                      self.key[2], self.exact_substeps)
            out = out.index_put((longer.nonzero().squeeze(-1),), exact.to(out.dtype))
        return out


class QuasiStaticPushModel(ForwardModel):
    """Quasi-static point pushing with an ellipsoidal limit surface (module docstring).

    Args:
        config: parameters; default :class:`QuasiStaticConfig()`.
    """

    model_type = "analytic"
    config_class = QuasiStaticConfig

    def __init__(self, config: Optional[QuasiStaticConfig] = None):
        self._take_config(config)
        self._table: Optional[DeltaTable] = None

    def table(self) -> DeltaTable:
        """The table of the model's current parameters (built on first use, rebuilt when the
        parameters change)."""
        key = (tuple(float(v) for v in self.half_extents), self.pusher_friction,
               self.limit_surface, TABLE_MAX_LENGTH)
        if self._table is None or self._table.key != key or \
                self._table.exact_substeps != self.config.substeps:
            self._table = DeltaTable(self.half_extents, self.pusher_friction, self.limit_surface,
                                     exact_substeps=self.config.substeps)
        return self._table

    def fast_delta(self, actions: torch.Tensor) -> torch.Tensor:
        """:meth:`delta` from the table (module docstring): the planner's path, no gradient."""
        with torch.no_grad():
            return self.table()(actions)

    # ------------------------------------------------------------------ parameters
    @property
    def half_extents(self) -> tuple[float, float]:
        return self.config.half_extents

    @property
    def uniform_limit_surface(self) -> float:
        """c of the box under uniform pressure (m)."""
        return uniform_limit_surface(*self.config.box_size[:2])

    @property
    def pusher_friction(self) -> float:
        return float(self.config.pusher_friction)

    @property
    def limit_surface(self) -> float:
        """c in use (m): the config's, or the uniform-pressure value where it is None."""
        c = self.config.limit_surface
        return self.uniform_limit_surface if c is None else float(c)

    # ------------------------------------------------------------------ the mechanics
    def delta(self, actions: torch.Tensor, pusher_friction=None, limit_surface=None
                      ) -> torch.Tensor:
        """Box-frame change of the pushes (differentiable).

        Args:
            actions: [N, 3] floating tensor (s, alpha, L).
            pusher_friction, limit_surface: None for the model's; a float or a tensor
                broadcastable to [N] (e.g. to differentiate with respect to them).
        Returns:
            [N, 3] (dx, dy m along the start box's axes, dtheta rad), the actions' dtype.
        """
        mu = self.pusher_friction if pusher_friction is None else pusher_friction
        c = self.limit_surface if limit_surface is None else limit_surface
        return quasistatic_delta(actions, self.half_extents, mu, c, self.config.substeps)

    def rollout(self, actions: torch.Tensor, pusher_friction=None, limit_surface=None,
                record: bool = False) -> Rollout:
        """:func:`rollout` with the model's box, parameters and substeps (``actions`` [N, 3];
        parameters as :meth:`delta`)."""
        mu = self.pusher_friction if pusher_friction is None else pusher_friction
        c = self.limit_surface if limit_surface is None else limit_surface
        return rollout(actions, self.half_extents, mu, c, self.config.substeps, record)

    def initial_twist(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(twist [N, 3], mode [N]) at the touch, box frame: :func:`initial_twist`."""
        return initial_twist(actions, self.half_extents, self.pusher_friction,
                             self.limit_surface)

    def predict_delta(self, states: torch.Tensor, actions: torch.Tensor):
        """Box-frame (mean [N, 3], var [N, 3], var_epistemic [N, 3]) as the other models give
        them (the constant sigma^2; epistemic 0), in the states' dtype."""
        mean = self.fast_delta(actions.to(states.dtype))
        var = (self._sigma_t(states) ** 2).expand_as(mean).clone()
        return mean, var, torch.zeros_like(var)

    def _sigma_t(self, like: torch.Tensor) -> torch.Tensor:
        return torch.as_tensor(self.config.sigma, dtype=like.dtype, device=like.device)

    def predict(self, states: torch.Tensor, actions: torch.Tensor) -> Prediction:
        """Next states (ForwardModel). states, actions [N, 3] tensors; the states' dtype."""
        check_predict_rows(states, actions)
        delta = self.fast_delta(actions.to(states.dtype))
        var = (self._sigma_t(states) ** 2).expand_as(delta)
        mean, wvar = delta_box_to_world(states, delta, var)
        sigma = wvar.sqrt()
        return Prediction(mean, sigma, torch.zeros_like(sigma),
                          scalar_uncertainty(sigma, self.angle_length_scale))

    def predict_mean_uncertainty(self, states: torch.Tensor, actions: torch.Tensor
                                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """MPPI's lean path: (next state [N, 3] world, uncertainty [N] m), the numbers of
        :meth:`predict` (the trace of the xy covariance does not depend on the frame, so the
        uncertainty is one constant)."""
        check_predict_rows(states, actions)
        delta = self.fast_delta(actions.to(states.dtype))
        x, y, th = states.unbind(-1)
        c, s = torch.cos(th), torch.sin(th)
        dx, dy, dth = delta.unbind(-1)
        mean = torch.stack((x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle_t(th + dth)),
                           -1)
        unc = scalar_uncertainty(self._sigma_t(states), self.angle_length_scale)
        return mean, unc.expand(states.shape[0]).contiguous()

    # ------------------------------------------------------------------ fitting
    def _loss_rows(self, actions, targets, mu, c) -> torch.Tensor:
        """[N] squared error (m^2) of (dx, dy, angle_length_scale * dtheta), summed over the
        three; mu, c broadcastable to [N]."""
        res = quasistatic_delta(actions, self.half_extents, mu, c, self.config.substeps) - targets
        ang = wrap_angle_t(res[:, 2]) * self.angle_length_scale
        return res[:, 0] ** 2 + res[:, 1] ** 2 + ang ** 2

    def fit(self, inputs, targets, grid: tuple = (16, 16), steps: int = 300, lr: float = 0.05,
            progress: Optional[Callable[[int, float], None]] = None,
            num_threads: Optional[int] = 1, tol: float = 1e-6, patience: int = 20) -> dict:
        """Fit (mu_p, c) to pushes and set sigma from the residuals (module docstring).

        Args:
            inputs: [n, 6] array-like ``[x, y, theta, s, alpha, L]`` (states, then actions; the
                table is uniform, so the states do not enter).
            targets: [n, 3] box-frame deltas (push_common.geometry.state_delta_box).
            grid: (n_mu, n_c) geometric grid sizes (each >= 2) over FIT_FRICTION_RANGE and
                FIT_LIMIT_SURFACE_RANGE x c_uniform.
            steps: most Adam steps from the best grid point (>= 0); the cosine schedule of
                the learning rate spans them.
            lr: Adam's initial learning rate on (softplus^-1 mu_p, log c / c_uniform) (> 0).
            progress: called as ``progress(step, loss)`` after every Adam step (1-based).
            num_threads: torch intra-op threads during the fit (restored); None leaves them.
            tol, patience: stop before ``steps`` once the best loss fell by at most ``tol``
                (relative) over the last ``patience`` steps (tol 0: run every step). Two
                parameters from a 16 x 16 grid's best: on 20 and 800 planar pushes the loss is
                within 1e-6 of its 300-step value after 50 and 25 steps; on 300 synthetic
                pushes the fit stops at step 49, 0.12 % above the loss of all 300 steps
                (the mean squared error's own standard error there is about 8 %).
        Returns:
            history dict: ``pusher_friction``, ``limit_surface`` (m), ``rmse`` [3] (dx m,
            dy m, dtheta rad), ``loss`` (mean of dx^2 + dy^2 + (angle_length_scale dtheta)^2,
            m^2), ``grid_best`` {pusher_friction, limit_surface, loss}, ``steps``
            (Adam steps run), ``max_steps``, ``train_seconds``. The model's config holds the
            fitted values and sigma.
        """
        X, Y = training_tensors(inputs, targets, np.float64)
        if len(grid) != 2 or any(int(g) != g or g < 2 for g in grid):
            raise ValueError(f"fit: grid must be two integers >= 2 (n_mu, n_c), got {grid!r}")
        if int(steps) != steps or steps < 0:
            raise ValueError(f"fit: steps must be an integer >= 0, got {steps!r}")
        if not (_is_number(lr) and lr > 0):
            raise ValueError(f"fit: lr must be a finite number > 0, got {lr!r}")
        if not (_is_number(tol) and tol >= 0):
            raise ValueError(f"fit: tol must be a finite number >= 0, got {tol!r}")
        if int(patience) != patience or patience < 1:
            raise ValueError(f"fit: patience must be an integer >= 1, got {patience!r}")
        A = X[:, 3:6].contiguous()
        n = A.shape[0]
        cu = self.uniform_limit_surface
        old_threads = torch.get_num_threads()
        if num_threads is not None:
            torch.set_num_threads(int(num_threads))
        t0 = time.perf_counter()
        try:
            with torch.no_grad():
                mus = torch.logspace(math.log10(FIT_FRICTION_RANGE[0]),
                                     math.log10(FIT_FRICTION_RANGE[1]), int(grid[0]),
                                     dtype=torch.float64)
                cs = cu * torch.logspace(math.log10(FIT_LIMIT_SURFACE_RANGE[0]),
                                         math.log10(FIT_LIMIT_SURFACE_RANGE[1]), int(grid[1]),
                                         dtype=torch.float64)
                gm, gc = torch.meshgrid(mus, cs, indexing="ij")
                gm = torch.cat((gm.reshape(-1), torch.tensor([self.pusher_friction],
                                                             dtype=torch.float64)))
                gc = torch.cat((gc.reshape(-1), torch.tensor([self.limit_surface],
                                                             dtype=torch.float64)))
                G = gm.numel()
                per = max(1, _GRID_CHUNK_ROWS // n)
                losses = []
                for g0 in range(0, G, per):
                    g1 = min(G, g0 + per)
                    k = g1 - g0
                    rows = self._loss_rows(A.repeat(k, 1), Y.repeat(k, 1),
                                           gm[g0:g1].repeat_interleave(n),
                                           gc[g0:g1].repeat_interleave(n))
                    losses.append(rows.view(k, n).mean(1))
                losses = torch.cat(losses)
                ib = int(torch.argmin(losses))
                grid_best = {"pusher_friction": float(gm[ib]), "limit_surface": float(gc[ib]),
                             "loss": float(losses[ib])}
            best = (grid_best["loss"], grid_best["pusher_friction"], grid_best["limit_surface"])
            r_mu = torch.tensor(_softplus_inv(max(best[1], 1e-6)), dtype=torch.float64,
                                requires_grad=True)
            r_c = torch.tensor(math.log(best[2] / cu), dtype=torch.float64, requires_grad=True)
            opt = torch.optim.Adam([r_mu, r_c], lr=float(lr))
            bests, ran = [], 0
            for step in range(int(steps)):
                for group in opt.param_groups:
                    group["lr"] = float(lr) * 0.5 * (1.0 + math.cos(math.pi * step / steps))
                mu = torch.nn.functional.softplus(r_mu)
                c = cu * torch.exp(r_c)
                loss = self._loss_rows(A, Y, mu, c).mean()
                lv = float(loss.detach())
                if lv < best[0]:
                    best = (lv, float(mu.detach()), float(c.detach()))
                opt.zero_grad()
                loss.backward()
                opt.step()
                ran = step + 1
                if progress is not None:
                    progress(ran, lv)
                bests.append(best[0])
                if (tol > 0 and len(bests) > patience
                        and bests[-1 - patience] - best[0] <= tol * best[0]):
                    break
            with torch.no_grad():
                mu = float(torch.nn.functional.softplus(r_mu))
                c = float(cu * torch.exp(r_c))
                last = float(self._loss_rows(A, Y, mu, c).mean())
                if last < best[0]:
                    best = (last, mu, c)
                self.config.pusher_friction, self.config.limit_surface = best[1], best[2]
                res = self.delta(A) - Y
                res[:, 2] = wrap_angle_t(res[:, 2])
                rmse = res.pow(2).mean(0).sqrt()
        finally:
            torch.set_num_threads(old_threads)
        self.config.sigma = tuple(max(float(r), f) for r, f in zip(rmse, SIGMA_FLOOR))
        self.config.validate()
        history = {"pusher_friction": best[1], "limit_surface": best[2],
                   "rmse": [float(v) for v in rmse], "loss": best[0], "grid_best": grid_best,
                   "steps": ran, "max_steps": int(steps),
                   "train_seconds": time.perf_counter() - t0}
        self.metadata["fit"] = {k: v for k, v in history.items() if k != "train_seconds"}
        _LOG.info("quasi-static fit on %d pushes: mu_p %.4f, c %.4f m (%.2f x uniform), rmse "
                  "%.2f mm, %.2f mm, %.2f deg in %.1f s", n, best[1], best[2], best[2] / cu,
                  1e3 * history["rmse"][0], 1e3 * history["rmse"][1],
                  math.degrees(history["rmse"][2]), history["train_seconds"])
        return history

    # ------------------------------------------------------------------ persistence
    def state_for_save(self):
        """(config dict, tensors dict) for push_models.io: the config alone."""
        return self.config.to_dict(), {}

    @classmethod
    def from_saved(cls, config: dict, tensors: dict) -> "QuasiStaticPushModel":
        """Inverse of :meth:`state_for_save`; ValueError for a config that does not fit."""
        return cls(QuasiStaticConfig.from_dict(config))

    def describe(self) -> dict:
        d = super().describe()
        d.update(config=self.config.to_dict(), metadata=self.metadata,
                 limit_surface_in_use=self.limit_surface,
                 uniform_limit_surface=self.uniform_limit_surface)
        return d
