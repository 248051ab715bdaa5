"""Real pushes through the tools: the shared MIT Push trials imported with `push_dataset
import-mit`, trained on with push_train (the analytic model) and with trainer_node fed by
bag_player (the hybrid), evaluated with push_eval, and the hybrid served by model_server over DDS.

The trials are read from ../shared/data/mit_push/{train,val} (never copied into the repository);
every test here skips, saying so, where that folder is absent.
"""
import json
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from std_srvs.srv import Trigger

from push_common.qos import LATCHED
from push_interfaces.msg import ModelInfo
from push_interfaces.srv import PredictPush
from push_models.base import box_half_extents
from push_models.dataset import read_transitions
from push_models.io import load_model
from push_models.mit_push import RECT1_SIZE
from push_models.predict_request import from_field, to_field

from ros_helpers import ROOT, executable, wait_until

DATA = ROOT.parent / "shared" / "data" / "mit_push"
RECT1_HALF = (RECT1_SIZE[0] / 2, RECT1_SIZE[1] / 2)


def _rms_errors(model, data) -> tuple[float, float]:
    """(position RMS (m), yaw RMS (rad)) of ``model``'s mean on the transitions ``data``."""
    err = model.predict_numpy(data.states, data.actions).mean - data.next_states
    yaw = (err[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return (math.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2)),
            math.sqrt(np.mean(yaw ** 2)))


@pytest.fixture(scope="module")
def mit_bags(tmp_path_factory):
    if not DATA.is_dir():
        pytest.skip(f"the shared MIT Push trials are not here ({DATA})")
    d = tmp_path_factory.mktemp("mit")
    bags = {}
    for split in ("train", "val"):
        out = d / split
        r = subprocess.run([str(executable("push_dataset")), "import-mit", str(DATA / split),
                            "--out", str(out)], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr
        n = len(list((DATA / split).glob("*.json")))
        assert f"trials read {n}, imported {n}, refused 0" in r.stdout, r.stdout
        bags[split] = out
    return bags


def test_push_train_and_push_eval_take_the_imported_real_pushes(mit_bags, tmp_path):
    """The analytic model fitted by push_train on the 20 train trials keeps rect1's size from
    the bag, and push_eval's position and yaw errors on the 12 val trials are those of real
    physics (README: 3.6 mm and about 5 deg), far below "no motion"."""
    path = tmp_path / "analytic.pt"
    r = subprocess.run([str(executable("push_train")), "--bags", str(mit_bags["train"]),
                        "--model", "analytic", "--out", str(path), "--quiet"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    model = load_model(path)
    assert box_half_extents(model) == pytest.approx(RECT1_HALF)
    out = tmp_path / "eval.json"
    r = subprocess.run([str(executable("push_eval")), "--model", str(path), "--bags",
                        str(mit_bags["val"]), "--split", "all", "--json", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("12 transitions (all)"), r.stdout
    m = json.loads(out.read_text())["models"][str(path)]
    val, _ = read_transitions([mit_bags["val"]])
    position, yaw = _rms_errors(model, val)
    assert m["position_rmse"] == pytest.approx(position, rel=1e-3)
    assert m["yaw_rmse"] == pytest.approx(yaw, rel=1e-3)
    still = math.sqrt(np.mean(np.sum((val.next_states[:, :2] - val.states[:, :2]) ** 2, 1)))
    assert m["position_rmse"] < 0.006 and m["position_rmse"] < 0.3 * still, (m, still)
    assert m["yaw_rmse"] < math.radians(7.0), m


def test_trainer_node_trains_a_hybrid_from_a_replayed_real_bag_and_model_server_serves_it(
        launch, graph, mit_bags, tmp_path):
    """bag_player replays the imported bag (its latched /box/info and its pushes), trainer_node
    trains the hybrid on them for rect1, not the simulated box, and model_server, which served
    Box2D before, answers PredictPush with the new file's predictions."""
    info = graph.collect(ModelInfo, "/forward_model/info", LATCHED)
    out = tmp_path / "hybrid_real.pt"
    server = launch.start("model_server", params={"model_path": "box2d"})
    trainer = launch.start("trainer_node", params={
        "output": str(out), "model_type": "hybrid", "epochs": 20, "members": 2, "hidden": [8],
        "min_transitions": 10})
    assert trainer.wait_for_log("call /trainer/train", 30.0), trainer.log()
    player = launch.start("bag_player", params={"bag": str(mit_bags["train"]), "rate": 50.0,
                                                "topics": ["/push_result", "/box/info"],
                                                "wait_for_subscribers": 1,
                                                "wait_timeout": 60.0})
    assert wait_until(lambda: not player.alive(), 120.0), player.log()
    assert player.popen.returncode == 0, player.log()
    result = graph.call(graph.client(Trigger, "/trainer/train"), Trigger.Request(), 300.0)
    assert result.success, result.message + trainer.log()[-2000:]
    n = re.search(r"wrote .*: (\d+) training transitions", result.message)
    assert n and 10 <= int(n.group(1)) <= 20, result.message
    assert f"training hybrid on {n.group(1)} transitions" in trainer.log()
    assert "model_server loaded it" in result.message, result.message
    model = load_model(out)
    assert model.describe()["metadata"]["transitions"] == 20
    assert box_half_extents(model) == pytest.approx(RECT1_HALF)
    assert info.wait_for(lambda m: any(x.model_path == str(out) and x.loaded
                                       and x.model_kind == "hybrid" for x in m), 20.0)
    served = [x for x in info.messages if x.model_path == str(out)][-1]
    assert tuple(served.box_half_extents) == pytest.approx(RECT1_HALF)
    val, _ = read_transitions([mit_bags["val"]])
    client = graph.client(PredictPush, "/forward_model/predict")
    r = graph.call(client, PredictPush.Request(states=to_field(val.states),
                                               actions=to_field(val.actions)), 30.0)
    assert r.success and str(out) in r.model_name, r.message
    expect = model.predict_numpy(val.states, val.actions)
    np.testing.assert_allclose(from_field(r.mean), expect.mean, atol=1e-5)
    np.testing.assert_allclose(from_field(r.sigma), expect.sigma, rtol=1e-4, atol=1e-7)
    position, _ = _rms_errors(model, val)
    assert position < 0.006, position
    assert trainer.stop() == 0 and server.stop() == 0


def test_the_trials_are_read_where_they_lie():
    """Nothing of the shared data is in the repository."""
    tracked = subprocess.run(["git", "-C", str(ROOT), "ls-files"], capture_output=True,
                             text=True, check=True).stdout.splitlines()
    assert not [p for p in tracked if "motion_surface=" in Path(p).name]
