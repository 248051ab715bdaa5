"""Unit tests of push_models.emdn: gradients, adversarial examples, Adam, ensemble formulas,
world conversion, and learning known synthetic dynamics (seeded, seconds)."""
import copy
import math

import numpy as np
import pytest
import torch

from push_common.geometry import apply_delta_box, wrap_angle
from push_models.base import scalar_uncertainty
from push_models.emdn import N_INPUTS, EMDNConfig, EnsembleMDN
from push_models.emdn_trainer import EMDNTrainer, _direct_adam_available, fit_emdn
from push_models.synthetic import SyntheticPushWorld
from push_models.training import evaluate, train_emdn

NOISE = (0.002, 0.002, 0.02)
WORLD = SyntheticPushWorld(rotation="torque", position_amplitude=0.3, noise_sigma=NOISE)
TABLE = ((-0.3, 0.3), (-0.3, 0.3))
LEFT_OUT = ((0.1, 0.3), (-0.3, 0.3))  # no training data with x in [0.1, 0.3]


def _rand_inputs(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    states = torch.rand(n, 3, generator=g) * torch.tensor([0.6, 0.6, 2 * math.pi]) \
        - torch.tensor([0.3, 0.3, math.pi])
    # general pushes (s, alpha, L): any face and contact, up to 70 deg off the normal, 1-7 cm
    actions = torch.stack([torch.rand(n, generator=g) * 4,
                           (torch.rand(n, generator=g) * 2 - 1) * 1.22,
                           0.01 + torch.rand(n, generator=g) * 0.06], 1)
    return states, actions


def _net_inputs(model, states, actions):
    """[N, 8] the network's raw inputs of states and actions [N, 3]."""
    return model.network_inputs(torch.cat((states, actions), 1))


def _model_with_params(model, flat):
    """A shallow copy of ``model`` whose weights are views of ``flat`` (for autograd)."""
    m2 = copy.copy(model)
    m2.weights, m2.biases = model._views(flat)
    return m2


def _batch(model, seed, rows=5):
    """A normalised batch for every member: h [M, rows, 8], y [M, rows, 3]."""
    M = model.config.n_members
    g = torch.Generator().manual_seed(seed)
    return torch.randn(M, rows, N_INPUTS, generator=g), torch.randn(M, rows, 3, generator=g)


def _autograd_adversarial(model, h, y):
    """(h + eps * sign(d NLL / d h) by autograd through ``member_nll``, that input gradient)."""
    hh = h.clone().requires_grad_(True)
    grad, = torch.autograd.grad(model.member_nll(hh, y).sum(), hh)
    return (h + model.config.adversarial_eps * torch.sign(grad)).detach(), grad


def _assert_same_fgsm_step(h_adv, expected, grad):
    """The hand-derived FGSM step equals autograd's wherever the sign of the input gradient is
    determined: two float32 computations of a gradient component near zero may disagree on its
    sign (by a rounding error), so components below 1e-5 of the largest are not compared."""
    clear = grad.abs() > 1e-5 * grad.abs().max()
    assert torch.equal(h_adv[clear], expected[clear])
    assert int(clear.sum()) >= 0.99 * clear.numel()  # ... which is nearly every component


# ---------------------------------------------------------------- interface for other engineers
def test_untrained_model_predicts_shapes_and_dtypes():
    model = EnsembleMDN(EMDNConfig())
    states, actions = _rand_inputs(150)
    p = model.predict(states, actions)
    assert p.mean.shape == (150, 3) and p.sigma.shape == (150, 3)
    assert p.sigma_epistemic.shape == (150, 3) and p.uncertainty.shape == (150,)
    assert p.mean.dtype == torch.float32
    assert torch.all(p.sigma > 0) and torch.all(p.sigma_epistemic <= p.sigma + 1e-6)
    assert torch.all(p.mean[:, 2].abs() <= math.pi)
    p64 = model.predict(states.double(), actions.double())
    assert p64.mean.dtype == torch.float64
    torch.testing.assert_close(p64.mean.float(), p.mean)
    pn = model.predict_numpy(states.numpy(), actions.numpy())
    assert isinstance(pn.mean, np.ndarray) and pn.mean.dtype == np.float64
    np.testing.assert_allclose(pn.uncertainty, p.uncertainty.numpy(), rtol=1e-6)


def test_bad_inputs_and_config_are_refused_with_the_value():
    model = EnsembleMDN(EMDNConfig(n_members=2))
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        model.predict(torch.zeros(4, 2), torch.zeros(4, 2))
    with pytest.raises(TypeError, match="predict_numpy"):
        model.predict(np.zeros((4, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="n_members=0"):
        EMDNConfig(n_members=0)
    with pytest.raises(ValueError, match="activation='sigmoid'"):
        EMDNConfig(activation="sigmoid")
    with pytest.raises(ValueError, match="fit expects"):
        fit_emdn(model, np.zeros((10, 5)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="box_size"):
        EMDNConfig(box_size=(0.1, -0.1))


# ---------------------------------------------------------------- hand-written training maths
@pytest.mark.parametrize("prior_scale", [0.0, 1.5])
@pytest.mark.parametrize("n_mixtures,activation", [(1, "tanh"), (3, "tanh"), (2, "relu")])
def test_manual_gradients_match_autograd(n_mixtures, activation, prior_scale):
    """The hand-derived input and parameter gradients, with and without the prior networks
    in the loss, against autograd through the reference path."""
    model = EnsembleMDN(EMDNConfig(n_members=3, hidden=(8, 7), n_mixtures=n_mixtures,
                                   activation=activation, seed=3, prior_scale=prior_scale,
                                   prior_width=5))
    model.flat.mul_(2.0)  # larger weights: a less trivial function
    tr = EMDNTrainer(model)
    h, y = _batch(model, seed=1)
    with torch.no_grad():
        h_adv, _ = tr.adversarial(h, y)
    _assert_same_fgsm_step(h_adv, *_autograd_adversarial(model, h, y))
    flat = model.flat.clone().requires_grad_(True)
    ref = _model_with_params(model, flat)
    loss = (ref.member_nll(h, y) + ref.member_nll(h_adv, y)).sum()
    expected, = torch.autograd.grad(loss, flat)
    with torch.no_grad():
        acts, out = tr.forward(torch.cat((h, h_adv), 1))
        tr.param_grad(acts, tr.head_grad(out, torch.cat((y, y), 1), torch.tensor(1.0 / 5)))
    torch.testing.assert_close(tr.grad, expected, rtol=1e-4, atol=1e-4)


def test_adversarial_examples_move_inputs_by_eps_sign_grad():
    eps = 0.005
    model = EnsembleMDN(EMDNConfig(n_members=4, adversarial_eps=eps, seed=5))
    tr = EMDNTrainer(model)
    h, y = _batch(model, seed=2)
    expected, grad = _autograd_adversarial(model, h, y)
    with torch.no_grad():
        h_adv, _ = tr.adversarial(h, y)
    _assert_same_fgsm_step(h_adv, expected, grad)
    assert torch.all(grad.abs() > 0)  # so every input really moved
    torch.testing.assert_close((h_adv - h).abs(), torch.full_like(h, eps), rtol=0, atol=1e-6)


def test_training_step_equals_autograd_with_torch_adam():
    cfg = EMDNConfig(n_members=3, hidden=(10, 10), lr=1e-2, seed=7)
    model = EnsembleMDN(cfg)
    flat = model.flat.clone().requires_grad_(True)
    ref = _model_with_params(model, flat)
    opt = torch.optim.Adam([flat], lr=cfg.lr)
    tr = EMDNTrainer(model)
    for seed in range(5):
        h, y = _batch(model, seed)
        h_adv, _ = _autograd_adversarial(ref, h, y)
        opt.zero_grad()
        (ref.member_nll(h, y) + ref.member_nll(h_adv, y)).sum().backward()
        opt.step()
        with torch.no_grad():
            tr.step(h, y, torch.tensor(1.0 / 5))
    torch.testing.assert_close(model.flat, flat.detach(), rtol=1e-4, atol=1e-5)
    assert not torch.equal(model.flat, EnsembleMDN(cfg).flat)  # it did move


def test_direct_fused_adam_and_the_public_optimiser_train_the_same_bits():
    """The direct kernel call, where the trainer uses it, is only a faster way to the public
    torch.optim.Adam(fused=True): both paths give the same weights, and neither leaves a
    gradient on the model."""
    if not _direct_adam_available():
        pytest.skip("this torch has no direct fused Adam that matches the public optimiser")
    cfg = EMDNConfig(n_members=3, hidden=(10, 10), batch_size=4, epochs=3, lr=1e-2, seed=7)
    g = torch.Generator().manual_seed(0)
    X, Y = torch.randn(30, N_INPUTS, generator=g), torch.randn(30, 3, generator=g)
    flats = []
    for direct in (True, False):
        model = EnsembleMDN(cfg)
        tr = EMDNTrainer(model, direct_adam=direct)
        assert tr.direct_adam is direct
        history = tr.run(X, Y, torch.Generator().manual_seed(1), None)
        assert model.flat.grad is None
        flats.append((model.flat, history["epoch_nll"]))
    assert torch.equal(flats[0][0], flats[1][0]) and flats[0][1] == flats[1][1]
    assert not torch.equal(flats[0][0], EnsembleMDN(cfg).flat)  # it did move


@pytest.mark.parametrize("broken", ["missing", "signature", "numbers"])
def test_training_falls_back_to_the_public_optimiser_if_the_private_kernel_changes(
        monkeypatch, broken):
    """A torch whose private fused Adam is gone, takes other arguments or computes other
    numbers trains through torch.optim.Adam(fused=True), to the same weights."""
    import push_models.emdn_trainer as trainer

    def changed(param, grad, exp_avg, exp_avg_sq, step, lr):
        if broken == "missing":
            raise AttributeError("module 'torch' has no attribute '_fused_adam_'")
        if broken == "signature":
            raise TypeError("_fused_adam_() got an unexpected keyword argument 'beta1'")
        param.sub_(lr * grad.sign())                                    # plain sign descent

    cfg = EMDNConfig(n_members=2, hidden=(6,), batch_size=8, epochs=2, seed=4)
    g = torch.Generator().manual_seed(0)
    X, Y = torch.randn(20, N_INPUTS, generator=g), torch.randn(20, 3, generator=g)
    public = EnsembleMDN(cfg)
    EMDNTrainer(public, direct_adam=False).run(X, Y, torch.Generator().manual_seed(1), None)
    monkeypatch.setattr(trainer, "_fused_adam", changed)
    _direct_adam_available.cache_clear()
    try:
        assert not _direct_adam_available()
        model = EnsembleMDN(cfg)
        tr = EMDNTrainer(model)
        assert not tr.direct_adam
        history = tr.run(X, Y, torch.Generator().manual_seed(1), None)
    finally:
        monkeypatch.undo()
        _direct_adam_available.cache_clear()
    assert history["steps"] == 2 * 3 and model.flat.grad is None
    assert torch.equal(model.flat, public.flat)
    assert not torch.equal(model.flat, EnsembleMDN(cfg).flat)


def test_each_member_gets_its_own_shuffling():
    model = EnsembleMDN(EMDNConfig(n_members=4, batch_size=4, epochs=1, seed=0))
    seen = []
    tr = EMDNTrainer(model)
    original = tr.step

    def spy(h, y, scale, jac=None):
        seen.append(h.clone())
        return original(h, y, scale, jac)

    tr.step = spy
    X = torch.arange(20, dtype=torch.float32).view(20, 1).expand(20, N_INPUTS).contiguous()
    tr.run(X, torch.zeros(20, 3), torch.Generator().manual_seed(0), None)
    first = seen[0][:, :, 0]                       # [M, B] row ids of the first batch
    assert len({tuple(r.tolist()) for r in first}) == 4  # members see different rows
    order = torch.cat([s[:, :, 0] for s in seen], 1)     # [M, n] a permutation per member
    for row in order:
        assert sorted(row.tolist()) == X[:, 0].tolist()  # every row once: no bootstrap


# ---------------------------------------------------------------- ensemble combination
def test_ensemble_moments_match_explicit_loops_and_sampling():
    cfg = EMDNConfig(n_members=4, hidden=(12,), n_mixtures=2, seed=11)
    model = EnsembleMDN(cfg)
    model.flat.mul_(3.0)
    model.set_normalisation([0.1, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.04],
                            [0.2, 0.3, 1.8, 0.07, 0.05, 0.7, 0.7, 0.02],
                            [0.03, -0.01, 0.05], [0.02, 0.015, 0.2])
    states, actions = _rand_inputs(6, seed=4)
    mean, var, epi = (t.double() for t in model.predict_delta(states, actions))

    # brute force: per member, per component, in float64, through the autograd reference path
    h = model.normalise_inputs(_net_inputs(model, states, actions).double())
    m64 = copy.copy(model)
    m64.weights = [w.double() for w in model.weights]
    m64.biases = [b.double() for b in model.biases]
    with torch.no_grad():
        log_pi, mu_n, sig_n = m64.member_outputs(h)
    y_mean, y_std = model.y_mean.double(), model.y_std.double()
    mu = mu_n * y_std + y_mean                       # [M, N, K, 3]
    sig = sig_n * y_std
    pi = log_pi.exp()
    M, N, K = mu.shape[0], mu.shape[1], mu.shape[2]
    for n in range(N):
        mu_m, var_m = [], []
        for m in range(M):
            mm = sum(pi[m, n, k] * mu[m, n, k] for k in range(K))
            second = sum(pi[m, n, k] * (sig[m, n, k] ** 2 + mu[m, n, k] ** 2) for k in range(K))
            mu_m.append(mm)
            var_m.append(second - mm ** 2)
        mu_hat = sum(mu_m) / M
        var_hat = sum(v + u ** 2 for v, u in zip(var_m, mu_m)) / M - mu_hat ** 2  # paper's eq.
        epi_hat = sum((u - mu_hat) ** 2 for u in mu_m) / M
        torch.testing.assert_close(mean[n], mu_hat, rtol=1e-5, atol=1e-7)
        torch.testing.assert_close(var[n], var_hat, rtol=1e-4, atol=1e-9)
        torch.testing.assert_close(epi[n], epi_hat, rtol=1e-4, atol=1e-10)

    # sampling: draw from the equally weighted mixture of the members' mixtures
    gen = torch.Generator().manual_seed(0)
    S = 400_000
    member = torch.randint(M, (S,), generator=gen)
    comp = torch.multinomial(pi[:, 0].reshape(M, K)[member], 1, generator=gen).squeeze(1)
    draws = mu[member, 0, comp] + sig[member, 0, comp] * torch.randn(S, 3, generator=gen,
                                                                    dtype=torch.float64)
    se = torch.sqrt(var[0] / S)
    assert torch.all((draws.mean(0) - mean[0]).abs() < 5 * se)
    assert torch.all((draws.var(0) / var[0] - 1).abs() < 0.02)


def test_predict_is_the_box_frame_delta_in_the_world_frame():
    model = EnsembleMDN(EMDNConfig(n_members=5, seed=2))
    model.set_normalisation(np.zeros(N_INPUTS), np.ones(N_INPUTS), [0.04, 0.0, 0.0],
                            [0.01, 0.01, 0.1])
    states, actions = _rand_inputs(64, seed=9)
    p = model.predict(states, actions)
    mean, var, epi = (t.double().numpy() for t in model.predict_delta(states, actions))
    s = states.double().numpy()
    np.testing.assert_allclose(p.mean.numpy(), apply_delta_box(s, mean), atol=2e-6)
    c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
    for sig, v in ((p.sigma, var), (p.sigma_epistemic, epi)):
        wvx = c ** 2 * v[:, 0] + sn ** 2 * v[:, 1]
        wvy = sn ** 2 * v[:, 0] + c ** 2 * v[:, 1]
        np.testing.assert_allclose(sig.numpy() ** 2, np.column_stack([wvx, wvy, v[:, 2]]),
                                   rtol=1e-4, atol=1e-12)
    expected_unc = np.sqrt(var[:, 0] + var[:, 1] + (0.1 ** 2) * var[:, 2])
    np.testing.assert_allclose(p.uncertainty.numpy(), expected_unc, rtol=1e-5)
    np.testing.assert_allclose(scalar_uncertainty(p.sigma).numpy(), expected_unc, rtol=1e-5)
    fast_mean, fast_unc = model.predict_mean_uncertainty(states, actions)
    torch.testing.assert_close(fast_mean, p.mean)
    torch.testing.assert_close(fast_unc, p.uncertainty, rtol=1e-5, atol=1e-9)


def test_large_batches_in_blocks_give_the_same_numbers():
    from push_models.emdn import _CHUNK_ROWS
    model = EnsembleMDN(EMDNConfig(n_members=3, hidden=(8, 8), seed=1))
    states, actions = _rand_inputs(2 * _CHUNK_ROWS + 37, seed=3)
    blocked = model.predict_delta(states, actions)
    with torch.no_grad():
        whole = model._combine_block_t(states, actions)
    # The same numbers up to float32 rounding: blocks and the whole are matrix products of
    # different shapes, which need not agree to the last bit on every CPU and BLAS kernel.
    for b, w in zip(blocked, whole):
        torch.testing.assert_close(b, w.t(), rtol=1e-5, atol=1e-7)
    assert model.predict(states, actions).mean.shape == (2 * _CHUNK_ROWS + 37, 3)


# ---------------------------------------------------------------- learning
@pytest.fixture(scope="module")
def trained():
    rng = np.random.default_rng(0)
    train = WORLD.sample(800, rng, *TABLE, exclude=LEFT_OUT)
    held_out = WORLD.sample(1000, rng, (-0.3, 0.1), TABLE[1])
    outside = WORLD.sample(1000, rng, (0.2, 0.3), TABLE[1])
    cfg = EMDNConfig(n_members=8, hidden=(20, 20), batch_size=16, epochs=300, lr=3e-3, seed=0)
    model, history = train_emdn(train["states"], train["actions"], train["next_states"], cfg)
    return model, history, held_out, outside


def test_learns_known_dynamics_with_calibrated_noise(trained):
    model, history, held_out, _ = trained
    assert history["steps"] == 300 * math.ceil(800 / 16)
    assert history["epoch_nll"][-1] < history["epoch_nll"][0] - 1.0
    ev = evaluate(model, held_out["states"], held_out["actions"], held_out["next_states"])
    rmse = np.array(ev["delta"]["rmse"])
    # the best possible RMSE is the noise itself; allow 60 % for a small, fast fit of a push
    # with eight inputs (any face, angle and length)
    assert np.all(rmse < 1.6 * np.array(NOISE)), rmse
    assert np.all(rmse > 0.8 * np.array(NOISE)), rmse  # it cannot beat the noise
    cov2 = np.array(ev["delta"]["within_2sigma"])
    assert np.all((cov2 > 0.85) & (cov2 < 0.999)), cov2
    assert 0.55 < ev["delta"]["within_1sigma_all"] < 0.85, ev["delta"]["within_1sigma_all"]
    assert 0.85 < ev["world"]["within_2sigma_all"] < 0.999


def test_epistemic_uncertainty_is_higher_where_there_was_no_data(trained):
    model, _, held_out, outside = trained

    def mean_epistemic(d):
        _, _, epi = model.predict_delta(torch.tensor(d["states"], dtype=torch.float32),
                                        torch.tensor(d["actions"], dtype=torch.float32))
        return float(scalar_uncertainty(epi.sqrt()).mean())

    inside, left_out = mean_epistemic(held_out), mean_epistemic(outside)
    assert left_out > 2.0 * inside, (inside, left_out)


def test_training_is_repeatable_with_a_seed():
    rng = np.random.default_rng(1)
    d = WORLD.sample(40, rng)
    cfg = EMDNConfig(n_members=2, hidden=(6,), batch_size=8, epochs=3, seed=4)
    m1, h1 = train_emdn(d["states"], d["actions"], d["next_states"], cfg)
    m2, h2 = train_emdn(d["states"], d["actions"], d["next_states"], cfg)
    assert torch.equal(m1.flat, m2.flat) and h1["epoch_nll"] == h2["epoch_nll"]
    m3, _ = train_emdn(d["states"], d["actions"], d["next_states"],
                       EMDNConfig(n_members=2, hidden=(6,), batch_size=8, epochs=3, seed=5))
    assert not torch.equal(m1.flat, m3.flat)
    s = torch.tensor(d["states"], dtype=torch.float32)
    a = torch.tensor(d["actions"], dtype=torch.float32)
    # the folded inference path equals the reference path on the trained normalisation
    with torch.no_grad():
        _, mu_n, sig_n = m1.member_outputs(m1.normalise_inputs(_net_inputs(m1, s, a)))
    mu_ref = (mu_n[:, :, 0] * m1.y_std + m1.y_mean).mean(0)
    torch.testing.assert_close(m1.predict_delta(s, a)[0], mu_ref, rtol=1e-4, atol=1e-6)
    assert np.all(np.abs(wrap_angle(m1.predict(s, a).mean[:, 2].numpy())) <= math.pi)


# ---------------------------------------------------------------- yaw harmonics
def test_yaw_harmonics_join_the_inputs_and_fit_a_table_that_repeats_with_the_yaw():
    """EMDNConfig.yaw_harmonics = (4,): sin 4 theta and cos 4 theta follow the 8 inputs; the
    folded inference path equals the reference path; a model file keeps them and a config
    from before the option loads with none; on a table whose push turns the box by
    0.1 sin 4 theta more or less, the model with them fits the yaw far better than without."""
    states, actions = _rand_inputs(600, seed=7)
    theta = states[:, 2]
    rng = np.random.default_rng(7)
    d = np.column_stack([0.02 + 0.001 * rng.standard_normal(600),
                         0.001 * rng.standard_normal(600),
                         (0.1 * torch.sin(4 * theta)).numpy() + 0.005 * rng.standard_normal(600)])
    X = torch.cat((states, actions), 1).numpy()
    fits = {}
    for harmonics in ((), (4,)):
        cfg = EMDNConfig(n_members=2, hidden=(16, 16), batch_size=16, epochs=60, seed=1,
                         yaw_harmonics=harmonics)
        model = EnsembleMDN(cfg)
        fit_emdn(model, X[:500], d[:500])
        h = _net_inputs(model, states, actions)
        assert h.shape == (600, 8 + 2 * len(harmonics)) == (600, model.n_inputs)
        if harmonics:
            torch.testing.assert_close(h[:, 8], torch.sin(4 * theta))
            torch.testing.assert_close(h[:, 9], torch.cos(4 * theta))
        with torch.no_grad():
            _, mu_n, _ = model.member_outputs(model.normalise_inputs(h))
        mu_ref = (mu_n[:, :, 0] * model.y_std + model.y_mean).mean(0)
        mean = model.predict_delta(states, actions)[0]
        torch.testing.assert_close(mean, mu_ref, rtol=1e-4, atol=1e-6)
        fits[harmonics] = float(np.sqrt(np.mean((mean[500:, 2].numpy() - d[500:, 2]) ** 2)))
    assert fits[(4,)] < 0.5 * fits[()]                  # held-out yaw RMS, rad
    assert fits[(4,)] < 0.03

    old = {k: v for k, v in cfg.to_dict().items() if k != "yaw_harmonics"}
    assert EMDNConfig.from_dict(old).yaw_harmonics == ()
    assert EMDNConfig.from_dict(cfg.to_dict()).yaw_harmonics == (4,)
    for bad in ((0,), (4, 4), (2.5,), (True,)):
        with pytest.raises(ValueError, match="yaw_harmonics"):
            EMDNConfig(yaw_harmonics=bad)
