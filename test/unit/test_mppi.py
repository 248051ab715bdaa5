"""MPPI (the paper's Algorithm 1) over the general point push ``[s, alpha, L]``: hand-computed
pieces, a loop reference, and closed-loop runs on the synthetic field model."""
import math

import numpy as np
import pytest
import torch

from push_common.geometry import centre_angle, wrap_angle
from push_models.base import ForwardModel, Prediction
from push_models.field import FieldPushModel, UncertaintyBlob
from push_planner.config import GammaSchedule, MPPIConfig, gamma_schedule, mppi_preset
from push_planner.mppi import MPPI

PUSH = 0.05


class Recorder:
    """A dynamics callable that records every (states, actions) it is asked about."""

    def __init__(self, model):
        self.model = model
        self.calls = []

    def __call__(self, states, actions):
        self.calls.append((states.clone(), actions.clone()))
        return self.model.predict_mean_uncertainty(states, actions)


def run_closed_loop(model, mppi, start, goal, budget, tol):
    """Push with MPPI until the position error is below ``tol`` or ``budget`` pushes are spent.

    The box moves by the model's mean (the planner's model is exact). Returns (states [k+1, 3],
    summed uncertainty of the executed pushes, pushes used).
    """
    x = np.asarray(start, float)
    path, summed = [x], 0.0
    for _ in range(budget):
        u = mppi.step(x, goal)
        p = model.predict_numpy(x[None], u[None])
        summed += float(p.uncertainty[0])
        x = p.mean[0]
        path.append(x)
        if np.hypot(*(x[:2] - np.asarray(goal)[:2])) < tol:
            break
    return np.array(path), summed, len(path) - 1


# --- configuration ----------------------------------------------------------------------------
def test_defaults_are_the_papers_experiment_2():
    c = MPPIConfig()
    assert c.q_diag == (1.5, 1.5, 0.01) and c.r_diag == (0.0, 0.0, 0.0) and c.gamma == 0.0
    assert (c.horizon, c.num_samples, c.decay_steps) == (2, 150, 20)
    assert (c.temperature, c.rho, c.dt, c.eta_init, c.eta_decay) == (1.0, 1.0, 0.05, 1.0, 0.99)
    e3 = mppi_preset("experiment3")
    assert e3.q_diag == (0.5, 0.5, 0.5) and (e3.temperature, e3.rho) == (2.0, 2.0)
    assert (e3.horizon, e3.num_samples, e3.decay_steps, e3.gamma) == (2, 10, 0, 115.0)
    assert gamma_schedule("experiment3") == GammaSchedule(gamma=115.0, pushes=150)


@pytest.mark.parametrize("field,value", [
    ("num_samples", 0), ("horizon", 0), ("decay_steps", -1), ("temperature", 0.0),
    ("rho", -1.0), ("dt", 0.0), ("eta_init", 0.0), ("eta_decay", 1.5), ("gamma", -1.0),
    ("q_diag", (1.0, -1.0, 0.0)), ("r_diag", (0.0, 0.0)), ("u_init", (float("nan"), 0.0, 0.05)),
    ("u_init", (0.5, 0.0)), ("temperature_mode", "boltzmann"), ("dtype", "float16"),
    ("exclusion_radius", 0.0), ("gamma", float("nan")), ("action_scale", (0.1, 0.0, 0.01)),
    ("max_push_angle", 1.6), ("push_length_range", (0.05, 0.01)),
    ("push_length_range", (0.0, 0.05))])
def test_config_refuses_bad_values_and_names_them(field, value):
    with pytest.raises(ValueError, match=field):
        MPPIConfig(**{field: value})


@pytest.mark.parametrize("field,value", [("num_samples", 2.5), ("horizon", True),
                                         ("seed", "x"), ("q_diag", 3.0)])
def test_config_refuses_bad_types(field, value):
    with pytest.raises(TypeError, match=field):
        MPPIConfig(**{field: value})


def test_u_init_is_stored_projected():
    c = MPPIConfig(u_init=(5.5, 2.0, 0.3))
    assert c.u_init == (1.5, c.max_push_angle, c.push_length_range[1])


# --- hand-computed pieces ---------------------------------------------------------------------
def test_eta_schedule_hand_computed():
    np.testing.assert_allclose(MPPIConfig(decay_steps=3).eta_schedule(),
                               [1.0, 0.99, 0.99 * 0.99, 0.99 * 0.99 * 0.99])
    np.testing.assert_allclose(MPPIConfig(decay_steps=0).eta_schedule(), [1.0])
    np.testing.assert_allclose(MPPIConfig(eta_init=0.5, eta_decay=0.5, decay_steps=2)
                               .eta_schedule(), [0.5, 0.25, 0.125])


def test_sampled_perturbations_follow_the_decay_schedule():
    """Recover eta of every iteration from the samples the model saw.

    The perimeter coordinate s never clips, so sample n's s is u_s + k_l eps_n with
    k_l = eta_l action_scale_s / sqrt(rho dt); two samples give k_l = (v_0 - v_1) / (eps_0 -
    eps_1). The eps are the generator's first draw, [L + 1, T, N, 3].
    """
    N, T, L, rho, dt, seed = 4, 1, 3, 1e4, 0.05, 7
    rec = Recorder(FieldPushModel())
    mppi = MPPI(rec, MPPIConfig(num_samples=N, horizon=T, decay_steps=L, rho=rho, dt=dt,
                                dtype="float64", seed=seed))
    mppi.step([0.0, 0.0, 0.0], [0.3, 0.0, 0.0])
    eps = torch.randn((L + 1, T, N, 3), generator=torch.Generator().manual_seed(seed),
                      dtype=torch.float64).numpy().transpose(0, 2, 1, 3)   # [L + 1, N, T, 3]
    assert len(rec.calls) == T * (L + 1)
    unit = MPPIConfig().action_scale[0]
    for it, (_, actions) in enumerate(rec.calls):
        c = actions[:, 0].numpy()
        k = (c[0] - c[1]) / (eps[it, 0, 0, 0] - eps[it, 1, 0, 0])
        assert k * math.sqrt(rho * dt) / unit == pytest.approx(0.99 ** it, rel=1e-9)


class ConstantModel(ForwardModel):
    """Every push ends at ``target`` with uncertainty ``sigma`` (for cost checks)."""

    def __init__(self, target, sigma=0.0):
        self.target = torch.tensor(target, dtype=torch.float64)
        self.sigma = sigma

    def predict(self, states, actions):
        n = states.shape[0]
        mean = self.target.to(states).expand(n, 3).clone()
        unc = torch.full((n,), self.sigma, dtype=states.dtype)
        return Prediction(mean, torch.zeros_like(mean), torch.zeros_like(mean), unc)


def test_costs_use_the_wrapped_angle_error_and_gamma_sigma():
    """S = phi(x_T) + sum_t r_t by hand for a model that always lands at theta = 3 rad."""
    q = (1.0, 2.0, 0.5)
    T, gamma, sigma = 3, 4.0, 0.25
    mppi = MPPI(ConstantModel([0.1, 0.0, 3.0], sigma=sigma),
                MPPIConfig(q_diag=q, horizon=T, num_samples=5, decay_steps=0, gamma=gamma))
    x0, goal = np.array([0.0, 0.2, 0.0]), np.array([0.0, 0.0, -3.0])
    mppi.step(x0, goal)
    c0 = q[0] * 0.0 + q[1] * 0.2 ** 2 + q[2] * 3.0 ** 2
    ct = q[0] * 0.1 ** 2 + q[2] * (6.0 - 2.0 * math.pi) ** 2   # x_1 .. x_T, wrapped
    expected = c0 + T * ct + gamma * T * sigma
    np.testing.assert_allclose(mppi.last_costs, expected, rtol=1e-5)
    np.testing.assert_allclose(mppi.last_uncertainty, sigma)


def predict64(model, x, a):
    """One float64 prediction: (next state [3], uncertainty)."""
    p = model.predict(torch.tensor(x[None]), torch.tensor(a[None]))
    return p.mean[0].numpy(), float(p.uncertainty[0])


def reference_step(model, cfg, u_seq, x0, goal, eps):
    """Algorithm 1 with loops over iterations, samples and steps (float64, no vectorisation)."""
    N, T, L = cfg.num_samples, cfg.horizon, cfg.decay_steps
    Q, R = np.diag(cfg.q_diag), np.diag(cfg.r_diag)
    unit = np.asarray(cfg.action_scale)
    lo, hi = cfg.push_length_range
    u = u_seq.copy()
    for it in range(L + 1):
        eta = cfg.eta_init * cfg.eta_decay ** it
        v = np.zeros((N, T, 3))
        S = np.zeros(N)
        for n in range(N):
            x = np.array(x0, float)
            for t in range(T):
                a = u[t] + eta * eps[it, n, t] * unit / (math.sqrt(cfg.rho) * math.sqrt(cfg.dt))
                a[1] = min(max(a[1], -cfg.max_push_angle), cfg.max_push_angle)
                a[2] = min(max(a[2], lo), hi)
                v[n, t] = a
                nxt, sigma = predict64(model, x, a)
                e = x - goal
                e[2] = wrap_angle(e[2])
                S[n] += cfg.gamma * sigma + e @ Q @ e + a @ R @ a
                x = nxt
            e = x - goal
            e[2] = wrap_angle(e[2])
            S[n] += e @ Q @ e
        w = np.exp(-cfg.temperature * (S - S.min()) / (S.max() - S.min()))
        w /= w.sum()
        for t in range(T):
            s_old = u[t, 0]
            u[t] = u[t] + sum(w[n] * (v[n, t] - u[t]) for n in range(N))
            # s: the weighted circular mean round the outline (4 faces = 2 pi)
            c = sum(w[n] * math.cos(v[n, t, 0] * math.pi / 2) for n in range(N))
            sn = sum(w[n] * math.sin(v[n, t, 0] * math.pi / 2) for n in range(N))
            u[t, 0] = (math.atan2(sn, c) * 2 / math.pi) % 4.0 if math.hypot(c, sn) > 1e-9 \
                else s_old
    return u, v, S, w


def test_matches_a_loop_reference_implementation():
    model = FieldPushModel(blobs=[UncertaintyBlob((0.1, 0.05), 0.05, 0.05)])
    cfg = MPPIConfig(num_samples=5, horizon=3, decay_steps=2, gamma=10.0, rho=0.5,
                     r_diag=(0.1, 0.0, 0.2), dtype="float64", seed=3)
    mppi = MPPI(model, cfg)
    x0, goal = np.array([0.0, 0.0, 0.4]), np.array([0.2, 0.1, -2.9])
    eps = torch.randn((cfg.decay_steps + 1, cfg.horizon, cfg.num_samples, 3),
                      generator=torch.Generator().manual_seed(3), dtype=torch.float64
                      ).numpy().transpose(0, 2, 1, 3)                         # [L + 1, N, T, 3]
    u_ref, v_ref, S_ref, w_ref = reference_step(model, cfg, mppi.action_sequence, x0, goal, eps)
    plan = mppi.plan(x0, goal)
    np.testing.assert_allclose(mppi.last_actions, v_ref, atol=1e-9)
    np.testing.assert_allclose(mppi.last_costs, S_ref, rtol=1e-9)
    np.testing.assert_allclose(mppi.last_weights, w_ref, atol=1e-9)
    np.testing.assert_allclose(plan, u_ref, atol=1e-9)
    # the rollouts are the model's mean from x0 under the sampled actions
    r = mppi.last_rollouts
    np.testing.assert_allclose(r[:, 0], np.broadcast_to(x0, (5, 3)))
    for n in range(cfg.num_samples):
        for t in range(cfg.horizon):
            np.testing.assert_allclose(r[n, t + 1], predict64(model, r[n, t], v_ref[n, t])[0],
                                       atol=1e-12)


# --- behaviour --------------------------------------------------------------------------------
def test_step_sends_u0_then_shifts_and_appends_u_init():
    mppi = MPPI(FieldPushModel(), MPPIConfig(horizon=4, num_samples=20, decay_steps=1))
    x0, goal = [0.0, 0.0, 0.0], [0.3, 0.2, 0.0]
    mppi.plan(x0, goal)
    planned = mppi.action_sequence
    mppi2 = MPPI(FieldPushModel(), MPPIConfig(horizon=4, num_samples=20, decay_steps=1))
    u0 = mppi2.step(x0, goal)
    np.testing.assert_allclose(u0, planned[0], atol=1e-6)
    np.testing.assert_allclose(mppi2.action_sequence[:-1], planned[1:], atol=1e-6)
    np.testing.assert_allclose(mppi2.action_sequence[-1], MPPIConfig().u_init)
    assert mppi2.push_count == 1


def test_actions_stay_valid_with_large_perturbations():
    cfg = MPPIConfig(rho=0.01, num_samples=64, horizon=3)
    mppi = MPPI(FieldPushModel(), cfg)
    x = np.zeros(3)
    lo, hi = cfg.push_length_range
    for _ in range(3):
        u = mppi.step(x, [0.5, -0.2, 1.0])
        for a in (u[None], mppi.action_sequence, mppi.last_actions.reshape(-1, 3)):
            assert np.all(np.abs(a[:, 1]) <= cfg.max_push_angle + 1e-6)
            assert np.all((a[:, 2] >= lo - 1e-7) & (a[:, 2] <= hi + 1e-7))
        # the sequence (and what is sent) keeps s on the outline's [0, 4)
        for a in (u[None], mppi.action_sequence):
            assert np.all((a[:, 0] >= 0.0) & (a[:, 0] < 4.0))


def test_same_seed_same_actions_and_reset_reproduces():
    model = FieldPushModel()
    cfg = dict(num_samples=30, decay_steps=3)

    def episode(mppi):
        x, acts = np.array([0.0, 0.0, 0.0]), []
        for _ in range(5):
            u = mppi.step(x, [0.3, 0.1, 0.5])
            acts.append(u)
            x = model.predict_numpy(x[None], u[None]).mean[0]
        return np.array(acts)

    a = MPPI(model, MPPIConfig(seed=11, **cfg))
    b = MPPI(model, MPPIConfig(seed=11, **cfg))
    c = MPPI(model, MPPIConfig(seed=12, **cfg))
    first = episode(a)
    np.testing.assert_array_equal(first, episode(b))
    assert not np.allclose(first, episode(c))
    a.reset(seed=11)
    assert a.push_count == 0
    np.testing.assert_array_equal(first, episode(a))
    g = torch.Generator().manual_seed(11)
    np.testing.assert_array_equal(first, episode(MPPI(model, MPPIConfig(seed=99, **cfg),
                                                      generator=g)))


def test_uses_the_lean_path_when_the_model_has_one():
    class LeanOnly(FieldPushModel):
        def predict(self, states, actions):
            raise AssertionError("predict() should not be called")

    u = MPPI(LeanOnly(), MPPIConfig(num_samples=8, decay_steps=0)).step([0, 0, 0], [0.2, 0, 0])
    assert np.isfinite(u).all()

    class PredictOnly(ForwardModel):
        inner = FieldPushModel()

        def predict(self, states, actions):
            return self.inner.predict(states, actions)

    u2 = MPPI(PredictOnly(), MPPIConfig(num_samples=8, decay_steps=0)).step([0, 0, 0],
                                                                           [0.2, 0, 0])
    np.testing.assert_allclose(u2, u, atol=1e-6)


def test_refuses_bad_states():
    mppi = MPPI(FieldPushModel(), MPPIConfig(num_samples=4))
    with pytest.raises(ValueError, match="state"):
        mppi.step([0.0, np.nan, 0.0], [0.1, 0.0, 0.0])
    with pytest.raises(ValueError, match="goal"):
        mppi.step([0.0, 0.0, 0.0], [0.1, 0.0])
    with pytest.raises(TypeError, match="generator"):
        MPPI(FieldPushModel(), generator=np.random.default_rng(0))


def test_exposes_rollouts_costs_and_chosen_uncertainty():
    model = FieldPushModel(blobs=[UncertaintyBlob((0.05, 0.0), 0.05, 0.05)])
    N, T = 16, 3
    mppi = MPPI(model, MPPIConfig(num_samples=N, horizon=T, decay_steps=2))
    x0 = np.array([0.0, 0.0, 0.0])
    u = mppi.step(x0, [0.3, 0.0, 0.0])
    assert mppi.last_rollouts.shape == (N, T + 1, 3)
    assert mppi.last_actions.shape == (N, T, 3)
    assert mppi.last_costs.shape == mppi.last_weights.shape == (N,)
    assert mppi.last_uncertainty.shape == (N, T)
    pred = model.predict_numpy(x0[None], u[None])
    direct = pred.uncertainty[0]
    assert mppi.chosen_uncertainty() == pytest.approx(direct, rel=1e-5)
    mean, sigma = mppi.chosen_prediction()
    np.testing.assert_allclose(mean, pred.mean[0], atol=1e-6)
    assert sigma == pytest.approx(direct, rel=1e-5) and np.linalg.norm(mean[:2]) > 0.01
    states, sig = mppi.planned_rollout()
    assert states.shape == (T + 1, 3) and sig.shape == (T,)
    np.testing.assert_allclose(states[0], x0)
    assert sig[0] == pytest.approx(direct, rel=1e-5)


def action_distance(a, b):
    """The planner's action distance, by hand: s round the outline, alpha, L / 5 cm."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    ds = (a[:, 0] - b[:, 0] + 2.0) % 4.0 - 2.0
    return np.sqrt(ds ** 2 + (a[:, 1] - b[:, 1]) ** 2 + ((a[:, 2] - b[:, 2]) / 0.05) ** 2)


def test_action_distance_goes_round_the_outline():
    from push_planner.mppi import action_distance as planner_distance
    a = torch.tensor([[3.95, 0.1, 0.05], [0.5, 0.0, 0.05]], dtype=torch.float64)
    b = torch.tensor([[0.05, 0.1, 0.05]], dtype=torch.float64)
    d = planner_distance(a, b).numpy()[:, 0]
    np.testing.assert_allclose(d, action_distance(a.numpy(), b.numpy()), atol=1e-12)
    assert d[0] == pytest.approx(0.1)          # across the 4/0 seam, not 3.9


def test_excluded_action_is_avoided():
    model = FieldPushModel()
    cfg = MPPIConfig(num_samples=60, decay_steps=3, seed=5, exclusion_radius=0.3)
    x0, goal = [0.0, 0.0, 0.0], [0.4, 0.0, 0.0]
    chosen = MPPI(model, cfg).step(x0, goal)
    mppi = MPPI(model, cfg)
    mppi.exclude_action(chosen)
    assert mppi.excluded_actions.shape == (1, 3)
    again = mppi.step(x0, goal)
    r = cfg.exclusion_radius
    assert action_distance(again, chosen)[0] >= r
    near = action_distance(mppi.last_actions[:, 0], chosen) < r
    assert near.any()  # the sampler did propose nearby actions ...
    np.testing.assert_array_equal(mppi.last_weights[near], 0.0)  # ... and they got no weight
    mppi.clear_excluded_actions()
    assert mppi.excluded_actions.shape == (0, 3)
    with pytest.raises(ValueError, match="excluded action"):
        mppi.exclude_action([1.0, 0.0])


def test_gamma_schedule():
    s = GammaSchedule(gamma=115.0, pushes=150)
    assert s(0) == 115.0 and s(149) == 115.0 and s(150) == 0.0
    assert GammaSchedule(2.0)(10 ** 6) == 2.0
    with pytest.raises(ValueError, match="pushes"):
        GammaSchedule(1.0, pushes=-1)
    with pytest.raises(ValueError, match="gamma"):
        GammaSchedule(-1.0)
    mppi = MPPI(FieldPushModel(), MPPIConfig(num_samples=4, decay_steps=0),
                gamma_schedule=GammaSchedule(5.0, pushes=2))
    seen = []
    for _ in range(4):
        seen.append(mppi.current_gamma())
        mppi.step([0, 0, 0], [0.2, 0, 0])
    assert seen == [5.0, 5.0, 0.0, 0.0]
    mppi.reset()
    assert mppi.current_gamma() == 5.0


@pytest.mark.parametrize("start", [(0.0, 0.0, 0.0), (0.5, 0.3, 1.0), (-0.3, 0.4, -2.5)])
def test_experiment_2_reaches_the_goal(start):
    """The paper's Experiment 2 settings push the box to the goal position and its yaw (within
    2 cm and 0.2 rad) within a budget of three times the straight-line number of longest
    pushes plus twenty: general pushes steer the yaw too (its weight in Q is 0.01, so the last
    tenths of a radian come after the position)."""
    model = FieldPushModel(rotation_gain=0.6)
    goal = np.array([0.2, -0.1, 0.5])
    dist = float(np.hypot(*(np.asarray(start[:2]) - goal[:2])))
    budget = 3 * math.ceil(dist / 0.07) + 20
    mppi = MPPI(model, MPPIConfig(seed=1))
    x = np.asarray(start, float)
    pushes = 0
    while pushes < budget:
        x = model.predict_numpy(x[None], mppi.step(x, goal)[None]).mean[0]
        pushes += 1
        if np.hypot(*(x[:2] - goal[:2])) < 0.02 and abs(wrap_angle(x[2] - goal[2])) < 0.2:
            break
    assert np.hypot(*(x[:2] - goal[:2])) < 0.02, (pushes, x)
    assert abs(wrap_angle(x[2] - goal[2])) < 0.2, (pushes, x)


def uncertain_world():
    """A blob of uncertainty on the straight line from (0, 0) to (0.6, 0)."""
    return FieldPushModel(base_sigma=0.002, blobs=[UncertaintyBlob((0.3, 0.0), 0.08, 0.05)])


@pytest.mark.parametrize("seed", [0, 1])
def test_uncertainty_penalty_avoids_the_blob_and_still_reaches_the_goal(seed):
    """Experiment 3's cost (Q = diag(0.5, 0.5, 0.5), h = 2, rho = 2, T = 2, gamma = 115 for 150
    pushes, pushes through the box centre) with N = 50, L = 3 instead of N = 10, L = 0, which
    makes the gamma = 0 run a clean straight line (with N = 10, L = 0 it wanders; see the next
    test)."""
    model = uncertain_world()
    start, goal = (0.0, 0.0, 0.0), np.array([0.6, 0.0, 0.0])
    runs = {}
    for gamma in (0.0, 115.0):
        cfg = mppi_preset("experiment3", num_samples=50, decay_steps=3, seed=seed)
        mppi = MPPI(model, cfg, gamma_schedule=GammaSchedule(gamma, pushes=150))
        runs[gamma] = run_closed_loop(model, mppi, start, goal, budget=300, tol=PUSH)
    (p0, s0, _), (p1, s1, _) = runs[0.0], runs[115.0]
    for p in (p0, p1):
        assert np.hypot(*(p[-1, :2] - goal[:2])) < PUSH
    assert s1 < 0.5 * s0
    peak = model.blobs[0].peak * math.sqrt(3)

    def closest(p):
        return np.hypot(p[:, 0] - 0.3, p[:, 1]).min()
    assert closest(p1) > closest(p0) + model.blobs[0].width  # it went around
    assert s0 > peak  # sanity: the straight run did cross the blob


def test_experiment_3_exact_settings_lower_uncertainty_on_average():
    """N = 10, L = 0 and pushes through the centre as in the paper: single runs are noisy, the
    mean over seeds is lower."""
    model = uncertain_world()
    start, goal = (0.0, 0.0, 0.0), np.array([0.6, 0.0, 0.0])
    summed = {0.0: [], 115.0: []}
    for seed in range(6):
        for gamma in summed:
            mppi = MPPI(model, mppi_preset("experiment3", seed=seed),
                        gamma_schedule=GammaSchedule(gamma, pushes=150))
            path, s, _ = run_closed_loop(model, mppi, start, goal, budget=400, tol=PUSH)
            assert np.hypot(*(path[-1, :2] - goal[:2])) < PUSH
            summed[gamma].append(s)
    assert np.mean(summed[115.0]) < 0.8 * np.mean(summed[0.0])


def test_normalised_weights_keep_their_contrast_near_the_goal():
    """Experiment 2 near the goal: the plain softmax's best-to-worst weight ratio is
    exp(spread / h), close to 1; the normalised form's is exp(h) at any cost scale."""
    goal = (0.2, -0.1, 0.5)
    ratios = {}
    for mode in ("normalised", "softmax"):
        mppi = MPPI(FieldPushModel(), MPPIConfig(temperature_mode=mode))
        mppi.step((0.15, -0.05, 0.0), goal)
        w, S = mppi.last_weights, mppi.last_costs
        ratios[mode] = (w.max() / w.min(), S.max() - S.min())
    assert ratios["normalised"][0] == pytest.approx(math.e, rel=1e-4)
    ratio, spread = ratios["softmax"]
    assert ratio == pytest.approx(math.exp(spread), rel=1e-4)
    assert ratio < 1.1


def test_softmax_mode_with_a_huge_temperature_gives_uniform_weights():
    mppi = MPPI(FieldPushModel(), MPPIConfig(temperature_mode="softmax", temperature=1e9,
                                                num_samples=10, decay_steps=0))
    mppi.step([0, 0, 0], [0.3, 0, 0])
    np.testing.assert_allclose(mppi.last_weights, 0.1, rtol=1e-4)


def test_centre_contact_mode_plans_only_through_centre_pushes():
    """contact_mode 'centre': every sampled action and every action sent pushes through the box
    centre from its contact point, the box never turns, and the planner still reaches the goal
    position on the field model."""
    half = (0.08, 0.05)
    model = FieldPushModel()
    mppi = MPPI(model, MPPIConfig(contact_mode="centre", box_half_extents=half,
                                  seed=3))
    state, goal = np.array([0.0, 0.0, 0.0]), np.array([0.30, 0.15, 0.0])
    for _ in range(12):
        a = mppi.step(state, goal)
        np.testing.assert_allclose(a[1], centre_angle([a[0]], half)[0], atol=1e-5)
        v = mppi.last_actions.reshape(-1, 3)
        np.testing.assert_allclose(v[:, 1], centre_angle(v[:, 0], half), atol=1e-5)
        state = model.predict_numpy(state[None], a[None]).mean[0]
        assert abs(state[2]) < 1e-5
    assert np.hypot(*(state[:2] - goal[:2])) < 0.05
    with pytest.raises(ValueError, match="contact_mode"):
        MPPIConfig(contact_mode="edge")
    with pytest.raises(ValueError, match="box_half_extents"):
        MPPIConfig(box_half_extents=(0.08, -0.05))


def test_set_config_keeps_the_sequence_and_resizes_it():
    mppi = MPPI(FieldPushModel(), MPPIConfig(horizon=3, num_samples=10, decay_steps=1))
    mppi.plan([0, 0, 0], [0.3, 0.2, 0])
    before = mppi.action_sequence
    mppi.set_config(MPPIConfig(horizon=5, num_samples=20, decay_steps=1))
    after = mppi.action_sequence
    np.testing.assert_allclose(after[:3], before, atol=1e-6)
    np.testing.assert_allclose(after[3:], np.broadcast_to(MPPIConfig().u_init, (2, 3)))
    assert np.isfinite(mppi.step([0, 0, 0], [0.3, 0.2, 0])).all()
    assert mppi.last_actions.shape == (20, 5, 3)


def test_set_config_to_an_equal_config_keeps_the_warm_start():
    """What mppi_node does on a parameter change: the next step continues from the shifted
    sequence, the push count and the exclusions, as if set_config had not been called."""
    model = FieldPushModel()
    cfg = MPPIConfig(horizon=3, num_samples=20, decay_steps=2, exclusion_radius=0.05)
    a, b = MPPI(model, cfg), MPPI(model, cfg)
    for m in (a, b):
        m.exclude_action([1.5, 0.0, 0.05])
        m.step([0, 0, 0], [0.3, 0.2, 0])
    b.set_config(MPPIConfig(horizon=3, num_samples=20, decay_steps=2, exclusion_radius=0.05))
    assert b.push_count == 1 and b.excluded_actions.shape == (1, 3)
    np.testing.assert_array_equal(b.action_sequence, a.action_sequence)
    np.testing.assert_array_equal(b.step([0.05, 0, 0], [0.3, 0.2, 0]),
                                  a.step([0.05, 0, 0], [0.3, 0.2, 0]))


def test_a_hazard_on_the_straight_line_is_passed_round_and_the_goal_reached():
    """With a hole across the lower part of the straight line (MPPIConfig.hazards), no pose
    of the executed path has its centre in it and the goal is still reached; without it, the
    same planner's path crosses that rectangle."""
    model = FieldPushModel()
    start, goal = (0.0, 0.0, 0.0), np.array([0.4, 0.0, 0.0])
    hole = (0.15, 0.25, -0.3, 0.02)

    def inside(p):
        return (p[:, 0] >= hole[0]) & (p[:, 0] <= hole[1]) & (p[:, 1] >= hole[2]) & \
            (p[:, 1] <= hole[3])
    paths = {}
    for hazards in ((), hole):
        mppi = MPPI(model, MPPIConfig(seed=0, hazards=hazards))
        paths[hazards], _, _ = run_closed_loop(model, mppi, start, goal, budget=60, tol=0.02)
    assert inside(paths[()]).any()
    assert not inside(paths[hole]).any()
    assert np.hypot(*(paths[hole][-1, :2] - goal[:2])) < 0.02
