"""push_sim.collection: the collector's pure sampling and reset logic."""
from __future__ import annotations

import math

import numpy as np
import pytest

from push_sim.collection import CollectionConfig, CollectionPlan, inside, regions_from_flat


def plan(seed=0, **kw) -> CollectionPlan:
    return CollectionPlan(CollectionConfig(**kw), np.random.default_rng(seed))


def _corners(pose, size):
    a, b = size[0] / 2, size[1] / 2
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return [(pose[0] + c * x - s * y, pose[1] + s * x + c * y)
            for x, y in ((a, b), (-a, b), (-a, -b), (a, -b))]


def test_reset_poses_lie_in_the_start_region_on_the_table():
    p = plan(start_region=(0.55, 0.70, -0.40, -0.10))
    poses = np.array([p.reset_pose() for _ in range(500)])
    assert poses[:, 0].min() >= 0.55 and poses[:, 0].max() <= 0.70
    assert poses[:, 1].min() >= -0.40 and poses[:, 1].max() <= -0.10
    assert np.all(np.abs(poses[:, 2]) <= math.pi)
    assert all(inside(p.cfg.table, x, y)
               for pose in poses for x, y in _corners(pose, p.cfg.box_size))


def test_cover_evenly_and_avoid_regions():
    avoid = (0.60, 0.68, -0.30, -0.20)
    p = plan(cover_evenly=True, workspace=(0.5, 0.75, -0.45, -0.05), avoid=[avoid])
    poses = np.array([p.reset_pose() for _ in range(2000)])
    assert not any(inside(avoid, x, y) for x, y in poses[:, :2])
    # Even cover: every cell of a 5 x 5 grid over the workspace (except those inside the avoided
    # region) gets its share.
    h, _, _ = np.histogram2d(poses[:, 0], poses[:, 1], bins=5, range=[[0.5, 0.75], [-0.45, -0.05]])
    assert h.min() > 0 or np.count_nonzero(h == 0) <= 2
    assert np.sort(h.ravel())[3] > 0.4 * 2000 / 25


def test_actions_are_unit_uniform_and_feasible():
    p = plan(seed=1)
    pose = np.array([0.62, -0.25, 0.3])
    actions = np.array([p.next_action(pose) for _ in range(4000)])
    np.testing.assert_allclose(np.linalg.norm(actions[:, :2], axis=1), 1.0)
    assert actions[:, 2].min() >= 0 and actions[:, 2].max() <= 1
    angles = np.arctan2(actions[:, 1], actions[:, 0])
    counts, _ = np.histogram(angles, bins=8, range=(-np.pi, np.pi))
    assert counts.min() > 0.8 * 500 and counts.max() < 1.2 * 500  # all feasible: uniform
    contact, _ = np.histogram(actions[:, 2], bins=4, range=(0, 1))
    assert contact.min() > 0.85 * 1000


def test_near_the_edge_only_feasible_directions_and_uniform_among_them():
    p = plan(seed=2, workspace=(0.5, 0.75, -0.45, -0.05))
    pose = np.array([0.74, -0.25, 0.0])  # 1 cm from the +x edge: pushes along +x would leave
    actions = np.array([p.next_action(pose) for _ in range(3000)])
    ends = pose[:2] + 0.05 * actions[:, :2]
    assert all(inside(p.cfg.workspace, x, y) for x, y in ends)
    angles = np.arctan2(actions[:, 1], actions[:, 0])
    # cos(angle) <= 0.2 is the feasible set: |angle| >= acos(0.2); uniform inside it.
    assert np.all(np.cos(angles) <= 0.2 + 1e-9)
    counts, _ = np.histogram(np.abs(angles), bins=4, range=(math.acos(0.2), math.pi))
    assert counts.min() > 0.8 * counts.mean()


def test_pushes_that_would_end_in_an_avoided_region_are_not_chosen():
    avoid = (0.63, 0.70, -0.30, -0.20)
    p = plan(seed=3, avoid=[avoid])
    pose = np.array([0.61, -0.25, 0.0])
    for _ in range(500):
        a = p.next_action(pose)
        assert not inside(avoid, *(pose[:2] + 0.05 * a[:2]))
    # Every push from the middle of a 4 cm workspace would leave it: no feasible push.
    boxed_in = plan(workspace=(0.60, 0.64, -0.27, -0.23))
    assert boxed_in.next_action(np.array([0.62, -0.25, 0.0])) is None


def test_reset_reasons():
    p = plan(reset_every=3, avoid=[(0.6, 0.65, -0.3, -0.25)])
    inside_ws = np.array([0.58, -0.2, 0.0])
    assert p.reset_reason(inside_ws) is None
    assert p.reset_reason([0.9, -0.2, 0.0]) == "left_workspace"
    assert p.reset_reason([0.62, -0.27, 0.0]) == "in_avoided_region"
    assert p.reset_reason([float("nan"), 0.0, 0.0]) == "unknown_pose"
    for _ in range(3):
        assert p.record_result(True, 0) is None
    assert p.reset_reason(inside_ws) == "scheduled"
    p.reset_done("scheduled")
    assert p.reset_reason(inside_ws) is None
    assert p.record_result(False, 3) == "reach" and p.record_result(False, 4) == "reach"
    assert p.record_result(False, 5) == "box_off_table"
    assert p.record_result(False, 6) == "execution_failed"
    assert p.record_result(False, 1) is None
    assert p.record_timeout() == "timeout"
    s = p.stats
    assert s.successes == 3 and s.consecutive_failures == 6
    assert dict(s.failures) == {"ik_failed": 1, "out_of_workspace": 1, "box_off_table": 1,
                                "execution_failed": 1, "invalid_command": 1, "timeout": 1}
    assert "pushes 3/300 ok" in s.line(300, 60.0)


def test_seeded():
    a, b = plan(seed=7), plan(seed=7)
    for _ in range(20):
        pa, pb = a.reset_pose(), b.reset_pose()
        np.testing.assert_array_equal(pa, pb)
        np.testing.assert_array_equal(a.next_action(pa), b.next_action(pb))
    assert not np.array_equal(plan(seed=8).reset_pose(), plan(seed=7).reset_pose())


def test_bad_config_names_the_value():
    with pytest.raises(ValueError, match="start_region"):
        plan(start_region=(0.7, 0.6, -0.4, -0.1))
    with pytest.raises(ValueError, match="push_length"):
        plan(push_length=0.0)
    with pytest.raises(ValueError, match="4 numbers each"):
        regions_from_flat([0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="no reset pose possible"):
        plan(start_region=(0.55, 0.70, -0.40, -0.10), avoid=[(0.5, 0.75, -0.45, -0.05)])
    assert regions_from_flat([0.1, 0.2, 0.3, 0.4]) == [(0.1, 0.2, 0.3, 0.4)]


def test_paper_protocol_resets_to_the_start_pose_every_k():
    from push_common.world_config import world_config
    from push_sim.collection import protocol_config
    world = world_config("planar")
    p = CollectionPlan(protocol_config("paper", world, reset_every=4), np.random.default_rng(1))
    poses = np.array([p.reset_pose() for _ in range(200)])
    x0, y0, th0 = world.initial_box_pose
    assert np.all(np.abs(poses[:, 0] - x0) <= 0.01) and np.all(np.abs(poses[:, 1] - y0) <= 0.01)
    assert np.all(poses[:, 2] == th0)
    pose = poses[0]
    reasons = []
    for _ in range(9):
        reasons.append(p.reset_reason(pose))
        if reasons[-1]:
            p.reset_done(reasons[-1])
        p.record_result(True, 0)
    # No reset for the first 4 pushes, then a scheduled one before the 5th and the 9th.
    assert reasons == [None] * 4 + ["scheduled"] + [None] * 3 + ["scheduled"]


def test_even_protocol_and_unknown_protocol():
    from push_common.world_config import world_config
    from push_sim.collection import protocol_config
    cfg = protocol_config("even", world_config("planar"))
    assert cfg.cover_evenly and cfg.workspace == pytest.approx((-0.5, 0.5, -0.4, 0.4))
    with pytest.raises(ValueError, match="unknown protocol 'random'"):
        protocol_config("random")


def test_through_centre_contact_points_the_push_at_the_centre():
    from push_common.geometry import contact_point_box
    from push_sim.collection import centre_contact
    half = (0.08, 0.05)
    rng = np.random.default_rng(0)
    phi = rng.uniform(-np.pi, np.pi, 200)
    d = np.column_stack([np.cos(phi), np.sin(phi)])
    t = centre_contact(d, half)
    point, _ = contact_point_box(np.column_stack([d, t]), half)
    # The contact point lies on the line through the centre along the direction.
    cross = point[:, 0] * d[:, 1] - point[:, 1] * d[:, 0]
    assert np.allclose(cross, 0.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", point, d) < 0)   # behind the centre: the pushed face
    assert centre_contact([1.0, 0.0], half)[0] == pytest.approx(0.5)
    p = plan(through_centre=True)
    a = p.next_action(p.reset_pose())
    assert a[2] == pytest.approx(centre_contact(a[:2], half)[0])
