"""PushCommand <-> action: the one place that reads and writes a command's push fields (pure).

A PushCommand (push_interfaces/msg/PushCommand; any object with the fields ``face``,
``direction_x``, ``direction_y``, ``contact``, ``push_length``: a live rclpy message or one
decoded from a bag) carries a push as the executor runs it; an action ``u = [s, alpha, L]`` is
how the models and the planner see it (push_common.geometry). A command whose ``face`` is
FACE_IMPLIED (0, the first convention of the message, and what every bag recorded before the
field existed decodes to) names its face through its direction (geometry.select_face).

:func:`check_command` says why a command is refused (the executor's STATUS_INVALID_COMMAND and
the data set's ``invalid_command``): a non-finite value, a zero direction, a face outside 0..4, a
contact outside [0, 1], a length <= 0 (or above a maximum), a direction that does not point into
its face (more than ``max_angle`` off the inward normal).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from push_common.geometry import (
    FACE_IMPLIED,
    MAX_PUSH_ANGLE,
    action_from_command,
    command_from_action,
    face_from_msg,
    face_to_msg,
    push_angle,
    select_face,
)

#: PushCommand.face of a command that names no face.
MSG_FACE_IMPLIED = 0


def command_face(cmd) -> int:
    """The face index (0..3, or FACE_IMPLIED) of a command; a message without the field (a
    bag recorded before it existed) is implied."""
    return face_from_msg(getattr(cmd, "face", MSG_FACE_IMPLIED))


def check_command(cmd, max_push_length: Optional[float] = None,
                  max_angle: float = MAX_PUSH_ANGLE,
                  half_extents: Optional[tuple] = None) -> tuple[Optional[str], str]:
    """(why ``cmd`` is refused, or None; a note for the result, e.g. a normalised direction).

    ``half_extents`` (a, b) is needed only to check the angle of an implied-face command (whose
    face follows from the direction, so it always points into it).
    """
    values = {"direction_x": cmd.direction_x, "direction_y": cmd.direction_y,
              "contact": cmd.contact, "push_length": cmd.push_length}
    bad = [k for k, v in values.items() if not math.isfinite(v)]
    if bad:
        return f"non-finite {', '.join(f'{k}={values[k]!r}' for k in bad)}", ""
    try:
        face = command_face(cmd)
    except ValueError as exc:
        return str(exc), ""
    norm = math.hypot(cmd.direction_x, cmd.direction_y)
    if norm < 1e-9:
        return f"zero push direction ({cmd.direction_x!r}, {cmd.direction_y!r})", ""
    if not 0.0 <= cmd.contact <= 1.0:
        return f"contact {cmd.contact!r} is outside [0, 1]", ""
    if not cmd.push_length > 0.0:
        return f"push_length {cmd.push_length!r} m must be > 0", ""
    if max_push_length is not None and cmd.push_length > max_push_length:
        return (f"push_length {cmd.push_length:.3f} m exceeds max_push_length "
                f"{max_push_length:.3f} m", "")
    d = np.array([[cmd.direction_x, cmd.direction_y]])
    if face == FACE_IMPLIED and half_extents is not None:
        face = int(select_face(d, half_extents)[0])
    if face != FACE_IMPLIED:
        alpha = float(push_angle([face], d)[0])
        if abs(alpha) > max_angle + 1e-9:
            return (f"direction ({cmd.direction_x:.3f}, {cmd.direction_y:.3f}) is "
                    f"{math.degrees(alpha):.1f} deg off the inward normal of face {face} "
                    f"(at most {math.degrees(max_angle):.1f} deg: it must push into the face)",
                    "")
    note = f"direction normalised from length {norm:.3f}" if abs(norm - 1.0) > 1e-6 else ""
    return None, note


def command_action(cmd, half_extents) -> np.ndarray:
    """The action [3] (s, alpha, L) of a valid command (:func:`check_command`); an implied face
    follows from the direction and the box's ``half_extents`` (a, b)."""
    d = np.array([[cmd.direction_x, cmd.direction_y]], dtype=float)
    return action_from_command(d, [cmd.contact], [cmd.push_length], command_face(cmd),
                               half_extents)[0]


def fill_command(cmd, action):
    """Set ``cmd``'s face, direction, contact and length from an action [3] (s, alpha, L);
    returns ``cmd``. The face is always named (never implied)."""
    fields = command_from_action(np.asarray(action, dtype=float).reshape(1, 3))
    cmd.face = face_to_msg(int(fields["face"][0]))
    cmd.direction_x = float(fields["direction"][0, 0])
    cmd.direction_y = float(fields["direction"][0, 1])
    cmd.contact = float(fields["contact"][0])
    cmd.push_length = float(fields["push_length"][0])
    return cmd
