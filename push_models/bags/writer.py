"""Writing rosbag2 bags (version 9, MCAP or sqlite3) that survive a killed recorder (pure).

Writing goes through rosbags' ``Writer``. Its MCAP writer keeps messages in an in-memory chunk
until the chunk reaches 1 MiB, and its sqlite3 writer commits only on close, so a killed process
would lose everything: :meth:`BagWriter.flush` closes the pending MCAP chunk and flushes the file
(or commits the sqlite3 transaction); the recorder calls it periodically. Splitting by file size or
duration writes ``<bag>_0.mcap``, ``<bag>_1.mcap``, ... into one bag directory with one
metadata.yaml, as ``ros2 bag record --max-bag-size`` does (the file being written lives in
``<bag>/<bag>_<i>/`` until it is finished).
"""
from __future__ import annotations

import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from push_models.bags.errors import BagError
from push_models.bags.msgtypes import project_typestore, register_installed_types

LOG = logging.getLogger(__name__)

STORAGES = ("mcap", "sqlite3")
COMPRESSIONS = ("none", "zstd")


def check_storage(storage: str, compression: str) -> None:
    """ValueError unless ``storage`` and ``compression`` go together (zstd is MCAP chunk
    compression, so mcap storage only)."""
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    if compression not in COMPRESSIONS or (compression != "none" and storage != "mcap"):
        raise ValueError(f"compression must be one of {COMPRESSIONS} (zstd with mcap only), "
                         f"got {compression!r} with storage {storage!r}")


def qos_record(history: int, depth: int, reliability: int, durability: int,
               liveliness: int = 1, lease_ns: int = 0, deadline_ns: int = 0,
               lifespan_ns: int = 0) -> Qos:
    """A rosbags QoS record from the rmw enum values (the same numbers as rclpy's policies)."""
    def t(ns: int) -> QosTime:
        return QosTime(int(ns) // 10**9, int(ns) % 10**9)
    return Qos(QosHistory(history), int(depth), QosReliability(reliability),
               QosDurability(durability), t(deadline_ns), t(lifespan_ns),
               QosLiveliness(liveliness), t(lease_ns), False)


@dataclass
class _Topic:
    name: str
    msgtype: str
    qos: list


class BagWriter:
    """Serialized messages into one rosbag2 (version 9) bag directory, flushable and splittable.

    Args:
        path: the bag directory to create (must not exist).
        storage: "mcap" or "sqlite3".
        typestore: knows every type that will be added (default :func:`project_typestore`).
        max_file_size: bytes per data file before starting the next one (0: never).
        max_file_duration_ns: nanoseconds of messages per data file (0: never).
        compression: "none", or "zstd" (MCAP chunk compression, which every MCAP reader reads).
    """

    def __init__(self, path, storage: str = "mcap", typestore: Optional[Typestore] = None,
                 max_file_size: int = 0, max_file_duration_ns: int = 0,
                 compression: str = "none"):
        try:
            check_storage(storage, compression)
        except ValueError as exc:
            raise BagError(str(exc)) from None
        self.compression = compression
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already; a bag is never overwritten")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"cannot create the folder of bag {self.path}: {exc}") from None
        self.storage = storage
        self.typestore = typestore if typestore is not None else project_typestore()
        self.max_file_size = int(max_file_size)
        self.max_file_duration_ns = int(max_file_duration_ns)
        self.split = self.max_file_size > 0 or self.max_file_duration_ns > 0
        self.counts: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._connections: dict = {}
        self._parts: list[dict] = []        # metadata of the closed data files (split only)
        self._writer: Optional[Writer] = None
        self._part_start_ns: Optional[int] = None
        self._part_count = 0
        self._unflushed = 0
        if self.split:
            self.path.mkdir()
        self._open_part()

    # -- parts ---------------------------------------------------------------------------------
    def _part_dir(self) -> Path:
        return self.path / f"{self.path.name}_{len(self._parts)}" if self.split else self.path

    def _open_part(self) -> None:
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(self._part_dir(), version=9, storage_plugin=plugin)
        if self.compression == "zstd":  # MCAP chunk compression: every MCAP reader handles it
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.open()
        store = writer.storage
        # Periodic flushing needs these rosbags internals; fail loudly if an upgrade moved them.
        needed = ("chunk", "close_chunk", "bio") if self.storage == "mcap" else ("conn",)
        if not all(hasattr(store, name) for name in needed):
            writer.abort()
            raise BagError(f"this rosbags version's {type(store).__name__} lacks {needed}: "
                           f"BagWriter.flush cannot work; pin rosbags==0.11.9")
        self._writer = writer
        self._connections = {}
        self._part_start_ns = None
        self._part_count = 0
        for topic in self._topics.values():
            self._add_connection(topic)

    def _add_connection(self, topic: _Topic) -> None:
        self._connections[topic.name] = self._writer.add_connection(
            topic.name, topic.msgtype, typestore=self.typestore, offered_qos_profiles=topic.qos)

    def _close_part(self) -> None:
        writer, self._writer = self._writer, None
        writer.close()
        if not self.split:
            return
        part_dir = writer.path
        meta = YAML(typ="safe").load((part_dir / "metadata.yaml").read_text())
        info = meta["rosbag2_bagfile_information"]
        data_file = part_dir / info["relative_file_paths"][0]
        target = self.path / data_file.name
        data_file.replace(target)
        shutil.rmtree(part_dir)
        self._parts.append(info)

    def _current_size(self) -> int:
        store = self._writer.storage
        if self.storage == "mcap":
            return store.bio.tell() + store.chunk.bio.tell()
        return os.path.getsize(store.path)

    # -- public --------------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        """Declare a topic (once). Raises BagError for an unknown type or a repeated topic."""
        if topic in self._topics:
            raise BagError(f"topic {topic} was already added with type "
                           f"{self._topics[topic].msgtype}")
        if msgtype not in self.typestore.fielddefs:
            register_installed_types(self.typestore, [msgtype])
        entry = _Topic(topic, msgtype, list(offered_qos))
        self._add_connection(entry)
        self._topics[topic] = entry
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Append one serialized (CDR) message; may start the next data file first."""
        if self._writer is None:
            raise BagError(f"bag {self.path} is closed")
        if topic not in self._connections:
            raise BagError(f"topic {topic} was not added to bag {self.path}")
        if self.split and self._part_count > 0:
            too_long = (self.max_file_duration_ns > 0
                        and timestamp_ns - self._part_start_ns >= self.max_file_duration_ns)
            too_big = self.max_file_size > 0 and self._current_size() >= self.max_file_size
            if too_long or too_big:
                self._close_part()
                self._open_part()
        if self._part_start_ns is None:
            self._part_start_ns = timestamp_ns
        self._writer.write(self._connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1
        self._part_count += 1
        self._unflushed += 1

    def flush(self, fsync: bool = False) -> int:
        """Put every message written so far on disk (readable after a crash). Returns how many."""
        if self._writer is None or not self._unflushed:
            return 0
        store = self._writer.storage
        if self.storage == "mcap":
            if store.chunk.msgs:
                store.close_chunk()
            store.bio.flush()
            if fsync:
                os.fsync(store.bio.fileno())
        else:
            store.conn.commit()
        flushed, self._unflushed = self._unflushed, 0
        return flushed

    def close(self) -> Path:
        """Finish the data file(s) and write metadata.yaml. Returns the bag directory."""
        if self._writer is None:
            return self.path
        self._close_part()
        if self.split:
            self._write_split_metadata()
        return self.path

    def abort(self) -> None:
        """Close the files without metadata (the bag reads as not closed)."""
        if self._writer is None:
            return
        try:
            self.flush()
        except Exception:  # best effort: the bag is being abandoned
            LOG.warning("flush before abort failed for %s", self.path, exc_info=True)
        writer, self._writer = self._writer, None
        writer.abort()

    @property
    def closed(self) -> bool:
        return self._writer is None

    def _write_split_metadata(self) -> None:
        parts = self._parts
        topics: dict[str, dict] = {}
        for info in parts:
            for entry in info["topics_with_message_count"]:
                name = entry["topic_metadata"]["name"]
                if name in topics:
                    topics[name]["message_count"] += entry["message_count"]
                else:
                    topics[name] = {"topic_metadata": dict(entry["topic_metadata"]),
                                    "message_count": entry["message_count"]}
        counted = [p for p in parts if p["message_count"]]
        start = min((p["starting_time"]["nanoseconds_since_epoch"] for p in counted), default=0)
        end = max((p["starting_time"]["nanoseconds_since_epoch"] + p["duration"]["nanoseconds"]
                   for p in counted), default=0)
        info = {
            "version": 9,
            "storage_identifier": self.storage,
            "relative_file_paths": [p["relative_file_paths"][0] for p in parts],
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(p["message_count"] for p in parts),
            "topics_with_message_count": list(topics.values()),
            "compression_format": "",
            "compression_mode": "",
            "files": [f for p in parts for f in p["files"]],
            "custom_data": None,
            "ros_distro": "rosbags",
        }
        tmp = self.path / "metadata.yaml.tmp"
        yaml = YAML(typ="safe")
        yaml.default_flow_style = False
        with tmp.open("w") as out:
            yaml.dump({"rosbag2_bagfile_information": info}, out)
        tmp.replace(self.path / "metadata.yaml")
