"""The planner's configuration as data (push_planner.config) without a ROS graph: every field
carries its description and range, the presets come from config/*.yaml, and the nodes' parameter
sets (declared from the metadata) read, refuse and map -1 to None as they should."""
import dataclasses
import os

import pytest
import yaml

from push_common.settings import describe, settings_of
from push_planner.config import (
    GammaSchedule,
    MPPIConfig,
    MPPINodeSettings,
    PathOptimizerConfig,
    PathOptimizerNodeSettings,
    config_dir,
    gamma_schedule,
    mppi_preset,
    node_parameters,
)

CLASSES = (MPPIConfig, GammaSchedule, PathOptimizerConfig, MPPINodeSettings,
           PathOptimizerNodeSettings)
FILES = sorted(p.name for p in config_dir().glob("*.yaml"))


class FakeNode:
    """What push_common.ros_params needs of a node: declared parameters by name."""

    def __init__(self, overrides=None):
        self.values, self.descriptors = {}, {}
        self.overrides = dict(overrides or {})

    def declare_parameter(self, name, value, descriptor):
        assert name not in self.values, f"{name} declared twice"
        self.values[name] = self.overrides.get(name, value)
        self.descriptors[name] = descriptor

    def get_parameter(self, name):
        return type("P", (), {"value": self.values[name]})()


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_every_field_carries_its_description(cls):
    described = {f.name for f, _ in settings_of(cls)}
    assert described == {f.name for f in dataclasses.fields(cls)}
    for row in describe(cls):
        assert len(row["doc"]) > 10, row


def test_experiment2_and_table1_files_are_the_defaults():
    assert mppi_preset("experiment2") == MPPIConfig()
    assert mppi_preset("table1") == MPPIConfig()
    assert gamma_schedule("experiment2") == GammaSchedule(gamma=0.0, pushes=None)
    table = node_parameters("table1")
    assert (table["position_tolerance"], table["angle_tolerance"]) == (0.02, 0.2)


def test_presets_take_overrides_and_refuse_bad_ones():
    c = mppi_preset("experiment3", num_samples=50)
    assert (c.num_samples, c.gamma, c.q_diag) == (50, 115.0, (0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="num_samples"):
        mppi_preset("experiment3", num_samples=0)


@pytest.mark.parametrize("name", FILES)
def test_every_parameter_file_is_valid_and_names_only_known_parameters(name):
    from push_planner.mppi_node import declare_parameters
    data = yaml.safe_load((config_dir() / name).read_text())
    assert set(data) <= {"mppi_node", "path_optimizer_node"}
    node = FakeNode()
    declare_parameters(node)
    unknown = set(data["mppi_node"]["ros__parameters"]) - set(node.values)
    assert not unknown, f"{name}: mppi_node has no parameters {unknown}"
    for key, value in data["mppi_node"]["ros__parameters"].items():
        node.values[key] = value
    read_parameters_of("mppi_node")(node)           # valid: no ValueError/TypeError
    if "path_optimizer_node" in data:
        from push_planner.path_optimizer_node import declare_parameters as declare_po
        po = FakeNode()
        declare_po(po)
        unknown = set(data["path_optimizer_node"]["ros__parameters"]) - set(po.values)
        assert not unknown, f"{name}: path_optimizer_node has no parameters {unknown}"
        po.values.update(data["path_optimizer_node"]["ros__parameters"])
        read_parameters_of("path_optimizer_node")(po)


def read_parameters_of(node: str):
    if node == "mppi_node":
        from push_planner.mppi_node import read_parameters
    else:
        from push_planner.path_optimizer_node import read_parameters
    return read_parameters


def test_node_settings_refuse_bad_values_naming_them():
    with pytest.raises(ValueError, match="workspace"):
        MPPINodeSettings(workspace=(1.0, 0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="workspace"):
        PathOptimizerNodeSettings(workspace=(0.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="push_budget"):
        MPPINodeSettings(push_budget=0)
    with pytest.raises(TypeError, match="publish_rollouts"):
        MPPINodeSettings(publish_rollouts=1)
    assert PathOptimizerNodeSettings(workspace=(0.0, 1.0, -2.0, 2.0)).bounds() == \
        ((0.0, -2.0), (1.0, 2.0))


def test_mppi_node_parameters_cover_every_field_and_map_minus_one_to_none():
    from push_planner.mppi_node import declare_parameters, read_parameters
    node = FakeNode(overrides={"gamma": 3.0, "gamma_pushes": 7, "seed": -1})
    declare_parameters(node)
    fields = ({f.name for f in dataclasses.fields(MPPIConfig)}
              | {f.name for f in dataclasses.fields(MPPINodeSettings)} | {"gamma_pushes"})
    assert set(node.values) == fields
    settings, config, schedule = read_parameters(node)
    assert schedule == GammaSchedule(gamma=3.0, pushes=7) and config.seed is None
    assert settings == MPPINodeSettings()
    _, _, schedule = read_parameters(node, {"gamma_pushes": -1})
    assert schedule.pushes is None
    with pytest.raises(ValueError, match="gamma_pushes"):
        read_parameters(node, {"gamma_pushes": -2})
    with pytest.raises(ValueError, match="u_init"):
        read_parameters(node, {"u_init": [float("nan"), 0.0, 0.05]})
    # a ROS range where the metadata has a closed one
    assert node.descriptors["horizon"].integer_range[0].to_value == 100
    assert "(0, inf]" in node.descriptors["temperature"].description


def test_path_optimizer_node_parameters_take_the_bounds_from_the_workspace():
    from push_planner.path_optimizer_node import declare_parameters, read_parameters
    node = FakeNode(overrides={"workspace": [0.5, 1.0, -0.4, 0.1], "patience": 3})
    declare_parameters(node)
    assert "x_min" not in node.values and "x_max" not in node.values
    for name in ("patience", "weighting", "cost_scaling", "temperature_mode"):
        assert name in node.values
    settings, config = read_parameters(node)
    assert (config.x_min, config.x_max, config.patience) == ((0.5, -0.4), (1.0, 0.1), 3)
    with pytest.raises(ValueError, match="weighting"):
        read_parameters(node, {"weighting": "local"})


def test_hazards_a_list_of_any_length_through_a_real_rclpy_node():
    """MPPIConfig.hazards is a ROS double array of any length: declared unset (an empty list
    has no ROS type), read as (); a parameter file's list arrives whole; a bad length is refused
    with its name."""
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from push_planner.mppi_node import declare_parameters, read_parameters
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))  # this worker's own
    try:
        bare = Node("hazards_bare", context=ctx)
        declare_parameters(bare)
        assert read_parameters(bare)[1].hazards == ()
        hole = [-0.08, 0.08, -0.14, -0.07]
        node = Node("hazards_set", context=ctx,
                    parameter_overrides=[Parameter("hazards", value=hole)])
        declare_parameters(node)
        assert read_parameters(node)[1].hazards == tuple(hole)
        with pytest.raises(ValueError, match="hazards needs 4 numbers"):
            read_parameters(node, {"hazards": hole[:3]})
        assert read_parameters(node, {"hazards": []})[1].hazards == ()
        bare.destroy_node()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
