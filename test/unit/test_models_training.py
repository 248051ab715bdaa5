"""Unit tests of push_models.training.evaluate, push_models.heatmap and push_models.synthetic,
with an oracle model whose right answers are known in closed form."""
import math

import numpy as np
import pytest
import torch

from push_common.geometry import state_delta_box
from push_models.base import ForwardModel, Prediction, delta_box_to_world, scalar_uncertainty
from push_models.heatmap import uncertainty_heatmap
from push_models.synthetic import SyntheticPushWorld
from push_models.training import evaluate, train_emdn, transitions_to_xy

NOISE = (0.002, 0.003, 0.02)
WORLD = SyntheticPushWorld(noise_sigma=NOISE)


class Oracle(ForwardModel):
    """Knows the synthetic world: mean = clean delta, sigma = noise x factor(x)."""

    model_type = "oracle"

    def __init__(self, sigma_scale=1.0, slope=0.0):
        self.sigma_scale, self.slope, self.calls = sigma_scale, slope, 0

    def _factor(self, states):
        return 1.0 + self.slope * (states[:, 0] + 1.0)

    def predict_delta(self, states, actions):
        mean = torch.as_tensor(WORLD.clean_delta(states.numpy(), actions.numpy()),
                               dtype=states.dtype)
        sd = torch.tensor(NOISE, dtype=states.dtype) * self.sigma_scale
        var = (sd * self._factor(states)[:, None]) ** 2
        return mean, var, var * 0.0

    def predict(self, states, actions):
        self.calls += 1
        mean, var, epi = self.predict_delta(states, actions)
        nxt, wvar = delta_box_to_world(states, mean, var)
        sigma = wvar.sqrt()
        return Prediction(nxt, sigma, epi, scalar_uncertainty(sigma))


@pytest.fixture(scope="module")
def held_out():
    return WORLD.sample(20000, np.random.default_rng(0))


def test_evaluate_reports_the_known_calibration(held_out):
    d = held_out
    ev = evaluate(Oracle(), d["states"], d["actions"], d["next_states"])
    assert ev["n"] == 20000
    delta = ev["delta"]
    np.testing.assert_allclose(delta["rmse"], NOISE, rtol=0.03)
    expected_nll = 0.5 * np.log(2 * np.pi * np.square(NOISE)) + 0.5
    np.testing.assert_allclose(delta["nll"], expected_nll, atol=0.03)
    np.testing.assert_allclose(delta["within_1sigma"], 0.6827, atol=0.015)
    np.testing.assert_allclose(delta["within_2sigma"], 0.9545, atol=0.01)
    assert abs(delta["within_2sigma_all"] - 0.9545) < 0.01
    assert abs(ev["world"]["within_2sigma_all"] - 0.9545) < 0.015
    # the world frame keeps the angle error and its noise
    assert abs(ev["world"]["rmse"][2] - NOISE[2]) < 0.03 * NOISE[2]
    # an over-confident model: half the sigma, so 2 sigma covers what 1 sigma should (68 %)
    tight = evaluate(Oracle(sigma_scale=0.5), d["states"], d["actions"], d["next_states"])
    assert abs(tight["delta"]["within_2sigma_all"] - 0.6827) < 0.015
    assert all(t > e for t, e in zip(tight["delta"]["nll"], delta["nll"]))


def test_transitions_are_checked_and_converted():
    d = WORLD.sample(10, np.random.default_rng(1))
    h, y = transitions_to_xy(d["states"], d["actions"], d["next_states"])
    np.testing.assert_allclose(h, np.column_stack([d["states"], d["actions"]]))
    np.testing.assert_allclose(y, d["deltas"], atol=1e-12)
    np.testing.assert_allclose(y, state_delta_box(d["states"], d["next_states"]))
    with pytest.raises(ValueError, match="same length"):
        transitions_to_xy(d["states"], d["actions"][:5], d["next_states"])
    with pytest.raises(ValueError, match="NaN"):
        bad = d["states"].copy()
        bad[0, 0] = np.nan
        transitions_to_xy(bad, d["actions"], d["next_states"])
    with pytest.raises(ValueError, match=r"\[n, 3\]"):
        train_emdn(d["states"][:, :2], d["actions"], d["next_states"])


def test_heatmap_averages_uncertainty_over_random_actions_in_one_batch():
    model = Oracle(slope=2.0)
    grid, xs, ys = uncertainty_heatmap(model, (-0.5, 0.5), (0.0, 0.4), (10, 4), theta=0.3,
                                       n_actions=64, rng=np.random.default_rng(2))
    assert grid.shape == (4, 10) and xs.shape == (10,) and ys.shape == (4,)
    np.testing.assert_allclose(xs, -0.45 + 0.1 * np.arange(10))
    np.testing.assert_allclose(ys, 0.05 + 0.1 * np.arange(4))
    assert model.calls == 1                         # the whole grid in one predict call
    # expected: the oracle's scalar uncertainty does not depend on the action (the trace of
    # the covariance is rotation invariant), only on x through the factor
    base = math.sqrt(NOISE[0] ** 2 + NOISE[1] ** 2 + (0.1 * NOISE[2]) ** 2)
    expected = base * (1.0 + 2.0 * (xs + 1.0))
    np.testing.assert_allclose(grid, np.broadcast_to(expected, (4, 10)), rtol=1e-5)
    # chunking and sampled orientations do not change the average here
    model2 = Oracle(slope=2.0)
    grid2, _, _ = uncertainty_heatmap(model2, (-0.5, 0.5), (0.0, 0.4), (10, 4), theta=None,
                                      n_actions=64, rng=np.random.default_rng(2), max_rows=500)
    assert model2.calls == math.ceil(10 * 4 * 64 / 500)
    np.testing.assert_allclose(grid2, grid, rtol=1e-5)
    with pytest.raises(ValueError, match="resolution"):
        uncertainty_heatmap(model, (0, 1), (0, 1), 0)


class ActionNoise(ForwardModel):
    """sigma grows with the push direction's angle and with x; the epistemic part is a fixed
    fraction of it."""

    model_type = "action_noise"

    def predict(self, states, actions):
        phi = torch.atan2(actions[:, 1], actions[:, 0]).abs()
        s = (0.01 + 0.01 * phi + 0.05 * (states[:, 0] + 1.0)).unsqueeze(1).expand(-1, 3)
        sigma = s.contiguous()
        return Prediction(states.clone(), sigma, 0.25 * sigma, scalar_uncertainty(sigma))


def test_heatmap_common_samples_leave_only_the_models_differences_between_cells():
    model = ActionNoise()
    grid, xs, ys = uncertainty_heatmap(model, (-0.5, 0.5), (0.0, 0.4), (6, 5), theta=None,
                                       n_actions=16, rng=np.random.default_rng(3))
    # the same 16 actions in every cell: rows equal, columns differ by the model's x-term only
    np.testing.assert_allclose(grid, np.broadcast_to(grid[0], grid.shape), rtol=1e-6)
    factor = math.sqrt(2.0 + 0.01)  # sqrt(1 + 1 + 0.1^2): the same sigma on x, y and theta
    np.testing.assert_allclose(np.diff(grid[0]), 0.05 * np.diff(xs) * factor, rtol=1e-4)
    fresh, _, _ = uncertainty_heatmap(model, (-0.5, 0.5), (0.0, 0.4), (6, 5), theta=None,
                                      n_actions=16, rng=np.random.default_rng(3),
                                      common_samples=False)
    assert np.abs(fresh - fresh[0]).max() > 1e-3    # per-cell draws differ from row to row
    epi, _, _ = uncertainty_heatmap(model, (-0.5, 0.5), (0.0, 0.4), (6, 5), theta=None,
                                    n_actions=16, rng=np.random.default_rng(3),
                                    component="epistemic")
    np.testing.assert_allclose(epi, 0.25 * grid, rtol=1e-5)
    with pytest.raises(ValueError, match="component"):
        uncertainty_heatmap(model, (0, 1), (0, 1), 2, component="aleatoric")


def test_synthetic_world_rotation_sense_and_noise():
    w = SyntheticPushWorld()
    # face -x along its normal, 5 cm: at contact 0 (corner (-a, +b)) clockwise, near 1
    # counter-clockwise; the box moves gain x the push length along the push
    d = w.clean_delta(np.zeros((2, 3)), [[0.0, 0.0, 0.05], [0.999, 0.0, 0.05]])
    assert d[0, 2] < 0 < d[1, 2]
    np.testing.assert_allclose(d[:, 0], w.gain * 0.05)
    s = w.sample(20000, np.random.default_rng(3))
    np.testing.assert_allclose((s["deltas"] - s["clean_deltas"]).std(0), w.noise_sigma, rtol=0.03)
    left_out = w.sample(500, np.random.default_rng(4), exclude=((0.0, 0.3), (-0.3, 0.3)))
    assert np.all(left_out["states"][:, 0] < 0.0)
