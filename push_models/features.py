"""The general point push in torch: the counterpart of push_common.geometry's action functions
on the forward models' hot paths (pure: torch only, vectorised over N rows, no Python loop).

An action is ``u = [s, alpha, L]`` (push_common.geometry): perimeter coordinate (any real,
taken modulo 4), the angle from the face's inward normal (counter-clockwise, rad) and the push
length (m). Each function here returns the same numbers as its numpy namesake in
push_common.geometry (test/unit/test_push_geometry.py checks them against each other).

Shapes: N rows; actions [N, 3]; half extents (a, b) in metres.
"""
from __future__ import annotations

from typing import NamedTuple

import torch

from push_common.geometry import INWARD_NORMALS, PERIMETER

# Corner 0 of each face and the face's unit direction from corner 0 to corner 1, in units of
# the half extents (a, b): face -x runs from (-a, +b) to (-a, -b), and so on (geometry).
_CORNER0 = ((-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (1.0, 1.0))
_ALONG = ((0.0, -2.0), (2.0, 0.0), (0.0, 2.0), (-2.0, 0.0))


class Contact(NamedTuple):
    """Where pushes touch the box (box frame): ``point`` [N, 2] m, ``normal`` [N, 2] inward
    unit normal, ``tangent`` [N, 2] unit vector from the face's corner 0 to its corner 1,
    ``direction`` [N, 2] unit push direction, ``face`` [N] long, ``contact`` [N] in [0, 1),
    ``half_length`` [N] half the face's length (m), ``length`` [N] push length (m)."""

    point: torch.Tensor
    normal: torch.Tensor
    tangent: torch.Tensor
    direction: torch.Tensor
    face: torch.Tensor
    contact: torch.Tensor
    half_length: torch.Tensor
    length: torch.Tensor


_TABLES: dict = {}


def _tables(like: torch.Tensor, half_extents):
    """Per (dtype, device, box): corner 0 of each face [4, 2], corner 0 -> corner 1 [4, 2],
    inward normals [4, 2] (constant tensors: building them per call would cost more than the
    arithmetic on the MPPI path)."""
    key = (like.dtype, like.device, float(half_extents[0]), float(half_extents[1]))
    t = _TABLES.get(key)
    if t is None:
        ab = torch.tensor(key[2:], dtype=like.dtype, device=like.device)
        t = _TABLES[key] = (torch.tensor(_CORNER0, dtype=like.dtype, device=like.device) * ab,
                            torch.tensor(_ALONG, dtype=like.dtype, device=like.device) * ab,
                            torch.tensor(INWARD_NORMALS.tolist(), dtype=like.dtype,
                                         device=like.device))
    return t


def split_perimeter_t(s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """s [N] -> (face [N] long in 0..3, contact [N] in [0, 1))."""
    s4 = torch.remainder(s, PERIMETER)
    face = torch.floor(s4).clamp_(max=3.0)
    return face.long(), s4 - face


def push_contact_t(actions: torch.Tensor, half_extents) -> Contact:
    """push_common.geometry.push_contact in torch: where each push touches, box frame."""
    face, contact = split_perimeter_t(actions[:, 0])
    corner0, along_all, normals = _tables(actions, half_extents)
    along = along_all[face]                                          # corner 0 -> corner 1
    point = corner0[face] + contact.unsqueeze(-1) * along
    normal = normals[face]
    face_len = torch.linalg.vector_norm(along, dim=-1)
    tangent = along / face_len.unsqueeze(-1)
    c, s = torch.cos(actions[:, 1]), torch.sin(actions[:, 1])
    direction = torch.stack((c * normal[:, 0] - s * normal[:, 1],
                             s * normal[:, 0] + c * normal[:, 1]), -1)
    return Contact(point, normal, tangent, direction, face, contact, 0.5 * face_len,
                   actions[:, 2])


def action_features_t(actions: torch.Tensor, half_extents) -> torch.Tensor:
    """[N, 5] ``[cx, cy, dx, dy, L]``: push_common.geometry.action_features in torch (the lean
    path of the learned models' predictions)."""
    s4 = torch.remainder(actions[:, 0], PERIMETER)
    face_f = s4.floor().clamp_(max=3.0)
    face = face_f.long()
    corner0, along, normals = _tables(actions, half_extents)
    point = torch.addcmul(corner0[face], (s4 - face_f).unsqueeze(-1), along[face])
    n = normals[face]
    c, s = torch.cos(actions[:, 1:2]), torch.sin(actions[:, 1:2])
    # R(alpha) n = (c nx - s ny, s nx + c ny): with n.flip = (ny, nx) and sign (-1, +1)
    direction = torch.addcmul(c * n, s * n.flip(-1), _sign(actions))
    return torch.cat((point, direction, actions[:, 2:3]), -1)


_SIGNS: dict = {}


def _sign(like: torch.Tensor) -> torch.Tensor:
    key = (like.dtype, like.device)
    t = _SIGNS.get(key)
    if t is None:
        t = _SIGNS[key] = torch.tensor([-1.0, 1.0], dtype=like.dtype, device=like.device)
    return t


def yaw_harmonics_t(theta: torch.Tensor, harmonics) -> torch.Tensor:
    """[N, 2 H] ``[sin k1 theta, cos k1 theta, sin k2 theta, ...]`` of the box's world yaw for
    the H frequencies ``harmonics`` (integers; [N, 0] for none)."""
    k = torch.tensor([float(h) for h in harmonics], dtype=theta.dtype, device=theta.device)
    a = theta.unsqueeze(-1) * k                                          # [N, H]
    return torch.stack((torch.sin(a), torch.cos(a)), -1).reshape(theta.shape[0], -1)


def model_inputs_t(states: torch.Tensor, actions: torch.Tensor, half_extents,
                   harmonics=()) -> torch.Tensor:
    """[N, 8 + 2 H] a learned model's inputs ``[x, y, theta, cx, cy, dx, dy, L]``, then the
    ``harmonics``' sines and cosines of theta (:func:`yaw_harmonics_t`; none by default)."""
    out = torch.cat((states, action_features_t(actions, half_extents)), -1)
    if len(harmonics):
        out = torch.cat((out, yaw_harmonics_t(states[:, 2], harmonics)), -1)
    return out
