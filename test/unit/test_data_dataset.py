"""push_models.dataset, push_models.bags and the push_dataset CLI on bags the tests write."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from push_common.geometry import (
    apply_delta_box,
    face_to_msg,
    paper_actions,
    push_direction,
    state_delta_box,
)
from push_models import dataset_cli
from push_models.bags import BagWriter, open_bag, project_typestore
from push_models.dataset import (
    DEFAULT_BOX_SIZE,
    DatasetError,
    Transitions,
    coverage,
    parse_region,
    read_bag,
    read_transitions,
)

from data_bags import RESULT, Push, random_pushes, serialize, write_bag
from ros_helpers import executable


def _failures(t0: int) -> list[Push]:
    nan = float("nan")
    return [
        Push(101, (0.6, -0.2, 0.0), (0.6, -0.2, 0.0), success=False, status=3, stamp_ns=t0 + 1),
        Push(102, (0.6, -0.2, 0.0), (0.6, -0.2, 0.0), success=False, status=3, stamp_ns=t0 + 2),
        Push(103, (0.6, -0.2, 0.0), (0.6, -0.2, 0.0), success=False, status=4, stamp_ns=t0 + 3),
        Push(104, (0.6, -0.2, 0.0), (1.3, -0.2, 0.0), success=False, status=5, stamp_ns=t0 + 4),
        Push(105, (0.6, -0.2, 0.0), (nan, -0.2, 0.0), stamp_ns=t0 + 5),
        Push(106, (0.6, -0.2, 0.0), (0.6, -0.2, 0.0), direction=(0.0, 0.0), stamp_ns=t0 + 6),
        Push(107, (0.6, -0.2, 0.0), (0.6, -0.2, 0.0), success=True, status=3, stamp_ns=t0 + 7),
        Push(108, (0.6, -0.2, 0.0), (0.6, -0.2, 0.0), contact=1.5, stamp_ns=t0 + 8),
    ]


EXPECTED_SKIPS = {"failed:ik_failed": 2, "failed:out_of_workspace": 1,
                  "failed:box_off_table": 1, "non_finite": 1, "zero_direction": 1,
                  "inconsistent_status": 1, "invalid_command": 1}


@pytest.fixture
def mixed_bag(tmp_path):
    good = random_pushes(30, seed=1)
    pushes = sorted(good + _failures(10**18 + 5 * 10**8), key=lambda p: p.stamp_ns)
    return write_bag(tmp_path / "mixed", pushes, poses=20), good


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_transitions_are_the_successful_pushes(tmp_path, storage):
    good = random_pushes(30, seed=1)
    pushes = sorted(good + _failures(10**18 + 5 * 10**8), key=lambda p: p.stamp_ns)
    bag = write_bag(tmp_path / "b", pushes, storage=storage, poses=20)
    t, report = read_transitions([bag])
    assert len(t) == 30 == report.transitions
    b = report.bags[0]
    assert b.closed and b.storage == storage and not b.errors
    assert b.results == len(pushes)
    assert dict(b.skipped) == EXPECTED_SKIPS
    assert b.topics == {"/push_result": (RESULT, len(pushes)),
                        "/box/pose": ("geometry_msgs/msg/PoseStamped", 20)}
    np.testing.assert_allclose(t.states, [p.before for p in good])
    np.testing.assert_allclose(t.next_states, [p.after for p in good])
    # commands of the first convention (face implied by the direction) read as the same
    # general pushes; no /box/info: the simulated worlds' box, and the report says so
    d = np.array([p.direction for p in good])
    expected = paper_actions(np.column_stack([d, [p.contact for p in good]]), 0.05,
                             (0.08, 0.05))
    np.testing.assert_allclose(t.actions, expected, atol=1e-12)
    np.testing.assert_allclose(t.push_length, 0.05)
    assert t.box_size == DEFAULT_BOX_SIZE and t.pusher_radius == 0.01
    assert any("no /box/info in the bag: assuming" in n for n in b.notes)
    assert list(t.command_id) == [p.id for p in good]
    assert list(t.stamp_ns) == [p.stamp_ns for p in good]
    assert set(t.bag) == {"b"}
    assert t.inputs().shape == (30, 6)
    np.testing.assert_allclose(t.inputs()[:, :3], t.states)
    np.testing.assert_allclose(t.targets(), state_delta_box(t.states, t.next_states))
    np.testing.assert_allclose(apply_delta_box(t.states, t.targets()), t.next_states, atol=1e-12)


def test_target_is_in_the_start_box_frame_and_wrapped(tmp_path):
    pushes = [Push(1, (0.6, -0.2, np.pi / 2), (0.6, -0.15, np.pi / 2 + 0.1), stamp_ns=10**18),
              Push(2, (0.6, -0.2, 3.1), (0.6, -0.2, -3.1), stamp_ns=10**18 + 1)]
    t, _ = read_transitions(write_bag(tmp_path / "frame", pushes))
    # World +y is box +x when theta = pi/2; the yaw change wraps across +-pi.
    np.testing.assert_allclose(t.targets(), [[0.05, 0.0, 0.1], [0.0, 0.0, 2 * np.pi - 6.2]],
                               atol=1e-12)


def test_several_bags_and_folders_of_bags(tmp_path):
    write_bag(tmp_path / "runs" / "worker_0", random_pushes(5, seed=2))
    write_bag(tmp_path / "runs" / "worker_1", random_pushes(7, seed=3), storage="sqlite3")
    t, report = read_transitions([tmp_path / "runs"])
    assert len(t) == 12 and [b.transitions for b in report.bags] == [5, 7]
    assert sorted(set(t.bag)) == ["worker_0", "worker_1"]
    single, _ = read_transitions([tmp_path / "runs" / "worker_0" / "worker_0.mcap"])
    assert len(single) == 5


def _bad_inputs(tmp_path):
    good = write_bag(tmp_path / "good", random_pushes(10, seed=4))
    (tmp_path / "empty_dir").mkdir()
    (tmp_path / "empty_dir" / "notes.txt").write_text("not a bag")
    mcap = (good / "good.mcap").read_bytes()
    (tmp_path / "truncated.mcap").write_bytes(mcap[: len(mcap) * 2 // 5])  # cuts the chunk
    corrupt = bytearray(mcap)
    corrupt[8:40] = b"\xff" * 32
    (tmp_path / "corrupt.mcap").write_bytes(bytes(corrupt))
    (tmp_path / "garbage.mcap").write_bytes(b"this is no mcap file at all")
    no_results = write_bag(tmp_path / "poses_only", None, poses=5)
    return good, {
        "missing": (tmp_path / "no_such_bag", "does not exist"),
        "not_a_bag": (tmp_path / "empty_dir", "not a bag"),
        "truncated": (tmp_path / "truncated.mcap", "truncated.mcap"),
        "corrupt": (tmp_path / "corrupt.mcap", "corrupt.mcap"),
        "garbage": (tmp_path / "garbage.mcap", "not an MCAP file"),
        "no_results": (no_results, "no /push_result topic"),
    }


def test_bad_inputs_each_give_one_error_and_the_rest_is_kept(tmp_path):
    good, bad = _bad_inputs(tmp_path)
    for name, (path, text) in bad.items():
        _, report = read_bag(path)
        assert len(report.errors) == 1, (name, report.errors)
        assert str(path) in report.errors[0] and text in report.errors[0], name
        assert "\n" not in report.errors[0]
        with pytest.raises(DatasetError) as err:  # nothing at all could be read
            read_transitions([path])
        assert text in str(err.value) and str(path.name) in str(err.value), name
    t, report = read_transitions([good] + [p for p, _ in bad.values()])
    assert len(t) == 10
    assert len(report.errors) == len(bad)
    assert set(report.left_out) == {str(p) for p, _ in bad.values()}


def test_truncated_multi_chunk_file_keeps_the_complete_chunks(tmp_path):
    store = project_typestore()
    pushes = random_pushes(40, seed=5)
    w = BagWriter(tmp_path / "chunks", "mcap", store)
    w.add_topic("/push_result", RESULT)
    for i, p in enumerate(pushes):
        w.write("/push_result", p.stamp_ns, serialize(store, p))
        if i % 5 == 4:
            w.flush()  # one chunk per 5 messages
    w.close()
    data = (tmp_path / "chunks" / "chunks.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    t, report = read_bag(cut)
    assert 0 < len(t) < 40 and len(t) % 5 == 0
    assert len(report.errors) == 1 and "truncated or corrupt" in report.errors[0]
    assert not report.closed


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_that_was_not_closed_is_read_and_reported(tmp_path, storage):
    store = project_typestore()
    pushes = random_pushes(20, seed=6)
    w = BagWriter(tmp_path / "killed", storage, store)
    w.add_topic("/push_result", RESULT)
    for p in pushes[:15]:
        w.write("/push_result", p.stamp_ns, serialize(store, p))
    w.flush()
    for p in pushes[15:]:  # written but never flushed: lost, as after SIGKILL
        w.write("/push_result", p.stamp_ns, serialize(store, p))
    # No close(): the process "dies" here (the sqlite3 transaction stays open in its journal).
    assert not (tmp_path / "killed" / "metadata.yaml").exists()
    t, report = read_transitions([tmp_path / "killed"])
    b = report.bags[0]
    assert len(t) == 15 and not b.closed and not b.errors
    assert any("not closed" in n for n in b.notes)
    w.abort()


def test_split_bag_reads_as_one(tmp_path):
    store = project_typestore()
    pushes = random_pushes(60, seed=7)
    w = BagWriter(tmp_path / "split", "mcap", store, max_file_size=3000)
    w.add_topic("/push_result", RESULT)
    for p in pushes:
        w.write("/push_result", p.stamp_ns, serialize(store, p))
    w.close()
    files = sorted((tmp_path / "split").glob("*.mcap"))
    assert len(files) > 2
    with Reader(tmp_path / "split") as reader:  # rosbags' own reader: a valid multi-file bag
        assert reader.message_count == 60
        assert sum(1 for _ in reader.messages()) == 60
    t, report = read_transitions([tmp_path / "split"])
    assert len(t) == 60 and report.bags[0].closed
    assert list(t.command_id) == [p.id for p in pushes]


def test_lesion_removes_exactly_the_region(mixed_bag):
    bag, good = mixed_bag
    t, _ = read_transitions([bag])
    regions = [(0.55, 0.65, -0.3, -0.1), (0.7, 0.8, -0.45, -0.35)]
    kept, removed = t.lesion(regions)
    xy = np.array([p.before[:2] for p in good])
    inside = np.zeros(len(xy), bool)
    for x0, x1, y0, y1 in regions:
        inside |= (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
    assert removed == inside.sum() > 0
    assert len(kept) == len(t) - removed
    assert set(kept.command_id) == {p.id for p, i in zip(good, inside) if not i}
    with pytest.raises(DatasetError):
        parse_region("0.7,0.6,0,1")


def test_split_is_seeded_and_stable_when_bags_are_added(tmp_path):
    a, _ = read_transitions([write_bag(tmp_path / "a", random_pushes(400, seed=8))])
    b, _ = read_transitions([write_bag(tmp_path / "b", random_pushes(300, seed=9,
                                                                     t0_ns=2 * 10**18))])
    both = a + b
    parts_a = a.split((0.8, 0.1, 0.1), seed=3)
    parts_both = both.split((0.8, 0.1, 0.1), seed=3)
    assert sum(len(p) for p in parts_a) == len(a)
    for pa, pb in zip(parts_a, parts_both):
        assert set(pa.command_id) == set(pb.command_id[pb.bag == "a"])
    again = a.split((0.8, 0.1, 0.1), seed=3)
    assert all(np.array_equal(x.command_id, y.command_id) for x, y in zip(parts_a, again))
    other = a.split((0.8, 0.1, 0.1), seed=4)
    assert not np.array_equal(parts_a[0].command_id, other[0].command_id)
    n = len(both)
    assert abs(len(parts_both[0]) / n - 0.8) < 0.06 and abs(len(parts_both[2]) / n - 0.1) < 0.04
    with pytest.raises(ValueError):
        a.split((0.5, 0.2))


def test_the_same_pushes_recorded_at_another_time_split_the_same_way(tmp_path):
    # a collection run again with the same seeds records the same pushes under new wall-clock
    # stamps: the split, and so every model trained on it, must not change; another bag name
    # (another robot's recording) splits its rows independently
    first, _ = read_transitions([write_bag(tmp_path / "one" / "worker_0",
                                           random_pushes(200, seed=8))])
    again, _ = read_transitions([write_bag(tmp_path / "two" / "worker_0",
                                           random_pushes(200, seed=8, t0_ns=2 * 10**18))])
    assert not np.array_equal(first.stamp_ns, again.stamp_ns)
    assert np.array_equal(first.split_index(seed=0), again.split_index(seed=0))
    other, _ = read_transitions([write_bag(tmp_path / "worker_1", random_pushes(200, seed=8))])
    assert not np.array_equal(first.split_index(seed=0), other.split_index(seed=0))


def test_files_and_coverage(tmp_path, mixed_bag):
    bag, _ = mixed_bag
    t, _ = read_transitions([bag])
    back = Transitions.load_npz(t.save_npz(tmp_path / "t.npz"))
    assert back.box_size == t.box_size and back.pusher_radius == t.pusher_radius
    for f in ("states", "actions", "next_states", "push_length", "stamp_ns", "command_id"):
        np.testing.assert_array_equal(getattr(back, f), getattr(t, f))
    assert list(back.bag) == list(t.bag)
    t.save_csv(tmp_path / "t.csv")
    rows = (tmp_path / "t.csv").read_text().splitlines()
    assert len(rows) == 31 and rows[0].startswith("bag,stamp_ns,command_id,x,y,theta")
    cov = coverage(t, cell=0.1, bounds=(0.5, 0.8, -0.45, -0.05))
    assert cov["cells"]["total"] == 12 and 0 < cov["cells"]["occupied"] <= 12
    assert sum(cov["faces"]) == 30 and sum(cov["contact_quarters"]) == 30
    assert cov["push_length"] == {"min": 0.05, "max": 0.05, "mean": pytest.approx(0.05)}
    assert cov["box_size"] == [0.16, 0.10]
    with pytest.raises(DatasetError):
        Transitions.load_npz(tmp_path / "t.csv")


def test_cli_commands(tmp_path, mixed_bag, capsys):
    bag, good = mixed_bag
    assert dataset_cli.main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "30 transitions" in out and "skipped failed:ik_failed: 2" in out
    assert "closed" in out and "/box/pose" in out
    npz, csv_path, png = tmp_path / "x.npz", tmp_path / "x.csv", tmp_path / "cov.png"
    assert dataset_cli.main(["export", str(bag), "--out", str(npz)]) == 0
    assert len(Transitions.load_npz(npz)) == 30
    assert dataset_cli.main(["export", str(bag), "--out", str(csv_path)]) == 0
    assert len(csv_path.read_text().splitlines()) == 31
    assert dataset_cli.main(["lesion", str(bag), "--region", "0.5,0.65,-0.45,-0.05",
                             "--out", str(npz)]) == 0
    kept = Transitions.load_npz(npz)
    assert len(kept) == sum(1 for p in good if not (0.5 <= p.before[0] <= 0.65))
    assert dataset_cli.main(["plot", str(bag), "--out", str(png), "--region",
                             "0.5,0.65,-0.45,-0.05", "--table", "0.35,1.15,-0.8,0.4"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert dataset_cli.main(["info", str(bag), "--json"]) == 0
    assert '"transitions": 30' in capsys.readouterr().out


def test_cli_bad_input_one_line_no_traceback(tmp_path):
    good, bad = _bad_inputs(tmp_path)
    exe = str(executable("push_dataset"))
    for name, (path, text) in bad.items():
        run = subprocess.run([exe, "info", str(path)], capture_output=True, text=True, timeout=60)
        assert run.returncode == 1, name
        assert "Traceback" not in run.stderr
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1, (name, run.stderr)
        assert text in lines[0] and lines[0].startswith("push_dataset: error"), name
    run = subprocess.run([exe, "export", str(good), str(bad["garbage"][0]), "--out",
                          str(tmp_path / "partial.npz")], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 1 and "left out" in run.stderr and "Traceback" not in run.stderr
    assert len(Transitions.load_npz(tmp_path / "partial.npz")) == 10
    run = subprocess.run([exe, "info", str(good), "--bogus"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2 and "usage" in run.stderr


def test_open_bag_reads_messages_in_time_order(mixed_bag):
    bag, _ = mixed_bag
    with open_bag(bag) as b:
        stamps = [m[2] for m in b.messages()]
        assert stamps == sorted(stamps) and len(stamps) == 38 + 20


def test_decodes_from_the_bags_own_definitions_without_installed_types(tmp_path, monkeypatch):
    from push_models.bags import msgtypes

    bag = write_bag(tmp_path / "embedded", random_pushes(6, seed=13))

    def not_installed(*_a, **_k):
        raise msgtypes.BagError("package 'push_interfaces' is not installed (test)")

    monkeypatch.setattr(msgtypes, "project_msgtypes", not_installed)
    monkeypatch.setattr(msgtypes, "installed_msg_file", not_installed)
    t, report = read_transitions([bag])
    assert len(t) == 6 and not report.errors
    assert any("not installed (test)" in n for n in report.bags[0].notes)


def test_split_by_duration(tmp_path):
    store = project_typestore()
    pushes = random_pushes(30, seed=14)  # one per second
    w = BagWriter(tmp_path / "by_time", "mcap", store, max_file_duration_ns=10 * 10**9)
    w.add_topic("/push_result", RESULT)
    for p in pushes:
        w.write("/push_result", p.stamp_ns, serialize(store, p))
    w.close()
    assert len(list((tmp_path / "by_time").glob("*.mcap"))) == 3
    t, _ = read_transitions([tmp_path / "by_time"])
    assert len(t) == 30


# --- the general push and the pushed object ---------------------------------------------------
def test_bags_recorded_before_the_face_field_load_with_their_meaning(tmp_path):
    """A bag written with the first PushCommand definition (no face field) gives the same
    transitions as the same pushes written now with face 0 (implied)."""
    good = random_pushes(20, seed=4)
    old, _ = read_transitions([write_bag(tmp_path / "old", good, legacy=True)])
    new, _ = read_transitions([write_bag(tmp_path / "new", good)])
    with open_bag(tmp_path / "old") as reader:         # the old definition travels with it
        assert "uint8 face" not in reader.topics["/push_result"].msgdef
    np.testing.assert_array_equal(old.actions, new.actions)
    np.testing.assert_array_equal(old.states, new.states)
    expected = paper_actions(np.column_stack([[p.direction for p in good],
                                              [p.contact for p in good]]), 0.05, (0.08, 0.05))
    np.testing.assert_allclose(old.actions, expected, atol=1e-12)


def test_the_bags_box_info_sets_the_box_and_named_faces_are_read(tmp_path):
    # a 9 cm square and a 5 mm tip; the pushes name their face and point 80 deg off its normal
    pushes = []
    for i, (face, alpha) in enumerate([(0, 1.4), (1, -1.4), (2, 0.3), (3, 0.0)]):
        d = push_direction([face], [alpha])[0]
        pushes.append(Push(i + 1, (0.3, 0.0, 0.1), (0.31, 0.0, 0.1), tuple(d), 0.25, 0.04,
                           True, 0, 10**18 + i * 10**9, face=face_to_msg(face)))
    t, report = read_transitions([write_bag(tmp_path / "b", pushes, box=(0.09, 0.09, 0.005))])
    assert t.box_size == (0.09, 0.09) and t.pusher_radius == 0.005
    assert "box from test" in report.bags[0].box_source
    np.testing.assert_allclose(t.actions, [[0.25, 1.4, 0.04], [1.25, -1.4, 0.04],
                                           [2.25, 0.3, 0.04], [3.25, 0.0, 0.04]], atol=1e-12)
    # --box-size wins over the bag's; a push more than 85 deg off its face is not a transition
    given, _ = read_transitions([tmp_path / "b"], box_size=(0.2, 0.1))
    assert given.box_size == (0.2, 0.1)
    bad = [Push(9, (0.3, 0.0, 0.0), (0.3, 0.0, 0.0), (0.0, 1.0), 0.5, 0.04, True, 0, 10**18,
                face=face_to_msg(0))]
    t2, r2 = read_transitions([write_bag(tmp_path / "bad", bad)])
    assert len(t2) == 0 and r2.skipped["invalid_command"] == 1


def test_bags_of_different_objects_are_not_mixed(tmp_path):
    a = write_bag(tmp_path / "a", random_pushes(5, seed=1), box=(0.09, 0.09, 0.005))
    b = write_bag(tmp_path / "b", random_pushes(5, seed=2))
    with pytest.raises(DatasetError, match="different objects or pushers"):
        read_transitions([a, b])
