"""Table I's measures beside the cost ratio (push_planner.runs.demo.table_measures): what the
stopping rule does not fix, hand-computed."""
import math

import pytest

from push_planner.runs import demo
from push_planner.runs.demo import Q_TABLE, table_measures, write_table
from push_planner.runs.episodes import weighted_cost


def test_final_errors_and_the_ratio_after_the_papers_steps(tmp_path):
    goal = [0.5, 0.0, 0.0]
    # ten pushes along x; the paper's MPPI-E-MDN Pose 1 took 8 steps
    poses = [[0.4 + 0.01 * k, 0.0, 0.02 * k] for k in range(11)]
    poses[-1] = [0.497, 0.004, math.radians(10.0)]
    c0 = weighted_cost(poses[0], goal, Q_TABLE)
    row = {"treatment": "MPPI-E-MDN", "pose": "Pose 1", "goal": goal, "poses": poses,
           "initial_cost": c0, "final_cost": weighted_cost(poses[-1], goal, Q_TABLE),
           "pushes": 10, "reached": True}
    m = table_measures(row)
    assert m["final_position_error_mm"] == pytest.approx(5.0)
    assert m["final_yaw_error_deg"] == pytest.approx(10.0)
    assert m["paper_steps"] == 8
    assert m["ratio_at_paper_steps"] == pytest.approx(weighted_cost(poses[8], goal, Q_TABLE) / c0)
    # a run shorter than the paper's steps: its last pose
    short = dict(row, poses=poses[:4], pushes=3)
    assert table_measures(short)["ratio_at_paper_steps"] == pytest.approx(
        weighted_cost(poses[3], goal, Q_TABLE) / c0)
    table = write_table([row], tmp_path)
    assert "| MPPI-E-MDN | Pose 1 | yes | 10 | 5.0 | 10.0 |" in table
    assert "0.001" in (tmp_path / "table.md").read_text()   # the stopping rule's bound, said


@pytest.mark.parametrize("world", ["baxter", "planar"])
def test_table1_poses_lie_on_the_table_inside_the_planner_workspace_clear_of_the_zone(world):
    # `demo.sh --world planar` runs Table I from these settings (its graph test was folded into
    # the Baxter demo's); a goal the planner refuses or a start off the table would fail there.
    from push_common.world_config import world_config
    from push_planner.runs.demo import PLANNER_WORKSPACE, POSES
    cfg = world_config(world)
    x0, x1, y0, y1 = PLANNER_WORKSPACE[world]
    r = math.hypot(*cfg.half_extents)   # the box at any yaw lies within r of its centre
    assert set(POSES[world]) == {"Pose 1", "Pose 2"}
    for start, goal in POSES[world].values():
        for x, y, _ in (start, goal):
            assert cfg.table_rectangle.contains(x, y) and x0 <= x <= x1 and y0 <= y <= y1
            for zone in cfg.surface.zones:
                # the whole box, at any yaw (aversion.pads_in_zone checks one), clear of every zone
                assert x + r < zone.region.x[0] or x - r > zone.region.x[1] \
                    or y + r < zone.region.y[0] or y - r > zone.region.y[1], (world, x, y, zone)


def test_aversion_only_without_aversion_pushes_is_refused(tmp_path, capsys):
    # step 5 alone with no pushes to collect would run nothing: refused before any work
    with pytest.raises(SystemExit) as exc:
        demo.main(["--aversion-only", "--aversion-pushes", "0", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert "--aversion-only needs --aversion-pushes > 0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
