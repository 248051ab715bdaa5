"""Reading MCAP files that were not finished (push_models.bags.mcap_salvage, open_bag): every
message before a cut is read, none after it, and the report says where the file stopped."""
from __future__ import annotations

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter

from push_models.bags import BagError, BagWriter, open_bag, project_typestore
from push_models.bags.mcap_salvage import scan_mcap
from push_models.dataset import read_bag

from data_bags import RESULT, random_pushes, serialize

PER_CHUNK = 5


def _chunked_bag(tmp_path, compression: str, close: bool = True):
    """A bag of 40 PushResults written by BagWriter, flushed (one chunk) every 5 messages.
    Returns the bag directory, its .mcap file, the writer and the serialized messages."""
    store = project_typestore()
    pushes = random_pushes(40, seed=21)
    name = f"chunks_{compression}_{'closed' if close else 'open'}"
    w = BagWriter(tmp_path / name, "mcap", store, compression=compression)
    w.add_topic("/push_result", RESULT)
    sent = []
    for i, p in enumerate(pushes):
        data = bytes(serialize(store, p))
        w.write("/push_result", p.stamp_ns, data)
        sent.append((p.stamp_ns, data))
        if i % PER_CHUNK == PER_CHUNK - 1:
            w.flush()
    if close:
        w.close()
    return tmp_path / name, tmp_path / name / f"{name}.mcap", w, sent


def _chunk_index(mcap_file) -> list[tuple[int, int]]:
    """(start, end) offsets of the chunks, from the complete file's index (the library's seeking
    path, not the linear scan under test)."""
    with open(mcap_file, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length)
                  for c in summary.chunk_indexes)


def _chunk_ends(mcap_file) -> list[int]:
    return [end for _start, end in _chunk_index(mcap_file)]


def _cuts(ends: list[int], size: int) -> list[int]:
    """Byte offsets around every chunk boundary, inside every chunk and in the summary."""
    cuts = {0, 5, 8, 9, 20, size - 1}
    start = 8
    for end in ends:
        cuts |= {start + 1, start + 9, (start + end) // 2, end - 1, end, end + 1}
        start = end
    cuts |= {ends[-1] + (size - ends[-1]) // 2}
    return sorted(c for c in cuts if 0 <= c < size)


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_a_cut_file_keeps_every_complete_chunk_and_nothing_after(tmp_path, compression):
    _bag, mcap_file, _w, sent = _chunked_bag(tmp_path, compression)
    data = mcap_file.read_bytes()
    ends = _chunk_ends(mcap_file)
    assert len(ends) == len(sent) // PER_CHUNK
    cut_file = tmp_path / "cut.mcap"
    for cut in _cuts(ends, len(data)):
        cut_file.write_bytes(data[:cut])
        complete = sum(1 for e in ends if e <= cut) * PER_CHUNK
        if cut < 8:
            with pytest.raises(BagError, match="not an MCAP file"):
                scan_mcap(cut_file)
            continue
        scan = scan_mcap(cut_file)
        got = [(stamp, payload) for _cid, stamp, payload in scan.messages]
        assert got == sent[:complete], cut  # whole messages, in order, none invented
        assert scan.good_until <= cut and scan.footer == (cut >= len(data) - 8), cut
        # The file ends after a complete record (no problem) or inside one (it says so).
        assert bool(scan.problem) == (scan.good_until != cut), (cut, scan.problem)
        if not complete:
            with pytest.raises(BagError, match="no complete message"):
                open_bag(cut_file)
            continue
        assert scan.good_until >= max(e for e in ends if e <= cut), cut
        with open_bag(cut_file) as opened:
            assert not opened.closed and opened.topics["/push_result"].count == complete
            assert len(opened.problems) == 1, (cut, opened.problems)
            line = opened.problems[0]
            assert str(cut_file) in line and "truncated or corrupt MCAP file" in line
            assert f"read the {complete} messages before byte {scan.good_until} of {cut}" in line
            assert [m[3] for m in opened.messages()] == [d for _, d in sent[:complete]]


def test_a_cut_file_is_reported_by_the_data_set(tmp_path):
    _bag, mcap_file, _w, sent = _chunked_bag(tmp_path, "none")
    data = mcap_file.read_bytes()
    ends = _chunk_ends(mcap_file)
    cut_file = tmp_path / "cut.mcap"
    cut_file.write_bytes(data[:(ends[2] + ends[3]) // 2])  # inside the fourth chunk
    t, report = read_bag(cut_file)
    assert len(t) == 3 * PER_CHUNK and not report.closed
    assert len(report.errors) == 1 and "is cut off" in report.errors[0]


def test_an_unclosed_bag_is_a_note_not_an_error(tmp_path):
    """What a killed recorder leaves: flushed chunks, no footer, no metadata.yaml."""
    bag, mcap_file, w, sent = _chunked_bag(tmp_path, "zstd", close=False)
    try:
        assert not (bag / "metadata.yaml").exists()
        with open_bag(bag) as b:
            assert not b.closed and not b.problems
            assert b.topics["/push_result"].msgtype == RESULT
            assert b.topics["/push_result"].count == len(sent)
            assert any("no MCAP footer" in n and f"read {len(sent)} messages" in n
                       for n in b.notes), b.notes
            assert [m[2] for m in b.messages()] == [s for s, _ in sent]
        # The last chunk only partly on disk (killed inside a write): the chunks before it stay.
        data = mcap_file.read_bytes()
        last_frame = data.rfind(b"\x28\xb5\x2f\xfd")  # the last chunk's zstd data
        mcap_file.write_bytes(data[:last_frame + 10])
        with open_bag(bag) as b:
            assert b.topics["/push_result"].count == len(sent) - PER_CHUNK
            assert not b.problems and any("is cut off" in n for n in b.notes), b.notes
    finally:
        w.abort()


def test_a_cut_unchunked_message_is_never_returned_short(tmp_path):
    """Top-level messages (an MCAP writer without chunks): the library alone would hand back a
    cut message with its data cut short."""
    path = tmp_path / "flat.mcap"
    payloads = [bytes([i]) * (50 + i) for i in range(10)]
    with path.open("wb") as f:
        w = McapWriter(f, use_chunking=False)
        w.start()
        sid = w.register_schema("pkg/msg/Blob", "ros2msg", b"uint8[] data")
        cid = w.register_channel("/blob", "cdr", sid)
        for i, p in enumerate(payloads):
            w.add_message(cid, log_time=i, data=p, publish_time=i)
        w.finish()
    data = path.read_bytes()
    full = scan_mcap(path)
    assert full.footer and [m[2] for m in full.messages] == payloads
    cut_file = tmp_path / "flat_cut.mcap"
    for cut in range(8, len(data), 7):
        cut_file.write_bytes(data[:cut])
        scan = scan_mcap(cut_file)
        got = [m[2] for m in scan.messages]
        assert got == payloads[:len(got)], cut
        assert scan.good_until <= cut


def test_corrupt_chunk_stops_the_read_there(tmp_path):
    _bag, mcap_file, _w, sent = _chunked_bag(tmp_path, "zstd")
    chunks = _chunk_index(mcap_file)
    data = bytearray(mcap_file.read_bytes())
    frame = data.find(b"\x28\xb5\x2f\xfd", chunks[4][0])  # the fifth chunk's zstd frame
    assert chunks[4][0] < frame < chunks[4][1]
    data[frame:frame + 4] = b"\x00" * 4
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    scan = scan_mcap(bad)
    assert [m[2] for m in scan.messages] == [d for _, d in sent[:4 * PER_CHUNK]]
    assert scan.problem.startswith(f"bad record at byte {scan.good_until}")
    assert chunks[3][1] <= scan.good_until <= chunks[4][0]
    with open_bag(bad) as b:  # complete file: rosbags opens it, and fails on the bad chunk
        read = []
        with pytest.raises(BagError, match="cannot read on"):
            for message in b.messages():
                read.append(message[3])
        assert read == [d for _, d in sent[:4 * PER_CHUNK]]
