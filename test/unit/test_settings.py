"""push_common.settings: a config field's description and range, and validation from them."""
from __future__ import annotations

from dataclasses import dataclass

import pytest

from push_common.settings import check_settings, describe, setting


@dataclass
class Example:
    count: int = setting(3, "How many.", lo=1, hi=10)
    scale: float = setting(0.5, "How much.", lo=0.0, lo_open=True)
    mode: str = setting("a", "Which.", choices=("a", "b"))
    weights: tuple = setting((1.0, 2.0, 3.0), "Per axis.", lo=0.0)
    seed: object = setting(None, "Seed.", none_as=-1, kind="int", lo=0)
    on: bool = setting(True, "Switch.")

    def __post_init__(self):
        check_settings(self)


def test_defaults_pass_and_values_are_normalised():
    e = Example(count=4.0, scale=1, weights=[0, 1, 2], seed=7)
    assert e.count == 4 and isinstance(e.count, int)
    assert e.scale == 1.0 and isinstance(e.scale, float)
    assert e.weights == (0.0, 1.0, 2.0) and e.seed == 7


@pytest.mark.parametrize("kw, text", [
    ({"count": 0}, "count must be >= 1"), ({"count": 11}, "count must be <= 10"),
    ({"count": 2.5}, "count must be an int"), ({"count": True}, "count must be an int"),
    ({"scale": 0.0}, "scale must be > 0"), ({"scale": float("nan")}, "scale must be finite"),
    ({"mode": "c"}, "mode must be one of"), ({"weights": (1.0, 2.0)}, "weights must have 3"),
    ({"weights": (1.0, -2.0, 0.0)}, "weights must be >= 0"), ({"weights": "abc"}, "sequence"),
    ({"seed": -3}, "seed must be >= 0"), ({"on": 1}, "on must be true or false"),
])
def test_bad_values_are_refused_with_the_field_and_value(kw, text):
    with pytest.raises((TypeError, ValueError), match=text):
        Example(**kw)


def test_describe_lists_every_setting_with_its_range():
    rows = {r["name"]: r for r in describe(Example)}
    assert list(rows) == ["count", "scale", "mode", "weights", "seed", "on"]
    assert rows["count"]["range"] == "[1, 10]" and rows["scale"]["range"] == "(0, inf]"
    assert "'a', 'b'" in rows["mode"]["range"] and rows["seed"]["default"] is None
    assert rows["weights"]["doc"] == "Per axis."


@dataclass
class Topics:
    topics: tuple = setting(("/a", "/b"), "Topics.", kind="strs")
    mode: str = setting("x", "Fixed at start.", choices=("x", "y"), read_only=True)

    def __post_init__(self):
        check_settings(self)


def test_string_arrays_and_read_only_settings():
    assert Topics(topics=["/c"]).topics == ("/c",)
    with pytest.raises(TypeError, match="topics must be a sequence of strings"):
        Topics(topics="/c")
    with pytest.raises(TypeError, match="topics must be a sequence of strings"):
        Topics(topics=["/c", 3])
    rows = {r["name"]: r for r in describe(Topics)}
    assert rows["mode"]["range"].endswith("read-only") and rows["topics"]["kind"] == "strs"
