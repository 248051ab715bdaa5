"""rosbag2 bags of the push system: message types, a flushing writer and a tolerant reader (pure).

No rclpy here: the recorder and player nodes (``recorder_node``, ``bag_player``) and the data set
(``push_models.dataset``) share this module.

* **Types.** rosbags' Jazzy typestore knows the common interfaces; our ``push_interfaces`` types are
  read from the *installed* ``.msg`` files (``ament_index_python``: ``share/push_interfaces/msg``)
  and registered with :func:`rosbags.typesys.get_types_from_msg`, so every bag carries the exact
  message definitions (MCAP schema ``ros2msg`` text and the RIHS01 type hash, equal to the one
  rosidl generates) and ``ros2 bag``, Foxglove and the ``mcap`` readers decode it.
* **Writing** (:class:`BagWriter`): rosbags' ``Writer`` (rosbag2 version 9, MCAP or sqlite3).
  rosbags' MCAP writer keeps messages in an in-memory chunk until the chunk reaches 1 MiB, and the
  sqlite3 writer commits only on close, so a killed process would lose everything.
  :meth:`BagWriter.flush` closes the pending MCAP chunk and flushes the file (or commits the
  sqlite3 transaction); the recorder calls it periodically. Splitting by file size or duration
  writes ``<bag>_0.mcap``, ``<bag>_1.mcap``, ... into one bag directory with one metadata.yaml, as
  ``ros2 bag record --max-bag-size`` does.
* **Reading** (:func:`open_bag`): a closed bag through rosbags' ``Reader``; a bag that was not
  closed (no metadata.yaml: the recorder was killed) or a truncated MCAP file is read record by
  record up to the last complete one, and says so.

Bag layout written here (split or not, the data files are named like ``ros2 bag``'s)::

    <bag>/metadata.yaml          written on close only
    <bag>/<bag>.mcap             without splitting
    <bag>/<bag>_0.mcap, ...      with splitting; the file being written lives in <bag>/<bag>_<i>/
"""
from __future__ import annotations

import heapq
import logging
import os
import shutil
import sqlite3
import struct
import tempfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Optional, Sequence

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

LOG = logging.getLogger(__name__)

#: Packages whose message types are always registered from their installed .msg files.
PROJECT_MSG_PACKAGES = ("push_interfaces",)
STORAGES = ("mcap", "sqlite3")
COMPRESSIONS = ("none", "zstd")
_SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SEPARATOR = "=" * 80


class BagError(Exception):
    """A bag cannot be written or read; the message names the file and what is wrong."""


# --- message types ------------------------------------------------------------------------------
def _split_msgtype(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2:  # "pkg/Name" (the ROS 1 / rosbag2 msgdef spelling)
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise BagError(f"message type {msgtype!r} is not of the form 'package/msg/Name'")
    return parts[0], parts[1], parts[2]


def installed_msg_file(msgtype: str) -> Path:
    """The installed ``.msg`` file of ``msgtype`` ("pkg/msg/Name"), via the ament index."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    pkg, kind, name = _split_msgtype(msgtype)
    try:
        share = Path(get_package_share_directory(pkg))
    except (PackageNotFoundError, ValueError, LookupError) as exc:
        raise BagError(f"package {pkg!r} of type {msgtype!r} is not installed in "
                       f"AMENT_PREFIX_PATH ({exc}); run scripts/setup.sh and source "
                       f"scripts/env.sh") from None
    path = share / kind / f"{name}.msg"
    if not path.is_file():
        raise BagError(f"{path} does not exist: {msgtype!r} is not an installed message type")
    return path


def _field_types(parsetree) -> Iterator[str]:
    """Names of the message types a parse tree's fields refer to."""
    _consts, fields = parsetree
    for _name, desc in fields:
        while desc[0].name in ("ARRAY", "SEQUENCE"):
            desc = desc[1][0]
        if desc[0].name == "NAME":
            yield desc[1]


def register_installed_types(typestore: Typestore, msgtypes: Iterable[str]) -> list[str]:
    """Register ``msgtypes`` and every type they use from their installed ``.msg`` files.

    Types the typestore already has are left alone. Returns the names registered.
    Raises BagError when a type (or one it uses) is not installed.
    """
    todo = [t for t in msgtypes if t not in typestore.fielddefs]
    found: dict = {}
    while todo:
        msgtype = todo.pop()
        if msgtype in found or msgtype in typestore.fielddefs:
            continue
        types = get_types_from_msg(installed_msg_file(msgtype).read_text(), msgtype)
        found.update(types)
        for tree in types.values():
            todo.extend(t for t in _field_types(tree)
                        if t not in found and t not in typestore.fielddefs)
    if found:
        typestore.register(found)
    return sorted(found)


def project_msgtypes(packages: Sequence[str] = PROJECT_MSG_PACKAGES) -> list[str]:
    """Every message type of the installed project packages ('push_interfaces/msg/...')."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    names = []
    for pkg in packages:
        try:
            msg_dir = Path(get_package_share_directory(pkg)) / "msg"
        except (PackageNotFoundError, ValueError, LookupError):
            raise BagError(f"package {pkg!r} is not installed in AMENT_PREFIX_PATH: run "
                           f"scripts/setup.sh and source scripts/env.sh") from None
        names += [f"{pkg}/msg/{p.stem}" for p in sorted(msg_dir.glob("*.msg"))]
    return names


def project_typestore(extra_msgtypes: Iterable[str] = ()) -> Typestore:
    """rosbags' ROS 2 Jazzy typestore plus the installed project types and ``extra_msgtypes``."""
    store = get_typestore(Stores.ROS2_JAZZY)
    register_installed_types(store, list(project_msgtypes()) + list(extra_msgtypes))
    return store


def types_from_msgdef(msgtype: str, msgdef: str) -> dict:
    """Parse a rosbag2 ``ros2msg`` definition (the type's text, then ``MSG: pkg/Name`` sections)."""
    types: dict = {}
    name = msgtype
    lines: list[str] = []
    for line in msgdef.splitlines() + [_SEPARATOR]:
        if line.strip() == _SEPARATOR:
            if name is not None:
                types.update(get_types_from_msg("\n".join(lines), name))
            name, lines = None, []
        elif name is None and line.startswith("MSG: "):
            pkg, kind, short = _split_msgtype(line[5:].strip())
            name = f"{pkg}/{kind}/{short}"
        else:
            lines.append(line)
    return types


def reader_typestore(connections: Iterable[tuple[str, str]]) -> tuple[Typestore, list[str]]:
    """A typestore that decodes a bag: its embedded definitions first, installed ones for the rest.

    Args:
        connections: (msgtype, msgdef text) per topic; msgdef may be empty.
    Returns:
        the typestore and a list of notes (definitions that could not be used).
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    notes = []
    for msgtype, msgdef in connections:
        if msgtype in store.fielddefs or not msgdef:
            continue
        try:
            store.register(types_from_msgdef(msgtype, msgdef))
        except Exception as exc:  # rosbags raises several types for a bad definition
            notes.append(f"embedded definition of {msgtype} not usable: {exc}")
    try:
        register_installed_types(store, project_msgtypes())
    except BagError as exc:
        notes.append(str(exc))
    except Exception as exc:  # an installed type that conflicts with the bag's own definition
        notes.append(f"installed project types not registered: {exc}")
    for msgtype, _ in connections:
        if msgtype not in store.fielddefs:
            try:
                register_installed_types(store, [msgtype])
            except BagError as exc:
                notes.append(str(exc))
    return store, notes


# --- QoS ----------------------------------------------------------------------------------------
def qos_record(history: int, depth: int, reliability: int, durability: int,
               liveliness: int = 1, lease_ns: int = 0, deadline_ns: int = 0,
               lifespan_ns: int = 0) -> Qos:
    """A rosbags QoS record from the rmw enum values (the same numbers as rclpy's policies)."""
    def t(ns: int) -> QosTime:
        return QosTime(int(ns) // 10**9, int(ns) % 10**9)
    return Qos(QosHistory(history), int(depth), QosReliability(reliability),
               QosDurability(durability), t(deadline_ns), t(lifespan_ns),
               QosLiveliness(liveliness), t(lease_ns), False)


# --- writing ------------------------------------------------------------------------------------
@dataclass
class RecorderConfig:
    """Settings of ``recorder_node`` (its ROS parameters have these defaults and limits)."""

    topics: tuple = ("/push_command", "/push_result", "/box/pose")
    output: str = ""                 # bag directory; "" -> bags/push_<date>_<time> in the cwd
    storage: str = "mcap"            # "mcap" (Jazzy's default) or "sqlite3"
    compression: str = "none"        # "none" or "zstd" (MCAP chunk compression, mcap only)
    max_file_size: int = 0           # bytes per data file before a split; 0: no split by size
    max_file_duration: float = 0.0   # seconds per data file before a split; 0: no split by time
    flush_period: float = 0.5        # seconds between flushes to disk (what SIGKILL may lose)
    topic_scan_period: float = 1.0   # seconds between looks for new topics of `topics`
    qos_depth: int = 1000            # subscription queue depth (KEEP_LAST)

    def validate(self) -> None:
        """Raise ValueError naming the bad value."""
        if not self.topics or not all(isinstance(t, str) and t.strip() for t in self.topics):
            raise ValueError(f"topics must be a non-empty list of topic names, got {self.topics!r}")
        if self.storage not in STORAGES:
            raise ValueError(f"storage must be one of {STORAGES}, got {self.storage!r}")
        if self.compression not in COMPRESSIONS or (self.compression != "none"
                                                    and self.storage != "mcap"):
            raise ValueError(f"compression must be one of {COMPRESSIONS} (zstd with mcap only), "
                             f"got {self.compression!r} with storage {self.storage!r}")
        if self.max_file_size < 0:
            raise ValueError(f"max_file_size must be >= 0 bytes, got {self.max_file_size}")
        if self.max_file_duration < 0:
            raise ValueError(f"max_file_duration must be >= 0 s, got {self.max_file_duration}")
        if not 0.01 <= self.flush_period <= 1.0:
            raise ValueError(f"flush_period must be in [0.01, 1.0] s, got {self.flush_period}")
        if not 0.05 <= self.topic_scan_period <= 60.0:
            raise ValueError(f"topic_scan_period must be in [0.05, 60] s, "
                             f"got {self.topic_scan_period}")
        if not 1 <= self.qos_depth <= 100000:
            raise ValueError(f"qos_depth must be in [1, 100000], got {self.qos_depth}")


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
    """

    def __init__(self, path, storage: str = "mcap", typestore: Optional[Typestore] = None,
                 max_file_size: int = 0, max_file_duration_ns: int = 0,
                 compression: str = "none"):
        if storage not in STORAGES:
            raise BagError(f"storage must be one of {STORAGES}, got {storage!r}")
        if compression not in COMPRESSIONS or (compression != "none" and storage != "mcap"):
            raise BagError(f"compression must be one of {COMPRESSIONS} (zstd with mcap only), "
                           f"got {compression!r} with {storage}")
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


# --- reading ------------------------------------------------------------------------------------
@dataclass
class TopicInfo:
    """One topic of a bag: its type, message count, embedded definition and type hash."""

    msgtype: str
    count: int
    msgdef: str = ""
    digest: str = ""
    qos: list = field(default_factory=list)


@dataclass
class _Source:
    """One data file and how to read it."""

    path: Path
    storage: str
    mode: str          # "reader" (rosbags) or "salvage" (record by record)
    read_path: Path    # what to open (a rolled-back copy for a sqlite3 file with a hot journal)


class OpenedBag:
    """A bag opened for reading; see :func:`open_bag`.

    Attributes:
        path: what was given.
        storage: "mcap" or "sqlite3".
        closed: True when the bag was closed properly (metadata.yaml and complete files).
        notes: what is unusual but expected (the bag was not closed), one line each.
        problems: damage found (a truncated or corrupt file, a file rosbags cannot open), one
            line each naming the file; what could be read is still read.
        topics: topic -> :class:`TopicInfo`.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.storage = ""
        self.closed = True
        self.notes: list[str] = []
        self.problems: list[str] = []
        self.topics: dict[str, TopicInfo] = {}
        self._reader_dir: Optional[Path] = None
        self._sources: list[_Source] = []
        self._tmp: Optional[tempfile.TemporaryDirectory] = None
        self._typestore: Optional[Typestore] = None

    # -- context -------------------------------------------------------------------------------
    def close(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- reading -------------------------------------------------------------------------------
    def typestore(self) -> Typestore:
        """A typestore that decodes every topic (embedded definitions, then installed ones)."""
        if self._typestore is None:
            self._typestore, notes = reader_typestore(
                [(t.msgtype, t.msgdef) for t in self.topics.values()])
            self.notes += [n for n in notes if n not in self.notes]
        return self._typestore

    def messages(self, topics: Optional[Iterable[str]] = None
                 ) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, msgtype, timestamp ns, serialized CDR) in timestamp order.

        Raises BagError when a file that opened cannot be read on (corrupt data); what was
        yielded before stays valid.
        """
        wanted = set(self.topics) if topics is None else set(topics)
        if self._reader_dir is not None:
            yield from _reader_messages(self._reader_dir, wanted)
            return
        streams = []
        for src in self._sources:
            if src.mode == "reader":
                streams.append(_reader_messages(src.read_path, wanted))
            else:
                streams.append(iter(sorted(_salvage_messages(src.path, wanted),
                                           key=lambda m: m[2])))
        yield from heapq.merge(*streams, key=lambda m: m[2])


def _reader_messages(path: Path, wanted: set) -> Iterator[tuple[str, str, int, bytes]]:
    try:
        with Reader(path) as reader:
            conns = [c for c in reader.connections if c.topic in wanted]
            if not conns:
                return
            for conn, stamp, data in reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, stamp, bytes(data)
    except BagError:
        raise
    except Exception as exc:
        raise BagError(f"{path}: cannot read on: {exc}") from None


def _storage_of(path: Path) -> Optional[str]:
    return {".mcap": "mcap", ".db3": "sqlite3"}.get(path.suffix)


def find_data_files(bag_dir: Path) -> list[Path]:
    """Data files of a bag directory that has no metadata.yaml: ``*.mcap``/``*.db3`` in it and in
    its ``<name>_<i>/`` sub-folders (where :class:`BagWriter` keeps the file being written)."""
    files = [p for p in bag_dir.iterdir() if p.is_file() and _storage_of(p)]
    for sub in bag_dir.iterdir():
        if sub.is_dir() and sub.name.startswith(bag_dir.name + "_") and \
                not (sub / "metadata.yaml").exists():
            files += [p for p in sub.iterdir() if p.is_file() and _storage_of(p)]
    return sorted(files, key=_file_order)


def _file_order(path: Path):
    stem = path.stem
    tail = stem.rsplit("_", 1)[-1]
    return (int(tail) if tail.isdigit() else -1, str(path))


def is_bag(path: Path) -> bool:
    """A bag directory (metadata.yaml or data files) or a data file."""
    path = Path(path)
    if path.is_file():
        return _storage_of(path) is not None
    return path.is_dir() and ((path / "metadata.yaml").exists() or bool(find_data_files(path)))


def expand_bag_paths(paths: Iterable) -> list[Path]:
    """Each path as given, except a folder that is not a bag but holds bags (for example the
    output of ``scripts/collect.sh --workers K``): its bags, sorted."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir() and not is_bag(p):
            subs = sorted(s for s in p.iterdir() if s.is_dir() and is_bag(s))
            out += subs if subs else [p]
        else:
            out.append(p)
    return out


def open_bag(path) -> OpenedBag:
    """Open a bag directory or a ``.mcap``/``.db3`` file for reading.

    Raises BagError, naming the path and what is wrong, when nothing can be read. A bag that was
    not closed, or a truncated file, opens with ``closed = False`` and a note.
    """
    path = Path(path)
    bag = OpenedBag(path)
    if not path.exists():
        raise BagError(f"{path}: does not exist")
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            _open_closed_dir(bag)
            return bag
        files = find_data_files(path)
        if not files:
            entries = sorted(p.name for p in path.iterdir())[:5]
            raise BagError(f"{path}: not a bag: no metadata.yaml and no .mcap or .db3 file "
                           f"(holds {entries or 'nothing'})")
        bag.closed = False
        bag.notes.append(f"{path}: bag was not closed (no metadata.yaml: the recorder was "
                         f"stopped without closing it); read as far as possible")
        for f in files:
            _add_source(bag, f, expect_complete=False)
    elif path.is_file():
        if _storage_of(path) is None:
            raise BagError(f"{path}: not a bag file (expected a directory, .mcap or .db3)")
        _add_source(bag, path, expect_complete=True)
    else:
        raise BagError(f"{path}: not a file or directory")
    if not bag._sources:
        raise BagError("; ".join(bag.problems) or f"{path}: nothing readable")
    storages = {s.storage for s in bag._sources}
    bag.storage = "+".join(sorted(storages))
    return bag


def _open_closed_dir(bag: OpenedBag) -> None:
    path = bag.path
    try:
        with Reader(path) as reader:
            for name, info in reader.topics.items():
                conn = info.connections[0]
                bag.topics[name] = TopicInfo(info.msgtype or conn.msgtype, info.msgcount,
                                             info.msgdef.data, conn.digest,
                                             list(conn.ext.offered_qos_profiles))
        meta = YAML(typ="safe").load((path / "metadata.yaml").read_text())
        bag.storage = meta["rosbag2_bagfile_information"]["storage_identifier"]
        bag._reader_dir = path
        return
    except Exception as exc:
        reason = _one_line(exc)
    # metadata.yaml is there but rosbags cannot open the bag: say why, read the files directly.
    bag.closed = False
    bag.problems.append(f"{path}: {reason}")
    files = find_data_files(path)
    if not files:
        raise BagError(f"{path}: {reason}; no data file to read")
    for f in files:
        _add_source(bag, f, expect_complete=True)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _add_source(bag: OpenedBag, path: Path, expect_complete: bool) -> None:
    """Add one data file: through rosbags if it is complete, else record by record."""
    storage = _storage_of(path)
    read_path = path
    if storage == "sqlite3":
        journal = path.with_name(path.name + "-journal")
        if journal.exists() and journal.stat().st_size > 0:
            read_path = _rolled_back_copy(bag, path, journal)
            bag.closed = False
            bag.notes.append(f"{path}: an interrupted transaction was rolled back (on a copy)")
    try:
        with Reader(read_path) as reader:
            for name, info in reader.topics.items():
                conn = info.connections[0]
                _merge_topic(bag, name, TopicInfo(info.msgtype or conn.msgtype, info.msgcount,
                                                  info.msgdef.data, conn.digest,
                                                  list(conn.ext.offered_qos_profiles)))
        bag._sources.append(_Source(path, storage, "reader", read_path))
        return
    except Exception as exc:
        reason = _one_line(exc)
    if storage != "mcap":
        bag.problems.append(f"{path}: cannot read sqlite3 file: {reason}")
        return
    try:
        scan = _scan_mcap(path)
    except BagError as exc:
        bag.problems.append(f"{path}: {exc}")
        return
    if not scan.messages:
        bag.problems.append(f"{path}: no complete message in the file "
                            f"({scan.problem or reason})")
        return
    bag.closed = False
    what = scan.problem or "no MCAP footer"
    if expect_complete or scan.problem.startswith("bad record"):
        bag.problems.append(f"{path}: truncated or corrupt MCAP file ({what}); read the "
                            f"{len(scan.messages)} messages before byte {scan.good_until} of "
                            f"{scan.size}")
    else:
        bag.notes.append(f"{path}: not closed ({what}): read {len(scan.messages)} messages "
                         f"flushed before byte {scan.good_until} of {scan.size}")
    for cid, channel in scan.channels.items():
        schema = scan.schemas.get(channel["schema_id"], {})
        count = sum(1 for m in scan.messages if m[0] == cid)
        _merge_topic(bag, channel["topic"], TopicInfo(schema.get("name", ""), count,
                                                      schema.get("data", ""), ""))
    bag._sources.append(_Source(path, storage, "salvage", path))


def _merge_topic(bag: OpenedBag, name: str, info: TopicInfo) -> None:
    if name in bag.topics:
        bag.topics[name].count += info.count
    else:
        bag.topics[name] = info


def _rolled_back_copy(bag: OpenedBag, path: Path, journal: Path) -> Path:
    if bag._tmp is None:
        bag._tmp = tempfile.TemporaryDirectory(prefix="push_bag_")
    dst = Path(bag._tmp.name) / path.name
    shutil.copy2(path, dst)
    shutil.copy2(journal, dst.with_name(dst.name + "-journal"))
    conn = sqlite3.connect(str(dst))
    try:
        conn.execute("SELECT count(*) FROM sqlite_master").fetchone()  # rolls the journal back
    finally:
        conn.close()
    return dst


# --- MCAP record by record (for files without a footer) -----------------------------------------
@dataclass
class _McapScan:
    size: int = 0
    good_until: int = 0
    problem: str = ""
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)   # (channel id, log time ns, data)


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        from backports import zstd
        return zstd.decompress(data)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise BagError(f"unknown MCAP chunk compression {compression!r}")


def _records(buf: memoryview, start: int, end: int, problems: list
             ) -> Iterator[tuple[int, int, memoryview]]:
    """(offset, opcode, body) of the complete records in buf[start:end]."""
    pos = start
    while pos < end:
        if pos + 9 > end:
            problems.append(f"incomplete record header at byte {pos}")
            return
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if pos + 9 + length > end:
            problems.append(f"record at byte {pos} (opcode 0x{op:02x}, {length} bytes) is cut off")
            return
        yield pos, op, buf[pos + 9:pos + 9 + length]
        pos += 9 + length


def _string(body: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", body, pos)
    return bytes(body[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _scan_mcap(path: Path) -> _McapScan:
    """Read an MCAP file record by record, up to the last complete, valid record."""
    data = path.read_bytes()
    scan = _McapScan(size=len(data))
    if len(data) < 8 or data[:8] != _MCAP_MAGIC:
        raise BagError(f"not an MCAP file (bad magic {data[:8]!r})")
    buf = memoryview(data)
    problems: list[str] = []
    scan.good_until = 8
    for pos, op, body in _records(buf, 8, len(data), problems):
        try:
            if op == 0x02:  # footer: the file is complete (rosbags failed for another reason)
                scan.good_until = pos + 9 + len(body)
                break
            if op == 0x06:
                _scan_chunk(body, scan)
            else:
                _scan_record(op, body, scan)
        except (struct.error, UnicodeDecodeError, BagError, ValueError) as exc:
            problems.append(f"bad record at byte {pos}: {exc}")
            break
        scan.good_until = pos + 9 + len(body)
    scan.problem = problems[0] if problems else ""
    return scan


def _scan_record(op: int, body: memoryview, scan: _McapScan) -> None:
    if op == 0x03:
        (sid,) = struct.unpack_from("<H", body, 0)
        name, p = _string(body, 2)
        encoding, p = _string(body, p)
        (n,) = struct.unpack_from("<I", body, p)
        scan.schemas[sid] = {"name": name, "encoding": encoding,
                             "data": bytes(body[p + 4:p + 4 + n]).decode()}
    elif op == 0x04:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, p = _string(body, 4)
        encoding, p = _string(body, p)
        scan.channels[cid] = {"schema_id": sid, "topic": topic, "encoding": encoding}
    elif op == 0x05:
        cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body, 0)
        if cid not in scan.channels:
            raise BagError(f"message on unknown channel {cid}")
        scan.messages.append((cid, log_time, bytes(body[22:])))


def _scan_chunk(body: memoryview, scan: _McapScan) -> None:
    _start, _end, size, crc = struct.unpack_from("<QQQI", body, 0)
    compression, p = _string(body, 28)
    (n,) = struct.unpack_from("<Q", body, p)
    raw = bytes(body[p + 8:p + 8 + n])
    if len(raw) != n:
        raise BagError("chunk data cut off")
    data = _decompress(raw, compression, size)
    if len(data) != size:
        raise BagError(f"chunk holds {len(data)} bytes, its header says {size}")
    if crc and zlib.crc32(data) != crc:
        raise BagError("chunk CRC mismatch")
    inner: list[str] = []
    staged = _McapScan(schemas=dict(scan.schemas), channels=dict(scan.channels))
    view = memoryview(data)
    for _pos, op, rec in _records(view, 0, len(data), inner):
        _scan_record(op, rec, staged)
    if inner:
        raise BagError(f"inside a chunk: {inner[0]}")
    scan.schemas, scan.channels = staged.schemas, staged.channels
    scan.messages += staged.messages


def _salvage_messages(path: Path, wanted: set) -> list[tuple[str, str, int, bytes]]:
    scan = _scan_mcap(path)
    out = []
    for cid, stamp, data in scan.messages:
        channel = scan.channels[cid]
        if channel["topic"] in wanted:
            msgtype = scan.schemas.get(channel["schema_id"], {}).get("name", "")
            out.append((channel["topic"], msgtype, stamp, data))
    return out


__all__ = ["BagError", "BagWriter", "OpenedBag", "RecorderConfig", "TopicInfo", "expand_bag_paths",
           "find_data_files", "installed_msg_file", "is_bag", "open_bag", "project_msgtypes",
           "project_typestore", "qos_record", "reader_typestore", "register_installed_types",
           "types_from_msgdef"]
