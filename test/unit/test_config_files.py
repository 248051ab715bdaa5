"""The parameter files under config/ are accepted by the nodes as they are: every key of a
file's mppi_node (and path_optimizer_node) section is a parameter the node declares (an
undeclared key would be dropped silently by ROS), reads back with the file's value, and the
node's configs built from them are valid.

The file is given as the nodes get it from ``ros2 run ... --ros-args --params-file FILE``: on
the command line of an rclpy context (rcl parses it), to a node of the node's name on which the
node's own ``declare_parameters`` and ``read_parameters`` run, which is how mppi_node and
path_optimizer_node begin. (A process per file asked over its parameter services cost 100 s of
the suite for the same checks; the running nodes' parameter services are test_ros_params'.)
"""
import math
import os

import pytest
import yaml

from push_planner import mppi_node, path_optimizer_node

from ros_helpers import ROOT

FILES = sorted(p.name for p in (ROOT / "config").glob("*.yaml"))
NODES = {"mppi_node": mppi_node, "path_optimizer_node": path_optimizer_node}


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=0.0, abs_tol=0.0)
    return a == b


def check_node_takes_file(name: str, path) -> None:
    """A node called ``name`` given ``path`` on its command line: every key of the file's
    section for it is declared by the node's declare_parameters and reads back as written,
    and read_parameters builds valid configs from them (ValueError/TypeError otherwise)."""
    import rclpy
    from rclpy.node import Node

    section = yaml.safe_load(path.read_text())[name]["ros__parameters"]
    module = NODES[name]
    context = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=context,
               domain_id=int(os.environ["ROS_DOMAIN_ID"]))  # this worker's own
    try:
        node = Node(name, context=context)
        try:
            module.declare_parameters(node)
            unknown = sorted(k for k in section if not node.has_parameter(k))
            assert not unknown, f"{path.name}: {name} declares no {unknown}"
            for key, value in section.items():
                back = node.get_parameter(key).value
                assert _same(value, back), f"{path.name}: {name}.{key} = {back!r}"
            module.read_parameters(node)
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize("name", FILES)
def test_mppi_node_takes_parameter_file(name):
    check_node_takes_file("mppi_node", ROOT / "config" / name)


@pytest.mark.parametrize("name", [n for n in FILES if "path_optimizer_node" in
                                  yaml.safe_load((ROOT / "config" / n).read_text())])
def test_path_optimizer_node_takes_parameter_file(name):
    check_node_takes_file("path_optimizer_node", ROOT / "config" / name)


def test_a_key_the_node_does_not_declare_is_found(tmp_path):
    """What the check above would catch: a misspelt key in a file."""
    path = tmp_path / "typo.yaml"
    path.write_text("mppi_node:\n  ros__parameters:\n    horizon: 8\n    gama: 5.0\n")
    with pytest.raises(AssertionError, match=r"declares no \['gama'\]"):
        check_node_takes_file("mppi_node", path)


def test_a_value_the_node_refuses_is_found(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("mppi_node:\n  ros__parameters:\n    horizon: 0\n")
    from rclpy.exceptions import ParameterException
    with pytest.raises((ValueError, ParameterException), match="horizon"):
        check_node_takes_file("mppi_node", path)
