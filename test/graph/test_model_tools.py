"""The model tool chain end to end on a generated bag: push_train, push_eval, push_heatmap,
model_server over DDS (started from scripts/serve_model.sh), and trainer_node fed by bag_player."""
import json
import math
import re
import subprocess

import numpy as np
import pytest
from std_srvs.srv import Trigger

from push_common.geometry import command_from_action, face_to_msg, wrap_angle
from push_common.qos import LATCHED
from push_interfaces.msg import ModelInfo
from push_interfaces.srv import PredictPush
from push_models.base import box_half_extents
from push_models.dataset import read_transitions
from push_models.field import FieldPushModel
from push_models.io import load_forward_model, load_model
from push_models.predict_request import from_field, to_field
from push_models.training import HOLDOUT_MIN

from data_bags import Push, write_bag
from ros_helpers import ROOT, executable, wait_until

NOISE = 0.003  # m: standard deviation added to the analytic model's next positions


def synthetic_pushes(n, seed=0):
    """General pushes (any face, up to 60 deg off its normal, 3-7 cm) whose outcome is the field
    model's plus Gaussian noise of known size, as PushResults naming their face."""
    rng = np.random.default_rng(seed)
    model = FieldPushModel(rotation_gain=0.2)
    states = np.column_stack([rng.uniform(0.55, 0.75, n), rng.uniform(-0.45, -0.05, n),
                              rng.uniform(-math.pi, math.pi, n)])
    actions = np.column_stack([rng.uniform(0, 4, n), rng.uniform(-1.05, 1.05, n),
                               rng.uniform(0.03, 0.07, n)])
    nxt = model.predict_numpy(states, actions).mean
    nxt[:, :2] += rng.normal(0.0, NOISE, (n, 2))
    c = command_from_action(actions)
    return [Push(i + 1, tuple(states[i]), tuple(nxt[i]), tuple(c["direction"][i]),
                 float(c["contact"][i]), float(c["push_length"][i]), True, 0, 10**18 + i * 10**9,
                 face=face_to_msg(c["face"][i])) for i in range(n)]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    bag = write_bag(d / "bag", synthetic_pushes(160), poses=5)
    out = {}
    for kind, extra in (("emdn", ["--epochs", "60", "--members", "4", "--hidden", "20,20"]),
                        ("gp", ["--epochs", "40"])):
        path = d / f"{kind}.pt"
        r = subprocess.run([str(executable("push_train")), "--bags", str(bag), "--model", kind,
                            "--out", str(path), "--quiet", *extra], capture_output=True,
                           text=True, timeout=240)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "held-out evaluation" in r.stdout
        out[kind], out[kind + "_stdout"] = path, r.stdout
    out["bag"], out["dir"] = bag, d
    return out


def test_push_train_writes_self_describing_models(trained):
    for kind in ("emdn", "gp"):
        model = load_model(trained[kind])
        meta = model.describe()["metadata"]
        assert meta["transitions"] == 160
        assert meta["bags"][0]["sha256"] and len(meta["bags"][0]["sha256"]) == 64
        assert meta["split"]["train"] + meta["split"]["validation"] + meta["split"]["test"] == 160
        rmse = meta["held_out"]["world"]["rmse"]
        assert rmse[0] < 0.02 and rmse[1] < 0.02  # learned, not noise-free: noise is 3 mm


def test_push_eval_compares_models_side_by_side(trained, tmp_path):
    out = tmp_path / "eval.json"
    r = subprocess.run([str(executable("push_eval")), "--model", str(trained["emdn"]),
                        str(trained["gp"]), "--bags", str(trained["bag"]), "--json", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "emdn.pt" in r.stdout and "gp.pt" in r.stdout
    data = json.loads(out.read_text())
    assert set(data["models"]) == {str(trained["emdn"]), str(trained["gp"])}
    for m in data["models"].values():
        # calibrated models on pushes whose noise is Gaussian and known: near 95 %
        assert 0.85 <= m["world"]["within_2sigma_all"] <= 0.995, m["world"]


def test_push_eval_json_gives_each_models_position_and_yaw_error(trained, tmp_path):
    """position_rmse: the RMS of the box centre's distance from where the model put it (m);
    yaw_rmse: the RMS of the wrapped yaw error (rad); computed here from the bag's pushes."""
    out = tmp_path / "eval.json"
    r = subprocess.run([str(executable("push_eval")), "--model", str(trained["emdn"]),
                        str(trained["gp"]), "box2d", "--bags", str(trained["bag"]), "--split",
                        "all", "--json", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    models = json.loads(out.read_text())["models"]
    data, _ = read_transitions([trained["bag"]])
    for name, m in models.items():
        model = load_forward_model(name)
        mean = model.predict_numpy(data.states, data.actions).mean
        err = mean - data.next_states
        position = math.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2))
        yaw = math.sqrt(np.mean(wrap_angle(err[:, 2]) ** 2))
        assert m["position_rmse"] == pytest.approx(position, rel=1e-3), name
        assert m["yaw_rmse"] == pytest.approx(yaw, rel=1e-3, abs=1e-6), name
    # the learned models know the bag's world; the nominal physics does not
    assert models["box2d"]["position_rmse"] > models[str(trained["gp"])]["position_rmse"]


def test_push_eval_of_all_pushes_counts_each_push_once_in_a_tiny_bag(tmp_path):
    """12 pushes leave too few to test on (their validation rows are evaluated with the test
    rows): --split all is still the 12, not the parts concatenated (15, once)."""
    bag = write_bag(tmp_path / "tiny", synthetic_pushes(12, seed=3), poses=2)
    for split, n in (("all", 12), ("test", None)):
        r = subprocess.run([str(executable("push_eval")), "--model", "box2d", "--bags",
                            str(bag), "--split", split], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        shown = int(re.match(r"(\d+) transitions", r.stdout)[1])
        assert shown == n if n else 2 <= shown < 12, r.stdout


def test_push_train_calibrates_and_push_eval_reports_raw_and_calibrated(trained, tmp_path):
    for kind in ("emdn", "gp"):
        model = load_model(trained[kind])
        meta = model.metadata
        assert model.calibration is not None and meta["calibration"]["method"] == "coverage"
        # 160 pushes leave 11 validation rows: too few to hold out (HOLDOUT_MIN), so the
        # calibration is cross-validated over training and validation rows together, and the
        # model kept is trained on both
        split = meta["split"]
        assert split["validation"] < HOLDOUT_MIN
        assert meta["calibration"]["n"] == split["train"] + split["validation"]
        assert "5-fold cross-validation" in meta["calibration"]["how"]
        assert meta["n_transitions"] == split["train"] + split["validation"]
        assert "within_1sigma_all" in meta["held_out_uncalibrated"]["world"]
        stdout = trained[kind + "_stdout"]
        assert "calibrated sigma by 5-fold cross-validation" in stdout
        assert "out-of-fold within 1 / 2 sigma raw" in stdout
        assert f"{kind}.pt (raw)" in stdout and f"{kind}.pt (calibrated)" in stdout
    out = tmp_path / "eval.json"
    r = subprocess.run([str(executable("push_eval")), "--model", str(trained["emdn"]),
                        str(trained["gp"]), "--bags", str(trained["bag"]), "--json", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for kind in ("emdn", "gp"):
        assert f"{kind}.pt (raw)" in r.stdout and f"{kind}.pt (calibrated)" in r.stdout
    for m in json.loads(out.read_text())["models"].values():
        # raw and calibrated coverage both reported; calibration brings 1 sigma near 68 %
        assert "within_1sigma_all" in m["uncalibrated"]["world"]
        assert 0.55 <= m["world"]["within_1sigma_all"] <= 0.85, m["world"]
        assert len(m["calibration"]["var_scale"]) == 3
    raw = tmp_path / "gp_raw.pt"
    r = subprocess.run([str(executable("push_train")), "--bags", str(trained["bag"]), "--model",
                        "gp", "--out", str(raw), "--quiet", "--epochs", "10", "--no-calibrate"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "calibrated" not in r.stdout and load_model(raw).calibration is None
    r = subprocess.run([str(executable("push_eval")), "--model", str(raw), "--bags",
                        str(trained["bag"])], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "gp_raw.pt" in r.stdout and "(calibrated)" not in r.stdout


def test_push_train_hybrid_with_a_place_field_says_what_it_fitted(trained, tmp_path):
    path = tmp_path / "hybrid.pt"
    r = subprocess.run([str(executable("push_train")), "--bags", str(trained["bag"]), "--model",
                        "hybrid", "--out", str(path), "--quiet", "--epochs", "10", "--members",
                        "2", "--hidden", "8", "--place-field", "--fold-workers", "2"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    record = load_model(path).metadata["place_field"]
    assert record["rows"] > 0 and "5-fold out-of-fold errors" in record["how"]
    # either a field with its bandwidth and likelihoods, or the reason there is none
    if "skipped" in record:
        assert f"no place field: {record['skipped']}" in r.stdout
    else:
        assert f"bandwidth {record['bandwidth']} m" in r.stdout and load_model(path).place


def test_push_heatmap_writes_map_and_figure(trained, tmp_path):
    r = subprocess.run([str(executable("push_heatmap")), "--model", str(trained["emdn"]),
                        "--out", str(tmp_path), "--bags", str(trained["bag"]), "--resolution",
                        "12", "--actions", "8", "--lesion", "0.55,0.65,-0.45,-0.25"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    grid = np.load(tmp_path / "heatmap.npy")
    assert grid.shape == (12, 12) and np.all(grid > 0)
    assert (tmp_path / "heatmap.png").stat().st_size > 1000
    assert "ratio" in json.loads((tmp_path / "heatmap.json").read_text())


@pytest.mark.parametrize("args,words", [
    (["--bags", "/nonexistent/bag", "--model", "emdn", "--out", "x.pt"], "does not exist"),
    (["--bags", "BAG", "--model", "emdn", "--out", "/nonexistent/dir/x.pt"], "does not exist"),
    (["--bags", "BAG", "--model", "emdn", "--out", "x.pt", "--lesion", "1,2,3"], "expected four"),
    (["--bags", "BAG", "--model", "gp", "--out", "x.pt", "--place-field"],
     "--place-field is for --model hybrid"),
    (["--bags", "BAG", "--model", "hybrid", "--out", "x.pt", "--fold-workers", "0"],
     "--fold-workers must be >= 1"),
    (["--bags", "BAG", "--model", "hybrid", "--out", "x.pt", "--place-field-lengths"],
     "--place-field-lengths needs --place-field"),
    (["--bags", "BAG", "--model", "gp", "--out", "x.pt", "--yaw-harmonics", "4"],
     "--yaw-harmonics is for --model emdn or hybrid"),
    (["--bags", "BAG", "--model", "emdn", "--out", "x.pt", "--yaw-harmonics", "4", "4"],
     "distinct integers >= 1"),
])
def test_push_train_bad_input_is_one_clear_line(trained, tmp_path, args, words):
    args = [str(trained["bag"]) if a == "BAG" else a for a in args]
    r = subprocess.run([str(executable("push_train")), *args], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    assert r.returncode == 2
    assert words in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def predict(graph, client, states, actions, timeout=20.0):
    req = PredictPush.Request(states=to_field(states), actions=to_field(actions))
    return graph.call(client, req, timeout)


def test_model_server_smoke_from_shell_script(launch, graph, trained):
    """The toolchain end to end: a script starts the installed executable in its own process
    group; it answers PredictPush over DDS with push_interfaces types; SIGINT ends it with 0."""
    proc = launch.start_command(["bash", str(ROOT / "scripts" / "serve_model.sh"),
                                 str(trained["emdn"])], "serve_model")
    client = graph.client(PredictPush, "/forward_model/predict")
    model = load_model(trained["emdn"])
    rng = np.random.default_rng(1)
    for n in (1, 1000):
        s = np.column_stack([rng.uniform(0.55, 0.75, n), rng.uniform(-0.45, -0.05, n),
                             rng.uniform(-3, 3, n)])
        a = np.column_stack([np.ones(n), np.zeros(n), rng.uniform(0, 1, n)])
        r = predict(graph, client, s, a, timeout=30.0)
        assert r.success, r.message
        expect = model.predict_numpy(s, a)
        np.testing.assert_allclose(from_field(r.mean), expect.mean, atol=1e-5)
        np.testing.assert_allclose(from_field(r.sigma), expect.sigma, rtol=1e-4, atol=1e-7)
        np.testing.assert_allclose(from_field(r.uncertainty, 1).ravel(), expect.uncertainty,
                                   rtol=1e-4)
        assert np.all(from_field(r.sigma_epistemic) <= from_field(r.sigma) + 1e-9)
    assert proc.stop() == 0


def test_model_server_refuses_bad_requests_and_bad_files(launch, graph, trained, tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    info = graph.collect(ModelInfo, "/forward_model/info", LATCHED)
    server = launch.start("model_server", params={"model_path": str(trained["emdn"]),
                                                  "max_rows": 5000})
    client = graph.client(PredictPush, "/forward_model/predict")
    bad = [([0.0] * 4, [0.0] * 3, "multiple of 3"), ([0.0] * 3, [0.0] * 6, "rows"),
           ([], [], "N = 0"), ([0.0] * 15003, [0.0] * 15003, "maximum"),
           ([0.7, -0.2, math.nan], [0.5, 0.0, 0.05], "non-finite")]
    for states, actions, words in bad:
        r = graph.call(client, PredictPush.Request(states=states, actions=actions), 20.0)
        assert not r.success and words in r.message, r.message
        assert len(r.mean) == 0
    far = predict(graph, client, np.array([[5.0, 5.0, 0.0]]), np.array([[0.5, 0.0, 0.05]]))
    near = predict(graph, client, np.array([[0.65, -0.25, 0.0]]), np.array([[0.5, 0.0, 0.05]]))
    assert far.success and near.success
    assert far.uncertainty[0] > near.uncertainty[0]  # outside the data: less sure, no crash
    assert server.alive()

    param_client = graph.client(SetParameters, "/model_server/set_parameters")

    def set_model(path):
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(path))
        req = SetParameters.Request(parameters=[Parameter(name="model_path", value=value)])
        return graph.call(param_client, req, 60.0).results[0]

    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    for path in (junk, tmp_path / "missing.pt"):
        res = set_model(path)
        assert not res.successful and "kept" in res.reason
    r = predict(graph, client, np.array([[0.65, -0.25, 0.0]]), np.array([[0.5, 0.0, 0.05]]))
    assert r.success and "emdn" in r.model_name
    # A good file beside a bad setting, at once: refused whole, the old model keeps serving.
    from rcl_interfaces.srv import SetParametersAtomically
    atomic = graph.client(SetParametersAtomically, "/model_server/set_parameters_atomically")
    req = SetParametersAtomically.Request(parameters=[
        Parameter(name="model_path", value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=str(trained["gp"]))),
        Parameter(name="stats_period", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0))])
    res = graph.call(atomic, req, 60.0).result
    assert not res.successful and "stats_period" in res.reason, res.reason
    r = predict(graph, client, np.array([[0.65, -0.25, 0.0]]), np.array([[0.5, 0.0, 0.05]]))
    assert r.success and "emdn" in r.model_name
    assert set_model(trained["gp"]).successful
    r = predict(graph, client, np.array([[0.65, -0.25, 0.0]]), np.array([[0.5, 0.0, 0.05]]))
    assert r.success and "gp" in r.model_name
    assert info.wait_for(lambda m: any(x.model_path == str(trained["gp"]) and x.loaded
                                       and x.model_kind == "gp" and len(x.sha256) == 64
                                       for x in m), 10.0)
    # ModelInfo, typed: the box the model was built for, the load counter (the refused files
    # before it loaded nothing: emdn was load 1, gp load 2)
    gp_info = [x for x in info.messages if x.model_path == str(trained["gp"])][-1]
    assert gp_info.version == 2 and gp_info.name.endswith("(gp) v2"), gp_info
    assert all(math.isfinite(v) and v > 0 for v in gp_info.box_half_extents), gp_info
    assert json.loads(gp_info.description), gp_info.description
    assert server.stop() == 0


def test_trainer_node_learns_from_a_replayed_bag(launch, graph, trained, tmp_path):
    out = tmp_path / "streamed.pt"
    server = launch.start("model_server")
    trainer = launch.start("trainer_node", params={
        "output": str(out), "epochs": 20, "members": 3, "hidden": [16], "min_transitions": 50})
    assert trainer.wait_for_log("call /trainer/train", 30.0), trainer.log()
    player = launch.start("bag_player", params={"bag": str(trained["bag"]), "rate": 50.0,
                                                "topics": ["/push_result"],
                                                "wait_for_subscribers": 1,
                                                "wait_timeout": 60.0})
    assert wait_until(lambda: not player.alive(), 120.0), player.log()
    assert player.popen.returncode == 0, player.log()
    assert "playing without" not in player.log(), player.log()
    client = graph.client(Trigger, "/trainer/train")
    result = graph.call(client, Trigger.Request(), 240.0)
    assert result.success, result.message
    # trained on the streamed pushes: the training part of the 160 (split 0.8 / 0.1 / 0.1)
    trained_on = re.search(r"wrote .*: (\d+) training transitions", result.message)
    assert trained_on and 100 <= int(trained_on.group(1)) < 160, result.message
    assert f"training emdn on {trained_on.group(1)} transitions" in trainer.log()
    assert "model_server loaded it" in result.message, result.message
    assert out.exists()
    predict_client = graph.client(PredictPush, "/forward_model/predict")
    r = predict(graph, predict_client, np.array([[0.65, -0.25, 0.0]]),
                np.array([[0.5, 0.0, 0.05]]))
    assert r.success and str(out) in r.model_name
    assert load_model(out).describe()["metadata"]["transitions"] == 160
    assert trainer.stop() == 0 and server.stop() == 0


def test_a_newly_trained_model_reaches_the_mirroring_planner(launch, graph, trained, tmp_path):
    """Hot swap with the mirror: trainer_node trains, model_server loads the file, and the
    planner's next goal is pushed with it (version 2 on /planner/status). Announcements of a
    missing or replaced file are refused with the reason; the last good model stays."""
    from geometry_msgs.msg import PoseStamped

    from push_interfaces.msg import PlannerStatus

    from fixtures.analytic_world import AnalyticWorld, goal_msg

    world = AnalyticWorld(graph.node, start=(0.62, -0.22, 0.0))
    world.stop_serving()
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    out = tmp_path / "streamed.pt"
    server = launch.start("model_server", params={"model_path": str(trained["gp"])})
    trainer = launch.start("trainer_node", params={
        "output": str(out), "epochs": 20, "members": 3, "hidden": [16], "min_transitions": 50})
    planner = launch.start("mppi_node", params={"num_samples": 24, "decay_steps": 2,
                                                "push_budget": 2, "result_timeout": 30.0})
    goal_pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(goal_pub, 1, 60.0)
    final = (PlannerStatus.PHASE_REACHED, PlannerStatus.PHASE_BUDGET_EXHAUSTED)

    def push_with(goal, label_start):
        n = len(status)
        goal_pub.publish(goal_msg(graph.node, *goal))
        assert status.wait_for(lambda m: len(m) > n and m[-1].phase in final
                               and any(x.phase == PlannerStatus.PHASE_PLANNING for x in m[n:]),
                               120.0), planner.log()[-2000:]
        models = [m.model for m in status.messages[n:] if m.phase == PlannerStatus.PHASE_PUSHING]
        # until the mirror has loaded, the planner plans through the service (on a loaded
        # machine the first pushes of the first goal; a CI run at decb141): from the first
        # mirrored push on, every push is the mirror's
        first = next((i for i, x in enumerate(models) if x.startswith(label_start)), None)
        assert first is not None and all(x.startswith(label_start) for x in models[first:]), \
            models
        assert all(x.startswith("service /forward_model/predict") for x in models[:first]), \
            models

    push_with((0.70, -0.15, 0.0), f"mirror {trained['gp']} v1")
    assert trainer.wait_for_log("call /trainer/train", 30.0), trainer.log()
    # /push_result has two subscribers here, mppi_node and trainer_node: with 1 the player
    # could start when only mppi_node had matched it and the trainer missed the first pushes
    # (a CI run at cc015f4: 31 of 160 heard)
    player = launch.start("bag_player", params={"bag": str(trained["bag"]), "rate": 50.0,
                                                "topics": ["/push_result"],
                                                "wait_for_subscribers": 2,
                                                "wait_timeout": 60.0})
    assert wait_until(lambda: not player.alive(), 120.0), player.log()
    assert "playing without" not in player.log(), player.log()
    result = graph.call(graph.client(Trigger, "/trainer/train"), Trigger.Request(), 240.0)
    assert "model_server loaded it" in result.message, result.message
    assert status.wait_for(lambda m: m[-1].model == f"mirror {out} v2", 30.0), \
        planner.log()[-2000:]
    push_with((0.64, -0.25, 0.0), f"mirror {out} v2")
    # Announcements the mirror must refuse: a file that is not there, a file replaced since.
    info = graph.publisher(ModelInfo, "/forward_model/info", LATCHED)
    fake = out.with_name("changed.pt")
    fake.write_bytes(out.read_bytes() + b" ")
    for path, why in ((tmp_path / "gone.pt", "No such file"), (fake, "SHA-256")):
        n = len(status)
        info.publish(ModelInfo(model_path=str(path), loaded=True, version=7, sha256="0" * 64,
                               model_kind="emdn"))
        assert status.wait_for(lambda m, w=why, k=n: any("cannot mirror" in x.message
                                                         and w in x.message for x in m[k:]),
                               30.0), \
            planner.log()[-2000:]
    push_with((0.70, -0.15, 0.0), f"mirror {out} v2")
    assert server.alive() and planner.alive()
    assert trainer.stop() == 0 and server.stop() == 0 and planner.stop() == 0


def test_trainer_node_takes_pushes_heard_before_box_info_as_that_boxs(launch, graph, tmp_path):
    """/push_result and /box/info are two topics, delivered in no order: pushes that came
    before the first /box/info are of the box it names (a replayed bag's first pushes could
    overtake its /box/info), and a /box/info naming another box after that is refused."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from push_interfaces.msg import BoxInfo, PushCommand, PushResult

    out = tmp_path / "analytic.pt"
    trainer = launch.start("trainer_node", params={
        "output": str(out), "model_type": "analytic", "min_transitions": 1000,
        "model_server": ""})
    assert trainer.wait_for_log("call /trainer/train", 30.0), trainer.log()
    results = graph.publisher(PushResult, "/push_result",
                              QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    box = graph.publisher(BoxInfo, "/box/info", LATCHED)
    assert graph.wait_for_subscribers(results, 1, 30.0)
    assert graph.wait_for_subscribers(box, 1, 30.0)
    pushes = synthetic_pushes(40, seed=5)
    for p in pushes:
        msg = PushResult(success=True, status=0, pose_before=list(p.before),
                         pose_after=list(p.after))
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(p.stamp_ns, 10**9)
        msg.command = PushCommand(id=p.id, face=p.face, contact=p.contact,
                                  direction_x=p.direction[0], direction_y=p.direction[1],
                                  push_length=p.push_length)
        results.publish(msg)
    train = graph.client(Trigger, "/trainer/train")
    # min_transitions 1000: the answer counts what was heard, before any /box/info
    assert wait_until(lambda: "only 40 transitions" in graph.call(
        train, Trigger.Request(), 30.0).message, 30.0), trainer.log()
    box.publish(BoxInfo(name="square", size_x=0.09, size_y=0.09, pusher_radius=0.005,
                        source="test"))
    assert trainer.wait_for_log("the 40 transitions heard before it are taken as this box's",
                                30.0), trainer.log()
    setter = graph.client(SetParameters, "/trainer_node/set_parameters")
    value = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=10)
    assert graph.call(setter, SetParameters.Request(parameters=[
        Parameter(name="min_transitions", value=value)]), 30.0).results[0].successful
    result = graph.call(train, Trigger.Request(), 240.0)
    assert result.success, result.message + trainer.log()[-2000:]
    model = load_model(out)
    assert box_half_extents(model) == pytest.approx((0.045, 0.045))
    assert model.describe()["metadata"]["transitions"] == 40
    box.publish(BoxInfo(name="other", size_x=0.16, size_y=0.10, pusher_radius=0.005,
                        source="test"))
    assert trainer.wait_for_log("ignored (train one model per object)", 30.0), trainer.log()
    assert trainer.alive() and trainer.stop() == 0
