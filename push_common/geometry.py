"""Planar push geometry shared by the executor, every forward model and the data pipeline (pure).

Conventions (REP-103): metres, radians, right-handed, z up. A box pose is ``[x, y, theta]`` in the
world frame with theta the yaw, wrapped to (-pi, pi]. The box frame has its origin at the box
centre, x along the box's ``size_x`` side and y along its ``size_y`` side; half sizes (a, b).

**The general point push.** A push is a straight stroke of a round pusher against one face of
the box. An action is ``u = [s, alpha, L]`` (msg_docs/PushCommand.md, msg_docs/conventions.md):

* ``s``, the perimeter coordinate: ``s = face + contact`` with ``face`` in 0..3 (FACE_MINUS_X,
  FACE_MINUS_Y, FACE_PLUS_X, FACE_PLUS_Y) and ``contact`` in [0, 1) along that face in the
  counter-clockwise sense of the outline seen from above. s runs once round the box from corner
  C3 (-a, +b): face -x from C3 to C0 (-a, -b), face -y from C0 to C1 (+a, -b), face +x from C1 to
  C2 (+a, +b), face +y from C2 back to C3. Any real s is taken modulo 4.
* ``alpha``, the push direction's angle from the face's **inward** normal, counter-clockwise
  positive (rad). The pusher can push into the face for |alpha| < pi / 2; the executor takes
  |alpha| <= MAX_PUSH_ANGLE (85 deg).
* ``L``, the push length: how far the pusher's centre travels after it touches the face (m > 0).

The paper's action ``[px, py, a]`` (a direction and a contact position, the face implied by the
direction) is the special case that the old PushCommand convention wrote:
:func:`action_from_command` turns such a command (``face = FACE_IMPLIED``) into ``u``, and
:func:`command_from_action` gives a command's fields for any ``u``.

**Where the pusher is** (:func:`push_stroke`, the one geometry function that the executor, the
Box2D, pybullet and analytic models all use): a pusher of radius r touches the face at the
contact point when its centre is r outside it along the face normal (a round tip on a flat face
touches at the projection of its centre). The centre starts ``standoff`` / max(cos alpha, 0.25)
before that touch position along the direction (``standoff`` clear of the face for |alpha| up
to 75 deg), touches, and travels L further along the direction.

**Learned models' features** (:func:`action_features`): ``[cx, cy, dx, dy, L]``, the contact
point (box frame, m), the unit push direction (box frame) and the length: continuous round the
whole outline, which s is not at its wrap.

Shapes: N rows; states [N, 3], actions [N, 3].
"""
from __future__ import annotations

import math

import numpy as np

# Face indices, counter-clockwise from the -x face.
FACE_MINUS_X, FACE_MINUS_Y, FACE_PLUS_X, FACE_PLUS_Y = 0, 1, 2, 3
FACE_NAMES = ("-x", "-y", "+x", "+y")
#: The face index meaning "the face the direction implies" (the first PushCommand convention,
#: :func:`select_face`). In the message, ``PushCommand.face`` is the face index + 1 and 0
#: (FACE_IMPLIED there) is implied: :func:`face_to_msg`, :func:`face_from_msg`.
FACE_IMPLIED = -1
#: The largest angle between a push and the face's inward normal the executor accepts (rad).
MAX_PUSH_ANGLE = math.radians(85.0)
#: Inward normals of the faces (box frame): the direction of a push at alpha = 0.
INWARD_NORMALS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
#: Perimeter coordinate length (4 faces of length 1 each).
PERIMETER = 4.0
#: The largest contact an action holds (contact 1.0 is stored as this, on the same face).
CONTACT_MAX = 1.0 - 1e-9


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


# --- the general point push ------------------------------------------------------------------
def _rows(actions) -> np.ndarray:
    u = np.atleast_2d(np.asarray(actions, dtype=float))
    if u.shape[-1] != 3:
        raise ValueError(f"actions must be [N, 3] rows (s, alpha, L), got shape {u.shape}")
    return u


def face_to_msg(face) -> int:
    """A face index (0..3, or FACE_IMPLIED) -> PushCommand.face (1..4, or 0)."""
    return int(face) + 1


def face_from_msg(face) -> int:
    """PushCommand.face (0: implied, 1..4) -> a face index (FACE_IMPLIED, 0..3); ValueError
    for any other value."""
    f = int(face)
    if not 0 <= f <= 4:
        raise ValueError(f"PushCommand.face must be 0 (implied) or 1..4, got {f}")
    return f - 1


def split_perimeter(s):
    """Perimeter coordinates [N] (any real, taken modulo 4) -> (face [N] int, contact [N] in
    [0, 1))."""
    s4 = np.mod(np.asarray(s, dtype=float), PERIMETER)
    face = np.minimum(np.floor(s4), 3.0)
    return face.astype(int), s4 - face


def perimeter(face, contact) -> np.ndarray:
    """(face [N] in 0..3, contact [N] in [0, 1]) -> perimeter coordinate s [N] in [0, 4)."""
    return np.mod(np.asarray(face, dtype=float) + np.asarray(contact, dtype=float), PERIMETER)


def push_direction(face, alpha) -> np.ndarray:
    """Box-frame unit directions [N, 2] of pushes at ``alpha`` [N] from ``face``'s inward
    normal (counter-clockwise positive)."""
    n = INWARD_NORMALS[np.asarray(face, dtype=int)]
    c, s = np.cos(alpha), np.sin(alpha)
    return np.stack([c * n[..., 0] - s * n[..., 1], s * n[..., 0] + c * n[..., 1]], -1)


def push_angle(face, direction) -> np.ndarray:
    """The angle [N] (rad, in (-pi, pi]) of box-frame ``direction`` [N, 2] (any length > 0) from
    ``face``'s inward normal, counter-clockwise positive."""
    d = np.atleast_2d(np.asarray(direction, dtype=float))
    n = INWARD_NORMALS[np.asarray(face, dtype=int)].reshape(-1, 2)
    return np.arctan2(n[:, 0] * d[:, 1] - n[:, 1] * d[:, 0], n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1])


def face_point(face, contact, half_extents) -> np.ndarray:
    """Points [N, 2] (box frame, m) at ``contact`` along ``face`` (0: its first corner)."""
    c0, c1 = face_corners(np.asarray(face, dtype=int), half_extents)
    t = np.asarray(contact, dtype=float)[..., None]
    return c0 + t * (c1 - c0)


def action_from_command(direction, contact, push_length, face=FACE_IMPLIED,
                        half_extents=None) -> np.ndarray:
    """A PushCommand's fields -> actions [N, 3] (s, alpha, L).

    Args:
        direction: [N, 2] box-frame push directions (length > 0; not normalised in place).
        contact: [N] in [0, 1] along the face.
        push_length: [N] (or scalar) metres.
        face: [N] (or scalar) face index, or FACE_IMPLIED (-1): the face the direction implies
            (:func:`select_face`, which needs ``half_extents``), the old convention.
        half_extents: (a, b) of the box, m; needed only for implied faces.
    """
    d = np.atleast_2d(np.asarray(direction, dtype=float))
    n = len(d)
    face = np.broadcast_to(np.asarray(face, dtype=int), (n,)).copy()
    implied = face == FACE_IMPLIED
    if implied.any():
        if half_extents is None:
            raise ValueError("a command with an implied face (-1) needs the box's half extents")
        face[implied] = select_face(d[implied], half_extents)
    if ((face < 0) | (face > 3)).any():
        raise ValueError(f"face must be -1 (implied) or 0..3, got {sorted(set(face.tolist()))}")
    contact = np.broadcast_to(np.asarray(contact, dtype=float), (n,))
    length = np.broadcast_to(np.asarray(push_length, dtype=float), (n,))
    # contact 1.0 is the face's last corner (the next face's contact 0); it stays on its own
    # face, whose normal alpha is measured from
    s = face + np.minimum(contact, CONTACT_MAX)
    return np.column_stack([s, push_angle(face, d), length])


def paper_actions(rows, push_length, half_extents) -> np.ndarray:
    """The paper's actions ``[px, py, a]`` [N, 3] (a direction and a contact position on the
    face the direction implies: the first PushCommand convention) of length ``push_length``
    [N] (or a scalar) -> general pushes [N, 3] (s, alpha, L)."""
    u = _rows(rows)
    return action_from_command(u[:, :2], u[:, 2], push_length, FACE_IMPLIED, half_extents)


def command_from_action(actions) -> dict:
    """Actions [N, 3] (s, alpha, L) -> a PushCommand's fields: ``face`` [N] int, ``contact``
    [N], ``direction`` [N, 2] unit (box frame), ``push_length`` [N]."""
    u = _rows(actions)
    face, contact = split_perimeter(u[:, 0])
    return {"face": face, "contact": contact, "direction": push_direction(face, u[:, 1]),
            "push_length": u[:, 2].copy()}


def push_contact(actions, half_extents) -> dict:
    """Where each push touches the box, in the box frame: ``point`` [N, 2] (m) on the face,
    ``normal`` [N, 2] (inward unit normal of the face), ``direction`` [N, 2] (unit), ``face``
    [N], ``contact`` [N], ``alpha`` [N], ``length`` [N]."""
    u = _rows(actions)
    face, contact = split_perimeter(u[:, 0])
    return {"point": face_point(face, contact, half_extents), "normal": INWARD_NORMALS[face],
            "direction": push_direction(face, u[:, 1]), "face": face, "contact": contact,
            "alpha": u[:, 1].copy(), "length": u[:, 2].copy()}


def action_features(actions, half_extents) -> np.ndarray:
    """[N, 5] learned models' action features ``[cx, cy, dx, dy, L]`` (module docstring)."""
    c = push_contact(actions, half_extents)
    return np.column_stack([c["point"], c["direction"], c["length"]])


def centre_angle(s, half_extents) -> np.ndarray:
    """alpha [N] of the push from perimeter coordinate ``s`` [N] whose line passes through the
    box centre (its nominal centre of rotation: a box on uniform friction does not turn)."""
    face, contact = split_perimeter(s)
    p = face_point(face, contact, half_extents)
    return push_angle(face, -p)


def through_centre(actions, half_extents) -> np.ndarray:
    """A copy of ``actions`` [N, 3] with each alpha replaced by :func:`centre_angle` of its s."""
    u = _rows(actions).copy()
    u[:, 1] = centre_angle(u[:, 0], half_extents)
    return u


def push_stroke(states, actions, half_extents, pusher_radius: float = 0.0,
                standoff: float = 0.02) -> dict:
    """Where the pusher's centre starts, touches and ends, in the world frame (module
    docstring): the one geometry function of every push.

    Args:
        states: [N, 3] box poses (world). actions: [N, 3] (s, alpha, L).
        half_extents: (a, b) m. pusher_radius: m (>= 0). standoff: m, the clearance before
            the touch.
    Returns:
        dict of world-frame [N, 2] arrays ``start``, ``touch`` (the pusher centre when it
        touches), ``end``, ``contact`` (the touched point on the face), ``direction`` (unit),
        ``normal`` (inward), and [N] ``face``, ``contact_param``, ``alpha``, ``length``.
    """
    s = np.atleast_2d(np.asarray(states, dtype=float))
    c = push_contact(actions, half_extents)
    touch_box = c["point"] - float(pusher_radius) * c["normal"]
    back = float(standoff) / np.maximum(np.cos(c["alpha"]), 0.25)
    touch = box_to_world(s, touch_box)
    d_world = direction_to_world(s, c["direction"])
    return {
        "start": touch - back[:, None] * d_world,
        "touch": touch,
        "end": touch + c["length"][:, None] * d_world,
        "contact": box_to_world(s, c["point"]),
        "direction": d_world,
        "normal": direction_to_world(s, c["normal"]),
        "face": c["face"],
        "contact_param": c["contact"],
        "alpha": c["alpha"],
        "length": c["length"],
    }
