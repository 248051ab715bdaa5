"""The E-MDN's randomized prior functions (EMDNConfig.prior_scale): epistemic sigma that grows
far from the training data, fixed (untrained) prior networks that travel with the model file,
and the hand-derived gradients with the prior in the loss (seeded, seconds)."""
import copy

import numpy as np
import pytest
import torch

from push_models.base import scalar_uncertainty
from push_models.emdn import EMDNConfig, EnsembleMDN, _Trainer
from push_models.io import load_model, save_model
from push_models.synthetic import SyntheticPushWorld
from push_models.training import train_emdn

WORLD = SyntheticPushWorld(rotation="linear", noise_sigma=(0.002, 0.002, 0.02))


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
    assert ratios[1.0] > 6.0, ratios
    assert ratios[1.0] > 1.5 * ratios[0.0], ratios


def test_prior_networks_are_fixed_and_travel_with_the_file(data, tmp_path):
    model = EnsembleMDN(EMDNConfig(n_members=3, hidden=(8,), epochs=0, prior_scale=2.0,
                                   prior_width=7, seed=4))
    before = model.prior_flat.clone()
    assert before.numel() == 3 * (6 * 7 + 7 + 7 * 3)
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


@pytest.mark.parametrize("n_mixtures,activation", [(1, "tanh"), (3, "tanh"), (2, "relu")])
def test_manual_gradients_with_the_prior_match_autograd(n_mixtures, activation):
    model = EnsembleMDN(EMDNConfig(n_members=3, hidden=(8, 7), n_mixtures=n_mixtures,
                                   activation=activation, seed=3, prior_scale=1.5,
                                   prior_width=5))
    model.flat.mul_(2.0)
    tr = _Trainer(model)
    g = torch.Generator().manual_seed(1)
    h, y = torch.randn(3, 5, 6, generator=g), torch.randn(3, 5, 3, generator=g)
    hh = h.clone().requires_grad_(True)
    g_h, = torch.autograd.grad(model.member_nll(hh, y).sum(), hh)
    with torch.no_grad():
        h_adv = tr.adversarial(h, y)
    assert torch.equal(h_adv, h + model.config.adversarial_eps * torch.sign(g_h))
    flat = model.flat.clone().requires_grad_(True)
    ref = copy.copy(model)
    ref.weights, ref.biases = model._views(flat)
    loss = (ref.member_nll(h, y) + ref.member_nll(h_adv, y)).sum()
    expected, = torch.autograd.grad(loss, flat)
    with torch.no_grad():
        acts, out = tr.forward(torch.cat((h, h_adv), 1))
        tr.param_grad(acts, tr.head_grad(out, torch.cat((y, y), 1), torch.tensor(1.0 / 5)))
    torch.testing.assert_close(tr.grad, expected, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("n_mixtures", [1, 2])
def test_folded_inference_with_the_prior_equals_the_reference_path(n_mixtures):
    model = EnsembleMDN(EMDNConfig(n_members=4, hidden=(9, 9), n_mixtures=n_mixtures, seed=2,
                                   prior_scale=1.0, prior_width=6))
    g = torch.Generator().manual_seed(0)
    model.set_normalisation(torch.randn(6, generator=g) * 0.1, torch.rand(6, generator=g) + 0.5,
                            torch.randn(3, generator=g) * 0.1, torch.rand(3, generator=g) + 0.5)
    s, a = torch.randn(2100, 3, generator=g), torch.randn(2100, 3, generator=g)  # > 2 blocks
    mu, _ = model.member_moments(s, a)
    with torch.no_grad():
        log_pi, mu_k, _ = model.member_outputs(model.normalise_inputs(torch.cat((s, a), 1)))
    ref = (log_pi.exp().unsqueeze(-1) * mu_k).sum(2) * model.y_std + model.y_mean
    torch.testing.assert_close(mu, ref, rtol=1e-4, atol=1e-5)
    mean, _, _ = model.predict_delta(s, a)
    torch.testing.assert_close(mean, ref.mean(0), rtol=1e-4, atol=1e-5)
