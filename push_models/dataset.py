"""Push transitions from rosbag2 bags: the forward models' training data (pure: no rclpy).

A **transition** comes from one ``/push_result`` message (push_interfaces/msg/PushResult) with
``success = true``:

* state ``x_t`` = ``pose_before`` = [x (m), y (m), theta (rad)], world frame, theta in (-pi, pi];
* action ``u_t`` = ``[s, alpha, L]``, the general point push of push_common.geometry: the
  perimeter coordinate (face + contact), the angle from the face's inward normal and the push
  length, from the command's face, direction, contact and push_length
  (push_common.commands.command_action). A command recorded before PushCommand had a ``face``
  (or with face FACE_IMPLIED) names its face through its direction, as it did then, and means
  the same push;
* next state ``x_{t+1}`` = ``pose_after`` (world frame).

**The object.** A bag says which box it holds on ``/box/info`` (push_interfaces/msg/BoxInfo:
sim_node publishes it, the recorder records it, ``push_dataset import-mit`` writes the measured
object). A bag without it (recorded before the topic existed) is taken to hold the simulated
worlds' box, ``DEFAULT_BOX_SIZE``, and says so in a note; ``box_size=`` overrides both. Every
transition set has one box size (:attr:`Transitions.box_size`): bags of different objects are
not mixed (DatasetError naming them). Models trained on the set use that size.

Model input ``h = [x_t, u_t]`` = ``[x, y, theta, s, alpha, L]`` ([N, 6]); the learned models turn
the action into features (push_common.geometry.action_features). Model target =
:func:`push_common.geometry.state_delta_box` ``(x_t, x_{t+1})`` ([N, 3]): (dx, dy) in metres
along the box's axes *at the start state* (the box frame of ``x_t``) and dtheta in radians
wrapped to (-pi, pi]. ``apply_delta_box(x_t, target) == x_{t+1}``.

Everything else is skipped and counted by reason (:data:`SKIP_REASONS`): failed pushes (one reason
per status: ``failed:ik_failed``, ``failed:box_off_table`` (the box fell off the table: never a
transition), ...), non-finite numbers, a zero direction, a malformed push (contact outside [0, 1],
a push length <= 0, a face outside 0..4, a direction that does not point into its face:
``invalid_command``), a status that contradicts ``success``, a message that does not decode, a
repeated message (same stamp and command id), and optionally a box outside the table.

Legend: N transitions, nx = 3 state, nu = 3 action.
"""
from __future__ import annotations

import csv
import hashlib
import json
import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional, Sequence

import numpy as np

from push_common.commands import check_command, command_action
from push_common.geometry import MAX_PUSH_ANGLE, state_delta_box
from push_common.region import Region
from push_common.region import check_region as _check_region
from push_common.status import STATUS_NAMES
from push_models.bags import BagError, expand_bag_paths, open_bag

LOG = logging.getLogger(__name__)

RESULT_TOPIC = "/push_result"
RESULT_TYPE = "push_interfaces/msg/PushResult"
BOX_TOPIC = "/box/info"
BOX_TYPE = "push_interfaces/msg/BoxInfo"
#: The box of both simulated worlds (push_common.world_config), which every bag recorded before
#: /box/info existed holds: [size_x, size_y] m.
DEFAULT_BOX_SIZE = (0.16, 0.10)
#: ... and their pusher rod's radius, m.
DEFAULT_PUSHER_RADIUS = 0.01
ACTION_COLUMNS = ("s", "alpha", "push_length")
INPUT_COLUMNS = ("x", "y", "theta") + ACTION_COLUMNS
TARGET_COLUMNS = ("dx_box", "dy_box", "dtheta")
# PushResult status codes (push_common.status) -> skip reason of a failed push.
SKIP_REASONS = tuple(f"failed:{name}" for code, name in STATUS_NAMES.items() if code) + (
    "failed:unknown_status", "inconsistent_status", "non_finite", "zero_direction",
    "invalid_command", "undecodable",
    "repeated_message", "outside_table")


class DatasetError(Exception):
    """Bad input to the data set; the message names the file or value and what is wrong."""


def parse_region(text: str) -> Region:
    """'xmin,xmax,ymin,ymax' (metres) -> a region; DatasetError when malformed."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise DatasetError(f"region {text!r}: expected four numbers xmin,xmax,ymin,ymax") from None
    return check_region(values)



def check_region(region: Sequence[float]) -> Region:
    """Validate a region (x_min, x_max, y_min, y_max); DatasetError naming the values."""
    return _check_region(region, "region", DatasetError)


def in_regions(xy: np.ndarray, regions: Iterable[Sequence[float]]) -> np.ndarray:
    """[N] bool: which points xy [N, 2] lie in any region (closed rectangles)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    mask = np.zeros(len(xy), dtype=bool)
    for region in regions:
        x0, x1, y0, y1 = check_region(region)
        mask |= (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
    return mask


def _split_unit(seed: int, bag: str, cid: int) -> float:
    """A number in [0, 1) fixed by (seed, bag, command id): the split key of a row. Not the
    stamp: it is the wall clock of the recording, so the same pushes recorded twice (the same
    seeds, a fresh collection) would split, and train, differently."""
    digest = hashlib.blake2b(f"{seed}\0{bag}\0{cid}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") / 2.0 ** 64


@dataclass
class Transitions:
    """N push transitions (see module docstring).

    Attributes:
        states: [N, 3] x_t, world frame (m, m, rad).
        actions: [N, 3] u_t = (s, alpha, L), box frame (push_common.geometry).
        next_states: [N, 3] x_{t+1}, world frame.
        bag: [N] name of the bag each row came from (its directory or file name).
        stamp_ns: [N] int64 header stamp of the PushResult, nanoseconds.
        command_id: [N] uint64 PushCommand id.
        box_size: (size_x, size_y) of the pushed box, m.
        pusher_radius: radius of the round pusher, m.
    """

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    bag: np.ndarray
    stamp_ns: np.ndarray
    command_id: np.ndarray
    box_size: tuple = DEFAULT_BOX_SIZE
    pusher_radius: float = DEFAULT_PUSHER_RADIUS

    def __post_init__(self):
        self.states = np.asarray(self.states, dtype=float).reshape(-1, 3)
        self.actions = np.asarray(self.actions, dtype=float).reshape(-1, 3)
        self.next_states = np.asarray(self.next_states, dtype=float).reshape(-1, 3)
        self.bag = np.asarray(self.bag, dtype=str).reshape(-1)
        self.stamp_ns = np.asarray(self.stamp_ns, dtype=np.int64).reshape(-1)
        self.command_id = np.asarray(self.command_id, dtype=np.uint64).reshape(-1)
        self.box_size = check_box_size(self.box_size)
        self.pusher_radius = float(self.pusher_radius)
        if not (np.isfinite(self.pusher_radius) and self.pusher_radius >= 0):
            raise DatasetError(f"pusher_radius must be >= 0 m, got {self.pusher_radius}")
        n = len(self.states)
        lengths = {name: len(getattr(self, name)) for name in
                   ("actions", "next_states", "bag", "stamp_ns", "command_id")}
        if any(v != n for v in lengths.values()):
            raise ValueError(f"Transitions: every field needs {n} rows (states), got {lengths}")

    @property
    def push_length(self) -> np.ndarray:
        """[N] push lengths, m (the actions' L)."""
        return self.actions[:, 2]

    @property
    def half_extents(self) -> tuple[float, float]:
        return (self.box_size[0] / 2.0, self.box_size[1] / 2.0)

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def empty(cls, box_size=DEFAULT_BOX_SIZE,
              pusher_radius: float = DEFAULT_PUSHER_RADIUS) -> "Transitions":
        z = np.zeros((0, 3))
        return cls(z, z, z, np.zeros(0, dtype=str), np.zeros(0, np.int64),
                   np.zeros(0, np.uint64), box_size, pusher_radius)

    @classmethod
    def concat(cls, parts: Iterable["Transitions"]) -> "Transitions":
        """All rows of ``parts``, in order; DatasetError when they hold different boxes (empty
        parts do not count)."""
        parts = list(parts)
        if not parts:
            return cls.empty()
        kinds = {(p.box_size, p.pusher_radius) for p in parts if len(p)} or \
            {(parts[0].box_size, parts[0].pusher_radius)}
        if len(kinds) > 1:
            named = sorted({f"{p.bag[0]}: {p.box_size[0]:.4f} x {p.box_size[1]:.4f} m box, "
                            f"pusher radius {p.pusher_radius:.4f} m" for p in parts if len(p)})
            raise DatasetError(f"the bags hold different objects or pushers "
                               f"({'; '.join(named)}): train one model per object")
        box, radius = kinds.pop()
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS),
                   box_size=box, pusher_radius=radius)

    def __add__(self, other: "Transitions") -> "Transitions":
        return Transitions.concat([self, other])

    def __len__(self) -> int:
        return len(self.states)

    def select(self, index) -> "Transitions":
        """The rows picked by a bool mask [N] or an index array."""
        return Transitions(*(getattr(self, f)[index] for f in _FIELDS), box_size=self.box_size,
                           pusher_radius=self.pusher_radius)

    # -- model arrays --------------------------------------------------------------------------
    def inputs(self) -> np.ndarray:
        """[N, 6] model inputs h = [x, y, theta, s, alpha, L]."""
        return np.column_stack([self.states, self.actions])

    def targets(self) -> np.ndarray:
        """[N, 3] state change in the box frame of x_t: (dx, dy) m, dtheta rad in (-pi, pi]."""
        if not len(self):
            return np.zeros((0, 3))
        return state_delta_box(self.states, self.next_states)

    # -- subsets -------------------------------------------------------------------------------
    def split_index(self, fractions: Sequence[float] = (0.8, 0.1, 0.1), seed: int = 0
                    ) -> np.ndarray:
        """[N] int: which part each row belongs to.

        A row's part depends only on (seed, bag, command id), never on the other rows, so
        adding bags never moves a transition from training to test, and never on when the row
        was recorded, so a collection run again with the same seeds splits the same way.
        """
        f = np.asarray(fractions, dtype=float)
        if f.ndim != 1 or len(f) < 1 or np.any(f < 0) or not np.isclose(f.sum(), 1.0):
            raise ValueError(f"fractions must be >= 0 and sum to 1, got {tuple(fractions)}")
        edges = np.cumsum(f)
        edges[-1] = 1.0
        u = np.array([_split_unit(seed, b, int(c)) for b, c in zip(self.bag, self.command_id)])
        return np.searchsorted(edges, u, side="right").clip(0, len(f) - 1)

    def split(self, fractions: Sequence[float] = (0.8, 0.1, 0.1), seed: int = 0
              ) -> tuple["Transitions", ...]:
        """Seeded, stable split into len(fractions) parts (default train, validation, test)."""
        part = self.split_index(fractions, seed)
        return tuple(self.select(part == i) for i in range(len(fractions)))

    def lesion(self, regions: Iterable[Sequence[float]]) -> tuple["Transitions", int]:
        """Drop every transition whose start (x, y) lies in any region (x_min, x_max, y_min, y_max).

        The paper's Experiment 1. Returns (kept transitions, number removed).
        """
        inside = in_regions(self.states[:, :2], list(regions))
        return self.select(~inside), int(inside.sum())

    # -- files ---------------------------------------------------------------------------------
    def save_npz(self, path, meta: Optional[dict] = None) -> Path:
        """Save every field, plus ``inputs``/``targets`` and a JSON ``meta`` string (with the
        columns, the box size and the action convention)."""
        path = Path(path)
        info = {"input_columns": INPUT_COLUMNS, "target_columns": TARGET_COLUMNS,
                "action": NPZ_ACTION, "box_size": list(self.box_size),
                "pusher_radius": self.pusher_radius,
                "target_frame": "box frame of the start state; dtheta wrapped to (-pi, pi]"}
        info.update(meta or {})
        np.savez(path, **{f: getattr(self, f) for f in _FIELDS}, inputs=self.inputs(),
                 targets=self.targets(), meta=np.array(json.dumps(info, default=str)))
        return path

    @classmethod
    def load_npz(cls, path) -> "Transitions":
        """Load a file written by :meth:`save_npz`; DatasetError when it is not one, or when it
        holds the first action convention (direction_x, direction_y, contact), which this
        reader does not guess at: export it again from its bags."""
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"])) if "meta" in data else {}
                if meta.get("action") != NPZ_ACTION:
                    raise DatasetError(
                        f"{path}: written with the action columns "
                        f"{meta.get('input_columns', '?')[3:]} (not {list(ACTION_COLUMNS)}): "
                        "export it again from its bags (push_dataset export)")
                return cls(*(data[f] for f in _FIELDS), box_size=tuple(meta["box_size"]),
                           pusher_radius=float(meta["pusher_radius"]))
        except (OSError, KeyError, ValueError) as exc:
            raise DatasetError(f"{path}: not a transitions .npz file ({exc})") from None

    def save_csv(self, path) -> Path:
        """One row per transition: bag, stamp, id, inputs (actions: s, alpha, L), next state,
        targets (the box size is in the .npz export's meta, not here)."""
        path = Path(path)
        targets = self.targets()
        with path.open("w", newline="") as out:
            w = csv.writer(out)
            w.writerow(["bag", "stamp_ns", "command_id", *INPUT_COLUMNS, "next_x", "next_y",
                        "next_theta", *TARGET_COLUMNS])
            for i in range(len(self)):
                w.writerow([self.bag[i], int(self.stamp_ns[i]), int(self.command_id[i]),
                            *(repr(float(v)) for v in self.states[i]),
                            *(repr(float(v)) for v in self.actions[i]),
                            *(repr(float(v)) for v in self.next_states[i]),
                            *(repr(float(v)) for v in targets[i])])
        return path


NPZ_ACTION = "s, alpha, L (push_common.geometry)"
_FIELDS = ("states", "actions", "next_states", "bag", "stamp_ns", "command_id")


def check_box_size(box_size) -> tuple[float, float]:
    """(size_x, size_y) as floats > 0 (the first two of a longer sequence); DatasetError
    naming the values otherwise."""
    try:
        sx, sy = (float(v) for v in tuple(box_size)[:2])
    except (TypeError, ValueError):
        raise DatasetError(f"box_size must be (size_x, size_y) in metres, got {box_size!r}"
                           ) from None
    if not (np.isfinite(sx) and np.isfinite(sy) and sx > 0 and sy > 0):
        raise DatasetError(f"box_size must be two finite sizes > 0 m, got ({sx}, {sy})")
    return (sx, sy)


@dataclass
class BagReport:
    """What reading one bag gave."""

    path: str
    closed: bool = True
    storage: str = ""
    topics: dict = field(default_factory=dict)    # topic -> (msgtype, message count)
    results: int = 0                              # PushResult messages read
    transitions: int = 0
    skipped: Counter = field(default_factory=Counter)
    errors: list = field(default_factory=list)    # the bag, or part of it, could not be read
    notes: list = field(default_factory=list)     # unusual but read (not closed, ...)
    box_size: Optional[tuple] = None              # (size_x, size_y) m of the pushed box
    box_source: str = ""                          # where box_size came from
    pusher_radius: Optional[float] = None         # m, from /box/info (else the default)

    @property
    def ok(self) -> bool:
        return not self.errors


@dataclass
class ReadReport:
    """Per bag: topics, counts, transitions, skipped by reason, errors (see :class:`BagReport`)."""

    bags: list = field(default_factory=list)

    @property
    def errors(self) -> list[str]:
        return [e for b in self.bags for e in b.errors]

    @property
    def left_out(self) -> list[str]:
        """Bags that gave no transition because of an error."""
        return [b.path for b in self.bags if b.errors and not b.transitions]

    @property
    def skipped(self) -> Counter:
        total: Counter = Counter()
        for b in self.bags:
            total.update(b.skipped)
        return total

    @property
    def transitions(self) -> int:
        return sum(b.transitions for b in self.bags)

    def lines(self) -> list[str]:
        """A human-readable summary, one bag after another."""
        out = []
        for b in self.bags:
            state = "closed" if b.closed else "NOT CLOSED"
            out.append(f"{b.path} ({b.storage or '?'}, {state}): {b.results} push results, "
                       f"{b.transitions} transitions")
            if b.box_size:
                out.append(f"  box {b.box_size[0]:g} x {b.box_size[1]:g} m ({b.box_source})")
            for topic, (msgtype, count) in sorted(b.topics.items()):
                out.append(f"  topic {topic} [{msgtype}]: {count} messages")
            for reason, count in sorted(b.skipped.items()):
                out.append(f"  skipped {reason}: {count}")
            out += [f"  note: {n}" for n in b.notes]
            out += [f"  error: {e}" for e in b.errors]
        return out


def _finite(*values) -> bool:
    return all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in values)


def _outside(xy, table: Optional[Region]) -> bool:
    return table is not None and not bool(in_regions(np.asarray(xy)[:2], [table])[0])


def bag_box(bag, store) -> tuple[Optional[tuple], float, str]:
    """(box size (size_x, size_y), pusher radius, what it is) from a bag's /box/info, or
    (None, DEFAULT_PUSHER_RADIUS, why not)."""
    none = (None, DEFAULT_PUSHER_RADIUS)
    if BOX_TOPIC not in bag.topics:
        return (*none, f"no {BOX_TOPIC} in the bag")
    if bag.topics[BOX_TOPIC].msgtype != BOX_TYPE:
        return (*none, f"{BOX_TOPIC} has type {bag.topics[BOX_TOPIC].msgtype}, expected "
                       f"{BOX_TYPE}")
    for _topic, msgtype, _stamp, raw in bag.messages([BOX_TOPIC]):
        try:
            msg = store.deserialize_cdr(raw, msgtype)
            size = check_box_size((msg.size_x, msg.size_y))
            radius = float(msg.pusher_radius)
            if not (np.isfinite(radius) and radius >= 0):
                raise DatasetError(f"pusher_radius {radius}")
        except Exception as exc:  # noqa: BLE001 - rosbags: many types for bad bytes
            return (*none, f"{BOX_TOPIC} unreadable ({exc})")
        return size, radius, f"{msg.name or 'box'} from {msg.source or 'unknown source'}"
    return (*none, f"{BOX_TOPIC} has no message")


def read_bag(path, topic: str = RESULT_TOPIC, table: Optional[Region] = None,
             box_size: Optional[Sequence[float]] = None) -> tuple[Transitions, BagReport]:
    """Transitions of one bag (directory, .mcap or .db3); never raises for a bad bag.

    Args:
        path: the bag.
        topic: the PushResult topic.
        table: optional (x_min, x_max, y_min, y_max): pushes starting or ending with the box
            centre outside are skipped as ``outside_table`` (the executor already reports a box
            that fell off as ``failed:box_off_table``).
        box_size: (size_x, size_y) m of the pushed box; None: the bag's /box/info, else
            DEFAULT_BOX_SIZE (module docstring; the report's notes say which).
    """
    report = BagReport(str(path))
    try:
        bag = open_bag(path)
    except BagError as exc:
        report.errors.append(str(exc))
        report.closed = False
        return Transitions.empty(), report
    name = Path(path).name if Path(path).is_dir() else Path(path).stem
    rows: dict[str, list] = {f: [] for f in _FIELDS}
    seen = set()
    with bag:
        report.closed, report.storage = bag.closed, bag.storage
        report.topics = {t: (i.msgtype, i.count) for t, i in bag.topics.items()}
        if topic not in bag.topics:
            report.errors.append(f"{path}: no {topic} topic in the bag (topics: "
                                 f"{', '.join(sorted(bag.topics)) or 'none'})")
            report.notes += bag.notes
            report.errors = bag.problems + report.errors
            return Transitions.empty(), report
        if bag.topics[topic].msgtype != RESULT_TYPE:
            report.errors.append(f"{path}: {topic} has type {bag.topics[topic].msgtype}, "
                                 f"expected {RESULT_TYPE}")
            report.notes += bag.notes
            report.errors = bag.problems + report.errors
            return Transitions.empty(), report
        store = bag.typestore()
        size, radius, what = bag_box(bag, store)
        if box_size is not None:
            size, report.box_source = check_box_size(box_size), "given"
        elif size is None:
            size = DEFAULT_BOX_SIZE
            report.notes.append(f"{what}: assuming the simulated worlds' box "
                                f"{size[0]:g} x {size[1]:g} m and pusher radius {radius:g} m")
            report.box_source = f"default ({what})"
        else:
            report.box_source = what
        report.box_size, report.pusher_radius = size, radius
        half = (size[0] / 2.0, size[1] / 2.0)
        try:
            for _topic, msgtype, _stamp, raw in bag.messages([topic]):
                report.results += 1
                try:
                    msg = store.deserialize_cdr(raw, msgtype)
                except Exception:  # noqa: BLE001 - rosbags: many types for bad bytes
                    report.skipped["undecodable"] += 1
                    continue
                reason = skip_reason(msg, table, half)
                if reason:
                    report.skipped[reason] += 1
                    continue
                stamp = int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)
                key = (stamp, int(msg.command.id))
                if key in seen:
                    report.skipped["repeated_message"] += 1
                    continue
                seen.add(key)
                rows["states"].append(np.asarray(msg.pose_before, dtype=float))
                rows["actions"].append(command_action(msg.command, half))
                rows["next_states"].append(np.asarray(msg.pose_after, dtype=float))
                rows["bag"].append(name)
                rows["stamp_ns"].append(stamp)
                rows["command_id"].append(int(msg.command.id))
        except BagError as exc:
            report.errors.append(f"{exc} (kept the {report.results} results before)")
        report.notes += bag.notes
        report.errors = bag.problems + report.errors
    t = (Transitions(*(np.array(rows[f]) for f in _FIELDS), box_size=size,
                     pusher_radius=radius) if rows["states"] else Transitions.empty(size, radius))
    report.transitions = len(t)
    return t, report


def skip_reason(msg, table: Optional[Region] = None,
                half_extents: Optional[tuple] = None) -> str:
    """Why a PushResult (a decoded bag message or a live rclpy message) is not a transition:
    one of :data:`SKIP_REASONS` except ``repeated_message``/``undecodable``, or '' if it is.
    ``half_extents`` (a, b) of the box lets an implied-face command's angle be checked too."""
    status = int(msg.status)
    if not msg.success:
        return f"failed:{STATUS_NAMES.get(status, 'unknown_status')}"
    if status != 0:
        return "inconsistent_status"
    c = msg.command
    if not _finite(msg.pose_before, msg.pose_after, c.direction_x, c.direction_y, c.contact,
                   c.push_length) or len(msg.pose_before) != 3 or len(msg.pose_after) != 3:
        return "non_finite"
    if np.hypot(c.direction_x, c.direction_y) <= 1e-12:
        return "zero_direction"
    why, _ = check_command(c, None, MAX_PUSH_ANGLE, half_extents)
    if why:
        return "invalid_command"
    if _outside(msg.pose_before, table) or _outside(msg.pose_after, table):
        return "outside_table"
    return ""


def read_transitions(paths, topic: str = RESULT_TOPIC, table: Optional[Region] = None,
                     box_size: Optional[Sequence[float]] = None
                     ) -> tuple[Transitions, ReadReport]:
    """Transitions of every bag in ``paths`` (directories, .mcap/.db3 files, or folders of bags).

    Bad bags are recorded in the report (one error line each, naming the file) and left out;
    the others are kept. Raises DatasetError when ``paths`` is empty, no bag could be read, or
    the bags hold boxes of different sizes. ``box_size`` as :func:`read_bag`.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = list(paths)
    if not paths:
        raise DatasetError("no bag given")
    report = ReadReport()
    parts = []
    for path in expand_bag_paths(paths):
        t, bag_report = read_bag(path, topic, table, box_size)
        parts.append(t)
        report.bags.append(bag_report)
        for err in bag_report.errors:
            LOG.warning("%s", err)
    if all(b.errors and not b.results for b in report.bags):
        raise DatasetError("no bag could be read: " + "; ".join(report.errors))
    return Transitions.concat(parts), report


def coverage(t: Transitions, cell: float = 0.05, bounds: Optional[Region] = None) -> dict:
    """How well the data cover states and actions.

    Returns a dict: per-state-dimension min/max/mean, the fraction of ``cell``-sized squares of
    ``bounds`` (default: the start positions' bounding box) that hold at least one start, the
    pushes per face (-x, -y, +x, +y), the contacts in 4 quarters of [0, 1], the push angles
    (degrees off the inward normal) and lengths, and the box size.
    """
    out: dict = {"transitions": len(t)}
    if not len(t):
        return out
    for i, name in enumerate(("x", "y", "theta")):
        col = t.states[:, i]
        out[name] = {"min": float(col.min()), "max": float(col.max()), "mean": float(col.mean())}
    if bounds is None:
        x0, y0 = t.states[:, :2].min(0)
        x1, y1 = t.states[:, :2].max(0)
        bounds = (float(x0), float(max(x1, x0 + cell)), float(y0), float(max(y1, y0 + cell)))
    x0, x1, y0, y1 = check_region(bounds)
    nx = max(1, int(np.ceil((x1 - x0) / cell - 1e-9)))  # 0.3 / 0.1 is 3, not 4
    ny = max(1, int(np.ceil((y1 - y0) / cell - 1e-9)))
    inside = in_regions(t.states[:, :2], [bounds])
    ix = np.clip(((t.states[inside, 0] - x0) / cell).astype(int), 0, nx - 1)
    iy = np.clip(((t.states[inside, 1] - y0) / cell).astype(int), 0, ny - 1)
    occupied = len(set(zip(ix.tolist(), iy.tolist())))
    out["cells"] = {"bounds": bounds, "cell": cell, "occupied": occupied, "total": nx * ny,
                    "fraction": occupied / (nx * ny)}
    face = np.minimum(np.floor(np.mod(t.actions[:, 0], 4.0)), 3).astype(int)
    out["faces"] = np.bincount(face, minlength=4).tolist()
    contact = np.mod(t.actions[:, 0], 4.0) - face
    out["contact_quarters"] = np.bincount(np.clip((contact * 4).astype(int), 0, 3),
                                          minlength=4).tolist()
    out["angle_deg"] = {"min": float(np.degrees(t.actions[:, 1].min())),
                        "max": float(np.degrees(t.actions[:, 1].max())),
                        "abs_mean": float(np.degrees(np.abs(t.actions[:, 1]).mean()))}
    out["push_length"] = {"min": float(t.push_length.min()), "max": float(t.push_length.max()),
                          "mean": float(t.push_length.mean())}
    out["box_size"] = list(t.box_size)
    return out
