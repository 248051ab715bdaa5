"""The parameter files under config/ are accepted by the nodes as they are: every key of a
file's mppi_node (and path_optimizer_node) section is a parameter the node declares (an
undeclared key would be dropped silently by ROS) and reads back with the file's value."""
import math

import pytest
import yaml
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.parameter import parameter_value_to_python

from push_common.qos import LATCHED
from push_interfaces.msg import PlannerStatus

from ros_helpers import ROOT, wait_until

FILES = sorted(p.name for p in (ROOT / "config").glob("*.yaml"))


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=0.0, abs_tol=0.0)
    return a == b


def check_node_takes_file(launch, graph, exe: str, path, section: dict, status=None) -> None:
    """Start ``exe`` with the file; every key of ``section`` is declared and reads back as
    written; with ``status``, the node also published its first /planner/status."""
    proc = launch.start(exe, args=["--ros-args", "--params-file", str(path)])
    lister = graph.client(ListParameters, f"/{exe}/list_parameters")
    assert wait_until(lambda: lister.service_is_ready() or not proc.alive(), 30.0), proc.log()
    assert proc.alive(), proc.log()
    answer = graph.call(lister, ListParameters.Request(), 30.0, resend_every=5.0)
    declared = set(answer.result.names)
    unknown = set(section) - declared
    assert not unknown, f"{path.name}: {exe} declares no {sorted(unknown)}"
    getter = graph.client(GetParameters, f"/{exe}/get_parameters")
    names = sorted(section)
    values = graph.call(getter, GetParameters.Request(names=names), 30.0, resend_every=5.0).values
    for name, value in zip(names, values):
        back = parameter_value_to_python(value)
        assert _same(section[name], back), f"{path.name}: {exe}.{name} = {back!r}"
    if status is not None:
        assert status.wait_count(1, 20.0), proc.log()
    assert proc.stop() == 0


@pytest.mark.parametrize("name", FILES)
def test_mppi_node_takes_parameter_file(launch, graph, name):
    path = ROOT / "config" / name
    data = yaml.safe_load(path.read_text())
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    check_node_takes_file(launch, graph, "mppi_node", path,
                          data["mppi_node"]["ros__parameters"], status=status)


@pytest.mark.parametrize("name", [n for n in FILES if "path_optimizer_node" in
                                  yaml.safe_load((ROOT / "config" / n).read_text())])
def test_path_optimizer_node_takes_parameter_file(launch, graph, name):
    path = ROOT / "config" / name
    data = yaml.safe_load(path.read_text())
    check_node_takes_file(launch, graph, "path_optimizer_node", path,
                          data["path_optimizer_node"]["ros__parameters"])
