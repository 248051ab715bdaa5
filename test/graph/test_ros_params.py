"""push_common.ros_params on a real rclpy node: parameters declared from a config's settings,
refused changes leave everything as it was."""
from __future__ import annotations

from dataclasses import dataclass, field

import pytest
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from push_common.ros_params import changes, declare, read
from push_common.settings import check_settings, setting


@dataclass
class Planner:
    count: int = setting(3, "How many.", lo=1, hi=10)
    weights: tuple = setting((1.0, 2.0), "Per axis.", lo=0.0)
    seed: object = setting(None, "Seed.", none_as=-1, kind="int", lo=0)
    mode: str = setting("a", "Which.", choices=("a", "b"))

    def __post_init__(self):
        check_settings(self)
        if self.mode == "b" and self.count > 5:
            raise ValueError("mode 'b' takes count <= 5")


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(context=context)
    n = Node("settings_test", context=context,
             parameter_overrides=[Parameter("count", value=4)])
    yield n
    n.destroy_node()
    rclpy.try_shutdown(context=context)


def test_declared_with_description_range_and_overrides(node):
    cfg = declare(node, Planner)
    assert cfg == Planner(count=4)                      # the override wins, None stays None
    assert node.get_parameter("seed").value == -1
    d = node.describe_parameter("count")
    assert d.description.startswith("How many.") and d.integer_range[0].to_value == 10
    assert "one of a, b" in node.describe_parameter("mode").additional_constraints


def test_a_change_is_validated_whole_before_it_is_applied(node):
    declare(node, Planner)
    applied = []

    def on_set(params):
        try:
            applied.append(read(node, Planner, changes(params)))
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    # One bad value in the batch: nothing changes, the reason names the cross-field rule.
    r = node.set_parameters_atomically([Parameter("mode", value="b"), Parameter("count", value=9)])
    assert not r.successful and "count <= 5" in r.reason
    assert node.get_parameter("mode").value == "a" and node.get_parameter("count").value == 4
    r = node.set_parameters_atomically([Parameter("weights", value=[1.0, -1.0])])
    assert not r.successful and "weights must be >= 0" in r.reason
    r = node.set_parameters_atomically([Parameter("seed", value=5), Parameter("mode", value="b")])
    assert r.successful and applied[-1] == Planner(count=4, seed=5, mode="b")
    assert read(node, Planner) == applied[-1]


@dataclass
class Inner:
    size: float = 1.0


@dataclass
class Outer:
    scale: float = setting(2.0, "Scale.", lo=0.0)
    inner: Inner = field(default_factory=Inner)  # a part, not a setting

    def __post_init__(self):
        check_settings(self)
        if self.inner.size * self.scale > 10.0:
            raise ValueError("too large")


def test_parts_that_are_not_settings_come_from_the_declared_config(node):
    cfg = declare(node, Outer(scale=3.0, inner=Inner(size=3.0)))
    assert cfg.inner == Inner(size=3.0) and node.get_parameter("scale").value == 3.0
    with pytest.raises(ValueError, match="too large"):       # checked with the config's part
        read(node, Outer, {"scale": 4.0}, base=cfg)
    assert read(node, Outer, base=cfg) == cfg
