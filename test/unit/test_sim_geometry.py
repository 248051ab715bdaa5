"""Unit tests of push_common.geometry: the action convention shared by executor and models."""
import math

import numpy as np
import pytest

from push_common.geometry import (
    FACE_MINUS_X,
    FACE_MINUS_Y,
    FACE_PLUS_X,
    FACE_PLUS_Y,
    apply_delta_box,
    contact_point_box,
    push_stroke_world,
    select_face,
    state_delta_box,
    wrap_angle,
)

HALF = (0.08, 0.05)


@pytest.mark.parametrize("direction, face", [((1, 0), FACE_MINUS_X), ((-1, 0), FACE_PLUS_X),
                                             ((0, 1), FACE_MINUS_Y), ((0, -1), FACE_PLUS_Y),
                                             ((1, 0.6), FACE_MINUS_X), ((0.6, 1), FACE_MINUS_Y)])
def test_face_is_where_the_pusher_comes_from(direction, face):
    assert select_face([direction], HALF)[0] == face


def test_contact_runs_counter_clockwise():
    points, _ = contact_point_box([[1, 0, 0.0], [1, 0, 1.0], [1, 0, 0.5], [0, 1, 0.0]], HALF)
    assert points[0] == pytest.approx([-0.08, 0.05])
    assert points[1] == pytest.approx([-0.08, -0.05])
    assert points[2] == pytest.approx([-0.08, 0.0])
    assert points[3] == pytest.approx([-0.08, -0.05])


def test_stroke_in_world_frame():
    state = [[0.6, -0.2, math.pi / 2]]
    s = push_stroke_world(state, [[2.0, 0.0, 0.5]], HALF, 0.05, standoff=0.02)
    assert s["direction"][0] == pytest.approx([0.0, 1.0], abs=1e-12)  # normalised and rotated
    assert s["contact"][0] == pytest.approx([0.6, -0.28], abs=1e-12)
    assert s["start"][0] == pytest.approx([0.6, -0.30], abs=1e-12)
    assert s["end"][0] == pytest.approx([0.6, -0.23], abs=1e-12)


def test_delta_round_trip_and_wrap():
    rng = np.random.default_rng(0)
    before = np.column_stack([rng.uniform(0.5, 0.8, 20), rng.uniform(-0.5, 0, 20),
                              rng.uniform(-math.pi, math.pi, 20)])
    delta = rng.normal(0, [0.03, 0.03, 0.5], (20, 3))
    after = apply_delta_box(before, delta)
    expected = np.column_stack([delta[:, :2], wrap_angle(delta[:, 2])])
    assert state_delta_box(before, after) == pytest.approx(expected, abs=1e-12)
    assert wrap_angle(math.pi) == math.pi and wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
