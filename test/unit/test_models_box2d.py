"""Unit tests of push_models.box2d_model (Box2D): push directions and rotation senses, frame
invariance, batch = singles, no history between calls, the model file, bad input and fitting."""
import dataclasses
import math

import numpy as np
import pytest
import torch

from push_common.geometry import apply_delta_box, paper_actions, state_delta_box
from push_common.world_config import PushPlanConfig
from push_models.base import ForwardModel
from push_models.box2d_fit import fit_box2d
from push_models.box2d_model import Box2DConfig, Box2DModel, mean_radius
from push_models.io import load_forward_model, load_model, save_model

CFG = Box2DConfig()
HALF = (CFG.box_size[0] / 2, CFG.box_size[1] / 2)
L = 0.05
# A centred push moves the box by the pusher's travel past the face, its length L, up to Box2D's
# contact tolerances: contact starts at the polygon skin, 0.01 units = 0.1 mm before the face, and
# up to the linear slop (0.05 mm) of overlap is left; the kinematic pusher ends its stroke on a
# whole step. So along = L within 0.5 mm, and across / turn only from float32 rounding.
ALONG_TOL = 5e-4


@pytest.fixture(scope="module")
def model():
    m = Box2DModel(CFG)
    yield m
    m.close()


def paper(rows, length=L):
    """The paper's actions [px, py, a] (the face implied by the direction) as general pushes."""
    return paper_actions(rows, length, HALF)


def _random_actions(n, seed):
    """General pushes: any face and contact, up to 70 deg off the normal, 2-7 cm long."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, 4, n), rng.uniform(-1.22, 1.22, n),
                            rng.uniform(0.02, 0.07, n)])


def test_config_defaults_are_the_nominal_world():
    assert Box2DConfig.from_world_config(plan=PushPlanConfig(push_speed=0.05)) == CFG
    fast = Box2DConfig.from_world_config(plan=PushPlanConfig(push_speed=0.4))
    assert fast.pusher_speed == 0.4 and fast.time_step == pytest.approx(1 / 480)
    assert Box2DConfig.from_world_config(time_step=0.01).time_step == 0.01
    assert isinstance(Box2DModel(), ForwardModel)
    # uniform pressure: r_mean of a square of side s is s * (sqrt(2) + asinh(1)) / 6
    assert mean_radius(1.0, 1.0) == pytest.approx((math.sqrt(2) + math.asinh(1.0)) / 6, rel=1e-5)


@pytest.mark.parametrize("direction", [(1, 0), (0, 1), (-1, 0), (0, -1)])
def test_centred_push_moves_the_box_by_the_push_length(model, direction):
    d = model.simulate_delta(paper([[direction[0], direction[1], 0.5]]))[0]
    along = d[0] * direction[0] + d[1] * direction[1]
    across = d[0] * direction[1] - d[1] * direction[0]
    assert abs(along - L) < ALONG_TOL, d
    assert abs(across) < 1e-5, d
    assert abs(d[2]) < 1e-3, d  # 0.06 deg: the four friction joints are solved in turn


def test_rotated_start_state_rotates_the_change(model):
    states = torch.tensor([[0.0, 0.0, 0.0], [0.3, -0.2, 1.0], [-1.0, 2.0, -2.5]],
                          dtype=torch.float64)
    actions = torch.tensor(paper([[1.0, 0.0, 0.5]] * 3), dtype=torch.float64)
    p = model.predict(states, actions)
    for th, row, s in zip(states[:, 2].tolist(), p.mean.numpy(), states.numpy()):
        moved = row[:2] - s[:2]
        np.testing.assert_allclose(moved, L * np.array([math.cos(th), math.sin(th)]),
                                   atol=ALONG_TOL)
        assert abs(row[2] - s[2]) < 1e-3
    delta = model.simulate_delta(actions.numpy())
    np.testing.assert_allclose(p.mean.numpy(), apply_delta_box(states.numpy(), delta), atol=1e-12)
    np.testing.assert_allclose(state_delta_box(states.numpy(), p.mean.numpy()), delta, atol=1e-9)
    assert torch.all(p.sigma == 0) and torch.all(p.sigma_epistemic == 0)
    assert torch.all(p.uncertainty == 0) and p.mean.dtype == torch.float64


def test_off_centre_push_turns_the_box_in_the_sense_of_the_torque(model):
    # Face -y pushed along +y: contact 0.1 is at x = -0.8 a, torque (-0.8 a)(F) < 0: clockwise;
    # contact 0.9 counter-clockwise. The push line passes 6.4 cm from the centre, beyond
    # r_mean = 5.05 cm, so the friction joint's torque limit gives way and the box turns a lot.
    # Face -x pushed along +x: contact 0.1 is (-a, 0.8 b), torque -0.8 b F < 0, also clockwise;
    # its 4 cm lever is inside r_mean, so with one friction joint (decoupled force and torque
    # limits) it turns only a little, still in the sense of the torque.
    d = model.simulate_delta(paper([[0, 1, 0.1], [0, 1, 0.9], [1, 0, 0.1], [1, 0, 0.9]]))
    assert d[0, 2] < -0.1 and d[1, 2] > 0.1, d[:, 2]
    assert d[2, 2] < 0 and d[3, 2] > 0, d[:, 2]
    assert abs(d[0, 2] + d[1, 2]) < 1e-3 and abs(d[2, 2] + d[3, 2]) < 1e-4  # mirror images
    spread = Box2DModel(dataclasses.replace(CFG, friction_points=2))
    d2 = spread.simulate_delta(paper([[1, 0, 0.1], [1, 0, 0.9]]))
    assert d2[0, 2] < -0.05 and d2[1, 2] > 0.05, d2[:, 2]  # coupled limits: it turns


def test_batch_equals_singles_and_calls_do_not_depend_on_the_last(model):
    actions = _random_actions(6, 0)
    actions[5, :2] = (1.003, 0.9)  # near a corner, oblique: chaotic, so any slot dependence
    #                                would show
    batch = model.simulate_delta(actions)
    singles = np.vstack([model.simulate_delta(a[None]) for a in actions])
    assert np.array_equal(batch, singles)  # bit for bit (the slots share one float32 binade)
    same = model.simulate_delta(np.repeat(actions[5:], 40, axis=0))
    assert np.array_equal(same, np.repeat(batch[5:], 40, axis=0))
    # a different batch with other friction in between, then the first batch again
    model.simulate_delta(_random_actions(50, 1), pusher_friction=0.9, box_friction=0.2)
    assert np.array_equal(model.simulate_delta(actions), batch)
    fresh = Box2DModel(CFG)
    assert np.array_equal(fresh.simulate_delta(actions[:2]), batch[:2])
    # predict: torch rows in, the same deltas; float32 in gives float32 out
    p = model.predict(torch.zeros(6, 3), torch.tensor(actions, dtype=torch.float32))
    assert p.mean.dtype == torch.float32 and p.mean.shape == (6, 3)


def test_fitted_sigma_is_aleatoric_and_rotates_with_the_box():
    m = Box2DModel(dataclasses.replace(CFG, residual_sigma=(0.01, 0.002, 0.1)))
    s = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2]], dtype=torch.float64)
    p = m.predict(s, torch.tensor(paper([[1.0, 0.0, 0.5]] * 2), dtype=torch.float64))
    np.testing.assert_allclose(p.sigma.numpy(), [[0.01, 0.002, 0.1], [0.002, 0.01, 0.1]],
                               atol=1e-12)
    assert torch.all(p.sigma_epistemic == 0)
    np.testing.assert_allclose(p.uncertainty.numpy(),
                               math.sqrt(0.01 ** 2 + 0.002 ** 2 + (0.1 * 0.1) ** 2), rtol=1e-9)


def test_model_file_round_trip_and_builtin_name(tmp_path):
    model = Box2DModel(dataclasses.replace(CFG, pusher_friction=0.5, torque_scale=0.8,
                                           residual_sigma=(0.001, 0.002, 0.01)))
    loaded = load_model(save_model(model, tmp_path / "box2d.pt", metadata={"note": "nominal"}))
    assert isinstance(loaded, Box2DModel) and loaded.config == model.config
    assert loaded.metadata == {"note": "nominal"}
    s = torch.tensor([[0.1, -0.2, 0.3], [0.5, 0.0, -2.0]], dtype=torch.float64)
    a = torch.tensor(paper([[0.6, 0.8, 0.2], [-1.0, 0.1, 0.7]]), dtype=torch.float64)
    p, q = model.predict(s, a), loaded.predict(s, a)
    for f in ("mean", "sigma", "sigma_epistemic", "uncertainty"):
        assert torch.equal(getattr(p, f), getattr(q, f)), f
    builtin = load_forward_model("box2d")
    assert isinstance(builtin, Box2DModel) and builtin.config == Box2DConfig.from_world_config()
    d = builtin.describe()
    assert d["type"] == "box2d" and d["parameters"] == "nominal" and "uniform" in d["knows"]


def test_bad_input_is_refused(model):
    s = torch.zeros(2, 3)
    with pytest.raises(ValueError, match=r"row 1 is \[1.0, nan, 0.05\]"):
        model.predict(s, torch.tensor([[1.0, 0.0, 0.05], [1.0, float("nan"), 0.05]],
                                      dtype=torch.float64))
    with pytest.raises(ValueError, match=r"push length must be in \(0, max_push_length = "
                                         r"0.08\] m: row 0 is \[1.0, 0.0, 0.0\]"):
        model.predict(s, torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.05]], dtype=torch.float64))
    with pytest.raises(ValueError, match=r"row 1 is \[1.0, 0.0, 0.2\]"):
        model.predict(s, torch.tensor([[1.0, 0.0, 0.05], [1.0, 0.0, 0.2]], dtype=torch.float64))
    with pytest.raises(ValueError, match="states must be finite: row 0"):
        model.predict(torch.tensor([[float("inf"), 0.0, 0.0]] * 2), torch.ones(2, 3))
    with pytest.raises(ValueError, match=r"\(2, 3\) and \(2, 2\)"):
        model.predict(s, torch.ones(2, 2))
    with pytest.raises(TypeError, match="torch tensors"):
        model.predict(np.zeros((2, 3)), np.ones((2, 3)))
    with pytest.raises(ValueError, match="shape"):
        model.simulate_delta(np.ones((2, 4)))
    with pytest.raises(ValueError, match="box_mass=-1"):
        Box2DConfig(box_mass=-1)
    with pytest.raises(ValueError, match="largest move per step"):
        Box2DConfig(pusher_speed=2.0, time_step=0.02)
    with pytest.raises(ValueError, match="spacing=0.2"):
        Box2DConfig(spacing=0.2)
    with pytest.raises(ValueError, match="spacing=0.6"):   # too close for 20 cm pushes
        Box2DConfig(max_push_length=0.2)
    with pytest.raises(ValueError, match="every number must be finite"):
        Box2DConfig(box_friction=float("nan"))
    with pytest.raises(ValueError, match="unknown fields"):
        Box2DConfig.from_dict({"warp_drive": 1})
    with pytest.raises(TypeError, match="Box2DConfig"):
        Box2DModel({"box_mass": 1.0})


def test_fit_recovers_the_pusher_friction():
    # Transitions made by the model itself with pusher-box friction 0.15 (the nominal is 0.3),
    # at random poses; the fit starts from the nominal config. Tolerance 0.02: the loss is flat
    # only where every push sticks or every push slides, and these pushes (up to 70 deg off the
    # face normal) slide at mu = tan(angle).
    true = dataclasses.replace(CFG, pusher_friction=0.15)
    rng = np.random.default_rng(4)
    actions = _random_actions(60, 3)
    states = np.column_stack([rng.uniform(-0.5, 0.5, (60, 2)), rng.uniform(-np.pi, np.pi, 60)])
    targets = Box2DModel(true).simulate_delta(actions)
    fitted = fit_box2d(np.column_stack([states, actions]), targets, CFG,
                       parameters=("pusher_friction",), grid_points=4, max_evals=20)
    assert abs(fitted.config.pusher_friction - 0.15) < 0.02, fitted.metadata
    assert fitted.config.box_friction == CFG.box_friction
    fit = fitted.metadata["fit"]
    assert fit["parameters"] == ["pusher_friction"] and fit["transitions"] == 60
    assert max(fitted.config.residual_sigma) < 2e-3 and fit["loss_m2"] < 1e-5
    assert fitted.describe()["parameters"] == "fitted on data: pusher_friction"
    # the default fit: pusher friction and the torque factor together
    true2 = dataclasses.replace(CFG, pusher_friction=0.2, torque_scale=0.7)
    both = fit_box2d(np.column_stack([states, actions]), Box2DModel(true2).simulate_delta(actions))
    assert abs(both.config.pusher_friction - 0.2) < 0.02, both.metadata
    assert abs(both.config.torque_scale - 0.7) < 0.05, both.metadata
    with pytest.raises(ValueError, match="expected distinct names"):
        fit_box2d(np.column_stack([states, actions]), targets, parameters=("gravity",))
    with pytest.raises(ValueError, match=r"inputs \[n, 6\]"):
        fit_box2d(actions, targets)
