"""The aversion study's scenario and measures (push_planner.runs.aversion), without a graph."""
import math

import numpy as np
import pytest

from push_models.field import FieldPushModel
from push_planner.runs import aversion

ZONE = aversion.zone_rectangles()[0]


def test_pairs_cross_the_zone_inside_the_workspace_and_alternate_direction():
    pairs = aversion.crossing_pairs(20, seed=3)
    assert len(pairs) == 20
    x0, x1, y0, y1 = aversion.workspace()
    for k, (start, goal) in enumerate(pairs):
        for p in (start, goal):
            assert x0 + 0.08 <= p[0] <= x1 - 0.08 and y0 <= p[1] <= y1
            assert not aversion.pads_in_zone([p])[0]        # both ends clear of the zone
        line = np.linspace(start[:2], goal[:2], 100)
        assert aversion.pads_in_zone(np.column_stack([line, np.zeros(100)])).any()
        assert (start[0] < goal[0]) == (k % 2 == 0)
    again = aversion.crossing_pairs(20, seed=3)
    np.testing.assert_array_equal(np.array(pairs), np.array(again))
    with pytest.raises(ValueError):
        aversion.crossing_pairs(0)


def test_pads_in_zone_follows_the_box_outline():
    # the box is 16 cm long: its centre 0.05 m left of the zone puts its pads inside at yaw 0,
    # not at yaw pi/2 (then only 5 cm half-width)
    x = ZONE[0] - 0.06
    assert aversion.pads_in_zone([[x, 0.0, 0.0]])[0]
    assert not aversion.pads_in_zone([[x, 0.0, math.pi / 2]])[0]
    assert not aversion.pads_in_zone([[ZONE[0] - 0.2, 0.0, 0.0]])[0]


def test_run_measures_success_error_zone_and_surprises():
    model = FieldPushModel(base_sigma=0.002)
    start, goal = np.array([-0.35, 0.0, 0.0]), np.array([-0.25, 0.0, 0.0])
    actions = np.array([[0.5, 0.0, 0.05], [0.5, 0.0, 0.05]])    # face -x, centre, 5 cm
    p1 = model.predict_numpy(start[None], actions[:1]).mean[0]
    # the second push lands 1.5 cm (7.5 sigma) off and turned 0.5 rad
    p2 = model.predict_numpy(p1[None], actions[1:]).mean[0] + [0.0, 0.015, 0.5]
    m = aversion.run_measures(np.array([start, p1, p2]), actions, goal, model, budget=40)
    assert m["pushes"] == 2 and m["budget"] == 40
    assert m["final_error"] == pytest.approx(0.015, abs=1e-6)
    assert m["final_angle_error"] == pytest.approx(0.5, abs=1e-6)
    assert not m["success"] and m["success_position"] and m["pushes_to_success"] is None
    assert m["outside_2sigma"] == 1 and m["n_predicted"] == 2
    assert m["mahalanobis"][0] < 1e-3 and m["mahalanobis"][1] > 5
    assert m["pushes_in_zone"] == 0
    reached = aversion.run_measures(np.array([start, p1, p1 + [0.05, 0.0, 0.0]]), actions,
                                    goal, None)
    assert reached["success"] and reached["pushes_to_success"] == 2
    assert "outside_2sigma" not in reached


def test_summary_counts_and_intervals():
    runs = [{"success": s, "success_position": s, "pushes_to_success": 10 if s else None,
             "pushes": 10 if s else 40, "final_error": e, "pushes_in_zone": z,
             "outside_2sigma": o, "n_predicted": 10}
            for s, e, z, o in [(True, 0.01, 0, 1), (False, 0.05, 4, 3), (True, 0.015, 2, 0)]]
    runs[1]["lost"] = True
    s = aversion.summarise(runs)
    assert s["lost"] == 1
    assert s["successes"] == 2 and s["runs"] == 3
    lo, hi = s["success_ci"]
    assert lo < 2 / 3 < hi
    assert s["outside_2sigma"] == 4 and s["predicted"] == 30
    assert s["pushes_in_zone"] == 6 and s["zone_fraction"] == pytest.approx(6 / 60)
    assert s["final_error_p90"] == pytest.approx(np.percentile([0.01, 0.05, 0.015], 90))
    md = aversion.study_markdown({"x": s}, {"x": "planner x"}, "setup")
    assert "| planner x | 2/3 (67 %" in md and "| 1/3 | 2/3 |" in md
    assert aversion.wilson_interval(0, 0) == (0.0, 1.0)


def test_hazard_measures_and_refusal():
    """near_hazard: box centres within HAZARD_RADIUS of a hole (distance to the rectangle);
    run_measures counts the pushes that start or end there; hazard_refusal refuses a hole that
    a box at a start or goal of the pairs would touch, and passes the planar hazard world."""
    from dataclasses import replace

    from push_common.world_config import (
        PLANAR_HAZARD_SURFACE,
        Hole,
        Rectangle,
        world_config,
    )
    hole = (0.0, 0.1, 0.0, 0.1)
    poses = np.array([[0.05, 0.05, 0.0], [0.13, 0.05, 1.0], [0.16, 0.05, 0.0],
                      [0.13, 0.13, 0.0], [-0.05, -0.05, 0.0], [-0.1, 0.0, 0.0]])
    # distances 0, 0.03, 0.06, hypot(0.03, 0.03) = 0.042, hypot(0.05, 0.05) = 0.071, 0.1
    near = [True, True, False, True, False, False]
    assert aversion.near_hazard(poses, [hole]).tolist() == near
    m = aversion.run_measures(poses, np.zeros((5, 3)), np.zeros(3), holes=[hole])
    assert m["pushes_near_hazard"] == 4            # all but 4 -> 5, which starts and ends far
    assert "pushes_near_hazard" not in aversion.run_measures(poses, np.zeros((5, 3)),
                                                             np.zeros(3))
    assert aversion.hazard_refusal(world_config("planar")) is None
    assert aversion.hazard_refusal(world_config("planar", surface=PLANAR_HAZARD_SURFACE)) is None
    start = aversion.crossing_pairs(1, seed=0)[0][0]
    at_start = replace(PLANAR_HAZARD_SURFACE, holes=(Hole(Rectangle(
        (start[0] - 0.02, start[0] + 0.02), (start[1] + 0.09, start[1] + 0.12))),))
    why = aversion.hazard_refusal(world_config("planar", surface=at_start))
    assert why is not None and "start or goal" in why


def test_unseen_region_leaves_its_pushes_out_and_is_measured():
    """The planar unseen world: leave_out_unseen sets aside every transition whose box has a
    foot pad in the region before or after its push, and counts them; unseen_measures counts a
    run's pushes into it and their outcomes outside 2 sigma; the summary and table carry both;
    a region off the table is refused."""
    from dataclasses import replace

    from push_common.world_config import (
        PLANAR_UNSEEN_SURFACE,
        Rectangle,
        UnseenRegion,
        world_config,
    )
    from push_models.dataset import Transitions
    cfg = world_config("planar", surface=PLANAR_UNSEEN_SURFACE)
    rects = aversion.unseen_rectangles(cfg)
    assert rects == [ZONE]
    x_in, x_edge, x_far = ZONE[0] + 0.05, ZONE[0] - 0.06, ZONE[0] - 0.2
    states = np.array([[x_far, 0.0, 0.0], [x_far, 0.0, 0.0], [x_edge, 0.0, 0.0],
                       [x_in, 0.0, 0.0], [x_edge, 0.0, math.pi / 2]])
    nxt = np.array([[x_far + 0.01, 0.0, 0.0], [x_in, 0.0, 0.0], [x_far, 0.0, 0.0],
                    [x_in + 0.02, 0.0, 0.0], [x_edge - 0.01, 0.0, math.pi / 2]])
    n = len(states)
    data = Transitions(states, np.tile([0.5, 0.0, 0.05], (n, 1)), nxt, np.full(n, "b"),
                       np.arange(n), np.arange(n, dtype=np.uint64))
    kept, left_out = aversion.leave_out_unseen(data, cfg)
    # rows 1 (ends inside), 2 (its pads reach in at yaw 0) and 3 (inside) go; 0 and 4 stay
    assert left_out == 3 and kept.states.tolist() == states[[0, 4]].tolist()
    same, none = aversion.leave_out_unseen(data, world_config("planar"))
    assert same is data and none == 0
    # pushes 1-3 start or end with a pad inside; the 4th (0.3 m above it, 4 sigma off) not
    run = {"poses": [[x_far, 0.0, 0.0], [x_edge, 0.0, 0.0], [x_in, 0.0, 0.0],
                     [x_in, 0.3, 0.0], [x_far, 0.3, 0.0]], "mahalanobis": [0.5, 3.0, 1.0, 4.0]}
    m = aversion.unseen_measures(run, rects)
    assert m == {"pushes_in_unseen": 3, "outside_2sigma_in_unseen": 1}
    assert aversion.unseen_measures({"poses": [[x_in, 0.0, 0.0]]}, rects)["pushes_in_unseen"] == 0
    runs = [dict(r, success=True, success_position=True, pushes_to_success=3, pushes=4,
                 final_error=0.01, pushes_in_zone=3, **m) for r in (run, run)]
    s = aversion.summarise(runs)
    assert s["pushes_in_unseen_per_run"] == 3 and s["outside_2sigma_in_unseen_rate"] == 1 / 3
    md = aversion.study_markdown({"x": s}, {"x": "planner x"}, "setup")
    assert "pushes into the unseen region per run" in md and "| 3.0 (33 %, 2/6) |" in md
    assert "pushes_in_unseen" not in aversion.summarise([{k: v for k, v in r.items()
                                                          if "unseen" not in k} for r in runs])
    assert aversion.hazard_refusal(cfg) is None
    start = aversion.crossing_pairs(1, seed=0)[0][0]
    at_start = replace(PLANAR_UNSEEN_SURFACE, unseen=(UnseenRegion(Rectangle(
        (start[0] - 0.02, start[0] + 0.02), (start[1] - 0.02, start[1] + 0.02))),))
    why = aversion.hazard_refusal(world_config("planar", surface=at_start))
    assert why is not None and why.startswith("unseen region 0") and "start or goal" in why
    off = replace(PLANAR_UNSEEN_SURFACE, unseen=(UnseenRegion(Rectangle((0.5, 0.7), (0, 0.1))),))
    with pytest.raises(ValueError, match="unseen region 0 .* is not on the table"):
        world_config("planar", surface=off)
