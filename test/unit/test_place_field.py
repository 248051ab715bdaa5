"""push_models.place_field (a variance over the table from held-out errors) and the hybrid that
carries it: a noisy disc is found, a flat world gets no field, the grid reads back its nodes,
the field travels in the model file, the lean MPPI path and the calibration include it, and
train_model fits it from out-of-fold errors; the data coverage's doubt is the physics' error
where no push started and a few per cent of it among the data, epistemic, carried and scaled
the same way (seeded, seconds)."""
import math

import numpy as np
import pytest
import torch

from push_common.geometry import apply_delta_box
from push_models.dataset import Transitions
from push_models.hybrid import HybridModel
from push_models.io import load_model, save_model
from push_models.place_field import (
    MIN_ROWS,
    DataCoverage,
    PlaceField,
    fit_coverage,
    fit_place_field,
)
from push_models.quasistatic import QuasiStaticConfig, QuasiStaticPushModel
from push_models.training import TrainingConfig, train_model

pytestmark = pytest.mark.unit

SIDE = 0.09


def _analytic():
    return QuasiStaticPushModel(QuasiStaticConfig(box_size=(SIDE, SIDE), pusher_friction=0.2,
                                                  limit_surface=0.04))


def _noisy_quarter(n=120, seed=5):
    """Pushes of a 9 cm square as the analytic model says, with 1 mm of noise, 6 mm more
    where the push starts at x > 0.1 m."""
    rng = np.random.default_rng(seed)
    u = np.column_stack([rng.uniform(0, 4, n), rng.uniform(-1.1, 1.1, n),
                         rng.uniform(0.02, 0.06, n)])
    s = np.column_stack([rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    with torch.no_grad():
        d = _analytic().delta(torch.as_tensor(u)).numpy()
    d += rng.normal(0, [0.001, 0.001, 0.01], (n, 3))
    noisy = s[:, 0] > 0.1
    d[noisy, :2] += rng.normal(0, 0.006, (int(noisy.sum()), 2))
    return Transitions(s, u, apply_delta_box(s, d), np.full(n, "synthetic"), np.arange(n),
                       np.arange(n, dtype=np.uint64), box_size=(SIDE, SIDE),
                       pusher_radius=0.005)

SIGMA = 0.002                 # the model's own sigma per dimension (m; rad for dtheta)
DISC = ((0.1, 0.05), 0.08)    # centre, radius of the noisy region


def _held_out(n=600, seed=0, inside_scale=3.0):
    """Rows on a 0.6 x 0.6 m table whose errors are the model's own sigma, ``inside_scale``
    times that inside DISC."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.3, 0.3, (n, 2))
    inside = np.hypot(*(xy - DISC[0]).T) < DISC[1]
    scale = np.where(inside, inside_scale, 1.0)[:, None]
    err = rng.normal(0.0, SIGMA, (n, 3)) * scale
    return xy, err, np.full((n, 3), SIGMA ** 2), inside


def test_a_noisy_disc_is_found_and_the_rest_of_the_table_gets_almost_nothing():
    xy, err, var, _ = _held_out()
    field, record = fit_place_field(xy, err, var)
    assert field is not None, record
    assert record["nll_with"] < record["nll_without"]
    v = field.variance(torch.tensor([DISC[0], (-0.2, -0.2), (0.25, -0.2)]))
    excess = (3.0 ** 2 - 1.0) * SIGMA ** 2
    assert v.shape == (3, 3)
    # at the disc's centre most of the excess variance, far from it next to none
    assert (v[0] > 0.4 * excess).all() and (v[0] < 1.5 * excess).all()
    assert (v[1:] < 0.1 * excess).all()
    # so the total sigma is about 2x larger inside, as the errors are
    ratio = math.sqrt((SIGMA ** 2 + float(v[0].mean())) / (SIGMA ** 2 + float(v[1:].mean())))
    assert ratio > 1.8
    # the chosen bandwidth is a scale of the disc, not the widest candidate
    assert record["bandwidth"] < 0.15


def test_a_world_that_the_model_already_explains_gets_no_field():
    xy, err, var, _ = _held_out(inside_scale=1.0)
    field, record = fit_place_field(xy, err, var)
    assert field is None
    assert "no bandwidth improves" in record["skipped"]


def test_too_few_rows_and_bad_arrays_are_refused_with_the_reason():
    xy, err, var, _ = _held_out(n=MIN_ROWS - 1)
    field, record = fit_place_field(xy, err, var)
    assert field is None and f"need >= {MIN_ROWS}" in record["skipped"]
    xy, err, var, _ = _held_out(n=50)
    with pytest.raises(ValueError, match="expects xy"):
        fit_place_field(xy, err[:, :2], var)
    err[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_place_field(xy, err, var)
    with pytest.raises(ValueError, match="bandwidths"):
        fit_place_field(xy, np.zeros((50, 3)), var, bandwidths=(0.0,))


def test_the_grid_reads_back_its_nodes_interpolates_between_them_and_is_zero_outside():
    values = torch.arange(3 * 4 * 5, dtype=torch.float32).reshape(3, 4, 5)
    f = PlaceField((1.0, -1.0), 0.5, values, bandwidth=1.0)
    nodes = torch.tensor([[1.0, -1.0], [1.0 + 0.5 * 4, -1.0 + 0.5 * 3], [1.5, -0.5]])
    v = f.variance(nodes)
    assert v.shape == (3, 3)
    assert torch.allclose(v[:, 0], torch.tensor([0.0, 19.0, 6.0]))
    assert torch.allclose(v[:, 2], values[2].reshape(-1)[[0, 19, 6]])
    mid = f.variance(torch.tensor([[1.25, -0.75]]))             # the middle of cell (0, 0)
    assert torch.allclose(mid[0, 0], torch.tensor((0.0 + 1 + 5 + 6) / 4))
    # half a cell beyond the last node: half of it; a cell or more beyond, and NaN: 0
    half = f.variance(torch.tensor([[1.0 + 0.5 * 4.5, -1.0 + 0.5 * 3]]))
    assert torch.allclose(half[0], values[:, 3, 4] / 2)
    out = f.variance(torch.tensor([[0.4, -1.0], [1.0, 1.1], [40.0, 0.0], [math.nan, -0.5],
                                   [math.inf, -math.inf]]))
    assert (out == 0).all()
    # a calibration's scale per dimension, formed once
    scaled = f.sample(nodes, f.scaled([1.0, 2.0, 4.0]))
    assert torch.allclose(scaled, v.t() * torch.tensor([[1.0], [2.0], [4.0]]))
    with pytest.raises(ValueError, match="values must be"):
        PlaceField((0, 0), 0.1, torch.zeros(2, 4, 4), bandwidth=0.1)
    with pytest.raises(ValueError, match=">= 0"):
        PlaceField((0, 0), 0.1, -torch.ones(3, 4, 4), bandwidth=0.1)


@pytest.fixture(scope="module")
def hybrid():
    from push_models.emdn import EMDNConfig, EnsembleMDN
    torch.manual_seed(0)
    model = HybridModel(_analytic(), EnsembleMDN(EMDNConfig(box_size=(SIDE, SIDE),
                                                            n_members=2, hidden=(8,))))
    xy, err, var, _ = _held_out()
    field, _ = fit_place_field(xy, err, var)
    # an untrained ensemble's sigma is metres: a field of its order, so that it shows
    return model, PlaceField(field.origin, field.cell, field.values * 1e6, field.bandwidth)


def test_the_hybrid_adds_the_field_to_its_total_variance_not_to_the_epistemic_part(
        hybrid, tmp_path):
    model, field = hybrid
    rng = np.random.default_rng(3)
    n = 40
    s = torch.tensor(np.column_stack([np.full(n, DISC[0][0]), np.full(n, DISC[0][1]),
                                      rng.uniform(-3, 3, n)]), dtype=torch.float32)
    a = torch.tensor(np.column_stack([rng.uniform(0, 4, n), rng.uniform(-1, 1, n),
                                      rng.uniform(0.02, 0.06, n)]), dtype=torch.float32)
    model.set_place_field(None)
    before = model.predict(s, a)
    model.set_place_field(field)
    after = model.predict(s, a)
    assert torch.allclose(after.mean, before.mean)
    assert torch.allclose(after.sigma_epistemic, before.sigma_epistemic)
    assert (after.uncertainty > before.uncertainty * 1.05).all()
    # box-frame variance: the field's at the push's start, added
    _, var0, _ = (t.clone() for t in (model.predict_delta(s, a)))
    model.set_place_field(None)
    _, var_none, _ = model.predict_delta(s, a)
    assert torch.allclose(var0 - var_none, field.variance(s), rtol=1e-4, atol=1e-10)
    model.set_place_field(field)
    # MPPI's lean path says the same
    nxt, unc = model.predict_mean_uncertainty(s, a)
    assert torch.allclose(unc, after.uncertainty, rtol=1e-4)
    # a calibration scales the field with the rest of the variance
    model.set_calibration([4.0, 4.0, 4.0])
    try:
        assert torch.allclose(model.predict(s, a).uncertainty, 2 * after.uncertainty, rtol=1e-4)
    finally:
        model.set_calibration(None)
    # the model file carries the field
    path = tmp_path / "hybrid.pt"
    save_model(model, path)
    back = load_model(path)
    assert back.place is not None and back.place.bandwidth == field.bandwidth
    assert torch.allclose(back.predict(s, a).uncertainty, after.uncertainty, rtol=1e-5)
    assert back.describe()["place"]["nodes"] == list(field.shape)
    with pytest.raises(TypeError, match="PlaceField"):
        model.set_place_field("not a field")
    # the place's own part of sigma-hat: the field's variance alone, whatever the push
    from push_models.base import scalar_uncertainty
    model.set_place_field(None)
    assert model.added_uncertainty(s) is None
    model.set_place_field(field)
    part = model.added_uncertainty(s)
    assert torch.allclose(part, scalar_uncertainty(field.variance(s).sqrt(),
                                                   model.angle_length_scale), rtol=1e-4)
    assert (part < after.uncertainty).all()


def test_train_model_fits_the_field_from_out_of_fold_errors_and_records_how():
    data = _noisy_quarter()
    cfg = TrainingConfig(epochs=40, members=2, hidden=(8,), cv_folds=3, physics_steps=20,
                         place_field=True, calibrate=False)
    model, history = train_model("hybrid", data, cfg)
    rec = history["place_field"]
    assert rec["rows"] == len(data) and "3-fold" in rec["how"]
    assert model.metadata["place_field"] is rec
    assert model.place is not None, rec
    v = model.place.variance(torch.tensor([[0.18, 0.0], [-0.15, 0.0]]))
    assert float(v[0, :2].sum()) > 3 * float(v[1, :2].sum())
    plain, _ = train_model("hybrid", data, TrainingConfig(epochs=2, members=2, hidden=(8,),
                                                          physics_steps=2, calibrate=False))
    assert plain.place is None and "place_field" not in plain.metadata


def test_folds_trained_on_two_processes_give_the_field_of_one():
    """TrainingConfig.fold_workers: the out-of-fold errors, and so the field, do not depend on
    how many processes train the folds."""
    from push_models.training import out_of_fold
    data = _noisy_quarter(n=45)
    cfg = TrainingConfig(epochs=5, members=2, hidden=(8,), cv_folds=3, physics_steps=5,
                         calibrate=False)
    one = out_of_fold("hybrid", data, cfg)
    two = out_of_fold("hybrid", data, TrainingConfig(**{**cfg.__dict__, "fold_workers": 2}))
    assert len(one.target) == len(data)
    for name in ("target", "mean", "var", "base", "residual", "states"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    with pytest.raises(ValueError, match="fold_workers"):
        TrainingConfig(fold_workers=0)


def _rows_round_a_hole(n=800, seed=2):
    """Start positions on a 0.8 x 0.8 m table less the disc of radius 0.2 m round the
    origin, the analytic model's errors (3 mm, 3 mm, 0.03 rad) and the model's variance."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.4, 0.4, (3 * n, 2))
    xy = xy[np.hypot(*xy.T) > 0.2][:n]
    err = rng.normal(0.0, [0.003, 0.003, 0.03], (len(xy), 3))
    var = np.tile(np.array([0.0015, 0.0015, 0.015]) ** 2, (len(xy), 1))
    return xy, err, var


def test_coverage_doubt_is_the_physics_error_where_no_push_started_and_small_among_them():
    xy, err, var = _rows_round_a_hole()
    cov, rec = fit_coverage(xy, err, var)
    s2 = (err ** 2).mean(0)
    assert np.allclose(rec["prior_sigma"], np.sqrt(s2))
    assert np.allclose(rec["prior_rows"], np.median(var, 0) / s2)         # k = noise / signal
    probe = torch.tensor([[5.0, 5.0], [float("nan"), 0.0], [0.0, 0.0], [0.3, 0.3],
                          [-0.3, 0.05]])
    u = cov.variance(probe).double().numpy()
    # far off the grid and at NaN: the whole prior; the hole's centre (20 cm = 4 h from any
    # start): nearly all of it
    assert np.allclose(u[:2], s2[None, :], rtol=1e-3)
    assert (u[2] > 0.9 * s2).all(), u[2] / s2
    # among the data: W ~ 1700 rows/m^2 * 2 pi h^2 ~ 27, k ~ 0.25, so ~1 % of the prior
    assert (u[3:] < 0.05 * s2[None, :]).all() and (u[3:] > 0).all(), u / s2
    # a point at the hole's rim lies between
    rim = cov.variance(torch.tensor([[0.2, 0.0]])).double().numpy()[0]
    assert (rim > u[3:].max(0)).all() and (rim < 0.8 * s2).all(), rim / s2
    with pytest.raises(ValueError, match="NaN or inf"):
        fit_coverage(np.full((3, 2), np.nan), np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="expects"):
        fit_coverage(xy, err[:, :2], var)
    with pytest.raises(ValueError, match="bandwidth"):
        fit_coverage(xy, err, var, bandwidth=0.0)
    with pytest.raises(ValueError, match="known"):
        DataCoverage((0, 0), 0.1, torch.ones(3, 4, 4) * 2.0, [1.0, 1.0, 1.0], (1, 1, 1))


def test_the_hybrid_adds_the_coverage_doubt_to_its_total_and_epistemic_variance(
        hybrid, tmp_path):
    model, _ = hybrid
    xy, err, var = _rows_round_a_hole()
    cov, _ = fit_coverage(xy, err * 1e4, var)     # 30 m of doubt: above an untrained net's 1 m
    rng = np.random.default_rng(4)
    n = 30
    centre = np.column_stack([np.zeros(n), np.zeros(n), rng.uniform(-3, 3, n)])
    among = np.column_stack([np.full(n, 0.3), np.full(n, -0.3), rng.uniform(-3, 3, n)])
    a = torch.tensor(np.column_stack([rng.uniform(0, 4, n), rng.uniform(-1, 1, n),
                                      rng.uniform(0.02, 0.06, n)]), dtype=torch.float32)
    model.set_place_field(None)
    try:
        for states in (centre, among):
            s = torch.tensor(states, dtype=torch.float32)
            model.set_coverage(None)
            m0, v0, e0 = (t.clone() for t in model.predict_delta(s, a))
            model.set_coverage(cov)
            m1, v1, e1 = model.predict_delta(s, a)
            add = cov.variance(s)
            assert torch.allclose(m1, m0)
            assert torch.allclose(v1 - v0, add, rtol=1e-3, atol=1e-4)
            assert torch.allclose(e1 - e0, add, rtol=1e-3, atol=1e-4)
            _, unc = model.predict_mean_uncertainty(s, a)       # MPPI's lean path agrees
            assert torch.allclose(unc, model.predict(s, a).uncertainty, rtol=1e-4)
        s = torch.tensor(centre, dtype=torch.float32)
        far, near = (model.predict(torch.tensor(x, dtype=torch.float32), a).sigma_epistemic
                     for x in (centre, among))
        assert float(far.median()) > 3 * float(near.median())
        model.set_calibration([4.0, 4.0, 4.0])                  # scaled with the rest
        try:
            _, v4, e4 = model.predict_delta(s, a)
        finally:
            model.set_calibration(None)
        _, v1, e1 = model.predict_delta(s, a)
        assert torch.allclose(e4, 4 * e1, rtol=1e-4) and torch.allclose(v4, 4 * v1, rtol=1e-4)
        path = tmp_path / "hybrid_cov.pt"
        save_model(model, path)
        back = load_model(path)
        assert back.coverage is not None and back.coverage.prior_rows == cov.prior_rows
        assert torch.allclose(back.predict(s, a).sigma_epistemic,
                              model.predict(s, a).sigma_epistemic, rtol=1e-5)
        assert back.describe()["coverage"]["nodes"] == list(cov.shape)
        with pytest.raises(TypeError, match="DataCoverage"):
            model.set_coverage("not a coverage")
    finally:
        model.set_coverage(None)


def test_the_field_and_the_doubt_are_read_from_one_table(hybrid):
    """With both, the hybrid reads one table on the coverage's grid (fitted to hold the
    field's): its added variance is the field's plus the doubt, to the re-interpolation of
    the field at the coverage's nodes, and MPPI's lean path says the same."""
    model, field = hybrid
    xy, err, var = _rows_round_a_hole()
    cov, _ = fit_coverage(xy, err * 1e4, var, cover=field)
    assert cov.holds(field)
    loose, _ = fit_coverage(xy, err * 1e4, var)         # its own grid: read apart, the same sums
    assert not loose.holds(field)
    ny, nx = cov.shape
    far = np.add(cov.origin, cov.cell * np.array([nx - 1, ny - 1]))
    ny_p, nx_p = field.shape
    assert (np.array(cov.origin) <= np.array(field.origin) + 1e-9).all()
    assert (far >= np.add(field.origin, field.cell * np.array([nx_p - 1, ny_p - 1])) - 1e-9).all()
    rng = np.random.default_rng(6)
    n = 50
    s = torch.tensor(np.column_stack([rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(-3, 3, n)]),
                     dtype=torch.float32)
    a = torch.tensor(np.column_stack([rng.uniform(0, 4, n), rng.uniform(-1, 1, n),
                                      rng.uniform(0.02, 0.06, n)]), dtype=torch.float32)
    model.set_place_field(None)
    _, v_none, e_none = (t.clone() for t in model.predict_delta(s, a))
    model.set_place_field(field)
    model.set_coverage(cov)
    try:
        _, v, e = model.predict_delta(s, a)
        want = field.variance(s) + cov.variance(s)
        assert torch.allclose(v - v_none, want, rtol=1e-3, atol=1e-4 * float(want.max()))
        assert torch.allclose(e - e_none, cov.variance(s), rtol=1e-3, atol=1e-4)
        _, unc = model.predict_mean_uncertainty(s, a)
        assert torch.allclose(unc, model.predict(s, a).uncertainty, rtol=1e-4)
        model.set_coverage(loose)
        _, v, _ = model.predict_delta(s, a)
        want = field.variance(s) + loose.variance(s)
        assert torch.allclose(v - v_none, want, rtol=1e-3, atol=1e-4 * float(want.max()))
    finally:
        model.set_coverage(None)


def test_train_model_fits_the_coverage_with_the_place_field():
    data = _noisy_quarter()
    cfg = TrainingConfig(epochs=20, members=2, hidden=(8,), cv_folds=3, physics_steps=20,
                         place_field=True, calibrate=False)
    model, history = train_model("hybrid", data, cfg)
    rec = history["place_field"]["coverage"]
    assert model.coverage is not None and rec["rows"] == len(data)
    with torch.no_grad():
        base = model.analytic.delta(torch.as_tensor(data.actions)).numpy()
    err = data.targets() - base        # (the fit reads the analytic model's table: within 1 %)
    assert np.allclose(rec["prior_sigma"][:2], np.sqrt((err[:, :2] ** 2).mean(0)), rtol=0.02)
    # no push started beyond x = 0.2 m: the doubt there is the prior's, among them little
    u = model.coverage.variance(torch.tensor([[0.6, 0.0], [0.0, 0.0]])).double().numpy()
    assert np.allclose(u[0], np.square(rec["prior_sigma"]), rtol=1e-4)
    assert (u[1] < 0.2 * u[0]).all(), u


# --- a field that grows with the push length --------------------------------------------------
def _held_out_lengths(n=800, seed=3, power=2.0):
    """Rows whose errors inside DISC exceed the model's sigma by 3x sigma at a 4 cm push, the
    excess variance growing as (L / 4 cm)^power; pushes of 1-7 cm."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.3, 0.3, (n, 2))
    length = rng.uniform(0.01, 0.07, n)
    inside = np.hypot(*(xy - DISC[0]).T) < DISC[1]
    excess = np.where(inside, 9.0 * SIGMA ** 2 * (length / 0.04) ** power, 0.0)
    err = rng.normal(0.0, 1.0, (n, 3)) * np.sqrt(SIGMA ** 2 + excess)[:, None]
    return xy, err, np.full((n, 3), SIGMA ** 2), length


def test_the_held_out_likelihood_finds_how_the_field_grows_with_the_push_length():
    """Where the excess grows as L^2 the fit picks q = 2 and the field reads about that excess at
    each length; where it does not grow, q = 0; without lengths the old fit is unchanged."""
    xy, err, var, length = _held_out_lengths()
    field, record = fit_place_field(xy, err, var, lengths=length, powers=(0.0, 1.0, 2.0))
    assert field is not None and record["length_power"] == 2.0 == field.length_power
    assert field.length_ref == pytest.approx(float(np.median(length)))
    assert record["nll_loo_power"]                    # every candidate's score is recorded
    centre = torch.tensor([DISC[0]] * 3)
    v = field.variance(centre, torch.tensor([0.02, 0.04, 0.06]))[:, 0].numpy()
    truth = 9.0 * SIGMA ** 2 * (np.array([0.02, 0.04, 0.06]) / 0.04) ** 2
    np.testing.assert_allclose(v, truth, rtol=0.5)
    assert v[2] / v[0] == pytest.approx(9.0, rel=1e-4)  # (6 / 2)^2 whatever the values
    flat = fit_place_field(*_held_out_lengths(power=0.0)[:3], lengths=length,
                           powers=(0.0, 1.0, 2.0))[0]
    assert flat is not None and flat.length_power == 0.0
    assert flat.length_factor(torch.tensor([0.02, 0.06])) is None
    plain, plain_record = fit_place_field(xy, err, var)
    assert plain.length_power == 0.0 and "length_power" not in plain_record
    with pytest.raises(ValueError, match="lengths"):
        fit_place_field(xy, err, var, powers=(0.0, 2.0))
    with pytest.raises(ValueError, match="lengths"):
        fit_place_field(xy, err, var, lengths=-length, powers=(2.0,))
    with pytest.raises(ValueError, match="powers"):
        fit_place_field(xy, err, var, lengths=length, powers=(-1.0,))


def test_a_hybrid_with_a_growing_field_doubts_long_pushes_more_and_keeps_it_in_its_file(
        tmp_path):
    """The hybrid's variance at a place in the field grows with the push as the field says
    (the lean MPPI path too); its file keeps the growth, and a file without it loads with
    none."""
    from push_models.emdn import EMDNConfig, EnsembleMDN
    xy, err, var, length = _held_out_lengths()
    field, _ = fit_place_field(xy, err, var, lengths=length, powers=(0.0, 2.0))
    model = HybridModel(_analytic(), EnsembleMDN(EMDNConfig(box_size=(SIDE, SIDE),
                                                            n_members=2, hidden=(8,))))
    # targets' std 0.1 mm: the untrained ensemble's own variance is well below the field's
    model.residual.set_normalisation(np.zeros(8), np.ones(8), np.zeros(3), np.full(3, 1e-4))
    model.set_place_field(field)
    s = torch.tensor([[DISC[0][0], DISC[0][1], 0.0]] * 2 + [[-0.2, -0.2, 0.0]] * 2)
    u = torch.tensor([[0.5, 0.0, 0.02], [0.5, 0.0, 0.06]] * 2)
    bare = HybridModel(model.analytic, model.residual)
    _, _, v_bare, _ = bare.parts(s, u)
    _, _, v, _ = model.parts(s, u)
    added = (v - v_bare)[:, 0]
    assert float(added[1] / added[0]) == pytest.approx(9.0, rel=1e-3)
    assert (added[2:].abs() < 0.1 * added[:2]).all()          # far from the disc, per length
    _, unc = model.predict_mean_uncertainty(s, u)
    _, unc_bare = bare.predict_mean_uncertainty(s, u)
    lean = (unc.double() ** 2 - unc_bare.double() ** 2)
    assert float(lean[1] / lean[0]) == pytest.approx(9.0, rel=1e-2)
    part = model.added_uncertainty(s, u)                 # the place's part, for these pushes
    assert float(part[1] / part[0]) == pytest.approx(3.0, rel=1e-3)
    at_ref = model.added_uncertainty(s)                  # without them: at L_ref
    assert float(at_ref[0]) == pytest.approx(float(at_ref[1]))
    assert float(part[0]) < float(at_ref[0]) < float(part[1])
    save_model(model, tmp_path / "m.pt")
    back = load_model(tmp_path / "m.pt")
    assert back.place.length_power == 2.0 and back.place.length_ref == field.length_ref
    torch.testing.assert_close(back.parts(s, u)[2], v)
    old = {k: v for k, v in field.to_dict().items() if not k.startswith("length_")}
    assert PlaceField.from_saved(old, field.values).length_power == 0.0
