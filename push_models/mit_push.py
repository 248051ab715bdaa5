"""Real pushes from the MIT Push dataset into this project's own bags (pure: no rclpy).

    push_dataset import-mit DIR_OR_FILE... --out BAG [--box-size SX SY] [--pusher-radius R]
                            [--storage mcap|sqlite3]
    python -m push_models.mit_push DIR_OR_FILE... --out BAG ...      (the same)

The MIT Push dataset (Yu, Bauza, Fazeli, Rodriguez, "More than a Million Ways to Be Pushed",
IROS 2016) records an ABB robot pushing objects with a round steel rod, tracked by motion
capture. One JSON file is one trial, one straight push; its name says what was commanded:
``motion_surface=<surface>_shape=<shape>_a=<accel>_v=<speed mm/s>_i=<side>_s=<pos>_t=<angle>``
``.json``. Keys ``tip_pose`` [n, 4], ``object_pose`` [m, 4] and ``ft_wrench`` [k, 4], rows
``[t (s, Unix), x (m), y (m), theta (rad)]`` (``ft_wrench``: ``[t, fx, fy, torque]``, N, N m),
world frame of the motion capture, x and y in the table plane.

**How a trial becomes a push** (:func:`trial_push`), every number measured from the samples:

* The object's yaw is unwrapped over the trial (np.unwrap: a trial may cross +-pi). Its samples
  are kept in recorded order: their time stamps jitter (in every trial some samples are stamped
  up to 20 ms late, after the next ones), so each time is lowered to the earliest time at or
  after it before it is used; a sample stamped more than ``MAX_TIME_AHEAD`` late is refused.
* **Start pose**: the object moves at the first sample whose displacement from the first pose
  exceeds ``MOVE_DISTANCE`` (0.5 mm) or ``MOVE_ANGLE`` (0.5 deg) and stays beyond on the next
  sample (a lone outlier does not count); the start pose is the median of the samples before
  that (the rest pose), stamped with the time of the last of them.
* **End pose**: the median of the samples after the last one farther than those thresholds
  from the median of the final ``REST_SAMPLES`` samples (the final rest); at least
  ``REST_SAMPLES`` samples must have settled, else the trial is refused (still moving).
* An object that never moves beyond the thresholds is a valid push with zero motion (start =
  end = the median of all its samples, stamped at the first tip sample) if the tip moved and
  touched it.
* **The stroke**: the tip's path in the START box frame. Its rest at either end is where it
  stays within ``MOVE_DISTANCE`` of its first sample / of its final rest (the median of the
  samples after it last moved: the stroke's end). A line is fitted (SVD) through the samples
  while it moves; the direction is the line's, pointing from the stroke's start to its end; a
  path more than ``MAX_LINE_DEVIATION`` off the line is refused.
* **Touch**: the tip must come within ``pusher_radius + TOUCH_MARGIN`` (3 mm) of the object's
  outline (box of ``box_size`` at the object pose interpolated at each tip sample) or the
  trial is refused. The touch point is where the tip's line enters the box grown by the pusher
  radius in the start pose (the slab method): there the tip centre is ``pusher_radius`` outside
  the face it enters through. That face is the pushed face (checked against the file's side),
  the contact is the touch point's projection on the face (clipped to [0, 1]: a round tip
  touches a corner with its side), alpha = geometry.push_angle(face, direction), and the push
  length is the tip centre's travel along the direction from the touch to the stroke's end.
* **Late tip records** (the object already moving at the first tip sample, 3 of the 32
  shared trials): the same rule follows the tip's line back to the touch, before the first
  tip sample, and the length counts from there (longer than the recorded tip travel).

**The file name against the measurement** (all 32 shared trials agree): side ``i`` = 0, 1, 2, 3
is this project's face +y, -x, -y, +x (indices 3, 0, 1, 2: :data:`SIDE_TO_FACE`), ``s`` runs
the same way as the contact parameter (within 0.008), and ``t`` = alpha with the same sign
(both counter-clockwise from the face's inward normal; within 0.8 deg). A trial that disagrees
(face, |contact - s| > ``CONTACT_CHECK``, |alpha - t| > ``ANGLE_CHECK``) is still imported and
the disagreement is reported in its :attr:`Push.notes`.

**The object** (:func:`measure_object`): the tip rests against the face before the stroke.
Along a face, its position against the file's ``s`` is a line whose slope is the face's length
(the faces +-y give size_x, +-x give size_y; an intercept per face absorbs an offset of the
tracked centre); across the face, its distance from the centre minus half the other side is
the tip radius (median over the trials). Both rest on where the robot put the tip relative to
the tracked object frame. The 32 shared rect1 trials (the 29 whose record shows the tip at
rest) measure 89.74 x 89.91 mm and a tip radius of 4.86 mm (the dataset's description says
90 mm): :data:`RECT1_SIZE`, :data:`MIT_TIP_RADIUS`. The command line uses these constants for
rect1, so that every bag of rect1 has the same box (subsets measure differently: the 12 val
trials 89.2 x 90.2 mm, 5.1 mm), and prints what the imported trials measure beside them. A
shape other than :data:`KNOWN_SHAPES` needs ``--box-size``.

**The bag** (:func:`write_bag`): rosbag2 (MCAP or sqlite3) with one latched
push_interfaces/msg/BoxInfo on ``/box/info`` (first, stamped at the first push's start) and
one push_interfaces/msg/PushResult per trial on ``/push_result`` (stamped at the trial's end),
with the offered QoS the simulation's publishers use. It is written in a temporary folder next
to ``out`` and renamed on success; an error removes it.

Shapes: n tip, m object, k wrench samples; poses [3] = [x, y, theta]; box-frame vectors [2].
"""
from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional, Sequence

import numpy as np

from push_common.geometry import (
    FACE_MINUS_X,
    FACE_MINUS_Y,
    FACE_NAMES,
    FACE_PLUS_X,
    FACE_PLUS_Y,
    MAX_PUSH_ANGLE,
    face_corners,
    face_to_msg,
    push_angle,
    rotation,
    wrap_angle,
)
from push_models.bags import BagError, BagWriter, check_storage, project_typestore, qos_record

PROG = "push_dataset import-mit"
KEYS = ("tip_pose", "object_pose", "ft_wrench")
RESULT_TOPIC = "/push_result"
RESULT_TYPE = "push_interfaces/msg/PushResult"
BOX_TOPIC = "/box/info"
BOX_TYPE = "push_interfaces/msg/BoxInfo"

#: File name side ``i`` (0..3) -> this project's face index: +y, -x, -y, +x.
SIDE_TO_FACE = (FACE_PLUS_Y, FACE_MINUS_X, FACE_MINUS_Y, FACE_PLUS_X)
#: rect1's size (size_x, size_y) in m, measured from the 32 shared trials (module docstring).
RECT1_SIZE = (0.08974, 0.08991)
#: The MIT Push dataset's tip radius in m, measured from the 32 shared rect1 trials.
MIT_TIP_RADIUS = 0.00486
#: Shapes whose size is known: name -> (size_x, size_y) m.
KNOWN_SHAPES = {"rect1": RECT1_SIZE}

#: The object (or the tip) moves once it is this far (m) / turned this much (rad) from rest.
MOVE_DISTANCE = 0.5e-3
MOVE_ANGLE = math.radians(0.5)
#: The tip touches when its centre is within pusher_radius + this (m) of the object's outline.
TOUCH_MARGIN = 3e-3
#: Samples that make a rest at the end of a record (the object's final rest needs this many).
REST_SAMPLES = 5
#: The least number of tip and object samples of a trial (ft_wrench: one).
MIN_SAMPLES = 10
#: The tip's path may leave its fitted line by this much (m).
MAX_LINE_DEVIATION = 2e-3
#: The least tip travel (m) and push length (m) of a push.
MIN_TIP_TRAVEL = 2e-3
MIN_PUSH_LENGTH = 1e-3
#: A sample's time stamp may be this far (s) after a later sample's (jitter), no farther.
MAX_TIME_AHEAD = 0.1
#: Disagreements with the file name that are reported in a push's notes.
CONTACT_CHECK = 0.05
ANGLE_CHECK = math.radians(5.0)

# rmw QoS enum values (the numbers rclpy's policies have): KEEP_LAST, RELIABLE, TRANSIENT_LOCAL,
# VOLATILE, as the executor (/push_result: depth 10) and sim_node (/box/info: latched, depth 1)
# offer them.
_KEEP_LAST, _RELIABLE, _TRANSIENT_LOCAL, _VOLATILE = 1, 1, 1, 2
RESULT_QOS_DEPTH = 10

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
NAME_PATTERN = re.compile(
    rf"^motion_surface=(?P<surface>.+?)_shape=(?P<shape>.+?)_a=(?P<a>{_NUM})_v=(?P<v>{_NUM})"
    rf"_i=(?P<i>{_NUM})_s=(?P<s>{_NUM})_t=(?P<t>{_NUM})\.json$")
NAME_FORM = "motion_surface=<surface>_shape=<shape>_a=<a>_v=<v>_i=<0..3>_s=<0..1>_t=<rad>.json"


class MitPushError(ValueError):
    """A trial cannot be read or used, or a bag cannot be written: names the file and why."""

    def __init__(self, path, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


@dataclass
class Trial:
    """One trial file: what its name commands and its samples ([t, x, y, theta] rows)."""

    path: Path
    surface: str
    shape: str
    acceleration: float
    speed: float            # mm/s, as the file name writes it
    side: int               # i, 0..3 (SIDE_TO_FACE)
    position: float         # s, 0..1 along the side
    angle: float            # t, rad
    tip: np.ndarray         # [n, 4]
    obj: np.ndarray         # [m, 4]
    wrench: np.ndarray      # [k, 4]

    @property
    def name(self) -> str:
        return self.path.name


@dataclass
class Push:
    """One trial as one straight push (module docstring), in this project's convention.

    ``direction``, ``touch`` in the START box frame (m); ``pose_before``/``pose_after`` world
    [x, y, theta] with theta wrapped to (-pi, pi]; ``delta`` = (dx, dy) in the start box frame
    and dtheta from the unwrapped yaw (rad); stamps in ns (Unix).
    """

    trial: str
    shape: str
    face: int
    contact: float
    direction: np.ndarray
    alpha: float
    push_length: float
    pose_before: np.ndarray
    pose_after: np.ndarray
    delta: np.ndarray
    start_ns: int
    end_ns: int
    touch: np.ndarray
    moved: bool = True
    late_tip: bool = False
    tip_travel: float = 0.0     # the recorded tip's travel, m
    backtrack: float = 0.0      # how far the touch lies before the first tip sample, m
    surface: str = ""
    speed: float = 0.0
    notes: list = field(default_factory=list)

    @property
    def command_face(self) -> int:
        """PushCommand.face (1..4)."""
        return face_to_msg(self.face)


# --- reading -----------------------------------------------------------------------------------
def parse_name(name: str, path=None) -> dict:
    """The commanded push of a trial file name: surface, shape, acceleration, speed, side,
    position, angle. MitPushError (naming ``path`` or ``name``) when it does not parse."""
    where = path if path is not None else name
    m = NAME_PATTERN.match(name)
    if m is None:
        raise MitPushError(where, f"file name does not parse: expected {NAME_FORM}")
    side = float(m["i"])
    if side not in (0.0, 1.0, 2.0, 3.0):
        raise MitPushError(where, f"file name does not parse: side i={m['i']} is not 0..3")
    pos, angle = float(m["s"]), float(m["t"])
    if not 0.0 <= pos <= 1.0:
        raise MitPushError(where, f"file name does not parse: position s={m['s']} is not in "
                                  f"[0, 1]")
    if abs(angle) >= math.pi / 2:
        raise MitPushError(where, f"file name does not parse: angle t={m['t']} rad is not a "
                                  f"push into the side (|t| < pi/2)")
    return {"surface": m["surface"], "shape": m["shape"], "acceleration": float(m["a"]),
            "speed": float(m["v"]), "side": int(side), "position": pos, "angle": angle}


def _rows(path, data: dict, key: str, least: int) -> np.ndarray:
    try:
        a = np.asarray(data[key], dtype=float)
    except (TypeError, ValueError):
        raise MitPushError(path, f"{key}: rows are not lists of 4 numbers") from None
    if a.ndim != 2 or a.shape[1] != 4:
        width = f"rows of width {a.shape[1]}" if a.ndim == 2 else f"an array of shape {a.shape}"
        raise MitPushError(path, f"{key}: {width}, expected rows [t, x, y, theta] of width 4")
    if len(a) < least:
        raise MitPushError(path, f"{key}: too few samples ({len(a)}, at least {least} needed)")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        raise MitPushError(path, f"{key}: {int(bad.sum())} row(s) hold NaN, inf or null "
                                 f"(first: row {int(np.argmax(bad))})")
    ahead = a[:, 0] - _times(a[:, 0])
    if ahead.max() > MAX_TIME_AHEAD:
        k = int(np.argmax(ahead > MAX_TIME_AHEAD))
        raise MitPushError(path, f"{key}: the time of row {k} is {ahead[k]:.3f} s after a later "
                                 f"row's (more than {MAX_TIME_AHEAD} s: samples out of order)")
    return a


def _times(t: np.ndarray) -> np.ndarray:
    """Non-decreasing sample times: each time lowered to the earliest time at or after it (a
    sample stamped late, the jitter of the object's record, gets the next sample's time)."""
    return np.minimum.accumulate(np.asarray(t, dtype=float)[::-1])[::-1]


def load_trial(path) -> Trial:
    """Read one trial JSON file (module docstring). MitPushError names the file and the reason:
    a name that does not parse, an unreadable file, malformed or truncated JSON, a missing
    key, rows of the wrong width, NaN/inf, too few samples, times out of order."""
    path = Path(path)
    meta = parse_name(path.name, path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise MitPushError(path, f"cannot read the file ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        if exc.pos >= len(text.rstrip()):
            raise MitPushError(path, f"truncated JSON: the file ends after {len(text)} "
                                     f"characters in the middle of the data ({exc.msg})") from None
        raise MitPushError(path, f"malformed JSON: {exc.msg} at line {exc.lineno} column "
                                 f"{exc.colno}") from None
    if not isinstance(data, dict):
        raise MitPushError(path, f"expected a JSON object with keys {', '.join(KEYS)}, got a "
                                 f"{type(data).__name__}")
    missing = [k for k in KEYS if k not in data]
    if missing:
        raise MitPushError(path, f"missing key(s) {', '.join(missing)} (a trial has "
                                 f"{', '.join(KEYS)})")
    tip = _rows(path, data, "tip_pose", MIN_SAMPLES)
    obj = _rows(path, data, "object_pose", MIN_SAMPLES)
    wrench = _rows(path, data, "ft_wrench", 1)
    return Trial(path=path, tip=tip, obj=obj, wrench=wrench, **meta)


# --- the object's and the tip's motion ----------------------------------------------------------
def _far(xy: np.ndarray, yaw: Optional[np.ndarray], ref_xy, ref_yaw) -> np.ndarray:
    far = np.hypot(*(xy - ref_xy).T) > MOVE_DISTANCE
    if yaw is not None:
        far |= np.abs(yaw - ref_yaw) > MOVE_ANGLE
    return far


def _onset(far: np.ndarray) -> Optional[int]:
    """The first index that is far and stays far on the next sample (or is the last)."""
    lasting = far.copy()
    lasting[:-1] &= far[1:]
    idx = np.flatnonzero(lasting)
    return int(idx[0]) if len(idx) else None


def _final_rest(xy: np.ndarray, yaw: Optional[np.ndarray]) -> tuple[int, np.ndarray]:
    """(first settled index, rest pose [x, y(, yaw)]) of the end of a record."""
    tail = slice(-min(REST_SAMPLES, len(xy)), None)
    ref_xy = np.median(xy[tail], axis=0)
    ref_yaw = float(np.median(yaw[tail])) if yaw is not None else 0.0
    far = np.flatnonzero(_far(xy, yaw, ref_xy, ref_yaw))
    first = int(far[-1]) + 1 if len(far) else 0
    rest = np.median(xy[first:], axis=0) if first < len(xy) else ref_xy
    if yaw is None:
        return first, rest
    ryaw = float(np.median(yaw[first:])) if first < len(xy) else ref_yaw
    return first, np.array([rest[0], rest[1], ryaw])


@dataclass
class _ObjectMotion:
    start: np.ndarray       # [x, y, yaw (unwrapped)]
    end: np.ndarray
    start_time: float       # s; nan when the object did not move (the caller stamps it)
    onset_time: float       # s, first sample seen moving; inf when it did not move
    moved: bool
    times: np.ndarray       # [m] non-decreasing
    yaw: np.ndarray         # [m] unwrapped


def _object_motion(trial: Trial) -> _ObjectMotion:
    obj = trial.obj
    times = _times(obj[:, 0])
    xy, yaw = obj[:, 1:3], np.unwrap(obj[:, 3])
    k = _onset(_far(xy, yaw, xy[0], yaw[0]))
    if k is None:
        rest = np.array([*np.median(xy, axis=0), float(np.median(yaw))])
        return _ObjectMotion(rest, rest.copy(), math.nan, math.inf, False, times, yaw)
    start = np.array([*np.median(xy[:k], axis=0), float(np.median(yaw[:k]))])
    first, end = _final_rest(xy, yaw)
    if len(xy) - first < REST_SAMPLES:
        raise MitPushError(trial.path, f"the object does not come to rest before its record "
                                       f"ends (only {len(xy) - first} of the last samples "
                                       f"within {MOVE_DISTANCE * 1e3:g} mm / "
                                       f"{math.degrees(MOVE_ANGLE):g} deg of its final pose, "
                                       f"{REST_SAMPLES} needed)")
    return _ObjectMotion(start, end, float(times[k - 1]), float(times[k]), True, times, yaw)


def _box_frame(points: np.ndarray, pose) -> np.ndarray:
    """World points [n, 2] -> the box frame of ``pose`` [x, y, theta]."""
    return (np.asarray(points) - pose[:2]) @ rotation(pose[2])


def _outline_distance(points: np.ndarray, half) -> np.ndarray:
    """Signed distance [n] of box-frame points from the outline of a box (negative inside)."""
    q = np.abs(points) - np.asarray(half)
    outside = np.hypot(*np.maximum(q, 0.0).T)
    return outside + np.minimum(q.max(axis=1), 0.0)


def _check_size(box_size, pusher_radius) -> tuple[np.ndarray, float]:
    half = 0.5 * np.asarray(box_size, dtype=float).reshape(-1)
    r = float(pusher_radius)
    if half.shape != (2,) or not np.all(np.isfinite(half)) or (half <= 0).any():
        raise ValueError(f"box_size must be (size_x, size_y) > 0 m, got {box_size!r}")
    if not math.isfinite(r) or r < 0:
        raise ValueError(f"pusher_radius must be >= 0 m, got {pusher_radius!r}")
    return half, r


def _entry(c: np.ndarray, d: np.ndarray, grown) -> Optional[tuple[float, int]]:
    """Where the line ``c + lam d`` enters the box of half extents ``grown`` (the slab method):
    (lam, face it enters through), or None when it misses the box."""
    enter, leave, face = -math.inf, math.inf, None
    faces = ((FACE_MINUS_X, FACE_PLUS_X), (FACE_MINUS_Y, FACE_PLUS_Y))
    for axis in (0, 1):
        if abs(d[axis]) < 1e-12:
            if abs(c[axis]) > grown[axis]:
                return None
            continue
        lo = (-grown[axis] - c[axis]) / d[axis]
        hi = (grown[axis] - c[axis]) / d[axis]
        if lo > hi:
            lo, hi = hi, lo
        if lo > enter:
            # moving towards +axis enters through the -axis face
            enter, face = lo, faces[axis][0] if d[axis] > 0 else faces[axis][1]
        leave = min(leave, hi)
    if face is None or enter > leave:
        return None
    return enter, face


def trial_push(trial: Trial, box_size, pusher_radius: float) -> Push:
    """One trial as one straight push (module docstring).

    Args:
        trial: from :func:`load_trial`.
        box_size: (size_x, size_y) of the object, m.
        pusher_radius: the tip's radius, m.
    Returns:
        the :class:`Push`. Raises MitPushError (naming the file and why) for a trial that is
        not a push: the tip does not move or never touches, its path is not straight, its line
        misses the object, the stroke ends before the touch, the object does not come to rest,
        it turns half a turn or more, or the push is more than 85 deg off the face's normal.
    """
    half, r = _check_size(box_size, pusher_radius)
    path = trial.path
    motion = _object_motion(trial)
    tip_t, tip_xy = _times(trial.tip[:, 0]), trial.tip[:, 1:3]
    travel = np.hypot(*(tip_xy - tip_xy[0]).T)
    if travel.max() < MIN_TIP_TRAVEL:
        raise MitPushError(path, f"the tip does not move (travel {travel.max() * 1e3:.2f} mm, "
                                 f"at least {MIN_TIP_TRAVEL * 1e3:g} mm needed)")
    # touching: the object's pose at each tip sample (held at the ends of its record)
    pose_t = np.column_stack([np.interp(tip_t, motion.times, trial.obj[:, 1]),
                              np.interp(tip_t, motion.times, trial.obj[:, 2]),
                              np.interp(tip_t, motion.times, motion.yaw)])
    rel = np.einsum("nji,nj->ni", rotation(pose_t[:, 2]), tip_xy - pose_t[:, :2])
    gap = _outline_distance(rel, half) - r
    if gap.min() > TOUCH_MARGIN:
        raise MitPushError(path, f"the tip never touches the object: its centre comes no closer "
                                 f"than {(gap.min() + r) * 1e3:.1f} mm to the object's outline "
                                 f"(touching needs pusher radius + {TOUCH_MARGIN * 1e3:g} mm = "
                                 f"{(r + TOUCH_MARGIN) * 1e3:.1f} mm)")
    start = np.array([motion.start[0], motion.start[1], motion.start[2]])
    tb = _box_frame(tip_xy, start)
    # the stroke: from the tip's first motion to its final rest
    k0 = _onset(travel > MOVE_DISTANCE)
    k0 = 0 if k0 is None else max(k0 - 1, 0)
    k1, end_point = _final_rest(tb, None)
    k1 = max(k1, k0 + 2)
    pts = tb[k0:k1]
    c = pts.mean(axis=0)
    _u, _s, vt = np.linalg.svd(pts - c, full_matrices=False)
    d = vt[0] / np.linalg.norm(vt[0])
    if float(d @ (end_point - tb[0])) < 0:
        d = -d
    deviation = float(np.abs((pts - c) @ np.array([-d[1], d[0]])).max())
    if deviation > MAX_LINE_DEVIATION:
        raise MitPushError(path, f"the tip's path is not a straight line ({deviation * 1e3:.1f} "
                                 f"mm off its fitted line, at most "
                                 f"{MAX_LINE_DEVIATION * 1e3:g} mm)")
    entry = _entry(c, d, half + r)
    if entry is None:
        raise MitPushError(path, "the tip's line passes beside the object in its start pose: "
                                 "no face to push")
    lam, face = entry
    touch = c + lam * d
    alpha = float(push_angle(face, d)[0])
    if abs(alpha) > MAX_PUSH_ANGLE:
        raise MitPushError(path, f"the push is {math.degrees(alpha):.1f} deg off the face's "
                                 f"inward normal (at most {math.degrees(MAX_PUSH_ANGLE):g})")
    c0, c1 = (v[0] for v in face_corners([face], half))
    raw_contact = float((touch - c0) @ (c1 - c0) / ((c1 - c0) @ (c1 - c0)))
    contact = min(max(raw_contact, 0.0), 1.0)
    length = float((end_point - touch) @ d)
    if length < MIN_PUSH_LENGTH:
        raise MitPushError(path, f"the stroke ends {length * 1e3:.1f} mm after the touch (at "
                                 f"least {MIN_PUSH_LENGTH * 1e3:g} mm needed): no push")
    end = motion.end
    dyaw = float(end[2] - start[2])
    if abs(dyaw) >= math.pi:
        raise MitPushError(path, f"the object turns {math.degrees(dyaw):.0f} deg: a push record "
                                 f"holds less than half a turn")
    dxy = (end[:2] - start[:2]) @ rotation(start[2])
    late = motion.moved and tip_t[0] >= motion.onset_time
    backtrack = float((tb[0] - touch) @ d)
    start_time = motion.start_time if motion.moved else float(tip_t[0])
    end_time = max(float(tip_t[-1]), float(motion.times[-1]))
    push = Push(
        trial=trial.name, shape=trial.shape, face=int(face), contact=contact, direction=d,
        alpha=alpha, push_length=length,
        pose_before=np.array([start[0], start[1], wrap_angle(start[2])]),
        pose_after=np.array([end[0], end[1], wrap_angle(end[2])]),
        delta=np.array([dxy[0], dxy[1], dyaw]), start_ns=int(round(start_time * 1e9)),
        end_ns=int(round(end_time * 1e9)), touch=touch, moved=motion.moved, late_tip=late,
        tip_travel=float(travel.max()), backtrack=backtrack, surface=trial.surface,
        speed=trial.speed)
    _check_against_name(push, trial, raw_contact)
    return push


def _check_against_name(push: Push, trial: Trial, raw_contact: float) -> None:
    notes = push.notes
    if not push.moved:
        notes.append(f"the object did not move (less than {MOVE_DISTANCE * 1e3:g} mm / "
                     f"{math.degrees(MOVE_ANGLE):g} deg)")
    if push.late_tip:
        notes.append(f"the tip record starts after the object began to move: the touch is "
                     f"followed back {push.backtrack * 1e3:.1f} mm along the tip's line")
    if not -0.01 <= raw_contact <= 1.01:
        notes.append(f"the touch lies {raw_contact:.3f} along the face: clipped to "
                     f"{push.contact:g} (the tip touches the corner)")
    expected = SIDE_TO_FACE[trial.side]
    if push.face != expected:
        notes.append(f"pushes face {FACE_NAMES[push.face]}, but the file's side i={trial.side} "
                     f"is face {FACE_NAMES[expected]}")
    elif abs(push.contact - trial.position) > CONTACT_CHECK:
        notes.append(f"contact {push.contact:.3f} differs from the file's s={trial.position:g}")
    if abs(wrap_angle(push.alpha - trial.angle)) > ANGLE_CHECK:
        notes.append(f"alpha {math.degrees(push.alpha):.1f} deg differs from the file's "
                     f"t={math.degrees(trial.angle):.1f} deg")


# --- measuring the object ----------------------------------------------------------------------
#: Unit vector along each face from its corner 0 to corner 1 (counter-clockwise).
_ALONG = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
_OUTWARD = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])


def _tip_rest(trial: Trial) -> Optional[np.ndarray]:
    """The tip's rest position before the stroke in the object's start box frame, or None
    when the record does not show it (a late tip record, or an object that never moves)."""
    motion = _object_motion(trial)
    tip_t, tip_xy = _times(trial.tip[:, 0]), trial.tip[:, 1:3]
    if not motion.moved or tip_t[0] >= motion.onset_time:
        return None
    travel = np.hypot(*(tip_xy - tip_xy[0]).T)
    k0 = _onset(travel > MOVE_DISTANCE)
    rest = tip_xy[: (k0 if k0 else len(tip_xy))]
    return _box_frame(np.median(rest, axis=0)[None], motion.start)[0]


def measure_object(trials: Iterable[Trial]) -> tuple[float, float, float]:
    """(size_x, size_y, tip_radius) in m, measured from the tip's rest against the object before
    each stroke (module docstring). Trials whose record does not show that rest (late tip, no
    motion), or whose tip rests against another face than the file's side names, are left out.
    MitPushError when the rest do not cover both pairs of faces with two positions each."""
    rows = []  # face, s, along, outward
    for trial in trials:
        try:
            p = _tip_rest(trial)
        except MitPushError:
            continue
        if p is None:
            continue
        outward = _OUTWARD @ p
        face = int(np.argmax(outward))
        if face != SIDE_TO_FACE[trial.side]:
            continue
        rows.append((face, trial.position, float(_ALONG[face] @ p), float(outward[face])))
    if not rows:
        raise MitPushError("measure_object", "no trial shows the tip at rest against the object")
    rows_a = np.array(rows)
    faces = rows_a[:, 0].astype(int)
    sizes = []
    # faces -y, +y (1, 3) run along x: size_x; faces -x, +x (0, 2) run along y: size_y
    for pair, what in (((FACE_MINUS_Y, FACE_PLUS_Y), "size_x"), ((FACE_MINUS_X, FACE_PLUS_X),
                                                                  "size_y")):
        sel = np.isin(faces, pair)
        if sel.sum() < 3 or len(np.unique(rows_a[sel, 1])) < 2:
            raise MitPushError("measure_object", f"{what} needs 3 trials on faces "
                                                 f"{FACE_NAMES[pair[0]]}/{FACE_NAMES[pair[1]]} at "
                                                 f"2 positions s or more, got {int(sel.sum())}")
        design = np.column_stack([rows_a[sel, 1]] + [(faces[sel] == f).astype(float)
                                                     for f in pair])
        design = design[:, np.abs(design).sum(axis=0) > 0]
        coef = np.linalg.lstsq(design, rows_a[sel, 2], rcond=None)[0]
        sizes.append(float(coef[0]))
    size_x, size_y = sizes
    half_normal = np.where(np.isin(faces, (FACE_MINUS_X, FACE_PLUS_X)), size_x / 2, size_y / 2)
    radius = float(np.median(rows_a[:, 3] - half_normal))
    return size_x, size_y, radius


# --- writing the bag ---------------------------------------------------------------------------
def _time(store, ns: int):
    return store.types["builtin_interfaces/msg/Time"](sec=int(ns) // 10**9,
                                                       nanosec=int(ns) % 10**9)


def _result_bytes(store, push: Push, push_id: int) -> bytes:
    T = store.types
    header = T["std_msgs/msg/Header"]
    cmd = T["push_interfaces/msg/PushCommand"](
        header=header(stamp=_time(store, push.start_ns), frame_id="box"), id=int(push_id),
        face=push.command_face, direction_x=float(push.direction[0]),
        direction_y=float(push.direction[1]), contact=float(push.contact),
        push_length=float(push.push_length))
    message = f"MIT Push trial {push.trial}"
    if push.notes:
        message += "; " + "; ".join(push.notes)
    msg = T[RESULT_TYPE](header=header(stamp=_time(store, push.end_ns), frame_id="world"),
                         command=cmd, pose_before=np.asarray(push.pose_before, dtype=float),
                         pose_after=np.asarray(push.pose_after, dtype=float), success=True,
                         status=0, message=message)
    return store.serialize_cdr(msg, RESULT_TYPE)


def _box_bytes(store, stamp_ns: int, box_size, pusher_radius: float, name: str,
               source: str) -> bytes:
    T = store.types
    msg = T[BOX_TYPE](header=T["std_msgs/msg/Header"](stamp=_time(store, stamp_ns),
                                                      frame_id="box"),
                      name=str(name), size_x=float(box_size[0]), size_y=float(box_size[1]),
                      size_z=0.0, pusher_radius=float(pusher_radius), source=str(source))
    return store.serialize_cdr(msg, BOX_TYPE)


def write_bag(pushes: Sequence[Push], out, box_size, pusher_radius: float, name: str,
              source: str, storage: str = "mcap") -> Path:
    """Write ``pushes`` as a rosbag2 bag ``out`` (module docstring) and return its path.

    One latched BoxInfo on /box/info (name, size_x/y, size_z 0, pusher_radius, source), stamped
    at the earliest push start and written first, then one PushResult per push on /push_result
    in the given order, ids 1..n, stamped at the trial's end. MitPushError for an existing
    ``out`` or no pushes; any error while writing removes the partial bag and is raised.
    """
    out = Path(out)
    half, r = _check_size(box_size, pusher_radius)
    check_storage(storage, "none")
    if out.exists():
        raise MitPushError(out, "exists already; a bag is never overwritten")
    if not pushes:
        raise MitPushError(out, "no pushes to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    writer = None
    try:
        store = project_typestore()
        writer = BagWriter(tmp / out.name, storage=storage, typestore=store)
        writer.add_topic(BOX_TOPIC, BOX_TYPE, [qos_record(_KEEP_LAST, 1, _RELIABLE,
                                                          _TRANSIENT_LOCAL)])
        writer.add_topic(RESULT_TOPIC, RESULT_TYPE, [qos_record(_KEEP_LAST, RESULT_QOS_DEPTH,
                                                                _RELIABLE, _VOLATILE)])
        first = min(p.start_ns for p in pushes)
        writer.write(BOX_TOPIC, first, _box_bytes(store, first, 2 * half, r, name, source))
        for i, push in enumerate(pushes, start=1):
            writer.write(RESULT_TOPIC, push.end_ns, _result_bytes(store, push, i))
        writer.close()
        if out.exists():
            raise MitPushError(out, "appeared while the bag was being written; not overwritten")
        (tmp / out.name).rename(out)
    except BaseException as exc:
        if writer is not None and not writer.closed:
            try:
                writer.abort()
            except Exception:  # noqa: BLE001 - the partial bag is removed below anyway
                pass
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, BagError):
            raise MitPushError(out, f"cannot write the bag: {exc}") from exc
        raise
    shutil.rmtree(tmp, ignore_errors=True)
    return out


# --- the command line --------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description="Import MIT Push dataset trials (one JSON file = one straight "
        "push) into a rosbag2 bag of PushResult messages with the object on /box/info.",
        epilog="Exit status: 0 every trial imported, 1 some refused (the bag holds the others), "
               "2 bad usage or none imported (no bag written).")
    p.add_argument("inputs", nargs="+", metavar="DIR_OR_FILE",
                   help="trial .json files, or folders of them (every *.json, sorted)")
    p.add_argument("--out", required=True, help="the bag directory to write (must not exist)")
    p.add_argument("--box-size", nargs=2, type=float, metavar=("SX", "SY"),
                   help="the object's size_x size_y, m (default: measured, for "
                        f"{', '.join(KNOWN_SHAPES)})")
    p.add_argument("--pusher-radius", type=float, metavar="R",
                   help=f"the tip's radius, m (default: measured, {MIT_TIP_RADIUS})")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    return p


def _files(inputs: Sequence[str]) -> list[Path]:
    files = []
    for text in inputs:
        path = Path(text)
        if path.is_dir():
            found = sorted(path.glob("*.json"))
            if not found:
                raise MitPushError(path, "folder holds no *.json trial files")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise MitPushError(path, "no such file or folder")
    return files


def _fmt(text: str) -> str:
    return f"{PROG}: {text}"


def import_main(argv: Optional[Sequence[str]] = None) -> int:
    """``push_dataset import-mit`` (module docstring). Returns the exit status: 0 all imported,
    1 some refused (the bag holds the others), 2 bad usage or none imported (no bag)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:   # --help (0) or bad usage (2)
        return int(exc.code or 0)
    out = Path(args.out)
    if out.exists():
        print(_fmt(f"error: {out} exists already; a bag is never overwritten"), file=sys.stderr)
        return 2
    if args.box_size is not None and not all(v > 0 and math.isfinite(v) for v in args.box_size):
        print(_fmt(f"error: --box-size must be two sizes > 0 m, got {args.box_size}"),
              file=sys.stderr)
        return 2
    if args.pusher_radius is not None and not (args.pusher_radius >= 0
                                               and math.isfinite(args.pusher_radius)):
        print(_fmt(f"error: --pusher-radius must be >= 0 m, got {args.pusher_radius}"),
              file=sys.stderr)
        return 2
    try:
        files = _files(args.inputs)
    except MitPushError as exc:
        print(_fmt(f"error: {exc}"), file=sys.stderr)
        return 2

    refused: list[str] = []
    trials = []
    for path in files:
        try:
            trials.append(load_trial(path))
        except MitPushError as exc:
            refused.append(str(exc))
    shapes = Counter(t.shape for t in trials)
    shape = min(shapes, key=lambda s: (-shapes[s], s)) if shapes else ""
    for t in [t for t in trials if t.shape != shape]:
        refused.append(str(MitPushError(t.path, f"shape {t.shape!r}: this bag holds {shape!r} "
                                                f"(the most trials); import each shape into "
                                                f"its own bag")))
    trials = [t for t in trials if t.shape == shape]

    measured = None
    if trials and shape in KNOWN_SHAPES:
        try:
            measured = measure_object(trials)
        except MitPushError:
            measured = None
    if args.box_size is not None:
        box_size, size_how = tuple(args.box_size), "given (--box-size)"
    elif shape in KNOWN_SHAPES:
        box_size = KNOWN_SHAPES[shape]
        size_how = f"measured ({shape}'s size from the 32 shared trials)"
    else:
        box_size = None
        for t in trials:
            refused.append(str(MitPushError(t.path, f"unknown shape {t.shape!r} (known: "
                                                    f"{', '.join(KNOWN_SHAPES)}): its size is "
                                                    f"not known; pass --box-size SX SY (m)")))
        trials = []
    if args.pusher_radius is not None:
        radius, radius_how = args.pusher_radius, "given (--pusher-radius)"
    else:
        radius, radius_how = MIT_TIP_RADIUS, "measured (from the 32 shared rect1 trials)"

    pushes = []
    for t in trials:
        try:
            pushes.append(trial_push(t, box_size, radius))
        except MitPushError as exc:
            refused.append(str(exc))
    for line in refused:
        print(f"refused {line}")
    for push in pushes:
        for note in push.notes:
            print(f"note {push.trial}: {note}")

    print(f"trials read {len(files)}, imported {len(pushes)}, refused {len(refused)}")
    if box_size is not None:
        print(f"object {shape}: {box_size[0] * 1e3:.2f} x {box_size[1] * 1e3:.2f} mm, "
              f"{size_how}; tip radius {radius * 1e3:.2f} mm, {radius_how}")
    if measured is not None:
        print(f"these trials measure {measured[0] * 1e3:.2f} x {measured[1] * 1e3:.2f} mm, tip "
              f"radius {measured[2] * 1e3:.2f} mm")
    if not pushes:
        print(_fmt("no trial could be imported: no bag written"), file=sys.stderr)
        return 2
    faces = Counter(p.face for p in pushes)
    print("per face: " + ", ".join(f"{FACE_NAMES[f]} {faces.get(f, 0)}" for f in range(4)))
    widest = max(pushes, key=lambda p: abs(p.alpha))
    print(f"largest |alpha| {math.degrees(abs(widest.alpha)):.1f} deg ({widest.trial})")
    late = [p.trial for p in pushes if p.late_tip]
    still = [p.trial for p in pushes if not p.moved]
    print(f"late tip records {len(late)}, objects that did not move {len(still)}")

    pushes.sort(key=lambda p: (p.start_ns, p.trial))
    surfaces = sorted({p.surface for p in pushes})
    speeds = sorted({p.speed for p in pushes})
    source = (f"MIT Push dataset (Yu et al. 2016): surface {', '.join(surfaces)}, tip speed "
              f"{', '.join(f'{v:g}' for v in speeds)} mm/s")
    try:
        write_bag(pushes, out, box_size, radius, shape, source, storage=args.storage)
    except (MitPushError, OSError, ValueError) as exc:
        print(_fmt(f"error: {exc}; no bag written"), file=sys.stderr)
        return 2
    print(f"wrote {out}: {len(pushes)} {RESULT_TOPIC}, 1 {BOX_TOPIC} ({args.storage})")
    return 1 if refused else 0


if __name__ == "__main__":
    sys.exit(import_main())
