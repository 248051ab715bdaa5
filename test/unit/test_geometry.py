"""Push geometry: face selection, contact corners, frames and angle wrapping."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from push_common import geometry as g

HALF = (0.08, 0.05)


def test_wrap_angle_range_and_pi():
    assert g.wrap_angle(np.pi) == pytest.approx(np.pi)
    assert g.wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert g.wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    w = g.wrap_angle(np.linspace(-20, 20, 1001))
    assert np.all(w > -np.pi) and np.all(w <= np.pi)


@pytest.mark.parametrize("direction,face", [
    ((1, 0), g.FACE_MINUS_X), ((-1, 0), g.FACE_PLUS_X),
    ((0, 1), g.FACE_MINUS_Y), ((0, -1), g.FACE_PLUS_Y),
    # The ray along -d leaves a 0.16 x 0.10 box through an x face iff |dx|/a >= |dy|/b.
    ((0.9, 0.4), g.FACE_MINUS_X), ((0.8, 0.6), g.FACE_MINUS_Y)])
def test_select_face(direction, face):
    assert g.select_face(np.array([direction], float), HALF)[0] == face


def test_contact_corners_follow_the_documented_convention():
    a, b = HALF
    p0, _ = g.contact_point_box([[1, 0, 0.0]], HALF)
    p1, _ = g.contact_point_box([[1, 0, 1.0]], HALF)
    pm, _ = g.contact_point_box([[1, 0, 0.5]], HALF)
    np.testing.assert_allclose(p0[0], [-a, b])
    np.testing.assert_allclose(p1[0], [-a, -b])
    np.testing.assert_allclose(pm[0], [-a, 0.0])
    q0, _ = g.contact_point_box([[0, 1, 0.0]], HALF)
    np.testing.assert_allclose(q0[0], [-a, -b])


def test_push_stroke_in_world_frame_of_a_rotated_box():
    state = np.array([[0.7, -0.2, np.pi / 2]])
    stroke = g.push_stroke_world(state, [[2.0, 0.0, 0.5]], HALF, push_length=0.05, standoff=0.02)
    # The box's x axis points along world +y; the -x face centre is at (0.7, -0.2 - a).
    np.testing.assert_allclose(stroke["contact"][0], [0.7, -0.2 - HALF[0]], atol=1e-12)
    np.testing.assert_allclose(stroke["direction"][0], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(stroke["end"][0], [0.7, -0.2 - HALF[0] + 0.05], atol=1e-12)
    np.testing.assert_allclose(stroke["start"][0], [0.7, -0.2 - HALF[0] - 0.02], atol=1e-12)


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
