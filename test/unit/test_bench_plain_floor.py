"""bench/bench_plain_floor.py: its corner test, its deviation, the pushes it draws, its table."""
import math

import numpy as np
import pytest

from bench import bench_plain_floor as bpf


def test_corner_distance_is_the_fraction_of_the_face_to_the_nearer_corner():
    d = bpf.corner_distance([0.0, 0.05, 1.5, 2.97, 3.9, 4.02])
    assert d == pytest.approx([0.0, 0.05, 0.5, 0.03, 0.1, 0.02])


def test_random_actions_keep_clear_of_the_corners_when_asked():
    rng = np.random.default_rng(0)
    a = bpf.random_actions(rng, 400, clear=True)
    assert (bpf.corner_distance(a[:, 0]) >= bpf.CORNER_CLEAR).all()
    assert set(np.floor(a[:, 0]).astype(int)) == {0, 1, 2, 3}       # every face
    assert (np.abs(a[:, 1]) <= 1.22).all() and (a[:, 2] >= 0.01).all() and (a[:, 2] <= 0.07).all()
    b = bpf.random_actions(np.random.default_rng(0), 400, clear=False)
    assert (bpf.corner_distance(b[:, 0]) < bpf.CORNER_CLEAR).any()


def test_deviation_is_the_spread_of_one_push_in_the_zone_spread_bench_s_metric():
    # two outcomes 2 mm apart along x and 0.02 rad apart: sample sd sqrt(2) mm and sqrt(2) 0.01
    d = np.array([[0.010, 0.0, 0.10], [0.012, 0.0, 0.12]])
    pos, yaw, scalar = bpf.deviation(d, 0.1)
    assert pos == pytest.approx(math.sqrt(2) * 1e-3)
    assert yaw == pytest.approx(math.sqrt(2) * 0.01)
    assert scalar == pytest.approx(math.sqrt(2) * math.hypot(1e-3, 0.1 * 0.01))
    # x and y spread add in quadrature
    e = np.array([[0.0, 0.0, 0.0], [0.003, 0.004, 0.0]])
    assert bpf.deviation(e, 0.1)[0] == pytest.approx(math.sqrt(0.5) * 0.005)
    same = np.array([[0.01, 0.0, 0.1]] * 3)
    assert bpf.deviation(same, 0.1) == pytest.approx((0, 0, 0), abs=1e-12)


def test_quiet_settings_turn_the_noise_off_and_the_tiles_uniform():
    from push_common.world_config import world_config
    base = world_config("planar")
    for name in ("positions", "yaws"):
        w = bpf.setting_world(name, base)
        assert not w.noise.enabled and w.surface.tile_friction[0] == w.surface.tile_friction[1]
    assert bpf.setting_world("all", base) is base and bpf.setting_world("repeat", base) is base
    rng = np.random.default_rng(1)
    starts = np.array([bpf.setting_start("positions", rng, k) for k in range(20)])
    assert (np.abs(starts[:, 0]) >= bpf.X_RANGE[0]).all() and np.ptp(starts[:, 2]) == 0.0
    assert np.ptp(np.array([bpf.setting_start("yaws", rng, k) for k in range(5)])[:, 0]) == 0.0


def test_markdown_tables_the_settings_the_sweep_and_the_groups():
    floor = {n: {"pushes": 2, "failed": 0, "position": 0.001 * (k + 1), "yaw": 0.01,
                 "scalar": 0.002} for k, n in enumerate(bpf.SETTINGS)}
    out = {"world_seed": 3, "angle_length_scale": 0.1, "pushes": 2, "starts": 3,
           "floor": floor, "sweep": [{"yaw_deg": 0, "delta": [0.03, -0.005, -0.4]},
                                     {"yaw_deg": 45, "delta": None}],
           "model": "m.pt",
           "model_errors": {"pushes": 4, "groups": {
               "rest": {"n": 3, "rms_position": 0.003, "rms_yaw": 0.05, "rms_scalar": 0.006,
                        "sigma_hat": 0.007, "share": 0.4}}}}
    md = bpf.markdown(out)
    assert "| yaws | the world yaw (noise off, uniform tiles) | 3.00 | 0.57 | 2.00 |" in md
    assert "at yaw 0 deg" in md and "dx 30.0 mm" in md     # the failed push left out
    assert "| rest | 3 | 3.00 | 2.86 | 6.00 | 7.00 | 40% |" in md
    assert "Model m.pt on 4 random" in md
