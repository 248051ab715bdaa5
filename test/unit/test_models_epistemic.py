"""The E-MDN's randomized prior functions (EMDNConfig.prior_scale): epistemic sigma that grows
far from the training data, fixed (untrained) prior networks that travel with the model file,
and the folded inference path with the prior (seeded, seconds). The hand-derived gradients
with the prior in the loss are checked in test_models_emdn.py, beside those without."""
import numpy as np
import pytest
import torch

from push_models.base import scalar_uncertainty
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.io import load_model, save_model
from push_models.synthetic import SyntheticPushWorld
from push_models.training import train_emdn

WORLD = SyntheticPushWorld(rotation="torque", noise_sigma=(0.002, 0.002, 0.02))


def _t(a):
    return torch.tensor(a, dtype=torch.float32)


def _median_epistemic(model, states, actions) -> float:
    _, _, epi = model.predict_delta(_t(states), _t(actions))
    return float(scalar_uncertainty(epi.sqrt()).median())


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    return WORLD.sample(200, rng), WORLD.sample(300, rng)   # both on x, y in [-0.3, 0.3]


def _train(data, prior_scale):
    train, _ = data
    cfg = EMDNConfig(n_members=5, hidden=(16, 16), batch_size=20, epochs=40, lr=3e-3, seed=0,
                     prior_scale=prior_scale)
    return train_emdn(train["states"], train["actions"], train["next_states"], cfg)[0]


def test_prior_makes_epistemic_sigma_grow_far_outside_the_data(data):
    _, probe = data
    far = probe["states"].copy()
    far[:, 0] += 1.5                      # 1.2-1.8 m beyond the data's x range of 0.6 m
    ratios = {}
    for beta in (0.0, 1.0):
        model = _train(data, beta)
        inside = _median_epistemic(model, probe["states"], probe["actions"])
        ratios[beta] = _median_epistemic(model, far, probe["actions"]) / inside
    assert ratios[1.0] > 4.0, ratios
    assert ratios[1.0] > 1.5 * ratios[0.0], ratios


def test_prior_networks_are_fixed_and_travel_with_the_file(data, tmp_path):
    model = EnsembleMDN(EMDNConfig(n_members=3, hidden=(8,), epochs=0, prior_scale=2.0,
                                   prior_width=7, seed=4))
    before = model.prior_flat.clone()
    assert before.numel() == 3 * (8 * 7 + 7 + 7 * 3)   # 8 network inputs, 7 units, 3 outputs
    trained = _train(data, 1.0)
    assert trained.prior_flat is not None
    again = EnsembleMDN(trained.config)
    assert torch.equal(again.prior_flat, trained.prior_flat)   # training did not touch it
    assert torch.equal(EnsembleMDN(model.config).prior_flat, before)  # drawn from the seed
    loaded = load_model(save_model(trained, tmp_path / "prior.pt"))
    assert torch.equal(loaded.prior_flat, trained.prior_flat)
    _, probe = data
    s, a = _t(probe["states"]), _t(probe["actions"])
    pa, pb = trained.predict(s, a), loaded.predict(s, a)
    for name in ("mean", "sigma", "sigma_epistemic", "uncertainty"):
        assert torch.equal(getattr(pa, name), getattr(pb, name)), name
    off = EnsembleMDN(EMDNConfig(n_members=3, hidden=(8,), prior_scale=0.0))
    assert off.prior_flat is None and "prior_flat" not in off.state_for_save()[1]
    with pytest.raises(ValueError, match="prior_scale=-1"):
        EMDNConfig(prior_scale=-1.0)


@pytest.mark.parametrize("n_mixtures", [1, 2])
def test_folded_inference_with_the_prior_equals_the_reference_path(n_mixtures):
    """predict_delta (normalisation and prior folded into the first and last layers, in
    blocks) against the ensemble moments of the differentiable reference path."""
    model = EnsembleMDN(EMDNConfig(n_members=4, hidden=(9, 9), n_mixtures=n_mixtures, seed=2,
                                   prior_scale=1.0, prior_width=6))
    g = torch.Generator().manual_seed(0)
    model.set_normalisation(torch.randn(8, generator=g) * 0.1, torch.rand(8, generator=g) + 0.5,
                            torch.randn(3, generator=g) * 0.1, torch.rand(3, generator=g) + 0.5)
    s, a = torch.randn(2100, 3, generator=g), torch.randn(2100, 3, generator=g)  # > 2 blocks
    with torch.no_grad():
        log_pi, mu_k, sig_k = model.member_outputs(
            model.normalise_inputs(model.network_inputs(torch.cat((s, a), 1))))
    pi = log_pi.exp().unsqueeze(-1)                                     # [M, N, K, 1]
    mu_k = mu_k * model.y_std + model.y_mean                            # raw units
    sig_k = sig_k * model.y_std
    mu_m = (pi * mu_k).sum(2)                                           # [M, N, 3]
    var_m = (pi * (sig_k ** 2 + (mu_k - mu_m.unsqueeze(2)) ** 2)).sum(2)
    epistemic = mu_m.var(0, unbiased=False)
    mean, var, epi = model.predict_delta(s, a)
    torch.testing.assert_close(mean, mu_m.mean(0), rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(epi, epistemic, rtol=1e-3, atol=1e-6)
    torch.testing.assert_close(var, var_m.mean(0) + epistemic, rtol=1e-3, atol=1e-6)
    assert torch.all(epistemic > 0)   # the members disagree: the comparison is not vacuous
