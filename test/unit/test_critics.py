"""The cost terms (push_planner.critics), each against a hand computation on a tiny case."""
import math

import numpy as np
import pytest
import torch

from push_planner.critics import (
    ActionCost,
    GoalCost,
    Rollouts,
    SmoothnessCost,
    UncertaintyCost,
    total_cost,
    total_terms,
)

F64 = torch.float64


def t(x):
    return torch.tensor(x, dtype=F64)


def test_goal_cost_hand_computed_with_the_wrapped_angle():
    """Two steps of one sample; the second's angle error 6 rad wraps to 6 - 2 pi."""
    q = (1.0, 2.0, 0.5)
    goal = t([0.0, 0.0, -3.0])
    states = t([[[1.0, 0.0, -3.0]], [[0.0, 0.5, 3.0]]])                  # [T = 2, N = 1, 3]
    step = [1.0 * 1.0, 2.0 * 0.25 + 0.5 * (6.0 - 2.0 * math.pi) ** 2]
    c = GoalCost(q, F64)
    r = Rollouts(states=states, goal=goal)
    np.testing.assert_allclose(c.terms(r)[:, 0].numpy(), step, rtol=1e-12)
    first = c(r)
    np.testing.assert_allclose(first.numpy(), [sum(step)], rtol=1e-12)
    # its reused error buffer leaves earlier results and the states alone
    doubled = [1.0 * 4.0 + 0.5 * 9.0, 2.0 * 1.0 + 0.5 * (9.0 - 2.0 * math.pi) ** 2]
    np.testing.assert_allclose(c(Rollouts(states=states * 2.0, goal=goal)).numpy(),
                               [sum(doubled)], rtol=1e-12)
    np.testing.assert_allclose(first.numpy(), [sum(step)], rtol=1e-12)
    # an angle error of -pi (-3 - pi - (-3)) is charged like +pi
    at_pi = Rollouts(states=t([[0.0, 0.0, -3.0 - math.pi]]), goal=goal)
    assert float(c.terms(at_pi)[0]) == pytest.approx(0.5 * math.pi ** 2)
    # the states are not changed
    assert float(states[1, 0, 2]) == 3.0


def test_action_cost_hand_computed():
    actions = t([[[0.6, 0.8, 0.5], [1.0, 0.0, 0.0]]])                    # [T = 1, N = 2, 3]
    c = ActionCost((0.1, 0.0, 2.0), F64)
    np.testing.assert_allclose(c(Rollouts(actions=actions)).numpy(),
                               [0.1 * 0.36 + 2.0 * 0.25, 0.1 * 1.0], rtol=1e-12)


@pytest.mark.parametrize("lib", [np.asarray, t])
def test_uncertainty_cost_hand_computed_for_numpy_and_torch(lib):
    sigma = lib([[0.1, 0.0], [0.3, 0.2]])                                 # [T = 2, N = 2]
    c = UncertaintyCost(5.0)
    r = Rollouts(sigma=sigma)
    np.testing.assert_allclose(np.asarray(c(r)), [5.0 * 0.4, 5.0 * 0.2], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(c.terms(r)), [[0.5, 0.0], [1.5, 1.0]], rtol=1e-12)


@pytest.mark.parametrize("lib", [np.asarray, t])
def test_smoothness_cost_hand_computed_for_numpy_and_torch(lib):
    """A bent path (0,0) (1,1) (2,0) (3,0): second differences (0,-2) and (0,1)."""
    path = lib([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 0.0]])         # [T = 4, 2]
    c = SmoothnessCost(0.5)
    r = Rollouts(states=path)
    np.testing.assert_allclose(np.asarray(c.terms(r)), [0.0, 0.5 * 4.0, 0.5 * 1.0, 0.0])
    assert float(c(r)) == pytest.approx(2.5)
    straight = Rollouts(states=lib([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]))
    assert float(c(straight)) == 0.0


def test_totals_sum_the_critics():
    r = Rollouts(states=t([[[1.0, 0.0, 0.0]], [[2.0, 0.0, 0.0]]]), goal=t([0.0, 0.0, 0.0]),
                 sigma=t([[0.1], [0.2]]), actions=t([[[1.0, 0.0, 1.0]], [[0.0, 1.0, 0.0]]]))
    critics = [GoalCost((1.0, 1.0, 1.0), F64), UncertaintyCost(10.0),
               ActionCost((0.0, 0.0, 3.0), F64)]
    expected = (1.0 + 4.0) + 10.0 * 0.3 + 3.0
    np.testing.assert_allclose(total_cost(critics, r).numpy(), [expected], rtol=1e-12)
    np.testing.assert_allclose(total_terms(critics, r)[:, 0].numpy(),
                               [1.0 + 1.0 + 3.0, 4.0 + 2.0 + 0.0], rtol=1e-12)


def test_hazard_cost_hand_computed():
    """HazardCost charges its weight for every step whose (x, y) lies in a rectangle (edges
    included), whatever the yaw, and sums over the steps."""
    from push_planner.critics import HazardCost
    c = HazardCost([(0.0, 0.1, 0.0, 0.1), (0.5, 0.6, -0.1, 0.0)], 10.0)
    states = torch.tensor([[[0.05, 0.05, 3.0], [0.2, 0.05, 0.0]],
                           [[0.5, -0.1, 0.0], [0.3, 0.3, 0.0]]], dtype=torch.float64)  # [T2, N2]
    r = Rollouts(states=states)
    assert c.terms(r).tolist() == [[10.0, 0.0], [10.0, 0.0]]
    assert c(r).tolist() == [20.0, 0.0]
