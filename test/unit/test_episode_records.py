"""What a planning run records (push_planner.runs.episodes): the pose after every executed push
whatever its status, a lost box, and one record per push answered."""
import numpy as np
import pytest

from push_interfaces.msg import PushCommand, PushResult
from push_planner.runs import aversion
from push_planner.runs.episodes import Episode, episode_poses

HALF = (0.08, 0.05)


def result(i, status, before, after, message=""):
    cmd = PushCommand(id=i, direction_x=1.0, direction_y=0.0, contact=0.5, push_length=0.05,
                      face=PushCommand.FACE_MINUS_X)
    return PushResult(command=cmd, status=status, success=status == PushResult.STATUS_SUCCESS,
                      pose_before=list(before), pose_after=list(after), message=message)


def test_final_pose_is_after_the_last_push_whatever_its_status():
    start = (0.0, 0.0, 0.0)
    results = [result(1, PushResult.STATUS_SUCCESS, start, (0.05, 0.0, 0.0)),
               result(2, PushResult.STATUS_IK_FAILED, (0.05, 0.0, 0.0), (0.05, 0.0, 0.0)),
               result(3, PushResult.STATUS_BOX_OFF_TABLE, (0.05, 0.0, 0.0), (0.61, 0.0, 0.4),
                      "the box fell off the table")]
    ep = Episode(start=np.array(start), goal=np.array([0.3, 0.0, 0.0]),
                 poses=episode_poses(start, results), results=results,
                 uncertainty=[0.004, 0.005, 0.006],
                 predictions=[[0.05, 0.0, 0.0], [0.1, 0.0, 0.0], [np.nan] * 3])
    # the refused push did not move the box and adds no pose; the lost one does
    np.testing.assert_allclose(ep.poses, [start, (0.05, 0, 0), (0.61, 0, 0.4)])
    np.testing.assert_allclose(ep.final_pose, (0.61, 0.0, 0.4))
    assert ep.lost and ep.pushes == 1 and ep.attempts == 3 and len(ep.executed) == 2
    m = aversion.run_measures(ep.poses, np.zeros((2, 3)), ep.goal)
    assert m["final_error"] == pytest.approx(np.hypot(0.31, 0.0))   # not 0.25 from push 1
    recs = ep.push_records(HALF)
    assert [r["status"] for r in recs] == ["success", "ik_failed", "box_off_table"]
    assert [r["executed"] for r in recs] == [True, False, True]
    assert recs[2]["pose_after"] == [0.61, 0.0, 0.4] and recs[2]["message"].startswith("the box")
    assert recs[1]["predicted_uncertainty"] == pytest.approx(0.005)
    # the prediction of the push sent, beside its outcome; none where the planner had none
    assert recs[0]["predicted_pose"] == [0.05, 0.0, 0.0] and "predicted_pose" not in recs[2]
    s, alpha, length = recs[0]["action"]
    assert s == pytest.approx(0.5) and alpha == pytest.approx(0.0) and length == 0.05


def test_a_malformed_command_is_recorded_with_its_reason():
    bad = result(4, PushResult.STATUS_INVALID_COMMAND, (0, 0, 0), (0, 0, 0))
    bad.command.direction_x = 0.0
    ep = Episode(start=np.zeros(3), goal=np.ones(3), poses=episode_poses((0, 0, 0), [bad]),
                 results=[bad])
    rec = ep.push_records(HALF)[0]
    assert rec["action"] is None and "direction" in rec["action_error"]
    assert not ep.lost and ep.poses.shape == (1, 3)
