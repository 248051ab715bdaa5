"""Unit tests of push_models.quasistatic (quasi-static pushing, ellipsoidal limit surface):
closed forms (centred push, Lynch's sticking twist, the motion cone's edges, frictionless
sliding), the turning sense, mirror symmetry, slipping off a corner, batch = singles, gradients
against finite differences, recovering known parameters by fitting, the ForwardModel interface,
the model file's contents and refused configs (float64 unless said; seconds on one core)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from push_common.geometry import apply_delta_box, rotation
from push_models.base import ForwardModel, scalar_uncertainty
from push_models.quasistatic import (
    NO_PUSH,
    OFF_FACE,
    SLIDE_NEG,
    SLIDE_POS,
    STICK,
    QuasiStaticConfig,
    QuasiStaticPushModel,
    contact_twist,
    initial_twist,
    quasistatic_delta,
    rollout,
    uniform_limit_surface,
)

pytestmark = pytest.mark.unit

SIDE = 0.09                                   # a square box (m)
A = B = SIDE / 2
HE = (A, B)
C_UNIFORM = uniform_limit_surface(SIDE, SIDE)
F64 = torch.float64


def _u(rows) -> torch.Tensor:
    return torch.tensor(rows, dtype=F64).reshape(-1, 3)


def _model(**kw) -> QuasiStaticPushModel:
    return QuasiStaticPushModel(QuasiStaticConfig(box_size=(SIDE, SIDE), **kw))


def _random_actions(n, seed, alpha_max=1.2, dtype=F64) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    s = torch.rand(n, generator=g, dtype=F64) * 4.0
    alpha = (2.0 * torch.rand(n, generator=g, dtype=F64) - 1.0) * alpha_max
    length = 0.01 + 0.05 * torch.rand(n, generator=g, dtype=F64)
    return torch.stack((s, alpha, length), 1).to(dtype)


def _lynch_sticking(p, v, c):
    """Lynch et al. (1992) sticking twist for contact p, pusher velocity v (box frame)."""
    px, py = p
    vpx, vpy = v
    den = c * c + px * px + py * py
    vx = ((c * c + px * px) * vpx + px * py * vpy) / den
    vy = (px * py * vpx + (c * c + py * py) * vpy) / den
    return vx, vy, (px * vy - py * vx) / (c * c)


def _motion_cone_edges(p, normal, tangent, mu, c):
    """The angles (from the inward normal, counter-clockwise) of the motion cone's edges
    A (n +- mu t): the contact point velocities of the friction cone's edge forces."""
    p, n, t = (np.asarray(v, dtype=float) for v in (p, normal, tangent))
    out = []
    for sign in (1.0, -1.0):
        f = n + sign * mu * t
        omega = (p[0] * f[1] - p[1] * f[0]) / (c * c)
        e = f + omega * np.array([-p[1], p[0]])
        out.append(math.atan2(n[0] * e[1] - n[1] * e[0], n @ e))
    return out


# ----------------------------------------------------------------------- the limit surface
def test_uniform_limit_surface_is_the_mean_radius():
    def closed(sx, sy):
        a, b = sx / 2, sy / 2
        d = math.hypot(a, b)
        return (2 * a * b * d + a ** 3 * math.log((b + d) / a)
                + b ** 3 * math.log((a + d) / b)) / (6 * a * b)
    for sx, sy in ((0.09, 0.09), (0.16, 0.10), (0.3, 0.05)):
        assert uniform_limit_surface(sx, sy) == pytest.approx(closed(sx, sy), rel=1e-5)
    assert C_UNIFORM == pytest.approx(0.3826 * SIDE, rel=1e-3)
    assert _model().limit_surface == C_UNIFORM          # None: the uniform-pressure value
    assert _model(limit_surface=0.05).limit_surface == 0.05
    with pytest.raises(ValueError, match="sizes > 0"):
        uniform_limit_surface(0.0, 0.1)


# ----------------------------------------------------------------------- 1. centred pushes
@pytest.mark.parametrize("face", [0, 1, 2, 3])
@pytest.mark.parametrize("box", [(SIDE, SIDE), (0.16, 0.10)])
def test_push_through_the_centre_translates_by_the_push_length(face, box):
    model = QuasiStaticPushModel(QuasiStaticConfig(box_size=box, pusher_friction=0.3))
    L = 0.05
    r = model.rollout(_u([face + 0.5, 0.0, L]))
    normal = [(1, 0), (0, 1), (-1, 0), (0, -1)][face]
    torch.testing.assert_close(r.delta[0], _u([L * normal[0], L * normal[1], 0.0])[0],
                               atol=1e-12, rtol=0)
    assert bool((r.modes == STICK).all())                 # frictional contact: it sticks
    assert abs(float(r.contact_end[0] - r.contact_start[0])) < 1e-15


# ----------------------------------------------------------------------- 2. turning sense
@pytest.mark.parametrize("mu", [0.3, 0.8])
@pytest.mark.parametrize("face", [0, 1, 2, 3])
def test_off_centre_push_turns_the_box_the_known_way(mu, face):
    """Contact 0.1 (on face -x the point (-a, +0.8 b), above the centre) pushed inward turns
    the box clockwise, contact 0.9 counter-clockwise: on every face, sticking or sliding."""
    model = _model(pusher_friction=mu)
    d = model.delta(_u([[face + 0.1, 0.0, 0.03], [face + 0.9, 0.0, 0.03]]))
    assert d[0, 2] < -0.05 and d[1, 2] > 0.05, d
    normal = torch.tensor([(1, 0), (0, 1), (-1, 0), (0, -1)][face], dtype=F64)
    assert bool((d[:, :2] @ normal > 0.005).all())      # and pushes it away from the pusher


@pytest.mark.parametrize("alpha", [0.0, 0.2, -0.25])
def test_first_substep_twist_is_lynchs_sticking_closed_form(alpha):
    mu, c, L = 0.8, C_UNIFORM, 0.02
    model = _model(pusher_friction=mu, substeps=20)
    u = _u([0.1, alpha, L])                              # face -x, p = (-a, +0.8 b)
    twist, mode = model.initial_twist(u)
    assert int(mode[0]) == STICK
    expected = _lynch_sticking((-A, 0.8 * B), (math.cos(alpha), math.sin(alpha)), c)
    torch.testing.assert_close(twist[0], _u(expected)[0], atol=1e-12, rtol=1e-12)
    assert expected[2] < 0                               # clockwise
    # the integration's first step applies that twist for ds = L / S of pusher travel
    r = model.rollout(u, record=True)
    ds = L / model.config.substeps
    vx, vy, omega = expected
    half = 0.5 * omega * ds
    first = [ds * (math.cos(half) * vx - math.sin(half) * vy),
             ds * (math.sin(half) * vx + math.cos(half) * vy), ds * omega]
    torch.testing.assert_close(r.poses[1, 0], _u(first)[0], atol=1e-15, rtol=1e-12)
    torch.testing.assert_close(r.poses[0, 0], torch.zeros(3, dtype=F64))
    torch.testing.assert_close(r.poses[-1], r.delta)
    # sticking: the contact point moves with the pusher (vc = v_p)
    vc = (vx - omega * 0.8 * B, vy + omega * (-A))
    assert vc == pytest.approx((math.cos(alpha), math.sin(alpha)), abs=1e-12)


def test_contact_twist_on_the_limit_surface_normal():
    """Both modes give a twist parallel to [f, (p x f) / c^2] of a force f in the friction cone,
    whose contact point velocity has the pusher's normal component."""
    g = torch.Generator().manual_seed(3)
    n = 400
    tau = (2 * torch.rand(n, generator=g, dtype=F64) - 1) * A
    h = torch.full((n,), B, dtype=F64)
    alpha = (2 * torch.rand(n, generator=g, dtype=F64) - 1) * 1.4
    vt, vn = -torch.sin(alpha), torch.cos(alpha)
    mu, c = 0.4, C_UNIFORM
    tw = contact_twist(tau, h, vt, vn, mu, c)
    assert 50 < int(tw.stick.sum()) < n - 50             # both modes occur
    # the force is (wt, wn) itself up to a positive scale: inside the cone, on it if sliding
    assert bool((tw.wn > 0).all())
    ratio = tw.wt / tw.wn
    assert bool((ratio.abs() <= mu + 1e-12).all())
    slide = ~tw.stick
    torch.testing.assert_close(ratio[slide].abs(), torch.full_like(ratio[slide], mu))
    torch.testing.assert_close(tw.omega * c * c, tau * tw.wn + h * tw.wt)      # p = (tau, -h)
    vcn = tw.wn + tw.omega * tau                         # contact point velocity along n
    torch.testing.assert_close(vcn, vn)
    vct = tw.wt + tw.omega * h
    torch.testing.assert_close(vct[tw.stick], vt[tw.stick])                     # sticks
    # sliding: the pusher slides along t relative to the object, on the side of the force
    assert bool(((vt - vct)[slide] * tw.side[slide] > 0).all())


def test_contact_twist_gradient_is_finite_where_the_sliding_denominator_vanishes():
    """c = 1, h = 1, mu = 2.5, tau = -0.5: the +t edge's A f_b . n = 1 + tau (tau + h mu) / c^2
    is exactly 0; the contact sticks there, and the branch not taken must not make NaN."""
    tau = torch.tensor([-0.5], dtype=F64, requires_grad=True)
    h = torch.tensor([1.0], dtype=F64, requires_grad=True)
    v = torch.tensor([0.3, 1.0], dtype=F64, requires_grad=True)
    mu = torch.tensor(2.5, dtype=F64, requires_grad=True)
    c = torch.tensor(1.0, dtype=F64, requires_grad=True)
    tw = contact_twist(tau, h, v[:1], v[1:], mu, c)
    assert bool(tw.stick[0]) and float(tw.side[0].detach()) == 1.0
    assert float((1 + tau * (tau + h * mu) / c ** 2).detach()) == 0.0
    (tw.wt + tw.wn + tw.omega).sum().backward()
    for x in (tau, h, v, mu, c):
        assert bool(torch.isfinite(x.grad).all()), x.grad
    assert float(mu.grad) == 0.0 and float(c.grad) != 0.0   # sticking: mu does not enter


# ----------------------------------------------------------------------- 3. the motion cone
@pytest.mark.parametrize("contact", [0.3, 0.5, 0.85])
def test_motion_cone_edge_separates_sticking_from_sliding(contact):
    mu, c = 0.3, C_UNIFORM
    p, normal, tangent = (-A, B * (1 - 2 * contact)), (1.0, 0.0), (0.0, -1.0)  # face -x
    edge_pos, edge_neg = _motion_cone_edges(p, normal, tangent, mu, c)
    assert edge_pos < edge_neg                           # +t is -y on face -x: clockwise
    eps = 1e-6
    u = _u([[contact, edge_pos + eps, 0.01], [contact, edge_pos - eps, 0.01],
            [contact, edge_neg - eps, 0.01], [contact, edge_neg + eps, 0.01]])
    _, mode = initial_twist(u, HE, mu, c)
    assert mode.tolist() == [STICK, SLIDE_POS, STICK, SLIDE_NEG]
    # a short push just inside the cone sticks all the way: the pusher stays at the same point
    # of the object (up to the integration's drift); just outside it slides along the face
    model = _model(pusher_friction=mu, substeps=100)
    margin, L = 0.05, 0.002
    u = _u([[contact, edge_pos + margin, L], [contact, edge_neg - margin, L],
            [contact, edge_pos - margin, L], [contact, edge_neg + margin, L]])
    r = model.rollout(u)
    moved = r.contact_end - r.contact_start
    assert bool((r.modes[:, :2] == STICK).all()), r.modes[:, :2].unique()
    assert bool((moved[:2].abs() < 1e-6).all()), moved
    assert bool((r.modes[:, 2] == SLIDE_POS).all()) and float(moved[2]) > 3e-5, moved
    assert bool((r.modes[:, 3] == SLIDE_NEG).all()) and float(moved[3]) < -3e-5, moved


@pytest.mark.parametrize("alpha", [-0.9, -0.3, 0.3, 0.9])
@pytest.mark.parametrize("contact", [0.5, 0.2])
def test_frictionless_contact_slides_and_pushes_along_the_normal(alpha, contact):
    model = _model(pusher_friction=0.0, substeps=50)
    L = 0.04
    r = model.rollout(_u([contact, alpha, L]), record=True)     # face -x
    sliding = (r.modes[:, 0] == SLIDE_POS) | (r.modes[:, 0] == SLIDE_NEG)
    assert bool(sliding[:10].all()) and not bool((r.modes == STICK).any())
    assert bool((sliding | (r.modes[:, 0] == OFF_FACE)).all())   # (it may slip off a corner)
    # every step moves the box along its face normal (+x of the box at the step's middle
    # rotation): the force is normal to the face; the pusher slides along the face
    poses = r.poses[:, 0]
    step = poses[1:, :2] - poses[:-1, :2]
    mid = 0.5 * (poses[1:, 2] + poses[:-1, 2])
    along_t = -torch.sin(mid) * step[:, 0] + torch.cos(mid) * step[:, 1]   # box y
    along_n = torch.cos(mid) * step[:, 0] + torch.sin(mid) * step[:, 1]
    assert float(along_t.abs().max()) < 1e-15 and bool((along_n[sliding] > 0).all())
    if contact == 0.5:
        slid = float(r.contact_end[0] - r.contact_start[0])  # tangent (0, -1): -L sin(alpha)
        assert slid * -math.sin(alpha) > 0 and abs(slid) > 0.5 * L * abs(math.sin(alpha))
    # at the face's centre the first twist is a translation at the pusher's normal speed
    twist, mode = model.initial_twist(_u([0.5, alpha, L]))
    torch.testing.assert_close(twist[0], _u([math.cos(alpha), 0.0, 0.0])[0], atol=1e-15,
                               rtol=1e-12)
    # off the centre it turns the box, still moving it along the normal
    twist, mode = model.initial_twist(_u([contact, alpha, L]))
    assert abs(float(twist[0, 1])) < 1e-15 and int(mode[0]) in (SLIDE_POS, SLIDE_NEG)
    assert (abs(float(twist[0, 2])) > 1.0) == (contact != 0.5)


def test_integration_converges_in_the_substeps():
    """First order in 1 / S: against S = 1000, S = 20 is within 0.3 mm / 0.3 deg on average
    and S = 40 about halves it (module docstring)."""
    u = _random_actions(300, seed=5)
    he, mu, c = HE, 0.3, C_UNIFORM
    ref = quasistatic_delta(u, he, mu, c, 1000)
    err = {}
    for S in (20, 40):
        d = quasistatic_delta(u, he, mu, c, S) - ref
        err[S] = (float(d[:, :2].norm(dim=1).mean()), float(d[:, 2].abs().mean()))
    assert err[20][0] < 3e-4 and err[20][1] < math.radians(0.3), err
    assert 0.35 < err[40][0] / err[20][0] < 0.65 and 0.35 < err[40][1] / err[20][1] < 0.65, err


# ----------------------------------------------------------------------- 4. symmetry
@pytest.mark.parametrize("mu", [0.0, 0.2, 0.6])
def test_mirrored_push_mirrors_the_outcome(mu):
    g = torch.Generator().manual_seed(4)
    n = 200
    contact = 0.01 + 0.98 * torch.rand(n, generator=g, dtype=F64)
    alpha = (2 * torch.rand(n, generator=g, dtype=F64) - 1) * 1.3
    L = 0.005 + 0.06 * torch.rand(n, generator=g, dtype=F64)
    model = _model(pusher_friction=mu)
    r = model.rollout(torch.stack((contact, alpha, L), 1))
    m = model.rollout(torch.stack((1.0 - contact, -alpha, L), 1))
    torch.testing.assert_close(m.delta, r.delta * torch.tensor([1.0, -1.0, -1.0], dtype=F64),
                               atol=1e-12, rtol=0)
    swap = {STICK: STICK, SLIDE_POS: SLIDE_NEG, SLIDE_NEG: SLIDE_POS, NO_PUSH: NO_PUSH,
            OFF_FACE: OFF_FACE}
    assert m.modes.tolist() == [[swap[v] for v in row] for row in r.modes.tolist()]
    assert bool((r.delta[:, 2].abs() > 1e-3).sum() > n // 2)   # most of them turn


# ----------------------------------------------------------------------- 5. no push
@pytest.mark.parametrize("row", [(0.95, -1.0), (0.05, 1.0), (2.97, -1.1)])
def test_slipping_off_the_corner_stops_the_box(row):
    contact, alpha = row
    model = _model(pusher_friction=0.1)
    r = model.rollout(_u([contact, alpha, 0.05]), record=True)
    modes = r.modes[:, 0].tolist()
    assert bool(r.slipped_off[0]) and OFF_FACE in modes
    first_off = modes.index(OFF_FACE)
    assert 0 < first_off < len(modes) - 1
    assert all(v == OFF_FACE for v in modes[first_off:])
    assert all(v in (SLIDE_POS, SLIDE_NEG) for v in modes[:first_off])
    moved = r.poses[first_off, 0]
    assert float(moved[:2].norm()) > 1e-4              # it moved before ...
    torch.testing.assert_close(r.poses[first_off:, 0], moved.expand(len(modes) - first_off + 1,
                                                                     3), atol=0, rtol=0)
    assert abs(float(r.contact_end[0])) > model.config.box_size[0] / 2   # ... and then not


@pytest.mark.parametrize("alpha", [math.pi / 2, -math.pi / 2, 2.0, -2.5, math.pi])
def test_push_without_a_normal_component_moves_nothing(alpha):
    model = _model()
    r = model.rollout(_u([[0.3, alpha, 0.05], [2.6, alpha, 0.05]]))
    assert float(r.delta.abs().max()) < 1e-16
    if abs(alpha) > math.pi / 2:                  # the pusher moves away (and off the face)
        assert float(r.delta.abs().max()) == 0.0
        assert bool(((r.modes == NO_PUSH) | (r.modes == OFF_FACE)).all())
        assert bool((r.modes[0] == NO_PUSH).all())
    for L in (0.0, -0.02):                               # L <= 0
        assert float(model.delta(_u([0.3, 0.2, L])).abs().max()) == 0.0


# ----------------------------------------------------------------------- 6. vectorisation
def test_batch_equals_rows_one_at_a_time():
    u = _random_actions(48, seed=6, alpha_max=1.5)
    model = _model(pusher_friction=0.25)
    batch = model.delta(u)
    singles = torch.cat([model.delta(u[i:i + 1]) for i in range(len(u))])
    torch.testing.assert_close(batch, singles, atol=1e-6, rtol=0)
    assert float((batch - singles).abs().max()) < 1e-12
    torch.testing.assert_close(model.delta(u.float()), batch.float(), atol=2e-5,
                               rtol=0)
    assert model.delta(u.float()).dtype == torch.float32
    # tensors for the parameters, per row, give the same as the floats
    mu = torch.full((48,), 0.25, dtype=F64)
    torch.testing.assert_close(model.delta(u, pusher_friction=mu), batch, atol=0, rtol=0)


def test_gradients_exist_for_the_parameters_and_the_action_without_nan():
    u = torch.cat((_random_actions(64, seed=7, alpha_max=1.4),
                   _u([[0.5, 0.0, 0.05], [0.3, 2.0, 0.05], [0.95, -1.0, 0.05],
                       [1.5, math.pi / 2, 0.04], [2.0, 0.3, 0.0]])))
    u.requires_grad_(True)
    mu = torch.tensor(0.3, dtype=F64, requires_grad=True)
    c = torch.tensor(C_UNIFORM, dtype=F64, requires_grad=True)
    r = rollout(u, HE, mu, c, 20)
    modes = r.modes
    assert bool((modes == STICK).any() and ((modes == SLIDE_POS) | (modes == SLIDE_NEG)).any())
    (r.delta * torch.tensor([1.0, 1.0, 0.1], dtype=F64)).sum().backward()
    for g in (mu.grad, c.grad, u.grad):
        assert g is not None and bool(torch.isfinite(g).all())
    assert float(mu.grad.abs()) > 0 and float(c.grad.abs()) > 0
    assert bool((u.grad[:64].abs().sum(1) > 0).all())
    assert float(u.grad[65].abs().max()) == 0.0          # no push: nothing depends on u
    # L = 0: d delta / dL is the twist at the touch
    twist, _ = initial_twist(u[68:].detach(), HE, 0.3, C_UNIFORM)
    expected = float(twist[0] @ torch.tensor([1.0, 1.0, 0.1], dtype=F64))
    assert float(u.grad[68, 2]) == pytest.approx(expected, rel=1e-12) and abs(expected) > 0.1
    # mu_p > 2 c / h: the sliding denominator A f_b . n is <= 0 on some rows (where they
    # stick), a branch not taken that must not poison the gradient
    mu_high = torch.tensor(3.0, dtype=F64, requires_grad=True)
    contact = torch.linspace(0.0, 0.999, 101, dtype=F64)
    tau = A * (2 * contact - 1)                          # face -y: tau along +x
    assert bool(((1 + tau * (tau - B * 3.0) / C_UNIFORM ** 2) <= 0).any())
    v = torch.stack((1.0 + contact, torch.full_like(contact, 0.3),
                     torch.full_like(contact, 0.03)), 1).requires_grad_(True)
    d = rollout(v, HE, mu_high, c, 20).delta
    d.sum().backward()
    assert bool(torch.isfinite(v.grad).all()) and bool(torch.isfinite(mu_high.grad))


def _stable_rows(u, mu, c, eps=1e-5):
    """Rows whose per-step modes stay the same under +-eps on each action component and the
    parameters, that stay on the face and push."""
    base = rollout(u, HE, mu, c, 20).modes
    keep = ~((base == OFF_FACE) | (base == NO_PUSH)).any(0)
    for j in range(3):
        for sgn in (1.0, -1.0):
            du = torch.zeros_like(u)
            du[:, j] = sgn * eps
            keep &= (rollout(u + du, HE, mu, c, 20).modes == base).all(0)
    for dmu, dc in ((eps, 0.0), (-eps, 0.0), (0.0, eps * c), (0.0, -eps * c)):
        keep &= (rollout(u, HE, mu + dmu, c + dc, 20).modes == base).all(0)
    return u[keep], base[:, keep]


def test_autograd_matches_finite_differences_on_sticking_and_sliding_rows():
    mu, c = 0.35, 1.1 * C_UNIFORM
    u, modes = _stable_rows(_random_actions(120, seed=8, alpha_max=1.1), mu, c)
    all_stick = (modes == STICK).all(0)
    all_slide = ((modes == SLIDE_POS) | (modes == SLIDE_NEG)).all(0)
    rows = torch.cat((u[all_stick][:6], u[all_slide][:6]))
    assert int(all_stick.sum()) >= 3 and int(all_slide.sum()) >= 3, (all_stick.sum(),
                                                                        all_slide.sum())
    # the contact (s), the angle and the length
    torch.autograd.gradcheck(lambda a: quasistatic_delta(a, HE, mu, c, 20),
                             (rows.clone().requires_grad_(True),), eps=1e-7, atol=1e-8,
                             rtol=1e-5)
    # the parameters (per row, so that the Jacobian is the rows' own)
    mus = torch.full((len(rows),), mu, dtype=F64, requires_grad=True)
    cs = torch.full((len(rows),), c, dtype=F64, requires_grad=True)
    torch.autograd.gradcheck(lambda m, cc: quasistatic_delta(rows, HE, m, cc, 20), (mus, cs),
                             eps=1e-7, atol=1e-8, rtol=1e-5)


# ----------------------------------------------------------------------- 7. fitting
MU_TRUE, C_TRUE = 0.17, 0.041
NOISE = (5e-4, 5e-4, 5e-3)


def test_fit_recovers_known_parameters_and_the_noise():
    truth = _model(pusher_friction=MU_TRUE, limit_surface=C_TRUE)
    n = 300
    u = _random_actions(n, seed=9)
    g = torch.Generator().manual_seed(10)
    states = torch.randn(n, 3, generator=g, dtype=F64)
    targets = truth.delta(u) + torch.tensor(NOISE, dtype=F64) * torch.randn(
        n, 3, generator=g, dtype=F64)
    model = _model()                                     # mu 0.3, uniform c: elsewhere
    assert model.pusher_friction == 0.3 and model.limit_surface == pytest.approx(0.0344, 1e-2)
    steps = []
    history = model.fit(torch.cat((states, u), 1).numpy(), targets.numpy(),
                        progress=lambda i, loss: steps.append((i, loss)))
    # it stops once the loss no longer falls (tol 1e-6 over 20 steps), before the 300
    assert steps[0][0] == 1 and len(steps) == history["steps"] < 300, history
    assert history["max_steps"] == 300
    mu, c = history["pusher_friction"], history["limit_surface"]
    assert abs(mu - MU_TRUE) < 0.03, history
    assert abs(c / C_TRUE - 1) < 0.10, history
    assert (model.pusher_friction, model.limit_surface) == (mu, c)
    for fitted, noise in zip(model.config.sigma, NOISE):
        assert 0.7 * noise < fitted < 1.4 * noise, (model.config.sigma, NOISE)
    assert history["rmse"] == pytest.approx(list(model.config.sigma))
    assert history["loss"] <= history["grid_best"]["loss"]
    assert set(history) >= {"pusher_friction", "limit_surface", "rmse", "grid_best",
                            "train_seconds"}
    assert model.metadata["fit"]["pusher_friction"] == mu
    json.dumps(model.describe())                         # JSON-serialisable
    # deterministic
    again = _model()
    h2 = again.fit(torch.cat((states, u), 1).numpy(), targets.numpy())
    assert (h2["pusher_friction"], h2["limit_surface"]) == (mu, c)
    # 120 steps, every one (tol 0): the loss it stopped at is within 1 % of theirs (the MSE's
    # own standard error on 300 pushes is about 8 %), the parameters within 2 %
    full = _model().fit(torch.cat((states, u), 1).numpy(), targets.numpy(), steps=120, tol=0)
    assert full["steps"] == 120
    assert history["loss"] <= full["loss"] * 1.01, (full, history)
    assert mu == pytest.approx(full["pusher_friction"], rel=0.02)
    assert c == pytest.approx(full["limit_surface"], rel=0.02)


def test_fit_refuses_bad_inputs():
    model = _model()
    with pytest.raises(ValueError, match=r"inputs \[n, 6\].*\(5, 5\)"):
        model.fit(np.zeros((5, 5)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"\(4, 6\) and \(5, 3\)"):
        model.fit(np.zeros((4, 6)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="NaN"):
        model.fit(np.full((4, 6), np.nan), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="grid"):
        model.fit(np.zeros((4, 6)), np.zeros((4, 3)), grid=(1, 16))
    with pytest.raises(ValueError, match="steps"):
        model.fit(np.zeros((4, 6)), np.zeros((4, 3)), steps=-1)
    with pytest.raises(ValueError, match="tol"):
        model.fit(np.zeros((4, 6)), np.zeros((4, 3)), tol=-1e-3)
    with pytest.raises(ValueError, match="patience"):
        model.fit(np.zeros((4, 6)), np.zeros((4, 3)), patience=0)


# ----------------------------------------------------------------------- the interface
def test_predict_gives_world_states_constant_sigma_and_the_lean_path_agrees():
    model = _model(pusher_friction=0.2, sigma=(0.002, 0.004, 0.03))
    assert isinstance(model, ForwardModel) and model.model_type == "analytic"
    g = torch.Generator().manual_seed(11)
    n = 40
    states = torch.randn(n, 3, generator=g, dtype=F64)
    u = _random_actions(n, seed=12)
    p = model.predict(states, u)
    delta = model.fast_delta(u)           # predictions read the table (the planner's path)
    np.testing.assert_allclose(p.mean.numpy(), apply_delta_box(states.numpy(), delta.numpy()),
                               atol=1e-12)
    R = rotation(states[:, 2].numpy())
    cov = R @ np.diag([0.002 ** 2, 0.004 ** 2])[None] @ np.swapaxes(R, 1, 2)
    np.testing.assert_allclose(p.sigma[:, :2].numpy() ** 2,
                               np.stack((cov[:, 0, 0], cov[:, 1, 1]), 1), rtol=1e-12)
    assert bool((p.sigma[:, 2] == 0.03).all()) and bool((p.sigma_epistemic == 0).all())
    torch.testing.assert_close(p.uncertainty, scalar_uncertainty(p.sigma, 0.1))
    mean, unc = model.predict_mean_uncertainty(states, u)
    torch.testing.assert_close(mean, p.mean, atol=1e-12, rtol=0)
    torch.testing.assert_close(unc, p.uncertainty, atol=1e-12, rtol=0)
    assert unc.shape == (n,)
    p32 = model.predict(states.float(), u.float())
    assert p32.mean.dtype == torch.float32 and p32.uncertainty.dtype == torch.float32
    pn = model.predict_numpy(states.numpy(), u.numpy())
    np.testing.assert_allclose(pn.mean, p.mean.numpy(), atol=1e-5)
    with pytest.raises(ValueError, match=r"states \[N, 3\] and actions \[N, 3\]"):
        model.predict(states, u[:-1])
    with pytest.raises(TypeError, match="torch tensors"):
        model.predict(states.numpy(), u)
    with pytest.raises(ValueError, match=r"\[N, 3\].*\(4, 2\)"):
        model.delta(torch.zeros(4, 2, dtype=F64))


# ----------------------------------------------------------------------- 8. the model file
def test_save_and_load_round_trip_gives_identical_predictions():
    model = _model(pusher_friction=0.21, limit_surface=0.037, substeps=13,
                   sigma=(0.001, 0.002, 0.02), pusher_radius=0.008)
    config, tensors = model.state_for_save()
    assert tensors == {}
    config = json.loads(json.dumps(config))              # as a model file stores it
    loaded = QuasiStaticPushModel.from_saved(config, {})
    assert loaded.config == model.config
    states = torch.randn(30, 3, generator=torch.Generator().manual_seed(13), dtype=F64)
    u = _random_actions(30, seed=14)
    a, b = model.predict(states, u), loaded.predict(states, u)
    for x, y in zip((a.mean, a.sigma, a.uncertainty), (b.mean, b.sigma, b.uncertainty)):
        assert torch.equal(x, y)
    d = loaded.describe()
    assert d["config"]["limit_surface"] == 0.037 and d["type"] == "analytic"
    # a model with the uniform-pressure default keeps None in its file
    default = QuasiStaticPushModel()
    assert default.state_for_save()[0]["limit_surface"] is None
    assert QuasiStaticPushModel.from_saved(default.state_for_save()[0], {}).limit_surface \
        == pytest.approx(uniform_limit_surface(0.16, 0.10))


@pytest.mark.parametrize("field, value", [
    ("box_size", (0.1,)), ("box_size", (0.1, -0.1)), ("box_size", (0.1, float("nan"))),
    ("pusher_radius", -0.01), ("pusher_friction", -0.1), ("pusher_friction", float("inf")),
    ("limit_surface", 0.0), ("limit_surface", -0.03), ("substeps", 0), ("substeps", 1001),
    ("substeps", 2.5), ("sigma", (0.001, 0.001)), ("sigma", (0.001, 0.0, 0.01)),
    ("angle_length_scale", 0.0),
])
def test_bad_configs_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"QuasiStaticConfig\.{field}=.*expected"):
        QuasiStaticConfig(**{field: value})


def test_config_from_dict_refuses_unknown_fields_and_the_model_a_wrong_config():
    with pytest.raises(ValueError, match="unknown fields.*friction"):
        QuasiStaticConfig.from_dict({"friction": 0.3})
    with pytest.raises(TypeError, match="QuasiStaticConfig"):
        QuasiStaticPushModel(config={"pusher_friction": 0.3})
    assert QuasiStaticConfig.from_dict(QuasiStaticConfig().to_dict()) == QuasiStaticConfig()


def test_the_planners_table_agrees_with_the_integration():
    """predict / predict_mean_uncertainty read the change from a table interpolated in
    (contact, angle, length) (module docstring): within 0.5 mm / 0.5 deg of the exact
    integration on average over random pushes, also across the 4/0 seam and for lengths
    beyond the table (integrated)."""
    model = _model(pusher_friction=0.17, limit_surface=0.041, substeps=200)
    g = torch.Generator().manual_seed(5)
    n = 2000
    u = torch.stack([torch.rand(n, generator=g, dtype=F64) * 4 - 1,   # s from -1: the seam
                     (torch.rand(n, generator=g, dtype=F64) * 2 - 1) * 1.4,
                     0.005 + torch.rand(n, generator=g, dtype=F64) * 0.09], 1)  # up to 9.5 cm
    exact, table = model.delta(u), model.fast_delta(u)
    err = (exact - table).abs()
    pos = err[:, :2].norm(dim=1)
    assert float(pos.mean()) < 5e-4 and float(err[:, 2].mean()) < math.radians(0.5)
    assert float(pos.quantile(0.95)) < 2e-3
    long = u[:, 2] > 0.08
    torch.testing.assert_close(table[long], exact[long].to(table.dtype), atol=2e-4, rtol=0)
    assert model.table() is model.table()                   # built once ...
    model.config.pusher_friction = 0.3
    assert model.table().key[1] == 0.3                        # ... again for new parameters
