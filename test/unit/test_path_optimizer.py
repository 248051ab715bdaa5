"""Algorithm 2 (low-uncertainty path) and the bilinear heat map."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from push_models.field import FieldPushModel, UncertaintyBlob
from push_planner.config import PathOptimizerConfig
from push_planner.path_optimizer import (
    Heatmap,
    heatmap_from_model,
    optimise_path,
    path_costs,
    weights,
)

LO, HI = (-0.5, -0.6), (1.0, 0.6)
START, GOAL = (0.0, 0.0), (0.6, 0.0)
BASE, PEAK, CENTER, WIDTH = 0.002, 0.05, (0.3, 0.0), 0.1


def blob(xy):
    xy = np.asarray(xy, float)
    d2 = (xy[..., 0] - CENTER[0]) ** 2 + (xy[..., 1] - CENTER[1]) ** 2
    return BASE + PEAK * np.exp(-d2 / (2 * WIDTH ** 2))


def weak_blob(xy):
    """A blob only 0.5x the floor above it (peak 1.5x the floor)."""
    xy = np.asarray(xy, float)
    d2 = (xy[..., 0] - CENTER[0]) ** 2 + (xy[..., 1] - CENTER[1]) ** 2
    return BASE + 0.5 * BASE * np.exp(-d2 / (2 * WIDTH ** 2))


def blob_map(outside="edge"):
    return Heatmap.from_function(blob, np.linspace(LO[0], HI[0], 61),
                                 np.linspace(LO[1], HI[1], 49), outside=outside)


def mean_sigma_along(waypoints, sigma, per_segment=50):
    """The mean of sigma along the polyline, sampled finely (an independent check)."""
    a, b = waypoints[:-1], waypoints[1:]
    f = np.linspace(0.0, 1.0, per_segment, endpoint=False)
    pts = a[:, None] + f[None, :, None] * (b - a)[:, None]
    lengths = np.linalg.norm(b - a, axis=1)
    return float((sigma(pts).mean(1) * lengths).sum() / lengths.sum())


# --- heat map ---------------------------------------------------------------------------------
def test_bilinear_lookup_hand_computed():
    grid = np.array([[0.0, 1.0], [2.0, 4.0]])           # rows y = 0, 1; columns x = 0, 2
    hm = Heatmap(grid, xs=[0.0, 2.0], ys=[0.0, 1.0])
    assert hm([0.0, 0.0]) == 0.0 and hm([2.0, 1.0]) == 4.0
    assert hm([1.0, 0.0]) == pytest.approx(0.5)          # half-way along x at y = 0
    assert hm([1.0, 0.5]) == pytest.approx((0 + 1 + 2 + 4) / 4)
    assert hm([0.5, 0.25]) == pytest.approx(0.75 * 0.75 * 0 + 0.25 * 0.75 * 1
                                            + 0.75 * 0.25 * 2 + 0.25 * 0.25 * 4)
    # outside: the border value (edge) or +inf
    assert hm([5.0, 0.5]) == pytest.approx(hm([2.0, 0.5]))
    assert hm([-1.0, -1.0]) == 0.0
    inf_map = Heatmap(grid, [0.0, 2.0], [0.0, 1.0], outside="inf")
    assert np.isinf(inf_map([5.0, 0.5])) and inf_map([1.0, 0.5]) == pytest.approx(1.75)
    assert hm(np.zeros((4, 5, 2))).shape == (4, 5)


@settings(max_examples=40, deadline=None)
@given(st.floats(-2, 2), st.floats(-2, 2), st.floats(-1, 1),
       st.lists(st.tuples(st.floats(-1, 3), st.floats(-2, 1)), min_size=1, max_size=8))
def test_bilinear_is_exact_for_linear_functions(a, b, c, points):
    xs, ys = np.array([-1.0, 0.2, 0.5, 3.0]), np.array([-2.0, -0.5, 1.0])
    hm = Heatmap.from_function(lambda p: a * p[..., 0] + b * p[..., 1] + c, xs, ys)
    p = np.array(points)
    np.testing.assert_allclose(hm(p), a * p[:, 0] + b * p[:, 1] + c, atol=1e-9)


@pytest.mark.parametrize("kwargs,match", [
    (dict(grid=np.zeros((2, 3)), xs=[0, 1], ys=[0, 1]), "grid"),
    (dict(grid=np.zeros((2, 2)), xs=[0, 0], ys=[0, 1]), "increasing"),
    (dict(grid=np.zeros((1, 2)), xs=[0, 1], ys=[0]), "at least 2"),
    (dict(grid=np.full((2, 2), np.nan), xs=[0, 1], ys=[0, 1]), "finite"),
    (dict(grid=np.zeros((2, 2)), xs=[0, 1], ys=[0, 1], outside="wrap"), "outside")])
def test_heatmap_refuses_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Heatmap(**kwargs)


def test_heatmap_from_model_finds_the_blob():
    model = FieldPushModel(base_sigma=BASE, blobs=[UncertaintyBlob(CENTER, WIDTH, PEAK)])
    hm = heatmap_from_model(model, (-0.05, 0.65, -0.35, 0.35), cell_size=0.1, num_actions=16)
    assert hm.grid.shape == (7, 7)
    np.testing.assert_allclose(hm.xs, np.linspace(0.0, 0.6, 7))
    j, i = np.unravel_index(np.argmax(hm.grid), hm.grid.shape)
    assert (hm.xs[i], hm.ys[j]) == pytest.approx(CENTER)
    # the model's field is sqrt(3) * (base + blob) at the push midpoint, 2.5 cm from the state
    assert hm.grid.min() == pytest.approx(np.sqrt(3) * BASE, rel=0.5)
    assert hm.grid.max() < np.sqrt(3) * (BASE + PEAK)


class _NaNModel(FieldPushModel):
    """The analytic model with its uncertainty NaN at x > ``cut`` (or everywhere)."""

    def __init__(self, cut=-np.inf, **kw):
        super().__init__(**kw)
        self.cut = cut

    def predict(self, states, actions):
        p = super().predict(states, actions)
        bad = states[:, 0] > self.cut
        p.uncertainty[bad] = float("nan")
        return p


def test_heatmap_from_model_fills_unknown_cells_and_refuses_an_empty_map():
    hm = heatmap_from_model(_NaNModel(cut=0.3, base_sigma=BASE), (0.0, 0.6, 0.0, 0.2),
                            cell_size=0.1, num_actions=4)
    assert np.isfinite(hm.grid).all()
    np.testing.assert_allclose(hm.grid[:, hm.xs > 0.3], hm.grid[:, hm.xs < 0.3].max())
    with pytest.raises(ValueError, match="no finite cell"):
        heatmap_from_model(_NaNModel(base_sigma=BASE), (0.0, 0.6, 0.0, 0.2), cell_size=0.1)


# --- weights and costs -----------------------------------------------------------------------
def test_weights_use_the_configs_temperature_and_drop_non_finite_costs():
    S = np.array([1.0, np.inf, 2.0, np.nan])
    e = np.array([1.0, 0.0, np.exp(-10.0), 0.0])                       # normalised, h = 10
    np.testing.assert_allclose(weights(S, PathOptimizerConfig()), e / e.sum(), rtol=1e-12)
    soft = PathOptimizerConfig(temperature=0.5, temperature_mode="softmax")
    e = np.array([1.0, 0.0, np.exp(-2.0), 0.0])
    np.testing.assert_allclose(weights(S, soft), e / e.sum(), rtol=1e-12)
    # per waypoint (cost_to_go): one set of samples per column; a column with no finite cost
    # gets no weight, so its waypoint does not move
    cols = np.array([[0.0, np.inf], [1.0, np.inf]])
    w = weights(cols[:, ::-1], PathOptimizerConfig())                    # a non-contiguous view
    np.testing.assert_array_equal(w[:, 0], [0.0, 0.0])
    np.testing.assert_allclose(w[:, 1], np.array([1.0, np.exp(-10.0)]) / (1 + np.exp(-10.0)))


def test_path_costs_hand_computed():
    """Three waypoints on a sigma field of x: (alpha / P) sum sigma + the second difference."""
    path = np.array([[0.0, 0.0], [0.5, 0.2], [1.0, 0.0]])
    cfg = PathOptimizerConfig(alpha=2.0, smoothness_weight=3.0)

    def sigma(p):
        return np.asarray(p)[..., 0]
    dd2 = 0.0 ** 2 + (-0.4) ** 2                                        # x_2 - 2 x_1 + x_0
    per_wp = [2.0 / 3 * 0.0, 2.0 / 3 * 0.5 + 3.0 * dd2, 2.0 / 3 * 1.0]
    np.testing.assert_allclose(path_costs(path, sigma, cfg, per_waypoint=True), per_wp)
    assert float(path_costs(path, sigma, cfg)) == pytest.approx(sum(per_wp))
    # densify = 1 checks each segment's midpoint too: P = 5 points; "sum" drops the 1 / P
    dense = PathOptimizerConfig(alpha=2.0, densify=1, cost_scaling="sum")
    assert float(path_costs(path, sigma, dense)) == pytest.approx(2.0 * (0 + 0.25 + 0.5 + 0.75
                                                                         + 1.0))
    batch = np.stack([path, path * 2.0])                                 # [N = 2, T, 2]
    np.testing.assert_allclose(path_costs(batch, sigma, cfg),
                               [path_costs(p, sigma, cfg) for p in batch])


def test_length_scaling_is_the_integral_of_sigma_along_the_path():
    """cost_scaling="length": each checked point weighs its share of its segment's length (the
    goal none), so on a flat map a path costs sigma times its length: a detour costs more,
    where the paper's scales charge it nothing."""
    path = np.array([[0.0, 0.0], [0.5, 0.2], [1.0, 0.0]])
    seg = np.hypot(0.5, 0.2)

    def sigma(p):
        return np.asarray(p)[..., 0]
    cfg = PathOptimizerConfig(alpha=2.0, densify=1, cost_scaling="length")
    hand = 2.0 * (seg / 2 * (0.0 + 0.25) + seg / 2 * (0.5 + 0.75))
    assert float(path_costs(path, sigma, cfg)) == pytest.approx(hand)

    def flat(p):
        return np.full(np.shape(p)[:-1], 0.004)
    straight = np.linspace([0.0, 0.0], [1.0, 0.0], 3)
    costs = {k: [float(path_costs(q, flat, PathOptimizerConfig(cost_scaling=k)))
                 for q in (straight, path)] for k in ("mean", "length")}
    assert costs["mean"][0] == pytest.approx(costs["mean"][1])           # a detour is free
    assert costs["length"][0] == pytest.approx(0.004 * 1.0)
    assert costs["length"][1] == pytest.approx(0.004 * 2 * seg)          # it costs its length

    var = PathOptimizerConfig(alpha=2.0, densify=1, cost_scaling="variance")
    hand = 2.0 * (seg / 2 * (0.0 + 0.25 ** 2) + seg / 2 * (0.5 ** 2 + 0.75 ** 2))
    assert float(path_costs(path, sigma, var)) == pytest.approx(hand)
    assert float(path_costs(path, flat, PathOptimizerConfig(cost_scaling="variance"))) == \
        pytest.approx(0.004 ** 2 * 2 * seg)


def test_with_the_length_in_the_cost_a_path_detours_only_where_it_pays():
    """A strong blob: both scales go round it, the length's on a shorter way; a weak blob
    (peak 0.5 x the floor): the paper's scale still goes round, the length's keeps close to
    the straight line, its own cost never above the line's."""
    cfg = dict(x_min=LO, x_max=HI, num_waypoints=20, max_iterations=200, patience=10)

    def length(wp):
        return float(np.linalg.norm(np.diff(wp, axis=0), axis=1).sum())

    weak = weak_blob
    weak_map = Heatmap.from_function(weak, np.linspace(LO[0], HI[0], 61),
                                     np.linspace(LO[1], HI[1], 49))
    out = {}
    for name, hm in (("strong", blob_map()), ("weak", weak_map)):
        for scaling in ("mean", "length"):
            r = optimise_path(START, GOAL, hm, PathOptimizerConfig(cost_scaling=scaling, **cfg),
                              np.random.default_rng(0))
            assert r.best_cost <= r.initial_cost
            out[name, scaling] = r.best_waypoints
    strong_m, strong_l = out["strong", "mean"], out["strong", "length"]
    assert mean_sigma_along(strong_l, blob) < 0.5 * mean_sigma_along(np.array([START, GOAL]),
                                                                     blob)
    assert length(strong_l) < length(strong_m)
    assert length(out["weak", "mean"]) > 1.3 * 0.6                      # round the weak blob
    assert length(out["weak", "length"]) < 1.1 * 0.6                    # straight on


def test_with_sigma_squared_in_the_cost_a_weak_blob_is_skirted():
    """cost_scaling="variance" weighs a blob 1.5x the floor 2.25x per metre: the path bends
    off it where the length's goes straight through, and keeps far shorter than the paper's
    way round; its mean sigma-hat along the way is below the length's, its own cost never
    above the straight line's."""
    cfg = dict(x_min=LO, x_max=HI, num_waypoints=20, max_iterations=200, patience=10)

    weak = weak_blob
    hm = Heatmap.from_function(weak, np.linspace(LO[0], HI[0], 61),
                               np.linspace(LO[1], HI[1], 49))
    out = {}
    for scaling, eps in (("mean", 1e-6), ("length", 1e-6), ("variance", 1e-6 * BASE)):
        r = optimise_path(START, GOAL, hm, PathOptimizerConfig(cost_scaling=scaling,
                                                               epsilon=eps, **cfg),
                          np.random.default_rng(0))
        assert r.best_cost <= r.initial_cost
        out[scaling] = r.best_waypoints
    lengths = {k: float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum()) for k, w in out.items()}
    assert lengths["variance"] > 1.1 * 0.6 > lengths["length"]
    assert lengths["variance"] < 0.8 * lengths["mean"]
    assert mean_sigma_along(out["variance"], weak) < mean_sigma_along(out["length"], weak)


# --- Algorithm 2 ------------------------------------------------------------------------------
def check_path(result, cfg):
    wp = result.waypoints
    assert wp.shape == (cfg.num_waypoints, 2)
    np.testing.assert_array_equal(wp[0], START)
    np.testing.assert_array_equal(wp[-1], GOAL)
    assert np.all(wp >= np.array(cfg.x_min)) and np.all(wp <= np.array(cfg.x_max))
    assert len(result.cost_history) == result.iterations + 1


def test_straight_line_cost_is_the_first_history_entry():
    cfg = PathOptimizerConfig(x_min=LO, x_max=HI, num_waypoints=11, max_iterations=0)
    r = optimise_path(START, GOAL, blob_map(), cfg, np.random.default_rng(0))
    line = np.linspace(START, GOAL, 11)
    assert r.initial_cost == pytest.approx(blob_map()(line).sum() / 11)  # alpha / T sum
    assert r.iterations == 0 and not r.converged
    np.testing.assert_allclose(r.waypoints, line)
    s = optimise_path(START, GOAL, blob_map(),
                      PathOptimizerConfig(x_min=LO, x_max=HI, num_waypoints=11, alpha=3.0,
                                          cost_scaling="sum", max_iterations=0))
    assert s.initial_cost == pytest.approx(3.0 * blob_map()(line).sum())


@pytest.mark.parametrize("weighting", ["path", "cost_to_go"])
def test_lowers_uncertainty_keeps_ends_and_bounds(weighting):
    cfg = PathOptimizerConfig(x_min=LO, x_max=HI, weighting=weighting)
    r = optimise_path(START, GOAL, blob_map(), cfg, np.random.default_rng(0))
    check_path(r, cfg)
    assert r.converged
    # the waypoints' uncertainty: from about the blob's mean along the line down to the floor
    assert r.cost < 0.25 * r.initial_cost
    assert r.cost == pytest.approx(float(path_costs(r.waypoints, blob_map(), cfg)))
    assert blob(r.waypoints).max() < BASE + 0.5 * PEAK


def test_densified_check_lowers_the_uncertainty_along_the_segments():
    """With densify the path, not just its waypoints, leaves the blob (checked independently,
    50 points per segment); smoothness keeps the path from zig-zagging across it."""
    cfg = PathOptimizerConfig(x_min=LO, x_max=HI, densify=4, smoothness_weight=0.01,
                              max_iterations=400)
    r = optimise_path(START, GOAL, blob_map(), cfg, np.random.default_rng(1))
    check_path(r, cfg)
    line = np.linspace(START, GOAL, cfg.num_waypoints)
    assert mean_sigma_along(r.best_waypoints, blob) < 0.5 * mean_sigma_along(line, blob)


def test_smoothness_term_makes_the_path_smoother():
    def roughness(wp):
        return float((np.diff(wp, 2, axis=0) ** 2).sum())
    plain = optimise_path(START, GOAL, blob_map(),
                          PathOptimizerConfig(x_min=LO, x_max=HI, ordered=False),
                          np.random.default_rng(0))
    smooth = optimise_path(START, GOAL, blob_map(),
                           PathOptimizerConfig(x_min=LO, x_max=HI, smoothness_weight=0.01,
                                               weighting="cost_to_go", ordered=False),
                           np.random.default_rng(0))
    assert roughness(smooth.waypoints) < 0.1 * roughness(plain.waypoints)
    assert smooth.cost < smooth.initial_cost


def test_tight_bounds_are_respected():
    """A band of +-0.08 m around the straight line with noise of std 0.1 m: about 40 % of the
    sampled y are clipped; neither the samples' mean nor the path leaves the band. The paper's
    free waypoints (``ordered=False``)."""
    lo, hi = (-0.05, -0.08), (0.65, 0.08)
    cfg = PathOptimizerConfig(x_min=lo, x_max=hi, noise_std=0.1, epsilon=0.0, max_iterations=200,
                              ordered=False)
    r = optimise_path(START, GOAL, blob, cfg, np.random.default_rng(2))
    check_path(r, cfg)
    assert r.cost < 0.5 * r.initial_cost
    # without smoothness the waypoints escape the blob by sliding along the band to its ends
    assert not np.any(np.abs(r.waypoints[:, 0] - CENTER[0]) < WIDTH)


def test_stops_on_cost_change_or_at_the_cap():
    flat = Heatmap(np.full((3, 3), 0.01), [-1, 0, 1], [-1, 0, 1])
    cfg = PathOptimizerConfig(x_min=LO, x_max=HI, epsilon=1e-9)
    r = optimise_path(START, GOAL, flat, cfg, np.random.default_rng(0))
    assert r.converged and r.iterations == 1       # nothing to gain: |S_prev - S| = 0 < eps
    r = optimise_path(START, GOAL, blob_map(),
                      PathOptimizerConfig(x_min=LO, x_max=HI, epsilon=0.0, max_iterations=7),
                      np.random.default_rng(0))
    assert not r.converged and r.iterations == 7 and len(r.cost_history) == 8
    r = optimise_path(START, GOAL, flat, PathOptimizerConfig(x_min=LO, x_max=HI, patience=3),
                      np.random.default_rng(0))
    assert r.converged and r.iterations == 3


def test_same_rng_same_path():
    cfg = PathOptimizerConfig(x_min=LO, x_max=HI, max_iterations=20)
    a = optimise_path(START, GOAL, blob_map(), cfg, np.random.default_rng(4))
    b = optimise_path(START, GOAL, blob_map(), cfg, np.random.default_rng(4))
    c = optimise_path(START, GOAL, blob_map(), cfg, np.random.default_rng(5))
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    assert not np.allclose(a.waypoints, c.waypoints)


def test_inf_outside_map_gets_no_weight():
    small = Heatmap.from_function(blob, np.linspace(-0.1, 0.7, 17), np.linspace(-0.3, 0.3, 13),
                                  outside="inf")
    cfg = PathOptimizerConfig(x_min=LO, x_max=HI, noise_std=0.1)
    r = optimise_path(START, GOAL, small, cfg, np.random.default_rng(0))
    assert np.isfinite(r.cost_history).all()
    assert np.all(np.abs(r.waypoints[:, 1]) <= 0.3) and np.all(r.waypoints[:, 0] >= -0.1)


@pytest.mark.parametrize("kwargs,match", [
    (dict(num_waypoints=2), "num_waypoints"), (dict(num_samples=0), "num_samples"),
    (dict(alpha=0.0), "alpha"), (dict(noise_std=-1.0), "noise_std"),
    (dict(epsilon=-1.0), "epsilon"), (dict(x_min=(0, 0), x_max=(0, 1)), "x_min"),
    (dict(weighting="local"), "weighting"), (dict(cost_scaling="max"), "cost_scaling"),
    (dict(temperature_mode="x"), "temperature_mode"), (dict(densify=-1), "densify"),
    (dict(smoothness_weight=float("inf")), "smoothness_weight")])
def test_config_refuses_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PathOptimizerConfig(**kwargs)


def test_refuses_ends_outside_bounds_and_bad_arguments():
    cfg = PathOptimizerConfig(x_min=LO, x_max=HI)
    with pytest.raises(ValueError, match="start_xy"):
        optimise_path((2.0, 0.0), GOAL, blob, cfg)
    with pytest.raises(ValueError, match="goal_xy"):
        optimise_path(START, (0.1, np.nan), blob, cfg)
    with pytest.raises(TypeError, match="rng"):
        optimise_path(START, GOAL, blob, cfg, rng=0)
    with pytest.raises(TypeError, match="sigma"):
        optimise_path(START, GOAL, np.zeros((3, 3)), cfg)


def test_on_a_flat_map_the_best_path_is_the_straight_line_the_last_may_have_wandered():
    """No gradient to follow: the noisy updates random-walk the waypoints, and only the
    smoothness term tells paths apart. The best path (what path_optimizer_node publishes)
    stays the straight line; the last iterate is worse."""
    flat = Heatmap(np.full((5, 5), 0.02), np.linspace(LO[0], HI[0], 5),
                   np.linspace(LO[1], HI[1], 5))
    cfg = PathOptimizerConfig(x_min=LO, x_max=HI, num_waypoints=12, smoothness_weight=1.0,
                              max_iterations=200, epsilon=0.0)
    start, goal = (LO[0] + 0.1, LO[1] + 0.1), (HI[0] - 0.1, HI[1] - 0.1)
    r = optimise_path(start, goal, flat, cfg, rng=np.random.default_rng(5))
    straight = np.linspace(start, goal, 12)
    assert r.cost > r.initial_cost                  # the last iterate wandered off
    assert r.best_cost == r.initial_cost
    np.testing.assert_allclose(r.best_waypoints, straight)


def _ordered_and_inside(wp, lo, hi):
    """Arc-length position of every waypoint increases; every waypoint is inside [lo, hi]."""
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    assert np.all(seg > 1e-6), seg                                     # no two on one spot
    assert np.all(wp >= np.asarray(lo) - 1e-12) and np.all(wp <= np.asarray(hi) + 1e-12)
    return seg


def test_ordered_path_goes_round_a_blob_of_a_model_evenly_spaced():
    """Algorithm 2 on an analytic world (push_models.field) with one uncertain blob between start
    and goal: the path is ordered from start to goal, inside the workspace, evenly spaced, goes
    round the blob and is cheaper than the straight line; the paper's free waypoints bunch."""
    model = FieldPushModel(base_sigma=0.002, blobs=[UncertaintyBlob((0.3, 0.0), 0.08, 0.05)])
    ws = (-0.1, 0.7, -0.35, 0.35)
    hm = heatmap_from_model(model, ws, 0.02, num_actions=16)
    lo, hi = (ws[0], ws[2]), (ws[1], ws[3])
    cfg = PathOptimizerConfig(x_min=lo, x_max=hi, num_waypoints=20, max_iterations=200)
    r = optimise_path(START, GOAL, hm, cfg, np.random.default_rng(0))
    wp = r.best_waypoints
    seg = _ordered_and_inside(wp, lo, hi)
    assert seg.max() < 1.5 * seg.min(), seg                            # evenly spaced
    np.testing.assert_allclose(wp[[0, -1]], [START, GOAL])
    # every waypoint moves on towards the goal (along the start-goal line, here x)
    assert np.all(np.diff(wp[:, 0]) >= -1e-9), wp
    assert r.best_cost < 0.5 * r.initial_cost
    assert np.min(np.hypot(wp[:, 0] - 0.3, wp[:, 1])) > 0.08            # round the blob
    free = optimise_path(START, GOAL, hm, PathOptimizerConfig(
        x_min=lo, x_max=hi, num_waypoints=20, max_iterations=200, ordered=False),
        np.random.default_rng(0)).best_waypoints
    free_seg = np.linalg.norm(np.diff(free, axis=0), axis=1)
    assert free_seg.max() > 3 * free_seg.min()                         # bunched and gapped


def test_max_spacing_bounds_the_detour():
    lo, hi = LO, HI
    cfg = PathOptimizerConfig(x_min=lo, x_max=hi, num_waypoints=20, max_spacing=0.04,
                              max_iterations=200)
    r = optimise_path(START, GOAL, blob_map(), cfg, np.random.default_rng(0))
    seg = _ordered_and_inside(r.best_waypoints, lo, hi)
    assert seg.max() <= 0.04 + 1e-9
    assert r.best_cost <= r.initial_cost
    free = optimise_path(START, GOAL, blob_map(), PathOptimizerConfig(
        x_min=lo, x_max=hi, num_waypoints=20, max_iterations=200), np.random.default_rng(0))
    length = np.linalg.norm(np.diff(free.best_waypoints, axis=0), axis=1).sum()
    assert length > 19 * 0.04                                          # the limit mattered
    with pytest.raises(ValueError, match="max_spacing"):
        optimise_path(START, GOAL, blob_map(), PathOptimizerConfig(
            x_min=lo, x_max=hi, num_waypoints=5, max_spacing=0.1), np.random.default_rng(0))


def _densified(wp, per_segment=20):
    a, b = wp[:-1], wp[1:]
    f = np.linspace(0.0, 1.0, per_segment, endpoint=False)
    return (a[:, None] + f[None, :, None] * (b - a)[:, None]).reshape(-1, 2)


@pytest.mark.parametrize("settings_", [dict(), dict(densify=4, smoothness_weight=1.0)])
def test_the_path_goes_round_a_hazard_on_the_straight_line(settings_):
    """A hole across the straight line on a flat heat map (nothing else to avoid): without
    hazards the best path is the straight line, through the hole; told of the hole (grown by a
    margin) no point of the path, checked finely, lies in the hole, and the path stays ordered
    and inside the workspace."""
    flat = Heatmap(np.full((5, 5), 0.007), np.linspace(LO[0], HI[0], 5),
                   np.linspace(LO[1], HI[1], 5))
    hole = (0.25, 0.35, -0.06, 0.04)
    base = dict(x_min=LO, x_max=HI, num_waypoints=20, max_iterations=300, **settings_)
    blind = optimise_path(START, GOAL, flat, PathOptimizerConfig(**base),
                          np.random.default_rng(0)).best_waypoints
    rects = [hole]
    from push_planner.path_optimizer import in_rectangles
    assert in_rectangles(_densified(blind), rects).any()
    cfg = PathOptimizerConfig(**base, hazards=hole, hazard_margin=0.02)
    r = optimise_path(START, GOAL, flat, cfg, np.random.default_rng(0))
    wp = r.best_waypoints
    assert not in_rectangles(_densified(wp, 50), rects).any(), wp
    _ordered_and_inside(wp, LO, HI)
    np.testing.assert_allclose(wp[[0, -1]], [START, GOAL])
    assert r.best_cost < r.initial_cost        # the straight line pays for the hole
    # nothing charged when hazard_cost is 0
    off = PathOptimizerConfig(**base, hazards=hole, hazard_cost=0.0)
    assert path_costs(np.linspace(START, GOAL, 20), flat, off) == pytest.approx(
        path_costs(np.linspace(START, GOAL, 20), flat, PathOptimizerConfig(**base)))


@pytest.mark.parametrize("hazards,match", [((0.0, 0.1, 0.0),
                                            "4 numbers per rectangle"),
                                           ((0.1, 0.0, 0.0, 0.1), "hazard 0 must have")])
def test_config_refuses_malformed_hazards(hazards, match):
    with pytest.raises(ValueError, match=match):
        PathOptimizerConfig(x_min=LO, x_max=HI, hazards=hazards)


def test_a_patient_search_leaves_the_straight_line_that_one_calm_iteration_would_keep():
    """On a map with one uncertain square across the straight line, the samples round the start
    path barely change its cost at first: stopping after one calm iteration (patience 1, the
    default) keeps a path through the square for some seeds; the planar Algorithm 2 configs'
    patience goes round it for every seed."""
    import dataclasses
    from pathlib import Path

    import yaml
    xs, ys = np.linspace(-0.45, 0.45, 46), np.linspace(-0.35, 0.35, 36)
    square = Heatmap.from_function(
        lambda p: np.where((np.abs(p[..., 0]) < 0.16) & (np.abs(p[..., 1]) < 0.16), 0.010, 0.005),
        xs, ys)
    root = Path(__file__).resolve().parents[2]
    params = yaml.safe_load((root / "config" / "planar_alg2.yaml").read_text())
    patience = params["path_optimizer_node"]["ros__parameters"]["patience"]
    base = PathOptimizerConfig(num_waypoints=20, num_samples=30, x_min=(-0.45, -0.35),
                               x_max=(0.45, 0.35))

    def best(p, seed):
        r = optimise_path((-0.35, 0.02), (0.35, -0.01), square,
                          dataclasses.replace(base, patience=p), rng=np.random.default_rng(seed))
        return min(r.cost_history)

    hasty = [best(1, s) for s in range(5)]
    patient = [best(patience, s) for s in range(5)]
    assert max(hasty) > 0.006                       # some search stopped inside the square
    assert max(patient) < 0.0051, patient           # every one went round it (0.005 outside)


# --- the box's footprint (path_optimizer_node's `footprint`, not in the paper) -----------------
def test_dilated_spreads_every_cell_over_a_disk_of_the_radius():
    xs = ys = np.round(np.arange(21) * 0.01, 10)
    grid = np.zeros((21, 21))
    grid[10, 10], grid[0, 20] = 1.0, 0.5                   # the middle and a corner
    hm = Heatmap(grid, xs, ys)
    out = hm.dilated(0.035)
    j, i = np.mgrid[0:21, 0:21]
    near_middle = (i - 10) ** 2 + (j - 10) ** 2 <= 3.5 ** 2
    near_corner = (i - 20) ** 2 + j ** 2 <= 3.5 ** 2
    expected = np.where(near_middle, 1.0, np.where(near_corner, 0.5, 0.0))
    np.testing.assert_array_equal(out.grid, expected)
    assert near_middle.sum() == 37                          # the cells of a 3.5-cell disk
    assert (out.grid >= hm.grid).all() and out.outside == hm.outside
    np.testing.assert_array_equal(out.xs, hm.xs)
    np.testing.assert_array_equal(hm.dilated(0.0).grid, grid)
    np.testing.assert_array_equal(hm.dilated(0.009).grid, grid)   # under one cell: the same
    for bad in (-0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="footprint radius"):
            hm.dilated(bad)


def _distance_to_square(points, lo, hi):
    """Euclidean distance of points [..., 2] to the axis-aligned square [lo, hi]^2 (0 inside)."""
    d = np.maximum(np.maximum(lo - points, points - hi), 0.0)
    return np.linalg.norm(d, axis=-1)


def test_a_footprint_keeps_the_path_its_radius_off_uncertainty():
    """A square of high sigma-hat between start and goal: the path over the plain map goes
    round it close to its edge, over the map dilated by 10 cm it keeps about 10 cm off (the box's
    pads, not its centre, stay off the square)."""
    lo, hi = np.array([0.2, -0.1]), np.array([0.4, 0.1])

    def square(xy):
        xy = np.asarray(xy, float)
        inside = np.all((xy >= lo) & (xy <= hi), axis=-1)
        return np.where(inside, PEAK, BASE)
    plain = Heatmap.from_function(square, np.linspace(LO[0], HI[0], 76),
                                  np.linspace(LO[1], HI[1], 61))
    cfg = PathOptimizerConfig(x_min=LO, x_max=HI, densify=4, max_iterations=400, patience=10)
    gaps = {}
    for r in (0.0, 0.10):
        res = optimise_path(START, GOAL, plain.dilated(r), cfg, np.random.default_rng(3))
        check_path(res, cfg)
        w = res.best_waypoints
        f = np.linspace(0.0, 1.0, 50)
        pts = w[:-1, None] + f[None, :, None] * (w[1:] - w[:-1])[:, None]
        gaps[r] = float(_distance_to_square(pts, lo, hi).min())
    assert gaps[0.0] < 0.05, gaps
    assert gaps[0.10] > 0.07, gaps
