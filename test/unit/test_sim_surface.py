"""The table's friction tiles, unpredictable zones and friction patches (push_common.world_config,
push_sim.surface, push_sim.world; pybullet, no ROS graph): configuration errors, the layout,
and the physics they cause: the same push spreads far more inside a zone than outside, and a
box across a patch edge turns."""
import math
from dataclasses import replace

import numpy as np
import pytest

from push_common.geometry import paper_actions, state_delta_box
from push_common.world_config import (
    FrictionPatch,
    NoiseConfig,
    Rectangle,
    SurfaceConfig,
    UnpredictableZone,
    WorldConfig,
    world_config,
)
from push_sim.direct import kinematics_for, plan_config_for, push_once
from push_sim.kinematics import BaxterKinematics, Workspace
from push_sim.surface import TableSurface
from push_sim.world import PushWorld

ANGLE_SCALE = 0.1  # m / rad, the spread's angle weight (push_models.base)


# --- configuration ---------------------------------------------------------------------------
def zone(x, y, friction=(0.02, 1.5)):
    return UnpredictableZone(Rectangle(x, y), friction)


def test_zone_off_the_table_is_refused():
    surface = SurfaceConfig(zones=(zone((1.0, 1.3), (-0.2, 0.0)),))
    with pytest.raises(ValueError, match=r"zone 0 .* is not on the table"):
        WorldConfig(surface=surface)


def test_overlapping_zones_and_patches_are_refused():
    with pytest.raises(ValueError, match="overlaps"):
        SurfaceConfig(zones=(zone((0.5, 0.7), (-0.3, -0.1)), zone((0.6, 0.8), (-0.2, 0.0))))
    with pytest.raises(ValueError, match="overlaps"):
        SurfaceConfig(zones=(zone((0.5, 0.7), (-0.3, -0.1)),),
                      patches=(FrictionPatch(Rectangle((0.68, 0.8), (-0.2, 0.0)), 0.9),))
    # Touching edges are no overlap.
    SurfaceConfig(zones=(zone((0.5, 0.6), (-0.3, -0.1)), zone((0.6, 0.7), (-0.3, -0.1))))


@pytest.mark.parametrize("friction", [(0.0, 1.0), (-0.1, 0.5), (0.5, 0.2), (0.1, math.inf)])
def test_friction_range_must_be_positive(friction):
    with pytest.raises(ValueError, match="friction"):
        zone((0.5, 0.7), (-0.3, -0.1), friction)
    with pytest.raises(ValueError, match="tile_friction"):
        SurfaceConfig(tile_friction=friction)


def test_patch_friction_and_tile_size_checked():
    with pytest.raises(ValueError, match="FrictionPatch.friction"):
        FrictionPatch(Rectangle((0.5, 0.6), (-0.2, -0.1)), 0.0)
    with pytest.raises(ValueError, match="tile_size"):
        SurfaceConfig(tile_size=0.0)


def test_unknown_world_is_refused():
    with pytest.raises(ValueError, match="unknown world 'moon'"):
        world_config("moon")
    with pytest.raises(ValueError, match="unknown world"):
        WorldConfig(name="moon")


# --- layout ------------------------------------------------------------------------------------
def test_layout_tiles_zones_and_patches():
    cfg = world_config("planar")
    surface = TableSurface(cfg.surface, cfg.table_rectangle)
    ts = cfg.surface.tile_size
    # x -0.6 .. 0.6 is 30 whole tiles; y -0.5 .. 0.5 cuts a tile at each edge: 26.
    assert surface.shape == (30, 26)
    z = cfg.surface.zones[0].region
    # The zone is given in whole tiles: exactly its area in tiles belongs to it.
    expected = round((z.x[1] - z.x[0]) / ts) * round((z.y[1] - z.y[0]) / ts)
    assert surface.zone_masks[0].sum() == expected
    lo, hi = cfg.surface.tile_friction
    outside = ~surface.zone_masks[0]
    patch = cfg.surface.patches[0]
    on_patch = surface.layout_at([[0.0, 0.36], [0.3, 0.30]])
    assert np.all(on_patch == patch.friction)
    plain = surface.layout_at([[-0.4, -0.4], [0.4, -0.3], [-0.3, 0.2]])
    assert np.all((plain >= lo) & (plain <= hi)) and len(set(plain)) == 3
    assert surface.in_zone([[0.0, 0.0], [0.15, -0.15]]).all()
    assert not surface.in_zone([[0.2, 0.0], [0.0, -0.2]]).any()
    rng = np.random.default_rng(0)
    surface.redraw(rng)
    assert np.array_equal(surface.friction[outside], surface.layout[outside])
    assert not np.allclose(surface.friction[~outside], surface.layout[~outside])
    # A box fully inside, half over the edge, and clear of the zone.
    frac = surface.zone_fraction([[0.0, 0.0, 0.3], [0.16, 0.0, 0.0], [0.35, 0.0, 0.0]],
                                 cfg.half_extents)
    assert frac[0] == 1.0 and 0.4 < frac[1] < 0.6 and frac[2] == 0.0


def test_the_same_table_for_every_world_seed():
    with PushWorld(world_config("planar"), seed=0) as a, PushWorld(world_config("planar"),
                                                                    seed=7) as b:
        assert np.array_equal(a.surface.layout, b.surface.layout)
        a.begin_push(), b.begin_push()
        mask = a.surface.zone_masks[0]
        assert not np.allclose(a.surface.friction[mask], b.surface.friction[mask])


# --- physics -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def baxter_kin():
    k = BaxterKinematics()
    yield k
    k.close()


def _kinematics(world, baxter_kin):
    if world.config.name == "planar":
        return kinematics_for(world)
    return baxter_kin, Workspace()


def _push(world, kin, ws, pose, action):
    """Push ``action`` of the paper's form [px, py, a] (the face implied), 5 cm, from pose."""
    world.reset_box(pose)
    u = paper_actions([action], 0.05, world.config.half_extents)[0]
    status, end = push_once(world, kin, ws, u, plan_config_for(world))
    assert status == 0, status
    return end


def _spread(ends) -> float:
    s = np.std(np.asarray(ends), axis=0, ddof=1)
    return float(math.sqrt(s[0] ** 2 + s[1] ** 2 + (ANGLE_SCALE * s[2]) ** 2))


@pytest.mark.parametrize("name, inside, outside, repeats", [
    ("planar", (0.0, 0.0, 0.0), (-0.32, -0.24, 0.0), 6),
    # 4 repeats (16 arm pushes, 45 s on a loaded 2-core machine): inside 8.6 and 16.7 mm,
    # outside 1.9 and 2.4 mm, 5.9x (5 repeats: 5.4x)
    ("baxter", (0.70, -0.26, 0.0), (0.58, -0.42, 0.0), 4),
])
def test_zone_spreads_the_same_push(name, inside, outside, repeats, baxter_kin):
    """The issue's target, measured with a few repeats: the same push from the same pose
    spreads >= 3x as much inside the unpredictable zone as outside, and >= 8 mm."""
    with PushWorld(world_config(name), seed=1) as w:
        kin, ws = _kinematics(w, baxter_kin)
        spreads = {}
        for where, pose in (("inside", inside), ("outside", outside)):
            values = []
            for action in ((1.0, 0.0, 0.5), (0.0, 1.0, 0.3)):
                values.append(_spread([_push(w, kin, ws, pose, action) for _ in range(repeats)]))
            spreads[where] = float(np.mean(values))
    assert spreads["inside"] >= 0.008, spreads
    assert spreads["inside"] >= 3.0 * spreads["outside"], spreads


def test_friction_patch_edge_turns_the_box_the_same_way_every_time(baxter_kin):
    """Deterministic and position-dependent: a box lying across the patch's edge turns towards
    the high-friction side (its +y half lags), one lying wholly on the patch does not."""
    cfg = world_config("planar", noise=NoiseConfig(enabled=False))
    with PushWorld(cfg) as w:
        kin, ws = _kinematics(w, baxter_kin)
        edge = (0.0, 0.28, 0.0)    # the patch starts at y = 0.28: the box's +y half is on it
        on = (0.0, 0.40, 0.0)
        turn = {}
        for pose in (edge, on):
            for action in ((1.0, 0.0, 0.5), (-1.0, 0.0, 0.5)):
                d = [state_delta_box(pose, _push(w, kin, ws, pose, action))[0, 2]
                     for _ in range(2)]
                # The same every time (to 0.1 deg: the arm starts each push from where the
                # last one left it, so the contacts differ by rounding).
                assert d[0] == pytest.approx(d[1], abs=2e-3)
                turn[pose, action[0]] = d[0]
    assert turn[edge, 1.0] > math.radians(3.0) and turn[edge, -1.0] < -math.radians(3.0), turn
    assert abs(turn[on, 1.0]) < math.radians(1.0) and abs(turn[on, -1.0]) < math.radians(1.0)


def test_planar_world_runs_gantry_trajectories(baxter_kin):
    with PushWorld(world_config("planar", noise=NoiseConfig(enabled=False))) as w:
        assert w.arm_joint_names() == ["pusher_x", "pusher_y", "pusher_z"]
        kin, ws = _kinematics(w, baxter_kin)
        start = (-0.3, -0.3, 0.0)
        end = _push(w, kin, ws, start, (1.0, 0.0, 0.5))
        d = state_delta_box(start, end)[0]
        assert 0.045 < d[0] < 0.055 and abs(d[1]) < 0.005
        with pytest.raises(ValueError, match="unknown"):
            w.check_trajectory(["right_s0"], [1.0], [[0.0]])


def test_world_config_overrides_and_replace_keep_checks():
    cfg = world_config("planar", box_mass=0.5)
    assert cfg.name == "planar" and cfg.box_mass == 0.5 and cfg.table_height == 0.0
    with pytest.raises(ValueError, match="pad_grid"):
        replace(cfg, pad_grid=(0, 3))


def test_box2d_baseline_differs_from_the_world_inside_the_zone(baxter_kin):
    """The Box2D model (nominal, uniform friction) predicts the planar world's pushes outside
    the zone to about a centimetre and misses by far more inside it, where the world's friction
    departs from its nominal value differently every push."""
    from push_models.io import load_forward_model
    box2d = load_forward_model("box2d")
    with PushWorld(world_config("planar"), seed=3) as w:
        kin, ws = _kinematics(w, baxter_kin)
        err = {}
        for where, pose in (("inside", (0.0, 0.0, 0.0)), ("outside", (-0.30, -0.26, 0.0))):
            e = []
            for action in ((1.0, 0.0, 0.5), (0.0, 1.0, 0.3), (-0.6, 0.8, 0.7)):
                u = paper_actions([action], 0.05, w.config.half_extents)
                pred = box2d.predict_numpy([pose], u).mean[0]
                for _ in range(4):
                    d = state_delta_box(pred, _push(w, kin, ws, pose, action))[0]
                    e.append(math.sqrt(d[0] ** 2 + d[1] ** 2 + (ANGLE_SCALE * d[2]) ** 2))
            err[where] = float(np.mean(e))
    # Measured (seed 3): 12 mm outside, 29 mm inside. Stated tolerance outside: 20 mm on
    # average (the planar box2d model turns an off-centre push less than pybullet does).
    assert err["outside"] < 0.020, err
    assert err["inside"] > 1.8 * err["outside"], err
