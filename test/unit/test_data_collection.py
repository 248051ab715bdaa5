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


def _world_direction(pose, actions):
    """[N, 2] world-frame push directions of actions (s, alpha, L) from ``pose``."""
    from push_common.geometry import command_from_action, direction_to_world
    d = command_from_action(actions)["direction"]
    return direction_to_world(np.repeat(np.asarray(pose)[None], len(d), 0), d)


def test_pushes_are_uniform_over_faces_contacts_angles_and_lengths():
    p = plan(seed=1)
    pose = np.array([0.62, -0.25, 0.3])
    actions = np.array([p.next_action(pose) for _ in range(4000)])
    s, alpha, length = actions.T
    assert s.min() >= 0 and s.max() < 4
    faces, _ = np.histogram(s, bins=4, range=(0, 4))
    assert faces.min() > 0.85 * 1000 and faces.max() < 1.15 * 1000
    contact, _ = np.histogram(s % 1.0, bins=4, range=(0, 1))
    assert contact.min() > 0.85 * 1000
    assert np.abs(alpha).max() <= p.cfg.max_push_angle
    angles, _ = np.histogram(alpha, bins=4, range=(-p.cfg.max_push_angle, p.cfg.max_push_angle))
    assert angles.min() > 0.85 * 1000
    lo, hi = p.cfg.push_length_range
    assert length.min() >= lo and length.max() <= hi and (lo, hi) == (0.01, 0.07)
    lengths, _ = np.histogram(length, bins=4, range=(lo, hi))
    assert lengths.min() > 0.85 * 1000
    # a fixed length when the range is one value
    fixed = plan(seed=1, push_length_range=(0.05, 0.05))
    assert all(fixed.next_action(pose)[2] == 0.05 for _ in range(20))


def test_near_the_edge_only_feasible_pushes_and_uniform_among_them():
    p = plan(seed=2, workspace=(0.5, 0.75, -0.45, -0.05))
    pose = np.array([0.74, -0.25, 0.0])  # 1 cm from the +x edge: pushes along +x would leave
    actions = np.array([p.next_action(pose) for _ in range(3000)])
    d = _world_direction(pose, actions)
    ends = pose[:2] + actions[:, 2:3] * d
    assert all(inside(p.cfg.workspace, x, y) for x, y in ends)
    # a push ends inside iff L cos(direction) <= 0.01: rejection keeps the feasible ones
    assert np.all(actions[:, 2] * d[:, 0] <= 0.01 + 1e-9)
    assert np.mean(d[:, 0] > 0) > 0.05             # short pushes along +x still happen


def test_pushes_that_would_end_in_an_avoided_region_are_not_chosen():
    avoid = (0.63, 0.70, -0.30, -0.20)
    p = plan(seed=3, avoid=[avoid])
    pose = np.array([0.61, -0.25, 0.0])
    for _ in range(500):
        a = p.next_action(pose)
        assert not inside(avoid, *(pose[:2] + a[2] * _world_direction(pose, a[None])[0]))
    # Every push of at least 3 cm from the middle of a 4 cm workspace would leave it.
    boxed_in = plan(workspace=(0.60, 0.64, -0.27, -0.23), push_length_range=(0.03, 0.07))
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
    with pytest.raises(ValueError, match="push_length_range"):
        plan(push_length_range=(0.0, 0.05))
    with pytest.raises(ValueError, match="push_length_range"):
        plan(push_length_range=(0.06, 0.05))
    with pytest.raises(ValueError, match="max_push_angle"):
        plan(max_push_angle=1.6)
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


def test_through_centre_pushes_point_at_the_centre():
    from push_common.geometry import push_contact
    p = plan(through_centre=True)
    actions = np.array([p.next_action(p.reset_pose()) for _ in range(200)])
    c = push_contact(actions, (0.08, 0.05))
    point, d = c["point"], c["direction"]
    # The contact point lies on the line through the centre along the direction, behind it.
    cross = point[:, 0] * d[:, 1] - point[:, 1] * d[:, 0]
    assert np.allclose(cross, 0.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", point, d) < 0)
