"""Unit tests of push_models.gp: known synthetic dynamics, the cached predictive path against
gpytorch's posterior, the variance split, and the automatic SVGP switch (seeded, seconds)."""
import math

import numpy as np
import pytest
import torch

from push_models.base import scalar_uncertainty
from push_models.gp import GaussianProcessModel, GPConfig
from push_models.synthetic import SyntheticPushWorld
from push_models.training import evaluate, train_gp

NOISE = (0.002, 0.002, 0.02)
WORLD = SyntheticPushWorld(rotation="torque", position_amplitude=0.3, noise_sigma=NOISE)
TABLE = ((-0.3, 0.3), (-0.3, 0.3))
LEFT_OUT = ((0.1, 0.3), (-0.3, 0.3))


def _t(a):
    return torch.tensor(a, dtype=torch.float32)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    return (WORLD.sample(400, rng, *TABLE, exclude=LEFT_OUT),
            WORLD.sample(1000, rng, (-0.3, 0.1), TABLE[1]),
            WORLD.sample(1000, rng, (0.2, 0.3), TABLE[1]))


@pytest.fixture(scope="module")
def trained(data):
    train, _, _ = data
    return train_gp(train["states"], train["actions"], train["next_states"],
                    GPConfig(training_iters=100, lr=0.1))


def test_learns_known_dynamics_with_calibrated_noise(data, trained):
    model, history = trained
    _, held_out, _ = data
    assert not history["sparse"] and not model.sparse
    assert history["loss"][-1] < history["loss"][0]
    ev = evaluate(model, held_out["states"], held_out["actions"], held_out["next_states"])
    rmse = np.array(ev["delta"]["rmse"])
    assert np.all(rmse < 1.5 * np.array(NOISE)), rmse
    assert np.all(rmse > 0.8 * np.array(NOISE)), rmse
    cov2 = np.array(ev["delta"]["within_2sigma"])
    assert np.all((cov2 > 0.85) & (cov2 < 0.99)), cov2
    # the fitted noise is the known noise (likelihood noise, raw units)
    noise_sd = np.sqrt(np.array(history["hyperparameters"]["noise"])) * model.y_std.numpy()
    np.testing.assert_allclose(noise_sd, NOISE, rtol=0.25)


def test_epistemic_uncertainty_is_higher_where_there_was_no_data(data, trained):
    model, _ = trained
    _, held_out, outside = data

    def mean_epistemic(d):
        _, _, epi = model.predict_delta(_t(d["states"]), _t(d["actions"]))
        return float(scalar_uncertainty(epi.sqrt()).mean())

    inside, left_out = mean_epistemic(held_out), mean_epistemic(outside)
    assert left_out > 2.0 * inside, (inside, left_out)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_cached_predictions_equal_gpytorch_posterior(data, trained, dtype):
    model, _ = trained
    model.config.predict_dtype = dtype
    model._refresh_cache()
    try:
        _, held_out, outside = data
        s = _t(np.vstack([held_out["states"][:100], outside["states"][:100]]))
        a = _t(np.vstack([held_out["actions"][:100], outside["actions"][:100]]))
        mean, var, latent = (t.double() for t in model.predict_delta(s, a))
        ref_mean, ref_latent = model.posterior_gpytorch(s.double(), a.double())
        tol = 1e-4 if dtype == "float32" else 1e-7
        torch.testing.assert_close(mean, ref_mean.t(), rtol=0, atol=tol * model.y_std.max().item())
        torch.testing.assert_close(latent, ref_latent.t(),
                                   rtol=5e-2 if dtype == "float32" else 1e-5, atol=1e-12)
        noise = model.likelihood.noise.detach().reshape(-1) * model.y_std ** 2
        # predictive variance = latent (epistemic) + likelihood noise (aleatoric)
        torch.testing.assert_close(var - latent, noise.expand_as(var), rtol=1e-5, atol=1e-12)
    finally:
        model.config.predict_dtype = "float32"
        model._refresh_cache()


def test_predict_world_frame_and_interface(trained):
    model, _ = trained
    g = torch.Generator().manual_seed(0)
    s = torch.rand(20, 3, generator=g) * 0.4 - 0.2
    phi = torch.rand(20, generator=g) * 2 * math.pi
    a = torch.stack([torch.cos(phi), torch.sin(phi), torch.rand(20, generator=g)], 1)
    p = model.predict(s, a)
    mean, var, epi = model.predict_delta(s, a)
    c, sn = torch.cos(s[:, 2]), torch.sin(s[:, 2])
    torch.testing.assert_close(p.mean[:, 0], s[:, 0] + c * mean[:, 0] - sn * mean[:, 1])
    torch.testing.assert_close(p.sigma[:, 2] ** 2, var[:, 2])
    assert torch.all(p.sigma_epistemic < p.sigma)
    assert p.mean.dtype == torch.float32 and p.uncertainty.shape == (20,)
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        model.predict(s[:, :2], a)
    with pytest.raises(ValueError, match="kernel='poly'"):
        GPConfig(kernel="poly")
    with pytest.raises(RuntimeError, match="not fitted"):
        GaussianProcessModel().predict(s, a)


def test_matern_kernel_cache_matches_gpytorch():
    rng = np.random.default_rng(3)
    d = WORLD.sample(80, rng)
    model, _ = train_gp(d["states"], d["actions"], d["next_states"],
                        GPConfig(kernel="matern52", training_iters=15, predict_dtype="float64"))
    t = WORLD.sample(30, rng)
    s, a = torch.tensor(t["states"]), torch.tensor(t["actions"])
    mean, _, latent = model.predict_delta(s, a)
    ref_mean, ref_latent = model.posterior_gpytorch(s, a)
    torch.testing.assert_close(mean, ref_mean.t(), rtol=1e-6, atol=1e-9)
    torch.testing.assert_close(latent, ref_latent.t(), rtol=1e-5, atol=1e-12)


def test_switches_to_svgp_above_the_size_limit():
    rng = np.random.default_rng(4)
    d = WORLD.sample(600, rng)
    cfg = GPConfig(sparse_threshold=500, n_inducing=48, svgp_epochs=40, svgp_batch_size=200,
                   svgp_lr=0.05, seed=1)
    model, history = train_gp(d["states"], d["actions"], d["next_states"], cfg)
    assert history["sparse"] and model.sparse
    assert model.gp.variational_strategy.inducing_points.shape == (3, 48, 8)
    assert history["loss"][-1] < history["loss"][0]
    t = WORLD.sample(500, rng)
    ev = evaluate(model, t["states"], t["actions"], t["next_states"])
    rmse = np.array(ev["delta"]["rmse"])
    assert np.all(rmse < 3.0 * np.array(NOISE)), rmse
    assert 0.8 < ev["delta"]["within_2sigma_all"] <= 1.0
