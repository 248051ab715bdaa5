"""The recorder's and the bag player's settings as data (RecorderConfig, PlayerConfig): each
field a ROS parameter with its description and range, each bad value refused by name."""
from __future__ import annotations

import dataclasses

import pytest

from push_common.ros_params import descriptor, names
from push_common.settings import describe, settings_of
from push_models.bag_player import PlayerConfig
from push_models.recorder_node import LIVE, RecorderConfig


def test_recorder_defaults_are_the_recorders():
    cfg = RecorderConfig()
    assert cfg.topics == ("/push_command", "/push_result", "/box/pose", "/box/info")
    assert (cfg.storage, cfg.compression, cfg.flush_period, cfg.qos_depth) == (
        "mcap", "none", 0.5, 1000)
    assert set(LIVE) <= set(names(RecorderConfig))


@pytest.mark.parametrize("change,text", [
    ({"storage": "tape"}, "storage must be one of"),
    ({"compression": "lz4"}, "compression must be one of"),
    ({"storage": "sqlite3", "compression": "zstd"}, "zstd with mcap only"),
    ({"max_file_size": -1}, "max_file_size"),
    ({"max_file_duration": -0.5}, "max_file_duration"),
    ({"flush_period": 1.5}, "flush_period"),
    ({"flush_period": 0.001}, "flush_period"),
    ({"topic_scan_period": 0.0}, "topic_scan_period"),
    ({"qos_depth": 0}, "qos_depth"),
    ({"topics": ()}, "topics must be a non-empty list"),
    ({"topics": ("/a", " ")}, "topics must be a non-empty list"),
    ({"topics": "/a"}, "topics must be a non-empty list"),
])
def test_recorder_refuses_each_bad_value_by_name(change, text):
    with pytest.raises((ValueError, TypeError), match=text):
        dataclasses.replace(RecorderConfig(), **change)


@pytest.mark.parametrize("change,text", [
    ({"rate": 0.0}, "rate"),
    ({"clock_frequency": 0.5}, "clock_frequency"),
    ({"start_delay": -1.0}, "start_delay"),
    ({"wait_for_subscribers": 101}, "wait_for_subscribers"),
    ({"wait_timeout": -1.0}, "wait_timeout"),
    ({"qos_depth": 0}, "qos_depth"),
    ({"loop": 1}, "loop"),
    ({"topics": "/push_result"}, "topics must be a list"),
])
def test_player_refuses_each_bad_value_by_name(change, text):
    with pytest.raises((ValueError, TypeError), match=text):
        dataclasses.replace(PlayerConfig(), **change)


def test_player_defaults_are_the_players():
    cfg = PlayerConfig()
    assert (cfg.bag, cfg.rate, cfg.loop, cfg.topics, cfg.clock, cfg.clock_frequency) == (
        "", 1.0, False, (), False, 100.0)
    assert (cfg.start_delay, cfg.wait_for_subscribers, cfg.wait_timeout, cfg.qos_depth) == (
        0.0, 0, 10.0, 1000)


def test_player_topics_drop_empty_names():
    assert PlayerConfig(topics=["/push_result", ""]).topics == ("/push_result",)


#: The ROS parameter ranges the nodes declared before their settings became data.
RANGES = {
    RecorderConfig: {"max_file_size": (0, 2**62), "max_file_duration": (0.0, 1e9),
                     "flush_period": (0.01, 1.0), "topic_scan_period": (0.05, 60.0),
                     "qos_depth": (1, 100000)},
    PlayerConfig: {"rate": (0.001, 1000.0), "clock_frequency": (1.0, 1000.0),
                   "start_delay": (0.0, 3600.0), "wait_for_subscribers": (0, 100),
                   "wait_timeout": (0.0, 3600.0),
                   "qos_depth": (1, 100000)},  # new: was the constant 1000, still the default
}


@pytest.mark.parametrize("cls", [RecorderConfig, PlayerConfig])
def test_every_setting_is_described_and_keeps_its_ros_range(cls):
    assert all(row["doc"] for row in describe(cls))
    ranges = {}
    for f, meta in settings_of(cls):
        desc = descriptor(meta)
        rng = desc.floating_point_range or desc.integer_range
        if rng:
            ranges[f.name] = (rng[0].from_value, rng[0].to_value)
    assert ranges == RANGES[cls]
