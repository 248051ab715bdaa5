"""Planar push geometry shared by the executor, the physics model and the data pipeline (pure).

Conventions (REP-103): metres, radians, right-handed, z up. A box pose is ``[x, y, theta]`` in the
world frame with theta the yaw, wrapped to (-pi, pi]. The box frame has its origin at the box
centre, x along the box's ``size_x`` side and y along its ``size_y`` side.

An action is ``[direction_x, direction_y, contact]`` in the box frame (msg_docs/PushCommand.md):

* The pushed face is the one that the ray from the box centre along ``-direction`` leaves the
  box through, i.e. the face the pusher comes from. For a direction along +x that is the face
  ``x = -size_x / 2``.
* ``contact`` runs along that face from one corner (0) to the other (1) in the counter-clockwise
  sense of the box outline seen from above: on the face ``x = -a`` contact 0 is ``(-a, +b)`` and
  contact 1 is ``(-a, -b)``; on ``y = -b`` it runs from ``(-a, -b)`` to ``(+a, -b)``; on ``x = +a``
  from ``(+a, -b)`` to ``(+a, +b)``; on ``y = +b`` from ``(+a, +b)`` to ``(-a, +b)``.

Shapes: N rows; states [N, 3], actions [N, 3].
"""
from __future__ import annotations

import math

import numpy as np

# Face indices, counter-clockwise from the -x face.
FACE_MINUS_X, FACE_MINUS_Y, FACE_PLUS_X, FACE_PLUS_Y = 0, 1, 2, 3
FACE_NAMES = ("-x", "-y", "+x", "+y")


def wrap_angle(theta):
    """Wrap angles to (-pi, pi]. Works on scalars and arrays."""
    wrapped = np.mod(np.asarray(theta, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    # np.mod maps +pi to -pi; the convention keeps +pi.
    wrapped = np.where(wrapped == -np.pi, np.pi, wrapped)
    return wrapped if wrapped.ndim else float(wrapped)


def rotation(theta):
    """2-D rotation matrices for angles ``theta`` [...] -> [..., 2, 2]."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def select_face(direction, half_extents):
    """Index of the pushed face for each direction.

    Args:
        direction: [N, 2] push directions in the box frame (need not be unit length, not zero).
        half_extents: (a, b), half of the box's size_x and size_y, metres.
    Returns:
        [N] int array of FACE_* indices.
    """
    d = np.atleast_2d(np.asarray(direction, dtype=float))
    a, b = half_extents
    # The ray from the centre along -d leaves through an x face when |d_x| / a >= |d_y| / b.
    through_x = np.abs(d[:, 0]) * b >= np.abs(d[:, 1]) * a
    face = np.where(through_x,
                    np.where(d[:, 0] >= 0.0, FACE_MINUS_X, FACE_PLUS_X),
                    np.where(d[:, 1] >= 0.0, FACE_MINUS_Y, FACE_PLUS_Y))
    return face


def face_corners(face, half_extents):
    """Corner 0 and corner 1 of each face in the box frame: ([N, 2], [N, 2])."""
    a, b = half_extents
    c0 = np.array([[-a, b], [-a, -b], [a, -b], [a, b]])
    c1 = np.array([[-a, -b], [a, -b], [a, b], [-a, b]])
    face = np.asarray(face)
    return c0[face], c1[face]


def contact_point_box(actions, half_extents):
    """Contact points on the box outline, in the box frame.

    Args:
        actions: [N, 3] rows (direction_x, direction_y, contact).
        half_extents: (a, b) metres.
    Returns:
        points [N, 2] metres (box frame), faces [N].
    """
    u = np.atleast_2d(np.asarray(actions, dtype=float))
    face = select_face(u[:, :2], half_extents)
    c0, c1 = face_corners(face, half_extents)
    t = np.clip(u[:, 2:3], 0.0, 1.0)
    return c0 + t * (c1 - c0), face


def centre_contact(direction, half_extents) -> np.ndarray:
    """Contact parameters [N] whose push line passes through the box centre.

    The pusher moving along box-frame ``direction`` [N, 2] (or [2]) touches the face that the
    ray from the centre along ``-direction`` leaves through (:func:`select_face`), at the point
    where that ray leaves: the push then points at the centre of the box, its nominal centre of
    rotation, and a box on uniform friction does not turn.
    """
    d = np.atleast_2d(np.asarray(direction, dtype=float))
    a, b = half_extents
    with np.errstate(divide="ignore"):
        scale = np.minimum(np.where(d[:, 0] != 0, a / np.abs(d[:, 0]), np.inf),
                           np.where(d[:, 1] != 0, b / np.abs(d[:, 1]), np.inf))
    point = -d * scale[:, None]
    c0, c1 = face_corners(select_face(d, half_extents), half_extents)
    edge = c1 - c0
    t = np.einsum("ij,ij->i", point - c0, edge) / np.einsum("ij,ij->i", edge, edge)
    return np.clip(t, 0.0, 1.0)


def box_to_world(states, points_box):
    """Transform points [N, 2] from the box frame of ``states`` [N, 3] to the world frame."""
    s = np.atleast_2d(np.asarray(states, dtype=float))
    p = np.atleast_2d(np.asarray(points_box, dtype=float))
    R = rotation(s[:, 2])
    return s[:, :2] + np.einsum("nij,nj->ni", R, p)


def direction_to_world(states, direction_box):
    """Rotate box-frame directions [N, 2] into the world frame."""
    s = np.atleast_2d(np.asarray(states, dtype=float))
    R = rotation(s[:, 2])
    return np.einsum("nij,nj->ni", R, np.atleast_2d(direction_box))


def push_stroke_world(states, actions, half_extents, push_length, standoff=0.02):
    """Where the pusher starts, touches and ends, in the world frame.

    The pusher (a point) approaches along the push direction: it starts ``standoff`` metres
    before the contact point, touches the box at the contact point and moves ``push_length``
    metres further along the direction.

    Returns:
        dict of [N, 2] arrays ``start``, ``contact``, ``end`` and [N, 2] unit ``direction``
        (all world frame, metres) and [N] ``face``.
    """
    u = np.atleast_2d(np.asarray(actions, dtype=float))
    d = u[:, :2] / np.linalg.norm(u[:, :2], axis=1, keepdims=True)
    p_box, face = contact_point_box(np.column_stack([d, u[:, 2]]), half_extents)
    contact = box_to_world(states, p_box)
    d_world = direction_to_world(states, d)
    return {
        "start": contact - standoff * d_world,
        "contact": contact,
        "end": contact + push_length * d_world,
        "direction": d_world,
        "face": face,
    }


def state_delta_box(before, after):
    """The change from ``before`` to ``after`` [N, 3], expressed in the box frame of ``before``.

    Returns [N, 3]: (dx, dy) in metres along the box axes at ``before``, dtheta in radians
    wrapped to (-pi, pi]. This is the forward models' regression target.
    """
    b = np.atleast_2d(np.asarray(before, dtype=float))
    a = np.atleast_2d(np.asarray(after, dtype=float))
    R_T = np.swapaxes(rotation(b[:, 2]), -1, -2)
    dxy = np.einsum("nij,nj->ni", R_T, a[:, :2] - b[:, :2])
    return np.column_stack([dxy, wrap_angle(a[:, 2] - b[:, 2])])


def apply_delta_box(before, delta):
    """Inverse of :func:`state_delta_box`: the state after applying box-frame ``delta`` [N, 3]."""
    b = np.atleast_2d(np.asarray(before, dtype=float))
    d = np.atleast_2d(np.asarray(delta, dtype=float))
    xy = b[:, :2] + np.einsum("nij,nj->ni", rotation(b[:, 2]), d[:, :2])
    return np.column_stack([xy, wrap_angle(b[:, 2] + d[:, 2])])


def yaw_from_quaternion(q) -> float:
    """Yaw (rad, about +z) of an (x, y, z, w) quaternion, wrapped to (-pi, pi]."""
    x, y, z, w = (float(v) for v in q)
    return float(wrap_angle(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))))
