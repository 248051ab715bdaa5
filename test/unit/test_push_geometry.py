"""push_common.geometry and push_common.commands: the general point push [s, alpha, L], the
first PushCommand convention it contains, the one stroke every model and the executor push
along, the learned models' features (numpy and torch), frames and angle wrapping."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from push_common import geometry as g
from push_common.commands import check_command, command_action, fill_command
from push_models.features import action_features_t, push_contact_t

pytestmark = pytest.mark.unit

HALF = (0.08, 0.05)
A, B = HALF


def cmd(dx, dy, contact, length=0.05, face=0):
    """A PushCommand-like object (face 0: implied, 1..4: named)."""
    return SimpleNamespace(direction_x=dx, direction_y=dy, contact=contact, push_length=length,
                           face=face)


# --- the first convention: the face the direction implies ------------------------------------
@pytest.mark.parametrize("direction,face", [
    ((1, 0), g.FACE_MINUS_X), ((-1, 0), g.FACE_PLUS_X),
    ((0, 1), g.FACE_MINUS_Y), ((0, -1), g.FACE_PLUS_Y),
    # The ray along -d leaves a 0.16 x 0.10 box through an x face iff |dx|/a >= |dy|/b.
    ((0.9, 0.4), g.FACE_MINUS_X), ((0.8, 0.6), g.FACE_MINUS_Y)])
def test_implied_face_is_where_the_pusher_comes_from(direction, face):
    assert g.select_face(np.array([direction], float), HALF)[0] == face


# --- the perimeter coordinate and the angle ---------------------------------------------------
def test_perimeter_runs_counter_clockwise_from_corner_c3():
    s = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 3.999999, 4.0, -0.5])
    points = g.push_contact(np.column_stack([s, 0 * s, 0 * s + 0.05]), HALF)["point"]
    expected = [(-A, B), (-A, 0), (-A, -B), (0, -B), (A, -B), (A, 0), (A, B), (0, B),
                (-A, B), (-A, B), (0, B)]
    np.testing.assert_allclose(points, expected, atol=1e-5)


@pytest.mark.parametrize("face,alpha,direction", [
    (g.FACE_MINUS_X, 0.0, (1, 0)), (g.FACE_MINUS_Y, 0.0, (0, 1)), (g.FACE_PLUS_X, 0.0, (-1, 0)),
    (g.FACE_PLUS_Y, 0.0, (0, -1)), (g.FACE_MINUS_X, math.pi / 4, (1, 1)),
    (g.FACE_MINUS_Y, -math.pi / 3, (math.sin(math.pi / 3), 0.5))])
def test_alpha_is_the_angle_off_the_inward_normal_counter_clockwise(face, alpha, direction):
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    np.testing.assert_allclose(g.push_direction([face], [alpha])[0], d, atol=1e-12)
    assert g.push_angle([face], [d])[0] == pytest.approx(alpha)


def test_paper_actions_are_general_pushes_with_the_same_meaning():
    """The first convention's [px, py, a] pushes become [s, alpha, L] and back, each at the
    same contact point along the same direction."""
    rows = np.array([[1, 0, 0.0], [1, 0, 1.0], [1, 0, 0.5], [0, 1, 0.0], [-0.3, -1, 0.7],
                     [0.9, 0.4, 0.2]])
    u = g.paper_actions(rows, 0.04, HALF)
    c = g.command_from_action(u)
    d = rows[:, :2] / np.linalg.norm(rows[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(c["direction"], d, atol=1e-9)
    np.testing.assert_allclose(c["contact"], rows[:, 2], atol=1e-8)
    np.testing.assert_array_equal(c["face"], g.select_face(d, HALF))
    np.testing.assert_allclose(c["push_length"], 0.04)
    # the documented corners: face -x runs from (-a, +b) (contact 0) to (-a, -b) (contact 1)
    p = g.push_contact(u, HALF)["point"]
    np.testing.assert_allclose(p[:4], [(-A, B), (-A, -B), (-A, 0), (-A, -B)], atol=1e-8)
    # alpha stays within 45 deg-ish of the normal: what the first convention could write
    assert np.all(np.abs(u[:, 1]) < math.atan2(A, B) + 1e-9)


def test_commands_and_actions_round_trip():
    rng = np.random.default_rng(3)
    u = np.column_stack([rng.uniform(0, 4, 200), rng.uniform(-1.4, 1.4, 200),
                         rng.uniform(0.01, 0.07, 200)])
    for row in u:
        m = fill_command(cmd(0.0, 0.0, 0.0), row)
        assert 1 <= m.face <= 4
        assert check_command(m, half_extents=HALF) == (None, "")
        np.testing.assert_allclose(command_action(m, HALF), row, atol=1e-9)


def test_centre_angle_points_the_push_at_the_centre():
    s = np.linspace(0, 3.99, 41)
    u = g.through_centre(np.column_stack([s, 0 * s, 0 * s + 0.05]), HALF)
    c = g.push_contact(u, HALF)
    cross = c["point"][:, 0] * c["direction"][:, 1] - c["point"][:, 1] * c["direction"][:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)                 # the line hits the centre
    assert np.all(np.einsum("ij,ij->i", c["point"], c["direction"]) < 0)  # ... towards it
    assert g.centre_angle([0.5], HALF)[0] == pytest.approx(0.0)


# --- the one stroke ---------------------------------------------------------------------------
def test_stroke_in_the_world_frame_of_a_rotated_box_with_the_pushers_radius():
    state = np.array([[0.7, -0.2, np.pi / 2]])
    u = [[0.5, 0.0, 0.05]]                       # face -x, centre, along +x (box frame)
    s = g.push_stroke(state, u, HALF, pusher_radius=0.01, standoff=0.02)
    # The box's x axis points along world +y; the -x face centre is at (0.7, -0.2 - a).
    np.testing.assert_allclose(s["contact"][0], [0.7, -0.2 - A], atol=1e-12)
    np.testing.assert_allclose(s["direction"][0], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(s["touch"][0], [0.7, -0.2 - A - 0.01], atol=1e-12)
    np.testing.assert_allclose(s["start"][0], [0.7, -0.2 - A - 0.03], atol=1e-12)
    np.testing.assert_allclose(s["end"][0], [0.7, -0.2 - A - 0.01 + 0.05], atol=1e-12)


def test_an_oblique_stroke_touches_at_the_contact_point():
    """The pusher's centre runs one radius outside the face, so its surface touches the face at
    the contact point whatever the angle (the models' and the executor's shared stroke; the
    first models drove the centre through the contact point, r tan(alpha) off for a round
    pusher)."""
    r = 0.01
    for alpha in (0.0, 0.6, -1.2, 1.45):
        s = g.push_stroke([[0.0, 0.0, 0.0]], [[0.3, alpha, 0.05]], HALF, r, 0.02)
        touch, contact, n = s["touch"][0], s["contact"][0], s["normal"][0]
        assert np.dot(contact - touch, n) == pytest.approx(r)      # r outside, along the normal
        assert abs(np.cross(contact - touch, n)) < 1e-12           # ... at the contact point
        # the start is clear of the face (by the standoff up to 75 deg off the normal)
        gap = np.dot(contact - s["start"][0], n) - r
        assert gap >= min(0.02, 0.02 * math.cos(alpha) / 0.25) - 1e-12
        np.testing.assert_allclose(np.linalg.norm(s["end"][0] - touch), 0.05)


def test_executor_and_engine_models_push_along_that_stroke(monkeypatch):
    """The executor's Cartesian push (push_sim.kinematics.push_waypoints) comes from
    push_stroke, and the Box2D and pybullet models drive their pushers along the same line:
    the strokes they compute touch the face where the executor's rod does (one radius outside
    the contact point), in the same direction, for the same push length."""
    from push_models import box2d_model, physics
    from push_models.io import load_forward_model
    from push_sim.kinematics import PushPlanConfig, push_waypoints
    pose, u = [0.62, -0.25, 0.4], [2.7, -0.9, 0.04]
    plan = PushPlanConfig()
    wps = push_waypoints(pose, u, [0.6, -0.2, 0.1], (0.16, 0.10, 0.08), -0.2, plan, 0.01)
    pushed = [w.position[:2] for w in wps if w.label == "push"]
    s = g.push_stroke([pose], [u], HALF, 0.01, plan.standoff)
    np.testing.assert_allclose(pushed[-1], s["end"][0], atol=1e-9)
    down = [w.position[:2] for w in wps if w.label == "descend"]
    np.testing.assert_allclose(down[-1], s["start"][0], atol=1e-9)
    # the executor's stroke in the box frame, against each engine's (seen by wrapping the
    # push_stroke each engine module calls)
    actions = np.array([u, [0.4, 1.1, 0.06], [1.5, 0.0, 0.02]])
    executor = g.push_stroke(np.zeros((3, 3)), actions, HALF, 0.01, plan.standoff)
    for module, name in ((box2d_model, "box2d"), (physics, "physics")):
        seen = []

        def spy(states, acts, half, radius, standoff, _real=g.push_stroke, _seen=seen):
            out = _real(states, acts, half, radius, standoff)
            _seen.append((np.asarray(states, float)[:, :2], out))
            return out

        monkeypatch.setattr(module, "push_stroke", spy)
        load_forward_model(name).predict_numpy(np.tile([0.62, -0.25, 0.4], (3, 1)), actions)
        origins, stroke = seen[-1]
        for key in ("touch", "end"):
            np.testing.assert_allclose(stroke[key] - origins, executor[key], atol=1e-6,
                                       err_msg=f"{name}: {key}")
        np.testing.assert_allclose(stroke["direction"], executor["direction"], atol=1e-6)


# --- the learned models' features -------------------------------------------------------------
def test_features_are_continuous_round_the_outline_and_match_in_torch():
    rng = np.random.default_rng(0)
    u = np.column_stack([rng.uniform(-2, 6, 500), rng.uniform(-1.4, 1.4, 500),
                         rng.uniform(0.01, 0.07, 500)])
    f = g.action_features(u, HALF)
    np.testing.assert_allclose(action_features_t(torch.tensor(u), HALF).numpy(), f, atol=1e-12)
    c = push_contact_t(torch.tensor(u), HALF)
    np.testing.assert_allclose(c.point.numpy(), g.push_contact(u, HALF)["point"], atol=1e-12)
    np.testing.assert_allclose(c.direction.numpy(), g.push_contact(u, HALF)["direction"],
                               atol=1e-12)
    # across the s = 4 / 0 seam (corner C3) the contact point does not jump
    seam = g.action_features([[3.9999, 0.0, 0.05], [0.0001, 0.0, 0.05]], HALF)
    assert np.linalg.norm(seam[0, :2] - seam[1, :2]) < 1e-4


# --- refusals ---------------------------------------------------------------------------------
@pytest.mark.parametrize("command,why", [
    (cmd(float("nan"), 0, 0.5), "non-finite direction_x"),
    (cmd(0, 0, 0.5), "zero push direction"),
    (cmd(1, 0, 1.5), "contact 1.5 is outside"),
    (cmd(1, 0, 0.5, length=0.0), "must be > 0"),
    (cmd(1, 0, 0.5, face=7), "face must be 0 (implied) or 1..4"),
    (cmd(-1, 0, 0.5, face=1), "180.0 deg off the inward normal of face 0"),
    (cmd(0.05, 1, 0.5, face=1), "87.1 deg off"),
])
def test_a_malformed_command_is_refused_with_its_reason(command, why):
    reason, _ = check_command(command, max_push_length=0.3, half_extents=HALF)
    assert reason is not None and why in reason, reason


def test_a_named_face_takes_pushes_the_first_convention_could_not_write():
    # 80 deg off face -x's normal: the direction implies face -y, but face -x is named
    d = g.push_direction([g.FACE_MINUS_X], [math.radians(80)])[0]
    m = cmd(d[0], d[1], 0.3, face=g.face_to_msg(g.FACE_MINUS_X))
    assert check_command(m, half_extents=HALF) == (None, "")
    u = command_action(m, HALF)
    assert u[0] == pytest.approx(0.3) and u[1] == pytest.approx(math.radians(80))
    assert g.select_face([d], HALF)[0] == g.FACE_MINUS_Y
    note = check_command(cmd(2.0, 0, 0.5), half_extents=HALF)[1]
    assert note == "direction normalised from length 2.000"


# --- frames -----------------------------------------------------------------------------------
def test_wrap_angle_range_and_pi():
    assert g.wrap_angle(np.pi) == pytest.approx(np.pi)
    assert g.wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert g.wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    w = g.wrap_angle(np.linspace(-20, 20, 1001))
    assert np.all(w > -np.pi) and np.all(w <= np.pi)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       st.lists(st.floats(-0.2, 0.2), min_size=2, max_size=2), st.floats(-3, 3))
def test_delta_roundtrip(before, dxy, dth):
    before = np.array([before])
    delta = np.array([[dxy[0], dxy[1], dth]])
    after = g.apply_delta_box(before, delta)
    back = g.state_delta_box(before, after)
    np.testing.assert_allclose(back[:, :2], delta[:, :2], atol=1e-9)
    assert abs(g.wrap_angle(back[0, 2] - dth)) < 1e-9
