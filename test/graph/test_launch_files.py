"""The launch files under launch/ (Python launch, for ``ros2 launch push_planner ...``).

Without ROS 2's launch packages (not on PyPI): every file parses, and every executable,
parameter file, launch argument and parameter it names exists and is declared by that node (the
nodes are started and asked over their list_parameters services). A bad launch argument makes
the node itself refuse to start, with its reason. With ``launch_ros`` importable (a ROS install),
each file is also run for real; otherwise that test is skipped and says why.
"""
import importlib.util
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml
from rcl_interfaces.srv import ListParameters

from push_planner.runs.launch_support import node_name, referenced_arguments, resolve

from ros_helpers import ROOT, executable, wait_until

FILES = sorted((ROOT / "launch").glob("*.launch.py"))
EXPECTED = {"sim.launch.py", "collect.launch.py", "plan.launch.py", "demo.launch.py"}


def load(path):
    spec = importlib.util.spec_from_file_location(path.stem.replace(".", "_"), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # no launch import at module level: runs anywhere
    return module


def console_scripts() -> set:
    text = (ROOT / "setup.py").read_text()
    return {line.split("=")[0].strip().strip('"') for line in text.splitlines()
            if "=push_" in line.replace(" ", "")}


def specs():
    for path in FILES:
        module = load(path)
        for spec in module.NODES:
            yield path.name, module.ARGUMENTS, spec


def test_the_four_launch_files_are_there_and_installed():
    assert EXPECTED <= {p.name for p in FILES}
    assert 'glob("launch/*.launch.py")' in (ROOT / "setup.py").read_text()


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_launch_file_parses_and_names_what_exists(path):
    compile(path.read_text(), str(path), "exec")
    module = load(path)
    assert callable(module.generate_launch_description)
    args = {k: v[0] for k, v in module.ARGUMENTS.items()}
    assert all(isinstance(v, tuple) and len(v) == 2 and v[1] for v in module.ARGUMENTS.values())
    installed = console_scripts()
    for spec in module.NODES:
        exe = spec["executable"]
        assert exe in installed and executable(exe).exists(), exe
        values = [*spec.get("parameters", {}).values(), spec.get("params_file"),
                  spec.get("condition")]
        for value in values:
            for name in referenced_arguments(value):
                assert name in module.ARGUMENTS, f"{path.name}: {exe} uses undeclared ${name}"
        if "condition" in spec:
            assert resolve(spec["condition"], args) in ("true", "false")
        if "params_file" in spec:
            file = ROOT / resolve(spec["params_file"], args)
            assert file.exists(), file
            data = yaml.safe_load(file.read_text())
            # a ROS parameter file; a node without a section of its own runs on its defaults
            assert all("ros__parameters" in v for v in data.values()), file
            assert node_name(spec) in data or "condition" in spec, (file, exe)
    used = {n for spec in module.NODES for v in [*spec.get("parameters", {}).values(),
                                                  spec.get("params_file"), spec.get("condition")]
            for n in referenced_arguments(v)}
    assert used == set(module.ARGUMENTS), f"{path.name}: unused arguments"


def test_every_parameter_a_launch_file_sets_is_declared_by_its_node(launch, graph, tmp_path):
    wanted: dict = {}
    for _file, _args, spec in specs():
        exe, params = wanted.setdefault(node_name(spec), (spec["executable"], set()))
        params |= set(spec.get("parameters", {})) - {"use_sim_time"}
    # All at once but the collector (with no collector nothing pushes: every node only lists
    # its parameters), then the collector alone (no graph to push on).
    for batch in ([n for n in wanted if wanted[n][0] != "collector_node"],
                  [n for n in wanted if wanted[n][0] == "collector_node"]):
        procs = {}
        for name in batch:
            exe = wanted[name][0]
            # the recorder's default bag folder is under the working directory: not here
            procs[name] = launch.start(exe, params={"output": str(tmp_path / "bag")}
                                       if exe == "recorder_node" else None)
        for name in batch:
            proc, params = procs[name], wanted[name][1]
            lister = graph.client(ListParameters, f"/{name}/list_parameters")
            assert wait_until(lambda c=lister, p=proc: c.service_is_ready() or not p.alive(),
                              60.0), proc.log()[-2000:]
            answer = graph.call(lister, ListParameters.Request(), 30.0, resend_every=5.0)
            declared = set(answer.result.names)
            assert params <= declared, f"{name} declares no {sorted(params - declared)}"
        launch.stop_all()  # the batch's nodes, all at once (those stopped before: no-op)
        for proc in procs.values():
            # 130: a collection interrupted
            assert proc.popen.returncode in (0, 130), proc.log()[-2000:]


@pytest.mark.parametrize("exe,params,reason", [
    ("model_server", {"model_path": "/no/such/model.pt", "model_required": True}, "does not load"),
    ("collector_node", {"pushes": -3}, "pushes"),
])
def test_a_bad_launch_argument_stops_its_node_at_once_with_the_reason(launch, exe, params,
                                                                       reason):
    proc = launch.start(exe, params=params)
    assert wait_until(lambda: not proc.alive(), 60.0), proc.log()[-2000:]
    assert proc.popen.returncode != 0
    assert "not started" in proc.log() and reason in proc.log(), proc.log()[-2000:]


def _launch_available() -> str:
    """'' when launch and launch_ros import, else why not."""
    try:
        import launch  # noqa: F401
        import launch_ros  # noqa: F401
    except ImportError as exc:
        return f"launch_ros is not importable ({exc}): not on PyPI, run this on a ROS install"
    return ""


def run_launch(path, *args, env=None):
    cmd = [sys.executable, "-m", "push_planner.runs.launch_support", str(path), *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env={**os.environ, **(env or {})})


@pytest.mark.skipif(bool(_launch_available()), reason=_launch_available() or "available")
def test_launch_files_run_for_real(graph, tmp_path):
    """sim.launch.py comes up (a /box/pose) and stops on Ctrl-C with 0; collect.launch.py
    collects and ends by itself; plan.launch.py with a missing model stops at once."""
    from geometry_msgs.msg import PoseStamped
    poses = graph.collect(PoseStamped, "/box/pose")
    sim = run_launch(ROOT / "launch" / "sim.launch.py", "world:=planar",
                     "real_time_factor:=0.0")
    try:
        assert poses.wait_count(1, 90.0)
    finally:
        os.killpg(sim.pid, signal.SIGINT)
        out, _ = sim.communicate(timeout=60)
    assert sim.returncode == 0, out[-3000:]
    t0 = time.monotonic()
    bad = run_launch(ROOT / "launch" / "plan.launch.py", "model:=/no/such/model.pt")
    out, _ = bad.communicate(timeout=120)
    assert bad.returncode != 0 and "does not load" in out, out[-3000:]
    assert time.monotonic() - t0 < 60.0
    collect = run_launch(ROOT / "launch" / "collect.launch.py", "pushes:=3", "world:=planar",
                         f"output:={tmp_path / 'bag'}")
    out, _ = collect.communicate(timeout=300)
    assert collect.returncode == 0, out[-3000:]
    assert (tmp_path / "bag" / "metadata.yaml").exists(), out[-3000:]
