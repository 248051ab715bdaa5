"""Validation of PredictPush requests (shared by model_server and the planner's client)."""
import array

import numpy as np
import pytest

from push_models.predict_request import MAX_ROWS, RequestError, from_field, parse_request, to_field


def test_valid_request_roundtrip():
    rng = np.random.default_rng(0)
    s = rng.normal(size=(7, 3))
    a = np.column_stack([rng.uniform(0, 4, 7), rng.uniform(-1, 1, 7), rng.uniform(0.01, 0.07, 7)])
    ps, pa = parse_request(to_field(s), to_field(a))
    np.testing.assert_array_equal(ps, s)
    np.testing.assert_array_equal(pa, a)
    assert isinstance(to_field(s), array.array)
    np.testing.assert_array_equal(from_field(to_field(s)), s)


@pytest.mark.parametrize("states,actions,words", [
    ([1.0, 2.0], [1.0, 2.0, 3.0], "multiple of 3"),
    ([0.0] * 3, [0.0] * 6, "rows but actions has 2"),
    ([], [], "N = 0"),
    ([0.0, 0.0, float("nan")], [1.0, 0.0, 0.5], "non-finite"),
    ([0.0, 0.0, 0.0], [float("inf"), 0.0, 0.5], "non-finite"),
    ([1e300, 0.0, 0.0], [1.0, 0.0, 0.5], "beyond"),
    ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], "push length .* must be > 0"),
])
def test_malformed_requests_are_refused_with_reason(states, actions, words):
    with pytest.raises(RequestError, match=words):
        parse_request(states, actions)


def test_too_many_rows():
    n = 11
    with pytest.raises(RequestError, match="exceeds the maximum of 10"):
        parse_request(np.zeros(3 * n), np.ones(3 * n), max_rows=10)
    assert MAX_ROWS >= 40000
