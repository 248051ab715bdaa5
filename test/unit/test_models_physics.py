"""Unit tests of push_models.physics (pybullet, DIRECT): push directions and rotation senses,
batch = singles, frame invariance, pool reuse and the perturbed-sample uncertainty."""
import math

import numpy as np
import pytest
import torch

from push_common.geometry import apply_delta_box, paper_actions, state_delta_box
from push_models.physics import PhysicsConfig, PhysicsModel

CFG = PhysicsConfig()
HALF = (CFG.box_size[0] / 2, CFG.box_size[1] / 2)
L = 0.05


def paper(rows, length=L):
    """The paper's actions [px, py, a] (the face implied by the direction) as general pushes."""
    return paper_actions(rows, length, HALF)


@pytest.fixture(scope="module")
def model():
    m = PhysicsModel(CFG)
    yield m
    m.close()


@pytest.mark.parametrize("direction", [(1, 0), (0, 1), (-1, 0), (0, -1)])
def test_centred_push_moves_the_box_along_the_push(model, direction):
    d = model.simulate_delta(paper([[direction[0], direction[1], 0.5]]))[0]
    along = d[0] * direction[0] + d[1] * direction[1]
    across = d[0] * direction[1] - d[1] * direction[0]
    assert along > 0.8 * L, d          # most of the push length ...
    assert along < L + 0.005, d        # ... and not more than the pusher travelled
    assert abs(across) < 0.1 * L, d
    assert abs(d[2]) < 0.05, d         # no real turn


def test_off_centre_push_turns_the_box_in_the_sense_of_the_torque(model):
    # face -x pushed along +x: contact 0 is the corner (-a, +b): torque (-a, b) x (1, 0) = -b < 0
    # (clockwise); contact 1 is (-a, -b): counter-clockwise. Face -y pushed along +y: contact 0
    # is (-a, -b): torque (-a)(1) < 0.
    d = model.simulate_delta(paper([[1, 0, 0.1], [1, 0, 0.9], [0, 1, 0.1], [0, 1, 0.9]]))
    assert d[0, 2] < -0.05 and d[1, 2] > 0.05, d[:, 2]
    assert d[2, 2] < -0.05 and d[3, 2] > 0.05, d[:, 2]
    # mirror-image pushes give mirror-image turns
    assert abs(d[0, 2] + d[1, 2]) < 0.2 * abs(d[0, 2])


def test_batch_gives_the_same_answers_as_singles(model):
    rng = np.random.default_rng(0)
    # general pushes of different lengths: each row is read after its own stroke
    actions = np.column_stack([rng.uniform(0, 4, 6), rng.uniform(-1.2, 1.2, 6),
                               rng.uniform(0.02, 0.07, 6)])
    actions[5, :2] = (1.003, 0.9)  # near a corner, oblique: chaotic, any slot dependence shows
    batch = model.simulate_delta(actions)
    singles = np.vstack([model.simulate_delta(a[None]) for a in actions])
    assert np.array_equal(batch, singles)  # bit for bit (slots share one binade)
    same = model.simulate_delta(np.repeat(actions[5:], 40, axis=0))
    assert np.array_equal(same, np.repeat(batch[5:], 40, axis=0))
    # the pool, now grown and used, answers a small call as a fresh model does (no history)
    fresh = PhysicsModel(CFG)
    try:
        assert np.array_equal(fresh.simulate_delta(actions[:2]), batch[:2])
    finally:
        fresh.close()


def test_predict_applies_the_box_frame_change_to_the_given_pose(model):
    states = torch.tensor([[0.6, -0.25, 0.0], [0.3, 0.1, math.pi / 2], [-1.0, 2.0, -2.5]],
                          dtype=torch.float64)
    actions = torch.tensor(paper([[1.0, 0.0, 0.5], [1.0, 0.0, 0.5], [0.3, 0.7, 0.2]]),
                           dtype=torch.float64)
    p = model.predict(states, actions)
    delta = model.simulate_delta(actions.numpy())
    np.testing.assert_allclose(p.mean.numpy(), apply_delta_box(states.numpy(), delta), atol=1e-9)
    np.testing.assert_allclose(state_delta_box(states.numpy(), p.mean.numpy()), delta, atol=1e-9)
    # a push along the box's +x at yaw 90 deg moves the box along world +y
    assert p.mean[1, 1] - states[1, 1] > 0.8 * L
    assert torch.all(p.sigma == 0) and torch.all(p.uncertainty == 0)
    assert p.mean.dtype == torch.float64


def test_perturbed_samples_give_a_seeded_spread():
    cfg = PhysicsConfig(uncertainty_samples=4, seed=3)
    m1, m2 = PhysicsModel(cfg), PhysicsModel(cfg)
    try:
        s = torch.zeros(2, 3)
        a = torch.tensor(paper([[1.0, 0.0, 0.2], [0.0, 1.0, 0.5]]), dtype=torch.float32)
        p1, p2 = m1.predict(s, a), m2.predict(s, a)
        assert torch.equal(p1.mean, p2.mean) and torch.equal(p1.sigma, p2.sigma)
        assert torch.all(p1.uncertainty > 0)
        assert torch.all(p1.sigma[0] > 0)
        torch.testing.assert_close(p1.sigma_epistemic, p1.sigma)
    finally:
        m1.close()
        m2.close()


def test_bad_config_and_actions_are_refused(model):
    with pytest.raises(ValueError, match="box_mass=-1"):
        PhysicsConfig(box_mass=-1)
    with pytest.raises(ValueError, match=r"push lengths must be in \(0, max_push_length"):
        model.simulate_delta([[0.5, 0.0, 0.0]])
    assert PhysicsConfig.from_world_config() == PhysicsConfig()
