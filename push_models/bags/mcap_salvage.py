"""Reading an MCAP file that was not finished, up to its last complete record (pure).

A recorder killed with SIGKILL leaves an MCAP file without its summary and footer, and possibly
with a last record cut off part-way. rosbags' reader refuses such a file; this module reads it
front to back with the ``mcap`` library's :class:`~mcap.stream_reader.StreamReader` and keeps every
message of every complete record. The library reads a record whole or raises
:class:`~mcap.exceptions.EndOfFile` (it reads to the record's stated end before handing it
over), so a file that ends inside a record is told from one that ends after a complete record by
where the last complete record ended. A chunk is taken whole or not at all: its schemas, channels
and messages are committed only once every record inside it has been read.
"""
from __future__ import annotations

import io
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream

from push_models.bags.errors import BagError, one_line

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class McapScan:
    """What a front-to-back read of one MCAP file found.

    Attributes:
        size: the file's size in bytes.
        good_until: the byte after the last complete record read.
        problem: what is wrong: "" when the file is complete or simply ends after a complete
            record (an unfinished file, every record whole); "record at byte ... is cut off"
            when it ends inside one; "bad record at byte ...: ..." when a record is corrupt;
            "no MCAP magic after the footer" when only the closing magic is missing.
        footer: whether the file has its footer (it is complete).
        schemas, channels: id -> the mcap library's Schema and Channel records.
        counts: channel id -> messages read.
        messages: (channel id, log time ns, data) in file order (only when asked for).
    """

    size: int = 0
    good_until: int = 0
    problem: str = ""
    footer: bool = False
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    counts: Counter = field(default_factory=Counter)
    messages: list = field(default_factory=list)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def topic_of(self, channel_id: int) -> tuple[str, str]:
        """(topic, message type) of a channel ("" type when its schema is unknown)."""
        channel = self.channels[channel_id]
        schema = self.schemas.get(channel.schema_id)
        return channel.topic, schema.name if schema is not None else ""


def scan_mcap(path: Path, keep_messages: bool = True) -> McapScan:
    """Read an MCAP file record by record up to the last complete, valid record.

    Raises BagError when the file is no MCAP file (bad magic) or cannot be opened; damage after
    the magic is reported in :attr:`McapScan.problem`, with every complete record before it kept.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        stream = path.open("rb")
    except OSError as exc:
        raise BagError(f"cannot open: {exc}") from None
    scan = McapScan(size=size, good_until=len(MCAP_MAGIC))
    with stream:
        magic = stream.read(len(MCAP_MAGIC))
        if magic != MCAP_MAGIC:
            raise BagError(f"not an MCAP file (bad magic {magic!r})")
        try:
            for record in StreamReader(stream, skip_magic=True, emit_chunks=True).records:
                if isinstance(record, Footer):
                    scan.footer = True
                elif isinstance(record, Chunk):
                    _take_chunk(record, scan, keep_messages)
                else:
                    _take(record, scan, keep_messages)
                scan.good_until = stream.tell()
                if scan.footer:
                    break
            if scan.footer and stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                scan.problem = f"no MCAP magic after the footer (byte {scan.good_until})"
        except EndOfFile:
            scan.size = stream.seek(0, io.SEEK_END)  # the file may have grown since stat()
            if scan.good_until != scan.size:
                scan.problem = (f"record at byte {scan.good_until} is cut off (the file ends at "
                                f"byte {scan.size})")
        except Exception as exc:  # noqa: BLE001 - mcap raises many types for corrupt data
            scan.problem = f"bad record at byte {scan.good_until}: {one_line(exc)}"
    return scan


def _take(record, scan: McapScan, keep_messages: bool) -> None:
    """Add one Schema, Channel or Message record to ``scan`` (others carry nothing to read)."""
    if isinstance(record, Schema):
        scan.schemas[record.id] = record
    elif isinstance(record, Channel):
        scan.channels[record.id] = record
    elif isinstance(record, Message):
        if record.channel_id not in scan.channels:
            raise BagError(f"message on unknown channel {record.channel_id}")
        scan.counts[record.channel_id] += 1
        if keep_messages:
            scan.messages.append((record.channel_id, record.log_time, bytes(record.data)))


def _take_chunk(chunk: Chunk, scan: McapScan, keep_messages: bool) -> None:
    """Add the records of a chunk, all or none (BagError when one is cut off or corrupt)."""
    data_stream, size = get_chunk_data_stream(chunk, validate_crc=True)
    if size != chunk.uncompressed_size:
        raise BagError(f"chunk holds {size} bytes, its header says {chunk.uncompressed_size}")
    inner = io.BytesIO(data_stream.read(size))
    staged = McapScan(schemas=dict(scan.schemas), channels=dict(scan.channels))
    end = 0
    try:
        for record in StreamReader(inner, skip_magic=True).records:
            _take(record, staged, keep_messages)
            end = inner.tell()
    except EndOfFile:
        if end != size:
            raise BagError(f"inside a chunk: record at byte {end} is cut off") from None
    scan.schemas, scan.channels = staged.schemas, staged.channels
    scan.counts.update(staged.counts)
    scan.messages += staged.messages
