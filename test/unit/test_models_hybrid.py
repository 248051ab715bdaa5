"""push_models.hybrid (analytic mean + E-MDN residual) and the one training path
(push_models.training.train_model): the whole model's adversarial gradients against autograd,
the residual's weight, predictions, files, cross-validated calibration with few pushes, every
kind through one function (seeded, seconds)."""
import math

import numpy as np
import pytest
import torch

from push_models.dataset import Transitions
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.emdn_trainer import EMDNTrainer
from push_models.hybrid import HybridModel
from push_models.io import load_model, save_model
from push_models.quasistatic import QuasiStaticConfig, QuasiStaticPushModel
from push_models.training import (
    HOLDOUT_MIN,
    KINDS,
    HeldOut,
    TrainingConfig,
    residual_weight,
    train_model,
)

pytestmark = pytest.mark.unit

SIDE = 0.09
F64 = torch.float64


def _analytic(mu=0.2, c=0.04):
    return QuasiStaticPushModel(QuasiStaticConfig(box_size=(SIDE, SIDE), pusher_friction=mu,
                                                  limit_surface=c))


def _actions(n, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, 4, n), rng.uniform(-1.1, 1.1, n),
                            rng.uniform(0.02, 0.06, n)])


def _pushes(n, seed, truth=None, noise=0.001, bias=0.0):
    """Transitions of a 9 cm square pushed as the analytic model ``truth`` says, plus noise and
    a bias of ``bias`` m along the box's y (what physics misses)."""
    truth = truth or _analytic()
    rng = np.random.default_rng(seed + 100)
    u = _actions(n, seed)
    s = np.column_stack([rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    with torch.no_grad():
        d = truth.delta(torch.as_tensor(u)).numpy()
    d[:, 1] += bias
    d += rng.normal(0, [noise, noise, 10 * noise], (n, 3))
    from push_common.geometry import apply_delta_box
    nxt = apply_delta_box(s, d)
    return Transitions(s, u, nxt, np.full(n, "synthetic"), np.arange(n),
                       np.arange(n, dtype=np.uint64), box_size=(SIDE, SIDE),
                       pusher_radius=0.005)


# --- the whole model's adversarial examples ---------------------------------------------------
def test_residual_fgsm_step_and_target_match_autograd_through_the_analytic_model():
    """With the analytic model's Jacobian, the trainer's adversarial input is the sign of
    d NLL(y - a(h) | h) / d h (autograd through the analytic model and the ensemble's reference
    path), and its adversarial target is the residual at h_adv to first order."""
    hybrid = HybridModel(_analytic(), EnsembleMDN(EMDNConfig(
        n_members=3, hidden=(8,), seed=2, box_size=(SIDE, SIDE), prior_scale=1.0,
        prior_width=5)))
    emdn = hybrid.residual
    data = _pushes(6, seed=1)
    h_raw = emdn.network_inputs(torch.as_tensor(data.inputs()))          # [n, 8] features
    x_mean, x_std = h_raw.mean(0), h_raw.std(0) + 0.01
    y_raw = torch.as_tensor(data.targets(), dtype=torch.float32)
    y_std = torch.tensor([0.01, 0.01, 0.1])
    emdn.set_normalisation(x_mean, x_std, torch.zeros(3), y_std)
    jac = hybrid.feature_jacobian(h_raw).float() * x_std.view(1, 1, -1) / y_std.view(1, -1, 1)
    with torch.no_grad():
        a = hybrid.analytic.delta(hybrid._actions_of(h_raw[:, 3:].double())).float()
    hn = emdn.normalise_inputs(h_raw)
    yn = (y_raw - a) / y_std                                              # residual targets
    M = emdn.config.n_members
    h3, y3, j3 = (t.unsqueeze(0).expand(M, *t.shape).contiguous() for t in (hn, yn, jac))
    tr = EMDNTrainer(emdn)
    with torch.no_grad():
        h_adv, y_adv = tr.adversarial(h3, y3, j3)

    # autograd: each member's NLL of the *raw* target minus the analytic change, as a function
    # of the (normalised) input, through the analytic model and the reference path (float64)
    feats = hn.double() * x_std.double() + x_mean.double()               # raw features
    m64 = _double(emdn)
    grads = []
    for m in range(M):
        hm = hn.clone().double().requires_grad_(True)
        fm = hm * x_std.double() + x_mean.double()
        rm = (y_raw.double() - hybrid.analytic.delta(hybrid._actions_of(fm[:, 3:]))) \
            / y_std.double()
        g, = torch.autograd.grad(m64.member_nll(hm.unsqueeze(0).expand(M, -1, -1),
                                                rm.unsqueeze(0).expand(M, -1, -1))[m], hm)
        grads.append(g)
    g = torch.stack(grads).float()
    clear = g.abs() > 1e-4 * g.abs().max()
    expected = h3 + emdn.config.adversarial_eps * torch.sign(g)
    assert torch.equal(h_adv[clear], expected[clear])
    assert clear.float().mean() > 0.9
    # without the Jacobian term the signs differ somewhere: the correction is not vacuous
    with torch.no_grad():
        plain, _ = tr.adversarial(h3, y3)
    assert not torch.equal(plain, h_adv)
    # the adversarial target: the residual at h_adv, to first order in eps (where no push
    # switches between sticking and sliding within the step: nearly all)
    with torch.no_grad():
        step = (h_adv - h3)[0].double() * x_std.double()
        a_adv = hybrid.analytic.delta(hybrid._actions_of((feats + step)[:, 3:].detach()))
        r_adv = ((y_raw.double() - a_adv) / y_std.double()).float()
    close = (y_adv[0] - r_adv).abs() < 5e-3
    assert close.float().mean() >= 0.8, (y_adv[0], r_adv)


def _double(model):
    import copy
    m = copy.copy(model)
    m.weights = [w.double() for w in model.weights]
    m.biases = [b.double() for b in model.biases]
    if model.prior_flat is not None:
        m.prior_flat = model.prior_flat.double()
    return m


# --- the residual's weight -------------------------------------------------------------------
def test_residual_weight_keeps_only_corrections_that_predict_new_pushes():
    rng = np.random.default_rng(0)
    n = 40
    base = rng.normal(0, 0.01, (n, 3))
    miss = rng.normal(0, 0.003, (n, 3))
    miss[:, 1] += 0.004                                   # physics misses 4 mm along y
    target = base + miss
    residual = np.zeros((n, 3))
    residual[:, 1] = miss[:, 1] + rng.normal(0, 0.0005, n)   # the ensemble learned dy only
    residual[:, 0] = rng.normal(0, 0.003, n)                  # ... and noise in dx
    held = HeldOut(target, base, np.full((n, 3), 1e-5), base, residual)
    w = residual_weight(held)
    assert w[0] == 0.0 and w[2] == 0.0                   # no gain: physics alone
    assert 0.8 < w[1] <= 1.0                              # a real correction: kept


# --- training: every kind through one function ----------------------------------------------
@pytest.fixture(scope="module")
def biased():
    """Physics with mu 0.2 misses a 3 mm sideways drift; 80 training and 60 test pushes."""
    return _pushes(80, seed=3, bias=0.003), _pushes(60, seed=4, bias=0.003)


def test_every_kind_trains_through_one_function(biased):
    train, _ = biased
    small = train.select(np.arange(30))
    cfg = TrainingConfig(epochs=3, members=2, hidden=(8,), cv_folds=3, physics_steps=5)
    for kind in KINDS:
        config = cfg if kind != "box2d" else TrainingConfig(epochs=2)
        model, history = train_model(kind, small, config)
        assert model.model_type == (kind if kind != "box2d" else "box2d")
        assert model.metadata["kind"] == kind and model.metadata["box_size"] == [SIDE, SIDE]
        p = model.predict_numpy(small.states[:4], small.actions[:4])
        assert np.isfinite(p.mean).all() and p.mean.shape == (4, 3)
    with pytest.raises(ValueError, match="unknown model kind 'svm'"):
        train_model("svm", small)
    # the E-MDN is trained by its trainer: the model has no fit of its own
    assert not hasattr(EnsembleMDN, "fit")


def test_hybrid_learns_what_physics_misses_and_keeps_physics_where_it_cannot(biased, tmp_path):
    train, test = biased
    cfg = TrainingConfig(epochs=150, members=4, hidden=(16, 16), cv_folds=4, seed=1,
                         physics_steps=60)
    hybrid, history = train_model("hybrid", train, cfg)
    analytic, _ = train_model("analytic", train, cfg)

    def rmse(model):
        err = HeldOut.of(model, test)
        e = err.target - err.mean
        return np.sqrt((e ** 2).mean(0))

    r_h, r_a = rmse(hybrid), rmse(analytic)
    # physics cannot learn the drift; the residual does, and its weight says so
    assert r_h[1] < 0.6 * r_a[1], (r_h, r_a)
    assert history["residual_weight"][1] > 0.5
    # few validation rows: calibrated by cross-validation over all the pushes, trained on all
    assert history["trained_on"] == "training" and "cross-validation" in \
        history["calibration"]["how"]
    assert history["calibration"]["n"] == len(train) < HOLDOUT_MIN * 10
    z = HeldOut.of(hybrid, test).errors()
    assert 0.8 <= float(np.mean(np.abs(z) <= 2.0)) <= 1.0
    # a file: the same predictions, the weight and the calibration travel with it
    loaded = load_model(save_model(hybrid, tmp_path / "hybrid.pt"))
    assert isinstance(loaded, HybridModel)
    torch.testing.assert_close(loaded.residual_weight, hybrid.residual_weight)
    s, a = (torch.as_tensor(x, dtype=torch.float32) for x in (test.states, test.actions))
    for f in ("mean", "sigma", "sigma_epistemic", "uncertainty"):
        torch.testing.assert_close(getattr(loaded.predict(s, a), f),
                                   getattr(hybrid.predict(s, a), f), rtol=0, atol=0)
    mean, unc = hybrid.predict_mean_uncertainty(s, a)
    p = hybrid.predict(s, a)
    torch.testing.assert_close(mean, p.mean, atol=1e-6, rtol=0)
    torch.testing.assert_close(unc, p.uncertainty, atol=1e-6, rtol=1e-5)


def test_with_twenty_pushes_the_hybrid_is_no_worse_than_physics(biased):
    """Twenty pushes of a world physics describes (no drift): the residual has nothing to
    learn, the weight drops it, and the hybrid's mean is the analytic model's."""
    train = _pushes(20, seed=7)
    cfg = TrainingConfig(epochs=100, members=3, hidden=(8, 8), cv_folds=5, physics_steps=60)
    hybrid, history = train_model("hybrid", train, cfg, validation=None)
    assert history["residual_weight"] == [0.0, 0.0, 0.0]
    test = _pushes(30, seed=8)
    s, a = (torch.as_tensor(x, dtype=torch.float32) for x in (test.states, test.actions))
    analytic = hybrid.analytic
    torch.testing.assert_close(hybrid.predict(s, a).mean, analytic.predict(s, a).mean,
                               atol=1e-6, rtol=0)
    # and the calibration still ran on the out-of-fold errors of all 20
    assert history["calibration"]["n"] == 20


def test_the_analytic_jacobian_is_zero_on_the_yaw_harmonics_and_a_file_keeps_them(tmp_path):
    """With yaw terms among the residual's inputs the analytic model's Jacobian has them as
    zero columns and is otherwise the one without; the hybrid's file keeps the terms and
    predicts the same after loading."""
    plain = HybridModel(_analytic(), EnsembleMDN(EMDNConfig(
        n_members=2, hidden=(8,), seed=2, box_size=(SIDE, SIDE))))
    yawed = HybridModel(_analytic(), EnsembleMDN(EMDNConfig(
        n_members=2, hidden=(8,), seed=2, box_size=(SIDE, SIDE), yaw_harmonics=(4, 2))))
    data = _pushes(12, seed=3)
    h8 = plain.residual.network_inputs(torch.as_tensor(data.inputs()))
    h12 = yawed.residual.network_inputs(torch.as_tensor(data.inputs()))
    assert h12.shape == (12, 12)
    torch.testing.assert_close(h12[:, :8], h8)
    j8, j12 = plain.feature_jacobian(h8), yawed.feature_jacobian(h12)
    assert j12.shape == (12, 3, 12)
    torch.testing.assert_close(j12[:, :, :8], j8)
    assert torch.count_nonzero(j12[:, :, 8:]) == 0 and torch.count_nonzero(j8[:, :, 3:]) > 0
    save_model(yawed, tmp_path / "h.pt")
    back = load_model(tmp_path / "h.pt")
    assert back.residual.config.yaw_harmonics == (4, 2)
    s = torch.as_tensor(data.states, dtype=torch.float32)
    u = torch.as_tensor(data.actions, dtype=torch.float32)
    torch.testing.assert_close(back.predict(s, u).mean, yawed.predict(s, u).mean)
