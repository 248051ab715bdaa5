"""push_models.mit_push: the 32 shared MIT Push trials (rect1 on plywood) as pushes and as a bag.

The trials are read from ../shared/data/mit_push/{train,val} (never copied into the repository);
the tests skip, saying so, where that folder is absent. Bad inputs are built in tmp_path from a
real trial.
"""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from push_common.geometry import (
    FACE_MINUS_X,
    FACE_MINUS_Y,
    FACE_PLUS_X,
    FACE_PLUS_Y,
    state_delta_box,
    wrap_angle,
)
from push_models import mit_push
from push_models.bags import open_bag
from push_models.mit_push import (
    KNOWN_SHAPES,
    MIT_TIP_RADIUS,
    RECT1_SIZE,
    SIDE_TO_FACE,
    MitPushError,
    import_main,
    load_trial,
    measure_object,
    parse_name,
    trial_push,
    write_bag,
)

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data" / "mit_push"
NAME = "motion_surface=plywood_shape=rect1_a=0_v=100_i={i}.000_s={s}_t={t}.json"
WRAPPED = "val/" + NAME.format(i=3, s="0.400", t="0.349")
LATE = ["train/" + NAME.format(i=1, s="0.100", t="0.698"),
        "train/" + NAME.format(i=3, s="0.700", t="-0.349"),
        WRAPPED]
HAND = "train/" + NAME.format(i=2, s="0.400", t="0.698")
RESULT, BOX = "push_interfaces/msg/PushResult", "push_interfaces/msg/BoxInfo"

needs_data = pytest.mark.skipif(not DATA.is_dir(),
                                reason=f"the shared MIT Push trials are not here ({DATA})")


@pytest.fixture(scope="module")
def trials():
    if not DATA.is_dir():
        pytest.skip(f"the shared MIT Push trials are not here ({DATA})")
    files = sorted(DATA.glob("*/*.json"))
    return {f"{f.parent.name}/{f.name}": load_trial(f) for f in files}


@pytest.fixture(scope="module")
def pushes(trials):
    return {k: trial_push(t, RECT1_SIZE, MIT_TIP_RADIUS) for k, t in trials.items()}


def _raw(rel: str) -> dict:
    return json.loads((DATA / rel).read_text())


def _write(tmp_path: Path, data, name: str = HAND.split("/")[1], text=None) -> Path:
    path = tmp_path / name
    path.write_text(text if text is not None else json.dumps(data))
    return path


# --- the shared trials --------------------------------------------------------------------------
def test_all_shared_trials_import_and_agree_with_their_names(trials, pushes):
    splits = {s: sum(k.startswith(s + "/") for k in trials) for s in ("train", "val")}
    assert splits == {"train": 20, "val": 12}
    assert len(pushes) == 32
    for key, push in pushes.items():
        t = trials[key]
        # side i = 0, 1, 2, 3 -> faces +y, -x, -y, +x; s runs as contact; t = +alpha
        assert push.face == SIDE_TO_FACE[t.side] == (FACE_PLUS_Y, FACE_MINUS_X, FACE_MINUS_Y,
                                                     FACE_PLUS_X)[t.side], key
        assert abs(push.contact - t.position) < 0.02, key
        assert abs(math.degrees(push.alpha - t.angle)) < 2.0, key
        assert 1 <= push.command_face <= 4
        assert 0.045 < push.push_length < 0.052, key
        assert abs(np.linalg.norm(push.direction) - 1.0) < 1e-9
        assert [n for n in push.notes if "tip record" not in n] == [], key
        # the delta's dtheta (unwrapped yaw) is the wrapped poses' difference
        assert -np.pi < push.pose_before[2] <= np.pi and -np.pi < push.pose_after[2] <= np.pi
        assert push.delta[2] == pytest.approx(
            wrap_angle(push.pose_after[2] - push.pose_before[2]), abs=1e-12)
        np.testing.assert_allclose(push.delta[:2], state_delta_box(
            push.pose_before, push.pose_after)[0, :2], atol=1e-12)
        assert push.start_ns < push.end_ns
    faces = sorted(p.face for p in pushes.values())
    assert faces == sorted([0] * 8 + [1] * 8 + [2] * 8 + [3] * 8)


def test_one_trial_worked_by_hand(trials, pushes):
    """Train i=2 s=0.4 t=0.698 (face -y, 40 deg): every number from the raw JSON with numpy."""
    raw = _raw(HAND)
    obj, tip = np.array(raw["object_pose"]), np.array(raw["tip_pose"])
    yaw = np.unwrap(obj[:, 3])
    xy = obj[:, 1:3]
    # start: the median of the samples before the object is 0.5 mm / 0.5 deg from its first pose
    far = (np.linalg.norm(xy - xy[0], axis=1) > 0.5e-3) | (np.abs(yaw - yaw[0]) > np.radians(0.5))
    k = int(np.flatnonzero(far[:-1] & far[1:])[0])
    assert k > 5 and not far[:k].any()
    start = np.array([*np.median(xy[:k], axis=0), np.median(yaw[:k])])
    # end: the samples that stay within 0.5 mm / 0.5 deg of the last five's median
    ref = np.median(np.column_stack([xy, yaw])[-5:], axis=0)
    moving = ((np.linalg.norm(xy - ref[:2], axis=1) > 0.5e-3)
              | (np.abs(yaw - ref[2]) > np.radians(0.5)))
    settled = np.flatnonzero(moving)[-1] + 1
    end = np.median(np.column_stack([xy, yaw])[settled:], axis=0)
    # the box-frame delta
    c, s = math.cos(start[2]), math.sin(start[2])
    d_world = end[:2] - start[:2]
    delta = [c * d_world[0] + s * d_world[1], -s * d_world[0] + c * d_world[1], end[2] - start[2]]
    push = pushes[HAND]
    np.testing.assert_allclose(push.pose_before[:2], start[:2], atol=1e-9)
    assert push.pose_before[2] == pytest.approx(wrap_angle(start[2]), abs=1e-9)
    np.testing.assert_allclose(push.pose_after[:2], end[:2], atol=1e-9)
    np.testing.assert_allclose(push.delta, delta, atol=1e-9)
    assert push.delta[1] > 0.02 and push.delta[2] < -0.3       # pushed along +y, turned cw
    assert push.start_ns == round(obj[k - 1, 0] * 1e9)
    # the tip in the start box frame: from its first sample to its last, a straight line
    p = (tip[:, 1:3] - start[:2]) @ np.array([[c, -s], [s, c]])
    direction = (p[-1] - p[0]) / np.linalg.norm(p[-1] - p[0])
    assert math.degrees(math.atan2(direction[1], direction[0])) == pytest.approx(130.0, abs=1.0)
    np.testing.assert_allclose(push.direction, direction, atol=2e-3)
    # face -y (inward normal +y): alpha = the angle from +y, counter-clockwise
    alpha = math.atan2(-direction[0], direction[1])
    assert push.alpha == pytest.approx(alpha, abs=2e-3)
    assert push.alpha == pytest.approx(0.698, abs=0.01)
    # touch: where the line is one tip radius outside the face y = -b; contact runs -x to +x
    a, b = RECT1_SIZE[0] / 2, RECT1_SIZE[1] / 2
    lam = (-(b + MIT_TIP_RADIUS) - p[0, 1]) / direction[1]
    touch = p[0] + lam * direction
    assert abs(lam) < 1e-3                                     # the tip starts at the face
    assert push.face == FACE_MINUS_Y
    assert push.contact == pytest.approx((touch[0] + a) / (2 * a), abs=3e-3)
    assert push.contact == pytest.approx(0.4, abs=0.01)
    assert push.push_length == pytest.approx((p[-1] - touch) @ direction, abs=3e-4)


def test_wrapped_yaw_trial(trials, pushes):
    raw = np.array(_raw(WRAPPED)["object_pose"])[:, 3]
    assert raw.max() > 3.0 and raw.min() < -3.0                # the raw yaw jumps across +-pi
    push = pushes[WRAPPED]
    yaw = np.unwrap(raw)
    assert abs(yaw[-1] - yaw[0]) < 1.0
    assert push.delta[2] == pytest.approx(-0.46, abs=0.02)     # about 26 deg clockwise, not 2 pi
    assert push.delta[2] == pytest.approx(yaw[-1] - yaw[0], abs=0.01)
    assert push.delta[2] == pytest.approx(
        wrap_angle(push.pose_after[2] - push.pose_before[2]), abs=1e-12)
    assert abs(push.pose_after[2] - push.pose_before[2]) > 5.0  # the wrapped poses straddle pi


def test_late_tip_trials_follow_the_tip_back(trials, pushes):
    late = sorted(k for k, p in pushes.items() if p.late_tip)
    assert late == sorted(LATE)
    for key in LATE:
        t, push = trials[key], pushes[key]
        obj = t.obj
        # the object moves before the first tip sample ...
        moved = np.linalg.norm(obj[:, 1:3] - obj[0, 1:3], axis=1) > 0.5e-3
        assert obj[np.argmax(moved), 0] < t.tip[0, 0]
        # ... the push starts at its rest pose before that, not at the first tip sample
        np.testing.assert_allclose(push.pose_before[:2], obj[0, 1:3], atol=2e-4)
        assert push.start_ns / 1e9 < t.tip[0, 0]
        # the touch is followed back along the tip's line: longer than the recorded travel
        assert push.backtrack > 0.5e-3
        assert push.push_length > push.tip_travel + 0.5e-3
        assert push.push_length == pytest.approx(push.tip_travel + push.backtrack, abs=5e-4)
        assert abs(push.contact - t.position) < 0.02
        assert any("tip record starts after" in n for n in push.notes)
    assert all(not p.late_tip and abs(p.backtrack) < 1.5e-3
               for k, p in pushes.items() if k not in LATE)


def test_measured_object(trials):
    size_x, size_y, radius = measure_object(trials.values())
    assert 0.089 < size_x < 0.0905 and 0.089 < size_y < 0.0905
    assert 0.0045 < radius < 0.0055
    # the module's rect1 constants are this measurement
    np.testing.assert_allclose([size_x, size_y, radius], [*RECT1_SIZE, MIT_TIP_RADIUS],
                               atol=2e-5)
    assert KNOWN_SHAPES["rect1"] == RECT1_SIZE
    with pytest.raises(MitPushError, match="size_x needs 3 trials"):
        measure_object([t for t in trials.values() if t.side in (1, 3)])


# --- bad input ----------------------------------------------------------------------------------
@needs_data
def test_bad_files_name_the_file_and_the_reason(tmp_path):
    raw = _raw(HAND)
    text = (DATA / HAND).read_text()
    nan_tip = [list(r) for r in raw["tip_pose"]]
    nan_tip[7][1] = math.nan
    cases = {
        "malformed JSON": (None, text[:200] + "}x{" + text[203:]),
        "truncated JSON": (None, text[: len(text) // 2]),
        "missing key(s) ft_wrench": ({k: v for k, v in raw.items() if k != "ft_wrench"}, None),
        "tip_pose: 1 row(s) hold NaN, inf or null": ({**raw, "tip_pose": nan_tip}, None),
        "object_pose: rows of width 3": ({**raw, "object_pose": [r[:3] for r in
                                                                 raw["object_pose"]]}, None),
        "tip_pose: too few samples": ({**raw, "tip_pose": raw["tip_pose"][:4]}, None),
        "expected a JSON object": ([1, 2], None),
    }
    for i, (reason, (data, bad_text)) in enumerate(cases.items()):
        folder = tmp_path / str(i)
        folder.mkdir()
        path = _write(folder, data, text=bad_text)
        with pytest.raises(MitPushError, match=re.escape(reason)) as info:
            load_trial(path)
        assert str(path) in str(info.value) and info.value.path == str(path)
        assert isinstance(info.value, ValueError)
    bad_name = _write(tmp_path, raw, name="trial_7.json")
    with pytest.raises(MitPushError, match="file name does not parse") as info:
        load_trial(bad_name)
    assert "trial_7.json" in str(info.value)
    with pytest.raises(MitPushError, match="side i=5"):
        parse_name(NAME.format(i=5, s="0.1", t="0.0"))
    assert parse_name(NAME.format(i=2, s="0.400", t="-0.698")) == {
        "surface": "plywood", "shape": "rect1", "acceleration": 0.0, "speed": 100.0,
        "side": 2, "position": 0.4, "angle": -0.698}


@needs_data
def test_object_that_never_moves_is_a_push_with_zero_motion(tmp_path, pushes):
    raw = _raw(HAND)
    first = raw["object_pose"][0]
    raw["object_pose"] = [[r[0], first[1], first[2], first[3]] for r in raw["object_pose"]]
    push = trial_push(load_trial(_write(tmp_path, raw)), RECT1_SIZE, MIT_TIP_RADIUS)
    assert not push.moved
    np.testing.assert_allclose(push.delta, 0.0, atol=1e-12)
    np.testing.assert_allclose(push.pose_before, push.pose_after)
    assert any("did not move" in n for n in push.notes)
    real = pushes[HAND]   # the tip is the same, so is the command
    assert push.face == real.face
    assert push.contact == pytest.approx(real.contact, abs=1e-3)
    assert push.push_length == pytest.approx(real.push_length, abs=1e-3)
    assert push.start_ns == round(raw["tip_pose"][0][0] * 1e9)


@needs_data
def test_tip_that_never_touches_is_refused(tmp_path):
    raw = _raw(HAND)
    raw["tip_pose"] = [[r[0], r[1] + 0.5, r[2], r[3]] for r in raw["tip_pose"]]
    path = _write(tmp_path, raw)
    with pytest.raises(MitPushError, match="never touches") as info:
        trial_push(load_trial(path), RECT1_SIZE, MIT_TIP_RADIUS)
    assert str(path) in str(info.value) and "7.9 mm" in str(info.value)


# --- the command line and the bag ---------------------------------------------------------------
def _read_bag(path: Path):
    with open_bag(path) as bag:
        store = bag.typestore()
        msgs = [(topic, stamp, store.deserialize_cdr(raw, msgtype))
                for topic, msgtype, stamp, raw in bag.messages()]
        return bag.closed, {t: (i.msgtype, i.count, i.qos) for t, i in bag.topics.items()}, msgs


@needs_data
def test_bag_of_all_trials_reads_back(tmp_path, capsys, pushes):
    out = tmp_path / "bags" / "mit"
    (tmp_path / "bags").mkdir()
    assert import_main([str(DATA / "train"), str(DATA / "val"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "trials read 32, imported 32, refused 0" in text
    assert "per face: -x 8, -y 8, +x 8, +y 8" in text
    assert "largest |alpha| 80.2 deg" in text and "measured" in text
    assert sorted(p.name for p in (tmp_path / "bags").iterdir()) == ["mit"]   # no temp folder
    closed, topics, msgs = _read_bag(out)
    assert closed
    assert topics["/push_result"][:2] == (RESULT, 32) and topics["/box/info"][:2] == (BOX, 1)
    assert topics["/box/info"][2][0].durability.name == "TRANSIENT_LOCAL"
    assert topics["/box/info"][2][0].depth == 1
    assert topics["/push_result"][2][0].durability.name == "VOLATILE"
    assert topics["/push_result"][2][0].reliability.name == "RELIABLE"
    assert msgs[0][0] == "/box/info"                          # before the first push
    info = msgs[0][2]
    assert (info.name, info.size_x, info.size_y, info.size_z, info.pusher_radius) == (
        "rect1", RECT1_SIZE[0], RECT1_SIZE[1], 0.0, MIT_TIP_RADIUS)
    assert info.source == "MIT Push dataset (Yu et al. 2016): surface plywood, tip speed 100 mm/s"
    results = [m for topic, _, m in msgs if topic == "/push_result"]
    by_trial = {p.trial: p for p in pushes.values()}
    assert sorted(r.command.id for r in results) == list(range(1, 33))
    for r in results:
        assert r.success and r.status == 0 and r.header.frame_id == "world"
        assert r.command.header.frame_id == "box" and 1 <= r.command.face <= 4
        trial = re.match(r"MIT Push trial (\S+?\.json)", r.message)[1]
        push = by_trial[trial]
        assert r.command.face == push.face + 1
        assert (r.command.contact, r.command.push_length) == (push.contact, push.push_length)
        np.testing.assert_allclose(r.pose_before, push.pose_before)
        np.testing.assert_allclose(r.pose_after, push.pose_after)
        delta = state_delta_box(r.pose_before, r.pose_after)[0]
        np.testing.assert_allclose(delta, push.delta, atol=1e-9)
        assert r.header.stamp.sec * 10**9 + r.header.stamp.nanosec == push.end_ns
    assert min(stamp for _, stamp, _ in msgs[1:]) > msgs[0][1]


@needs_data
def test_cli_imports_the_good_trials_and_reports_the_rest(tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    good = sorted((DATA / "train").glob("*.json"))[:3]
    for f in good:
        (src / f.name).write_text(f.read_text())
    raw = _raw(HAND)
    raw["tip_pose"] = [[r[0], r[1] + 0.5, r[2], r[3]] for r in raw["tip_pose"]]
    (src / HAND.split("/")[1]).write_text(json.dumps(raw))
    (src / NAME.format(i=0, s="0.500", t="0.000")).write_text("{\"tip_pose\": [[1, 2")
    out = tmp_path / "bag"
    assert import_main([str(src), "--out", str(out), "--storage", "sqlite3"]) == 1
    text = capsys.readouterr().out
    refused = [line for line in text.splitlines() if line.startswith("refused ")]
    assert len(refused) == 2
    assert any("never touches" in line and HAND.split("/")[1] in line for line in refused)
    assert any("truncated JSON" in line and "i=0.000_s=0.500" in line for line in refused)
    assert "trials read 5, imported 3, refused 2" in text
    _closed, topics, _msgs = _read_bag(out)
    assert topics["/push_result"][1] == 3
    # an existing output is refused, nothing is written
    assert import_main([str(src), "--out", str(out)]) == 2
    assert "exists already" in capsys.readouterr().err


@needs_data
def test_cli_writes_no_bag_when_nothing_imports(tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    unknown = NAME.format(i=1, s="0.500", t="0.000").replace("rect1", "rect9")
    (src / unknown).write_text((DATA / "train" / NAME.format(i=1, s="0.500", t="0.000"))
                               .read_text())
    out = tmp_path / "bag"
    assert import_main([str(src), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert "unknown shape 'rect9'" in captured.out and "pass --box-size" in captured.out
    assert unknown in captured.out and "no bag written" in captured.err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["in"]
    # with its size given, the same trial imports
    assert import_main([str(src), "--out", str(out), "--box-size", "0.09", "0.09"]) == 0
    assert "given (--box-size)" in capsys.readouterr().out
    _closed, _topics, msgs = _read_bag(out)
    assert msgs[0][2].name == "rect9" and msgs[0][2].size_x == 0.09
    # bad usage
    assert import_main([str(src / "missing.json"), "--out", str(tmp_path / "b2")]) == 2
    assert import_main([str(src), "--out", str(tmp_path / "b3"), "--box-size", "0", "1"]) == 2
    assert import_main([str(src)]) == 2
    assert not (tmp_path / "b2").exists() and not (tmp_path / "b3").exists()


@needs_data
def test_failed_write_leaves_no_bag(tmp_path, pushes, monkeypatch):
    out = tmp_path / "bag"
    items = list(pushes.values())[:4]
    real = mit_push._result_bytes
    calls = []

    def failing(store, push, push_id):
        calls.append(push_id)
        if push_id == 3:
            raise OSError("disk full (test)")
        return real(store, push, push_id)

    monkeypatch.setattr(mit_push, "_result_bytes", failing)
    with pytest.raises(OSError, match="disk full"):
        write_bag(items, out, RECT1_SIZE, MIT_TIP_RADIUS, "rect1", "test")
    assert calls == [1, 2, 3]
    assert not out.exists() and list(tmp_path.iterdir()) == []
    monkeypatch.setattr(mit_push, "_result_bytes", real)
    assert write_bag(items, out, RECT1_SIZE, MIT_TIP_RADIUS, "rect1", "test") == out
    with pytest.raises(MitPushError, match="exists already"):
        write_bag(items, out, RECT1_SIZE, MIT_TIP_RADIUS, "rect1", "test")
    with pytest.raises(MitPushError, match="no pushes"):
        write_bag([], tmp_path / "empty", RECT1_SIZE, MIT_TIP_RADIUS, "rect1", "test")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def test_module_runs_as_a_script():
    run = subprocess.run([sys.executable, "-m", "push_models.mit_push", "--help"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert run.returncode == 0 and "import-mit" in run.stdout and "--box-size" in run.stdout
