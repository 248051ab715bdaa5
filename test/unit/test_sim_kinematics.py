"""Unit tests of push_sim.kinematics and push_sim.baxter_model (pure: no ROS graph)."""
import hashlib
import math

import numpy as np
import pytest

from push_common.geometry import paper_actions
from push_common.world_config import WorldConfig
from push_sim import baxter_model
from push_sim.kinematics import (
    STATUS_IK_FAILED,
    STATUS_OUT_OF_WORKSPACE,
    BaxterKinematics,
    PlanningError,
    PushPlanConfig,
    Workspace,
    plan_push,
    push_waypoints,
)

WORLD = WorldConfig()
Z_PUSH = WORLD.table_height + WORLD.box_size[2] / 2


def paper(row, length=0.05):
    """One action of the paper's form [px, py, a] (the face implied) as a general push."""
    half = (WORLD.box_size[0] / 2, WORLD.box_size[1] / 2)
    return paper_actions([row], length, half)[0]


@pytest.fixture(scope="module")
def kin():
    k = BaxterKinematics()
    yield k
    k.close()


def test_prepared_urdf_has_absolute_meshes_and_leaves_original_alone(tmp_path):
    original = baxter_model.original_urdf_path()
    digest = hashlib.sha256(original.read_bytes()).hexdigest()
    out = baxter_model.prepare_urdf(tmp_path)
    text = out.read_text()
    assert "package://" not in text
    assert 'name="right_pusher_tip"' in text and 'name="left_pusher_tip"' in text
    assert hashlib.sha256(original.read_bytes()).hexdigest() == digest
    assert "package://example-robot-data/" in original.read_text()


@pytest.mark.parametrize("x", [0.50, 0.60, 0.70, 0.75])
def test_ik_reaches_tabletop_grid(kin, x):
    for y in (-0.50, -0.35, -0.20, -0.05):
        target = [x, y, Z_PUSH]
        q = kin.ik(target, -math.pi / 2, WORLD.right_home)
        pos, rot = kin.fk(q)
        assert np.linalg.norm(pos - target) < 1e-3, (target, pos)
        assert kin.tilt(rot) < 0.02
        assert np.all(q >= kin.lower - 1e-9) and np.all(q <= kin.upper + 1e-9)


def test_fk_verification_catches_bad_solution(kin):
    target = [0.62, -0.25, Z_PUSH]
    q = kin.ik(target, -math.pi / 2)
    kin.verify(q, target)  # the good one passes
    bad = q.copy()
    bad[1] += 0.1  # right_s1
    with pytest.raises(PlanningError) as info:
        kin.verify(bad, target)
    assert info.value.status == STATUS_IK_FAILED
    assert info.value.error > kin.config.position_tolerance
    assert "FK position error" in str(info.value)


def test_verification_catches_joint_limits(kin):
    q = np.array(WORLD.right_home)
    q[3] = -0.3  # right_e1 lower limit is -0.05
    with pytest.raises(PlanningError, match="right_e1"):
        kin.verify(q, kin.fk(q)[0])


def test_unreachable_point_fails_with_the_error(kin):
    with pytest.raises(PlanningError) as info:
        kin.ik([1.40, -0.20, Z_PUSH], -math.pi / 2)
    assert info.value.status == STATUS_IK_FAILED
    assert info.value.error > 0.1


def test_plan_push_shape_and_timing(kin):
    cfg = PushPlanConfig()
    pose = [0.62, -0.25, 0.3]
    traj = plan_push(kin, pose, paper([1.0, 0.0, 0.5]), WORLD.right_home, WORLD.box_size,
                     WORLD.table_height, cfg)
    labels = traj.labels
    phases = [p for i, p in enumerate(labels) if i == 0 or labels[i - 1] != p]
    assert phases == ["transit", "descend", "push", "retract"]
    assert np.all(np.diff(traj.times) > 0) and traj.times[0] > 0
    push = traj.tip_points[[lab == "push" for lab in labels]]
    assert np.allclose(push[:, 2], Z_PUSH)
    first_push = labels.index("push") - 1  # the last descend point starts the stroke
    stroke = traj.tip_points[first_push:first_push + len(push) + 1]
    assert np.linalg.norm(stroke[-1] - stroke[0]) == pytest.approx(cfg.standoff + 0.05, abs=1e-9)
    direction = (stroke[-1] - stroke[0])[:2] / np.linalg.norm((stroke[-1] - stroke[0])[:2])
    assert direction == pytest.approx([math.cos(0.3), math.sin(0.3)], abs=1e-9)
    # The rod's axis runs one radius outside the face (push_common.geometry.push_stroke); the
    # contact is the -x face centre.
    a = WORLD.box_size[0] / 2
    contact = np.array(pose[:2]) - a * direction
    start_expected = contact - (cfg.standoff + kin.pusher.radius) * direction
    assert stroke[0][:2] == pytest.approx(start_expected, abs=1e-9)
    # Joint speeds within the safety factor, stroke speed within push_speed.
    q = np.vstack([WORLD.right_home, traj.positions])
    t = np.concatenate([[0.0], traj.times])
    speed = np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]
    assert np.all(speed <= kin.velocity * cfg.velocity_scale + 1e-9)
    tips = np.vstack([kin.fk(WORLD.right_home)[0], traj.tip_points])
    tip_speed = np.linalg.norm(np.diff(tips, axis=0), axis=1) / np.diff(t)
    assert np.all(tip_speed[1:][[lab == "push" for lab in labels[1:]]] <= cfg.push_speed + 1e-9)
    # Every waypoint verified: FK of each solution is at its tip point.
    for qk, tip in zip(traj.positions, traj.tip_points):
        assert np.linalg.norm(kin.fk(qk)[0] - tip) < kin.config.position_tolerance


def test_plan_push_outside_workspace_names_the_waypoint(kin):
    with pytest.raises(PlanningError) as info:
        plan_push(kin, [0.95, -0.2, 0.0], paper([1.0, 0.0, 0.5]), WORLD.right_home,
                  WORLD.box_size, WORLD.table_height)
    err = info.value
    assert err.status == STATUS_OUT_OF_WORKSPACE
    assert err.label == "push" and err.waypoint is not None
    assert err.error == pytest.approx(0.01, abs=2e-3)
    assert "x = 0.910 > 0.900 by 0.010 m" in str(err)


def test_plan_push_ik_failure_inside_workspace(kin):
    with pytest.raises(PlanningError) as info:
        plan_push(kin, [0.82, 0.0, 0.0], paper([0.0, -1.0, 0.5]), WORLD.right_home,
                  WORLD.box_size, WORLD.table_height)
    assert info.value.status == STATUS_IK_FAILED
    assert "waypoint" in str(info.value) and "m > tolerance" in str(info.value)


@pytest.mark.parametrize("action, why", [
    ([0.5, 1.6, 0.05], "85 deg off the face's normal"), ([0.5, 0.0, 0.0], "must be > 0"),
    ([np.nan, 0.0, 0.05], "finite"), ([0.5, 0.0], "3 values")])
def test_plan_push_rejects_malformed(kin, action, why):
    with pytest.raises(ValueError, match=why):
        plan_push(kin, [0.62, -0.25, 0.0], action, WORLD.right_home, WORLD.box_size,
                  WORLD.table_height)


def test_waypoints_lift_first_when_low():
    tip = np.array([0.6, -0.2, Z_PUSH])
    wps = push_waypoints([0.62, -0.25, 0.0], paper([0.0, 1.0, 0.5]), tip, WORLD.box_size,
                         WORLD.table_height)
    assert wps[0].label == "lift"
    assert all(w.position[2] >= Z_PUSH - 1e-12 for w in wps)
    z_transit = WORLD.table_height + WORLD.box_size[2] + PushPlanConfig().clearance
    assert [w for w in wps if w.label == "transit"][0].position[2] == pytest.approx(z_transit)


def test_workspace_violation_and_mirror():
    ws = Workspace()
    assert ws.violation([0.6, -0.2, -0.1]) is None
    assert "y = 0.300 > 0.250" in ws.violation([0.6, 0.3, -0.1])
    assert ws.mirrored().y == (-0.25, 0.75)
    with pytest.raises(ValueError):
        Workspace(x=(1.0, 0.5))
