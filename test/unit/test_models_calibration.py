"""Unit tests of push_models.calibration: the fitting rule, calibrating miscalibrated synthetic
models (E-MDN and GP), how a calibration scales the predictions, and its storage in model files,
including files written before calibration existed (seeded, seconds)."""

import numpy as np
import pytest
import torch

from push_models.base import scalar_uncertainty
from push_models.calibration import (
    METHODS,
    MIN_ROWS,
    calibrate,
    coverage,
    fit_sigma_scale,
    standardised_errors,
    uncalibrated,
)
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.gp import GPConfig
from push_models.io import (
    CALIBRATION_KEY,
    FORMAT_VERSION,
    ModelFileError,
    load_model,
    read_model_file,
    save_model,
)
from push_models.physics import PhysicsConfig, PhysicsModel
from push_models.synthetic import SyntheticPushWorld
from push_models.training import evaluate, train_emdn, train_gp

NOISE = (0.002, 0.002, 0.02)
TRUTH = SyntheticPushWorld(rotation="torque", noise_sigma=NOISE)
# The same dynamics with other noise: a model trained on TRUTH is over-confident in dx and
# under-confident in dy there (dtheta depends also on how well it learned the turn).
SHIFTED = SyntheticPushWorld(rotation="torque", noise_sigma=(0.006, 0.001, 0.04))


def _t(a):
    return torch.tensor(a, dtype=torch.float32)


def _args(d):
    return d["states"], d["actions"], d["next_states"]


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    return TRUTH.sample(300, rng), SHIFTED.sample(400, rng), SHIFTED.sample(1500, rng)


@pytest.fixture(scope="module", params=["emdn", "gp"])
def miscalibrated(request, data):
    train, _, _ = data
    if request.param == "emdn":
        cfg = EMDNConfig(n_members=4, hidden=(16, 16), batch_size=32, epochs=150, lr=3e-3,
                         seed=0)
        model, _ = train_emdn(*_args(train), cfg)
    else:
        model, _ = train_gp(*_args(train), GPConfig(training_iters=100))
    return model


# ---------------------------------------------------------------- the rule
@pytest.mark.parametrize("method", METHODS)
def test_gaussian_errors_give_their_own_scale(method):
    z = 2.5 * np.random.default_rng(0).normal(size=20000)
    assert fit_sigma_scale(z, method) == pytest.approx(2.5, rel=0.03)


def test_heavy_tails_coverage_rule_matches_both_levels_where_mle_does_not():
    """10 % of the errors 8x wider (the unpredictable zone): the MLE scale is set by the tail."""
    rng = np.random.default_rng(1)
    z = np.where(rng.random(40000) < 0.1, 8.0, 1.0) * rng.normal(size=40000)
    cov = coverage((z / fit_sigma_scale(z, "coverage"))[:, None])
    mle = coverage((z / fit_sigma_scale(z, "mle"))[:, None])
    assert abs(cov["within_1sigma_all"] - 0.683) < 0.05
    assert abs(cov["within_2sigma_all"] - 0.954) < 0.06
    assert mle["within_1sigma_all"] > 0.85  # far too wide at 1 sigma


def test_bad_arguments_are_refused_with_the_value(miscalibrated, data):
    with pytest.raises(ValueError, match="'median'"):
        fit_sigma_scale(np.ones(10), "median")
    with pytest.raises(ValueError, match="got 1"):
        fit_sigma_scale(np.ones(1))
    _, val, _ = data
    small = {k: v[:MIN_ROWS - 1] for k, v in val.items()}
    with pytest.raises(ValueError, match=f"got {MIN_ROWS - 1}"):
        calibrate(miscalibrated, *_args(small))
    with pytest.raises(ValueError, match="var_scale"):
        miscalibrated.set_calibration([1.0, -1.0, 1.0])
    with pytest.raises(TypeError, match="no calibration"):
        calibrate(PhysicsModel(PhysicsConfig()), *_args(val))


# ---------------------------------------------------------------- calibrating models
def test_scales_make_a_miscalibrated_model_cover_68_and_95(miscalibrated, data):
    _, val, test = data
    model = miscalibrated
    model.set_calibration(None)
    z_test = standardised_errors(model, *_args(test))
    raw = coverage(z_test)
    assert raw["within_1sigma"][0] < 0.45 and raw["within_1sigma"][1] > 0.85  # really off
    record = calibrate(model, *_args(val))
    assert model.calibration is not None and model.metadata["calibration"] == record
    # the scales fitted on the validation rows are the ones the test rows need
    needed = [fit_sigma_scale(z_test[:, d]) for d in range(3)]
    np.testing.assert_allclose(record["sigma_scale"], needed, rtol=0.15)
    assert record["sigma_scale"][0] > 1.8 and record["sigma_scale"][1] < 0.8
    np.testing.assert_allclose(record["var_scale"], np.square(record["sigma_scale"]))
    cal = coverage(standardised_errors(model, *_args(test)))
    assert np.all(np.abs(np.array(cal["within_1sigma"]) - 0.683) < 0.06), cal
    assert np.all(np.abs(np.array(cal["within_2sigma"]) - 0.954) < 0.04), cal
    world = evaluate(model, *_args(test))["world"]  # the world frame follows
    assert abs(world["within_1sigma_all"] - 0.683) < 0.06
    assert abs(world["within_2sigma_all"] - 0.954) < 0.04
    # fitted on the raw errors: calibrating again gives the same scales, not compounded ones
    again = calibrate(model, *_args(val))
    np.testing.assert_allclose(again["sigma_scale"], record["sigma_scale"])
    model.set_calibration(None)


def test_calibration_scales_sigma_and_both_parts_and_keeps_the_mean(miscalibrated, data):
    model = miscalibrated
    _, val, test = data
    s, a = _t(test["states"][:200]), _t(test["actions"][:200])
    model.set_calibration(None)
    raw_delta = [t.double() for t in model.predict_delta(s, a)]
    raw = model.predict(s, a)
    c = torch.tensor([4.0, 0.25, 9.0], dtype=torch.float64)
    model.set_calibration(c)
    delta = [t.double() for t in model.predict_delta(s, a)]
    cal = model.predict(s, a)
    torch.testing.assert_close(delta[0], raw_delta[0], rtol=0, atol=0)       # mean unchanged
    torch.testing.assert_close(delta[1], raw_delta[1] * c, rtol=1e-5, atol=1e-12)  # total var
    torch.testing.assert_close(delta[2], raw_delta[2] * c, rtol=1e-5, atol=1e-12)  # epistemic
    torch.testing.assert_close(cal.mean, raw.mean, rtol=0, atol=0)
    torch.testing.assert_close(cal.sigma[:, 2], raw.sigma[:, 2] * 3.0, rtol=1e-5, atol=1e-9)
    torch.testing.assert_close(cal.sigma_epistemic[:, 2], raw.sigma_epistemic[:, 2] * 3.0,
                               rtol=1e-5, atol=1e-9)
    torch.testing.assert_close(cal.uncertainty, scalar_uncertainty(cal.sigma), rtol=1e-5,
                               atol=1e-9)
    if isinstance(model, EnsembleMDN):  # the planner's fused path agrees
        _, unc = model.predict_mean_uncertainty(s, a)
        torch.testing.assert_close(unc, cal.uncertainty, rtol=1e-5, atol=1e-9)
    with uncalibrated(model):
        torch.testing.assert_close(model.predict(s, a).sigma, raw.sigma, rtol=0, atol=0)
    torch.testing.assert_close(model.calibration, c)  # put back
    assert model.describe()["calibration"]["var_scale"] == [4.0, 0.25, 9.0]
    model.set_calibration(None)
    assert "calibration" not in model.describe()


# ---------------------------------------------------------------- files
def test_calibration_is_stored_and_reloaded(miscalibrated, data, tmp_path):
    model = miscalibrated
    _, val, test = data
    record = calibrate(model, *_args(val))
    path = save_model(model, tmp_path / "m.pt")
    info = read_model_file(path)
    assert info["format_version"] == FORMAT_VERSION == 3
    torch.testing.assert_close(info["tensors"][CALIBRATION_KEY],
                               torch.tensor(record["var_scale"], dtype=torch.float64))
    loaded = load_model(path)
    torch.testing.assert_close(loaded.calibration, model.calibration)
    assert loaded.metadata["calibration"]["sigma_scale"] == record["sigma_scale"]
    s, a = _t(test["states"][:100]), _t(test["actions"][:100])
    pa, pb = model.predict(s, a), loaded.predict(s, a)
    for name in ("mean", "sigma", "sigma_epistemic", "uncertainty"):
        assert torch.equal(getattr(pa, name), getattr(pb, name)), name
    model.set_calibration(None)
    path2 = save_model(model, tmp_path / "raw.pt")
    assert CALIBRATION_KEY not in read_model_file(path2)["tensors"]
    assert load_model(path2).calibration is None


def _as_version(path, out, version):
    """Rewrite a file with an older format version (as the software of then wrote it)."""
    payload = torch.load(path, weights_only=True)
    payload["format_version"] = version
    torch.save(payload, out)
    return out


@pytest.mark.parametrize("version", [1, 2])
def test_files_of_the_first_action_convention_are_refused_with_the_reason(version, data,
                                                                           tmp_path):
    """Versions 1 and 2 hold models of [direction_x, direction_y, contact] with one push
    length: this software's planners would misread their inputs, so they are refused and the
    message says to train them again (their bags still load)."""
    train, _, _ = data
    model, _ = train_emdn(*_args(train), EMDNConfig(n_members=3, hidden=(8,), epochs=2,
                                                    prior_scale=0.0, seed=1))
    old = _as_version(save_model(model, tmp_path / "new.pt"), tmp_path / "old.pt", version)
    with pytest.raises(ModelFileError, match=f"format version {version} holds a model of the "
                                             "first action convention.*train it again"):
        load_model(old)


def test_physics_model_files_carry_no_calibration(tmp_path):
    model = PhysicsModel(PhysicsConfig())
    assert model.calibration is None and not model.supports_calibration
    path = save_model(model, tmp_path / "p.pt")
    assert CALIBRATION_KEY not in read_model_file(path)["tensors"]
    assert load_model(path).calibration is None
    with pytest.raises(TypeError, match="no calibration"):
        model.set_calibration([1.0, 1.0, 1.0])
