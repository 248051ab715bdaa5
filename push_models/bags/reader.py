"""Reading rosbag2 bags, closed or not (pure).

A closed bag (metadata.yaml and complete data files) is read through rosbags' ``Reader``. A bag
that was not closed (no metadata.yaml: the recorder was killed), or a data file rosbags cannot
open, is read file by file: a sqlite3 file with an interrupted transaction is rolled back on a
copy, and an MCAP file without its footer, or truncated, is read up to its last complete record
with the ``mcap`` library (:mod:`push_models.bags.mcap_salvage`). Such a bag opens with
``closed = False`` and says what it found: a note when it is what a killed recorder leaves, a
problem when a file is damaged.
"""
from __future__ import annotations

import heapq
import shutil
import sqlite3
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Optional

from rosbags.rosbag2 import Reader
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from push_models.bags.errors import BagError, one_line
from push_models.bags.layout import find_data_files, storage_of
from push_models.bags.mcap_salvage import scan_mcap
from push_models.bags.msgtypes import reader_typestore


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
    except Exception as exc:  # noqa: BLE001 - rosbags raises many types for unreadable data
        raise BagError(f"{path}: cannot read on: {exc}") from None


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
            if _open_closed_dir(bag):
                return bag
        else:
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
        if storage_of(path) is None:
            raise BagError(f"{path}: not a bag file (expected a directory, .mcap or .db3)")
        _add_source(bag, path, expect_complete=True)
    else:
        raise BagError(f"{path}: not a file or directory")
    if not bag._sources:
        raise BagError("; ".join(bag.problems) or f"{path}: nothing readable")
    storages = {s.storage for s in bag._sources}
    bag.storage = "+".join(sorted(storages))
    return bag


def _open_closed_dir(bag: OpenedBag) -> bool:
    """Open a bag directory with metadata.yaml through rosbags; False when rosbags cannot (the
    reason is a problem of the bag, and its data files are added one by one)."""
    path = bag.path
    try:
        with Reader(path) as reader:
            bag.topics.update(_rosbags_topics(reader))
        meta = YAML(typ="safe").load((path / "metadata.yaml").read_text())
        bag.storage = meta["rosbag2_bagfile_information"]["storage_identifier"]
        bag._reader_dir = path
        return True
    except Exception as exc:  # noqa: BLE001 - rosbags raises many types for a bad bag
        reason = one_line(exc)
    bag.closed = False
    bag.topics.clear()
    bag.problems.append(f"{path}: {reason}")
    files = find_data_files(path)
    if not files:
        raise BagError(f"{path}: {reason}; no data file to read")
    for f in files:
        _add_source(bag, f, expect_complete=True)
    return False


def _rosbags_topics(reader: Reader) -> dict[str, TopicInfo]:
    """topic -> TopicInfo of a bag or file rosbags opened."""
    topics = {}
    for name, info in reader.topics.items():
        conn = info.connections[0]
        topics[name] = TopicInfo(info.msgtype or conn.msgtype, info.msgcount, info.msgdef.data,
                                 conn.digest, list(conn.ext.offered_qos_profiles))
    return topics


def _add_source(bag: OpenedBag, path: Path, expect_complete: bool) -> None:
    """Add one data file: through rosbags if it is complete, else record by record."""
    storage = storage_of(path)
    read_path = path
    if storage == "sqlite3":
        journal = path.with_name(path.name + "-journal")
        if journal.exists() and journal.stat().st_size > 0:
            read_path = _rolled_back_copy(bag, path, journal)
            bag.closed = False
            bag.notes.append(f"{path}: an interrupted transaction was rolled back (on a copy)")
    try:
        with Reader(read_path) as reader:
            for name, info in _rosbags_topics(reader).items():
                _merge_topic(bag, name, info)
        bag._sources.append(_Source(path, storage, "reader", read_path))
        return
    except Exception as exc:  # noqa: BLE001 - rosbags raises many types for a bad file
        reason = one_line(exc)
    if storage != "mcap":
        bag.problems.append(f"{path}: cannot read sqlite3 file: {reason}")
        return
    try:
        scan = scan_mcap(path, keep_messages=False)
    except BagError as exc:
        bag.problems.append(f"{path}: {exc}")
        return
    n = scan.message_count
    if not n:
        bag.problems.append(f"{path}: no complete message in the file "
                            f"({scan.problem or reason})")
        return
    bag.closed = False
    what = scan.problem or (f"rosbags cannot read it: {reason}" if scan.footer
                            else "no MCAP footer")
    if expect_complete or scan.problem.startswith("bad record"):
        bag.problems.append(f"{path}: truncated or corrupt MCAP file ({what}); read the "
                            f"{n} messages before byte {scan.good_until} of {scan.size}")
    else:
        bag.notes.append(f"{path}: not closed ({what}): read {n} messages "
                         f"flushed before byte {scan.good_until} of {scan.size}")
    for cid, channel in scan.channels.items():
        schema = scan.schemas.get(channel.schema_id)
        _merge_topic(bag, channel.topic, TopicInfo(
            schema.name if schema is not None else "", scan.counts[cid],
            schema.data.decode("utf-8", "replace") if schema is not None else "", ""))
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


def _salvage_messages(path: Path, wanted: set) -> list[tuple[str, str, int, bytes]]:
    """The complete messages of an unfinished MCAP file on the ``wanted`` topics, in file
    order."""
    scan = scan_mcap(path)
    out = []
    for cid, stamp, data in scan.messages:
        topic, msgtype = scan.topic_of(cid)
        if topic in wanted:
            out.append((topic, msgtype, stamp, data))
    return out
