"""The path-integral weights of Eq. pi_weight (push_planner.path_integral): both temperature
modes by hand, the mask, non-finite costs and the degenerate cases."""
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from push_planner.path_integral import path_integral_weights

S = torch.tensor([1.0, 2.0, 4.0], dtype=torch.float64)


def softmax(z):
    e = np.exp(np.asarray(z, float) - np.max(z))
    return e / e.sum()


def test_modes_hand_computed():
    # normalised, h = 1: z = -(S - 1) / (4 - 1) = [0, -1/3, -1]
    np.testing.assert_allclose(path_integral_weights(S, 1.0, "normalised").numpy(),
                               softmax([0.0, -1.0 / 3.0, -1.0]), rtol=1e-12)
    # normalised, h = 3: the best-to-worst ratio is e^h
    w = path_integral_weights(S, 3.0).numpy()
    assert w[0] / w[2] == pytest.approx(math.exp(3.0), rel=1e-12)
    # plain softmax, lambda = h = 2: z = -S / 2
    np.testing.assert_allclose(path_integral_weights(S, 2.0, "softmax").numpy(),
                               softmax([-0.5, -1.0, -2.0]), rtol=1e-12)
    with pytest.raises(ValueError, match="mode"):
        path_integral_weights(S, 1.0, "other")


@pytest.mark.parametrize("mode", ["normalised", "softmax"])
def test_all_equal_costs_give_uniform_weights(mode):
    w = path_integral_weights(torch.full((4,), 3.0, dtype=torch.float64), 1.0, mode)
    np.testing.assert_allclose(w.numpy(), [0.25] * 4, rtol=1e-12)


@pytest.mark.parametrize("mode", ["normalised", "softmax"])
def test_mask_gives_zero_weight_and_renormalises_over_the_rest(mode):
    """Excluding the best sample: its weight is 0 and the others are weighted as if it were not
    there (in the normalised mode S_min and S_max are the remaining ones')."""
    costs = torch.tensor([0.5, 1.0, 2.0, 4.0], dtype=torch.float64)
    mask = torch.tensor([True, False, False, False])
    w = path_integral_weights(costs, 2.0, mode, mask).numpy()
    assert w[0] == 0.0
    np.testing.assert_allclose(w[1:], path_integral_weights(costs[1:], 2.0, mode).numpy(),
                               rtol=1e-12)
    assert w.sum() == pytest.approx(1.0)


def test_a_mask_that_excludes_everything_is_ignored():
    mask = torch.ones(3, dtype=torch.bool)
    np.testing.assert_allclose(path_integral_weights(S, 1.0, mask=mask).numpy(),
                               path_integral_weights(S, 1.0).numpy(), rtol=1e-12)
    # ... also where the only samples it leaves have no finite cost
    costs = torch.tensor([1.0, math.inf, 3.0], dtype=torch.float64)
    w = path_integral_weights(costs, 1.0, mask=torch.tensor([True, False, True])).numpy()
    np.testing.assert_allclose(w, softmax([0.0, -np.inf, -1.0]), rtol=1e-12)


def test_non_finite_costs_get_zero_weight_and_no_finite_cost_gives_no_weight():
    costs = torch.tensor([1.0, math.inf, 2.0, math.nan, -math.inf], dtype=torch.float64)
    w = path_integral_weights(costs, 1.0).numpy()
    np.testing.assert_allclose(w, softmax([0.0, -np.inf, -1.0, -np.inf, -np.inf]), rtol=1e-12)
    none = path_integral_weights(torch.tensor([math.inf, math.nan], dtype=torch.float64), 1.0)
    np.testing.assert_array_equal(none.numpy(), [0.0, 0.0])


def test_weights_along_a_dimension_are_independent_sets():
    costs = torch.tensor([[1.0, 5.0], [2.0, math.inf], [4.0, 6.0]], dtype=torch.float64)
    w = path_integral_weights(costs, 1.0, dim=0)
    np.testing.assert_allclose(w[:, 0].numpy(), path_integral_weights(costs[:, 0], 1.0).numpy(),
                               rtol=1e-12)
    np.testing.assert_allclose(w[:, 1].numpy(), softmax([0.0, -np.inf, -1.0]), rtol=1e-12)
    np.testing.assert_allclose(path_integral_weights(costs.T, 1.0, dim=1).numpy(), w.T.numpy())


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(-1000, 1000), min_size=2, max_size=12),
       st.floats(0.01, 100), st.floats(-50, 50), st.floats(0.1, 10))
def test_normalised_weights_ignore_the_cost_scale(costs, a, b, h):
    """Integer costs: differences are never below the rounding of a * S + b."""
    s = torch.tensor(costs, dtype=torch.float64)
    w1 = path_integral_weights(s, h)
    w2 = path_integral_weights(a * s + b, h)
    np.testing.assert_allclose(w1.numpy(), w2.numpy(), atol=1e-9)
    assert float(w1.sum()) == pytest.approx(1.0)


def test_float32_in_float32_out():
    w = path_integral_weights(S.float(), 1.0, mask=torch.tensor([False, True, False]))
    assert w.dtype == torch.float32
    np.testing.assert_allclose(w.numpy(), softmax([0.0, -np.inf, -1.0]), rtol=1e-6)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("h", [1e-3, 1.0, 1e9])
def test_tiny_or_zero_spans_give_finite_weights(dtype, h):
    """All-equal costs, or a span of the smallest positive number: no overflow, no NaN."""
    zero = torch.zeros((), dtype=dtype)
    least = torch.nextafter(zero, torch.ones((), dtype=dtype))
    for costs in (torch.full((5,), 0.01, dtype=dtype), torch.stack([zero, least, zero])):
        w = path_integral_weights(costs, h)
        assert torch.isfinite(w).all() and float(w.sum()) == pytest.approx(1.0)
        assert float(w[0]) == float(w[-1]) >= float(w.max()) * 0.999
