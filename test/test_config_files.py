"""The parameter files under config/ are accepted by mppi_node as they are."""
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile

from push_interfaces.msg import PlannerStatus
from ros_helpers import ROOT

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "config").glob("*.yaml")))
def test_mppi_node_starts_with_parameter_file(launch, graph, name):
    from rcl_interfaces.srv import GetParameters
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    node = launch.start("mppi_node", args=["--ros-args", "--params-file",
                                           str(ROOT / "config" / name)])
    assert status.wait_count(1, 20.0), node.log()
    client = graph.client(GetParameters, "/mppi_node/get_parameters")
    values = graph.call(client, GetParameters.Request(names=["gamma", "num_samples"]), 10.0)
    import yaml
    expected = yaml.safe_load((ROOT / "config" / name).read_text())["mppi_node"]["ros__parameters"]
    assert values.values[0].double_value == expected["gamma"]
    assert values.values[1].integer_value == expected["num_samples"]
    assert node.stop() == 0
