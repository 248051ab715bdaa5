"""Small generated bags for the data tests: PushResults written with rosbags' Writer directly
(not with the project's writer), so the reader is checked against an independent writer.

A Push's command is written as given: ``face`` 0 (implied: the first convention, the face that
the direction implies) or 1..4 (named). :func:`write_bag` with ``legacy=True`` writes it with the
message definitions of before PushCommand had a face (the bags recorded then), and with
``box=(size_x, size_y, radius)`` a /box/info message first."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from push_models.bags import project_typestore

RESULT = "push_interfaces/msg/PushResult"
COMMAND = "push_interfaces/msg/PushCommand"
BOX = "push_interfaces/msg/BoxInfo"
POSE = "geometry_msgs/msg/PoseStamped"
# PushCommand and PushResult as they were before the general push (no face field): the bags
# recorded then carry these definitions.
LEGACY_COMMAND = """std_msgs/Header header
uint64 id
float64 direction_x
float64 direction_y
float64 contact
float64 push_length
"""
LEGACY_RESULT = """std_msgs/Header header
uint8 STATUS_SUCCESS = 0
uint8 STATUS_INVALID_COMMAND = 1
uint8 STATUS_BUSY = 2
uint8 STATUS_IK_FAILED = 3
uint8 STATUS_OUT_OF_WORKSPACE = 4
uint8 STATUS_BOX_OFF_TABLE = 5
uint8 STATUS_EXECUTION_FAILED = 6
uint8 STATUS_DUPLICATE = 7
PushCommand command
float64[3] pose_before
float64[3] pose_after
bool success
uint8 status
string message
"""


@dataclass
class Push:
    """One PushResult to write."""

    id: int
    before: tuple
    after: tuple
    direction: tuple = (1.0, 0.0)
    contact: float = 0.5
    push_length: float = 0.05
    success: bool = True
    status: int = 0
    stamp_ns: int = 0
    face: int = 0


def random_pushes(n: int, seed: int = 0, t0_ns: int = 10**18) -> list[Push]:
    """n successful pushes with random start poses over x [0.5, 0.8], y [-0.45, -0.05]."""
    rng = np.random.default_rng(seed)
    pushes = []
    for i in range(n):
        before = (rng.uniform(0.5, 0.8), rng.uniform(-0.45, -0.05), rng.uniform(-3.0, 3.0))
        after = (before[0] + rng.normal(0, 0.02), before[1] + rng.normal(0, 0.02),
                 float(np.angle(np.exp(1j * (before[2] + rng.normal(0, 0.2))))))
        angle = rng.uniform(-np.pi, np.pi)
        pushes.append(Push(i + 1, before, after, (2.0 * np.cos(angle), 2.0 * np.sin(angle)),
                           float(rng.uniform()), 0.05, True, 0, t0_ns + i * 10**9))
    return pushes


def serialize(store, push: Push) -> bytes:
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    stamp = Time(sec=push.stamp_ns // 10**9, nanosec=push.stamp_ns % 10**9)
    fields = dict(header=Header(stamp=stamp, frame_id="box"), id=push.id,
                  direction_x=float(push.direction[0]), direction_y=float(push.direction[1]),
                  contact=float(push.contact), push_length=float(push.push_length))
    if any(name == "face" for name, _ in store.fielddefs[COMMAND][1]):
        fields["face"] = int(push.face)
    cmd = T[COMMAND](**fields)
    msg = T[RESULT](header=Header(stamp=stamp, frame_id="world"), command=cmd,
                    pose_before=np.array(push.before, dtype=float),
                    pose_after=np.array(push.after, dtype=float), success=push.success,
                    status=push.status, message="")
    return store.serialize_cdr(msg, RESULT)


def pose_bytes(store, t_ns: int, x: float) -> bytes:
    T = store.types
    msg = T[POSE](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
        frame_id="world"),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    return store.serialize_cdr(msg, POSE)


def legacy_typestore():
    """rosbags' Jazzy types plus PushCommand / PushResult as they were before the face field."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    types = get_types_from_msg(LEGACY_COMMAND, COMMAND)
    types.update(get_types_from_msg(LEGACY_RESULT.replace("PushCommand command",
                                                          "push_interfaces/PushCommand command"),
                                    RESULT))
    store.register(types)
    return store


def box_bytes(store, size_x: float, size_y: float, radius: float, t_ns: int = 0) -> bytes:
    T = store.types
    msg = T[BOX](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
        frame_id="box"), name="box", size_x=float(size_x), size_y=float(size_y), size_z=0.05,
        pusher_radius=float(radius), source="test")
    return store.serialize_cdr(msg, BOX)


def write_bag(path: Path, pushes: Optional[list[Push]], storage: str = "mcap", poses: int = 0,
              result_topic: str = "/push_result", legacy: bool = False,
              box: Optional[tuple] = None) -> Path:
    """A closed bag with ``pushes`` on result_topic (None: no such topic), ``poses``
    PoseStamped on /box/pose, and with ``box`` (size_x, size_y, pusher radius) a /box/info;
    ``legacy``: the message definitions of before the face field."""
    store = legacy_typestore() if legacy else project_typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        if box is not None:
            box_conn = writer.add_connection("/box/info", BOX, typestore=store)
            writer.write(box_conn, 10**18 - 1, box_bytes(store, *box))
        if pushes is not None:
            conn = writer.add_connection(result_topic, RESULT, typestore=store)
        pose_conn = writer.add_connection("/box/pose", POSE, typestore=store) if poses else None
        t0 = min((p.stamp_ns for p in pushes), default=10**18) if pushes else 10**18
        for i in range(poses):
            writer.write(pose_conn, t0 + i * 10**7, pose_bytes(store, t0 + i * 10**7, 0.01 * i))
        for push in pushes or []:
            writer.write(conn, push.stamp_ns, serialize(store, push))
    return path
