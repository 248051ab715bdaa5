"""Unit tests of push_sim.world (pybullet, no ROS graph)."""
from dataclasses import replace

import numpy as np
import pytest

from push_common.geometry import paper_actions, state_delta_box
from push_common.world_config import NoiseConfig, Rectangle, SurfaceConfig, WorldConfig
from push_sim.kinematics import BaxterKinematics, plan_push
from push_sim.world import PushWorld

QUIET = WorldConfig(noise=NoiseConfig(enabled=False))


@pytest.fixture(scope="module")
def kin():
    k = BaxterKinematics()
    yield k
    k.close()


@pytest.fixture(scope="module")
def world():
    w = PushWorld(QUIET, seed=0)
    yield w
    w.close()


def push(world, kin, action, length=0.05):
    """Push ``action`` of the paper's form [px, py, a] (the face implied) ``length`` metres."""
    names = world.arm_joint_names("right")
    _, q, _ = world.joint_state(names)
    u = paper_actions([action], length, world.config.half_extents)[0]
    traj = plan_push(kin, world.box_pose(), u, q, world.config.box_size,
                     world.config.table_height)
    return world.run_trajectory(names, traj.times, traj.positions, settle_time=2.0)


def test_box_starts_and_rests_where_configured(world):
    world.reset_box(QUIET.initial_box_pose)
    before = world.box_pose()
    assert before == pytest.approx(QUIET.initial_box_pose, abs=1e-5)  # settling on 12 pads
    world.step(480)
    assert world.box_pose() == pytest.approx(before, abs=1e-6)
    assert world.box_on_table() and world.box_at_rest()
    z = world.box_pose_3d()[0][2]
    assert z == pytest.approx(QUIET.table_height + QUIET.box_size[2] / 2, abs=1e-3)


@pytest.mark.parametrize("pose", [[2.0, 0.0, 0.0], [0.38, -0.2, 0.0], [0.6, -0.78, 0.3],
                                  [float("nan"), 0.0, 0.0], [0.6, -0.2]])
def test_reset_box_refuses_off_table(world, pose):
    before = world.box_pose()
    with pytest.raises(ValueError):
        world.reset_box(pose)
    assert world.box_pose() == pytest.approx(before, abs=1e-9)


def test_trajectory_validation(world):
    right = world.arm_joint_names("right")
    q = np.array([QUIET.right_home])
    with pytest.raises(ValueError, match="unknown"):
        world.check_trajectory(["right_s9"] + right[1:], [1.0], q)
    with pytest.raises(ValueError, match="one arm"):
        world.check_trajectory(["left_s0"] + right[1:], [1.0], q)
    with pytest.raises(ValueError, match="increasing"):
        world.check_trajectory(right, [1.0, 1.0], np.vstack([q, q]))
    with pytest.raises(ValueError, match="outside"):
        bad = q.copy()
        bad[0, 3] = -1.0
        world.check_trajectory(right, [1.0], bad)
    with pytest.raises(ValueError, match="non-finite"):
        world.check_trajectory(right, [float("nan")], q)


def test_centre_push_translates_and_corner_push_rotates(world, kin):
    world.reset_box([0.62, -0.25, 0.0])
    before = world.box_pose()
    out = push(world, kin, [1.0, 0.0, 0.5])
    delta = state_delta_box(before, world.box_pose())[0]
    assert out.settled and out.box_on_table and out.final_error < 1e-3
    assert delta[0] > 0.045 and abs(delta[1]) < 0.005 and abs(delta[2]) < 0.02
    world.reset_box([0.62, -0.25, 0.0])
    push(world, kin, [1.0, 0.0, 0.0])  # contact (-a, +b) pushed along +x: clockwise
    assert state_delta_box([0.62, -0.25, 0.0], world.box_pose())[0, 2] < -0.1
    world.reset_box([0.62, -0.25, 0.0])
    push(world, kin, [1.0, 0.0, 1.0])  # contact (-a, -b): counter-clockwise
    assert state_delta_box([0.62, -0.25, 0.0], world.box_pose())[0, 2] > 0.1


def test_noise_off_is_nominal(world):
    before = world.surface.friction.copy()
    noise = world.begin_push()
    assert noise.table_jitter == 1.0 and noise.zone_cells_drawn == 0
    assert noise.pusher_box_friction == QUIET.pusher_box_friction
    assert noise.robot_offset == (0.0, 0.0)
    assert np.array_equal(world.surface.friction, before)
    assert np.array_equal(world.surface.friction, world.surface.layout)


def test_zone_tiles_redrawn_and_jitter():
    cfg = WorldConfig()
    zone = cfg.surface.zones[0]
    with PushWorld(cfg, seed=5) as w:
        mask = w.surface.zone_masks[0]
        w.reset_box([0.72, -0.26, 0.0])
        draws = []
        inside = []
        for _ in range(5):
            inside.append(w.begin_push())
            draws.append(w.surface.friction[mask].copy())
        outside_layout = w.surface.friction[~mask].copy()
        w.reset_box([0.58, -0.45, 0.0])
        outside = [w.begin_push() for _ in range(5)]
        assert np.array_equal(w.surface.friction[~mask], outside_layout)   # layout stays
        # Each pad takes the friction of the tile under its centre, times the push's jitter.
        w.step(1)
        pads = w.pad_positions()
        expected = w.surface.friction_at(pads) * w.noise.table_jitter
        got = [w.client.getDynamicsInfo(w.box_id, k)[1] for k in range(len(pads))]
        assert np.allclose(got, expected)
    draws = np.array(draws)
    lo, hi = zone.friction
    assert draws.shape[1] == mask.sum() >= 12
    assert np.all(draws >= lo) and np.all(draws <= hi)
    assert np.std(np.log(draws)) > 0.5                      # uneven, new every push
    assert not np.allclose(draws[0], draws[1])
    assert all(n.zone_fraction > 0.5 for n in inside)
    assert not any(n.zone_fraction > 0 for n in outside)
    j = 3 * cfg.noise.friction_jitter
    assert all(abs(n.table_jitter - 1) <= j + 1e-12 for n in inside + outside)
    offsets = np.array([n.robot_offset for n in inside + outside])
    assert np.all(np.abs(offsets) <= 3 * cfg.noise.contact_noise + 1e-12)
    assert np.any(offsets != 0.0)


def run_sequence(seed, kin, noise=True):
    cfg = WorldConfig(noise=NoiseConfig(enabled=noise))
    with PushWorld(cfg, seed=seed) as w:
        for action in ([1.0, 0.0, 0.3], [0.0, 1.0, 0.5]):
            w.begin_push()
            push(w, kin, action)
        return w.box_pose()


def test_same_seed_same_run(kin):
    a = run_sequence(3, kin)
    b = run_sequence(3, kin)
    c = run_sequence(4, kin)
    assert a == pytest.approx(b, abs=1e-12)
    assert not np.allclose(a, c, atol=1e-6)


def test_box_pushed_off_a_small_table_is_detected(kin):
    cfg = replace(QUIET, table_center=(0.6, -0.2), table_size=(0.5, 0.5),
                  box_workspace=Rectangle((0.5, 0.7), (-0.3, -0.1)), surface=SurfaceConfig())
    with PushWorld(cfg) as w:
        w.reset_box([0.76, -0.2, 0.0])
        out = push(w, kin, [1.0, 0.0, 0.5], length=0.12)
        assert not out.box_on_table and not w.box_on_table()
        w.step(480)
        assert w.box_pose_3d()[0][2] < cfg.table_height


def test_a_hole_in_the_table_swallows_the_box_and_refuses_resets_over_it(kin):
    """The table top is built as slabs round the hole (they tile the table less the hole); a
    reset with the box over the hole is refused with the reason; a box pushed until its centre
    comes over the hole falls through and is off the table."""
    from push_common.world_config import Hole
    hole = Rectangle((0.66, 0.80), (-0.32, -0.18))
    cfg = replace(QUIET, surface=SurfaceConfig(holes=(Hole(hole),)),
                  initial_box_pose=(0.57, -0.25, 0.0))
    with PushWorld(cfg) as w:
        assert len(w.table_ids) == 4
        with pytest.raises(ValueError, match="over the hole"):
            w.reset_box([0.60, -0.25, 0.0])       # its far edge, x 0.68, over the hole
        w.reset_box([0.57, -0.25, 0.0])
        assert w.box_on_table()
        out = push(w, kin, [1.0, 0.0, 0.5], length=0.12)
        assert not out.box_on_table and not w.box_on_table()
        w.step(480)
        assert w.box_pose_3d()[0][2] < cfg.table_height


def test_reseed_makes_an_episode_independent_of_what_ran_before():
    """Two planar worlds with noise on: one pushes three times first, the other not; after
    reseed(7) and the same reset, the same pushes give bit-equal poses in both, and another
    seed gives other poses. A negative seed is refused."""
    from push_common.world_config import world_config
    from push_sim.direct import kinematics_for, plan_config_for, push_once
    cfg = world_config("planar")
    pushes = [[0.5, 0.1, 0.05], [0.6, -0.2, 0.04], [1.5, 0.0, 0.03]]

    def episode(world, kin, ws, plan, seed):
        world.reseed(seed)
        world.reset_box([-0.05, 0.02, 0.1])    # on the zone: its friction is drawn every push
        return [push_once(world, kin, ws, a, plan)[1].tolist() for a in pushes]
    runs = []
    for warm_up in (True, False):
        with PushWorld(cfg, seed=3) as w:
            kin, ws = kinematics_for(w)
            plan = plan_config_for(w)
            try:
                if warm_up:
                    w.reset_box([0.2, -0.2, 0.0])
                    for a in pushes:
                        push_once(w, kin, ws, a, plan)
                runs.append(episode(w, kin, ws, plan, 7))
                if not warm_up:
                    other = episode(w, kin, ws, plan, 8)
                with pytest.raises(ValueError, match="seed must be"):
                    w.reseed(-1)
            finally:
                kin.close()
    assert runs[0] == runs[1]
    assert other != runs[1]
