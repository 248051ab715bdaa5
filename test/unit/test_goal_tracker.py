"""mppi_node's goal state machine (push_planner.goal_tracker) without a ROS graph: goals and
waypoints taken or refused, the decision before each push, and how pushes are counted."""
import numpy as np
import pytest

from push_planner import goal_tracker as gt
from push_planner.config import MPPINodeSettings

GOAL = np.array([0.85, -0.10, 0.0])


def tracker(**settings) -> gt.GoalTracker:
    return gt.GoalTracker(MPPINodeSettings(**settings), q_diag=(1.5, 1.5, 0.01))


def with_goal(goal=GOAL, now=0.0, **settings):
    t = tracker(**settings)
    accepted, _ = t.offer_goal(np.array(goal, float), now)
    assert accepted
    return t, t.task


def test_goals_are_numbered_and_refused_with_the_reason():
    t = tracker()
    ok, msg = t.offer_goal(None, 0.0)
    assert not ok and msg == "goal #1 refused: non-finite values or a zero quaternion"
    assert t.task is None and not t.active
    ok, msg = t.offer_goal(np.array([5.0, 0.0, 0.0]), 0.0)
    assert not ok and msg.startswith("goal #2 refused: (5.000, 0.000) lies outside the "
                                     "workspace x [0.4, 1.1], y [-0.8, 0.4]")
    ok, msg = t.offer_goal(GOAL, 1.0)
    assert ok and msg == "goal #3 accepted: x=0.850 y=-0.100 theta=0.000" and t.active


def test_a_goal_on_the_workspace_edge_is_taken_a_changed_workspace_applies():
    t = tracker(workspace=(0.0, 1.0, 0.0, 1.0))
    assert t.offer_goal(np.array([1.0, 0.0, 0.0]), 0.0)[0]
    t.settings = MPPINodeSettings(workspace=(0.0, 0.5, 0.0, 1.0))
    assert not t.offer_goal(np.array([1.0, 0.0, 0.0]), 0.0)[0]


def test_reached_only_within_both_tolerances_and_ends_the_goal():
    t, task = with_goal(position_tolerance=0.02, angle_tolerance=0.2)
    d = t.decide(task, GOAL + [0.03, 0.0, 0.0], 0.0)
    assert d.kind == gt.PUSH and d.index == -1 and np.array_equal(d.target, GOAL)
    assert d.cost == pytest.approx(1.5 * 0.03 ** 2)
    assert t.decide(task, GOAL + [0.0, 0.0, 0.3], 0.0).kind == gt.PUSH   # turned too far
    d = t.decide(task, GOAL + [0.01, 0.0, 0.1], 0.0)
    assert d.kind == gt.REACHED and task.done and not t.active
    assert d.message == ("goal reached in 0 pushes: position error 0.0100 m, angle error "
                         "0.100 rad")
    assert d.status_fields()["waypoint_index"] == -1


def test_the_angle_error_is_wrapped():
    t, task = with_goal(goal=(0.85, -0.10, np.pi - 0.05))
    assert t.decide(task, np.array([0.85, -0.10, -np.pi + 0.05]), 0.0).kind == gt.REACHED


def test_the_budget_counts_pushes_sent_not_pushes_that_worked():
    t, task = with_goal(push_budget=2)
    far = np.array([0.60, -0.20, 0.0])
    assert t.push_sent(task) == 1
    assert t.push_finished(task, success=False) == gt.EXCLUDE_ACTION
    assert t.decide(task, far, 0.0).kind == gt.PUSH
    assert t.push_sent(task) == 2
    assert t.push_finished(task, success=True) == gt.CLEAR_EXCLUSIONS
    d = t.decide(task, far, 0.0)
    assert d.kind == gt.BUDGET_EXHAUSTED and task.done and d.pushes == 1
    assert d.message.startswith("push budget of 2 used up; position error 0.2693 m")


def test_reaching_the_goal_wins_over_an_exhausted_budget():
    t, task = with_goal(push_budget=1)
    t.push_sent(task)
    assert t.decide(task, GOAL, 0.0).kind == gt.REACHED


def test_a_busy_refusal_backs_off_and_counts_no_push():
    t, task = with_goal()
    t.push_sent(task)
    assert t.push_finished(task, success=False, busy=True) == gt.BACK_OFF
    assert task.pushes == 0 and task.attempts == 1


def test_a_lost_box_ends_the_goal_and_a_new_goal_starts_afresh():
    t, task = with_goal(push_budget=10)
    t.push_sent(task)
    assert t.push_finished(task, success=False, lost=True) == gt.BOX_LOST
    assert task.done and not t.active and task.pushes == 0
    accepted, _ = t.offer_goal(GOAL, 1.0)
    assert accepted and t.active and t.task is not task


def test_waits_for_waypoints_until_they_come_or_the_wait_is_over():
    t, task = with_goal(now=100.0, wait_for_waypoints=5.0)
    start = np.array([0.60, -0.10, 0.0])
    assert t.decide(task, start, 102.0).kind == gt.WAIT_FOR_WAYPOINTS
    assert t.decide(task, start, 105.0).kind == gt.PUSH         # waited long enough
    t2, task2 = with_goal(now=100.0, wait_for_waypoints=5.0)
    assert t2.offer_waypoints([np.array([0.7, -0.1, 0.0]), GOAL.copy()]) is None
    assert t2.decide(task2, start, 101.0).kind == gt.PUSH        # the path came
    t3, task3 = with_goal(now=100.0)                              # wait_for_waypoints = 0
    assert t3.decide(task3, start, 100.0).kind == gt.PUSH


def test_waypoints_are_followed_in_order_and_passed_ones_skipped():
    t, task = with_goal(waypoint_tolerance=0.04)
    w0, w1 = np.array([0.70, -0.20, 0.0]), np.array([0.80, -0.20, 0.0])
    assert t.offer_waypoints([w0, w1, GOAL.copy()]) is None
    assert len(task.waypoints) == 2
    d = t.decide(task, np.array([0.60, -0.20, 0.0]), 0.0)
    assert d.index == 0 and np.array_equal(d.target, w0)
    d = t.decide(task, np.array([0.69, -0.20, 0.0]), 0.0)            # w0 passed
    assert d.index == 1 and np.array_equal(d.target, w1)
    d = t.decide(task, np.array([0.60, -0.20, 0.0]), 0.0)            # back: w0 stays passed
    assert d.index == 1
    d = t.decide(task, np.array([0.72, -0.25, 0.0]), 0.0)            # 9 cm off, behind w1
    assert d.index == 1 and d.kind == gt.PUSH
    # at the goal: beyond w1 in the direction of the goal, so w1 is passed and the goal reached
    assert t.decide(task, GOAL.copy(), 0.0).kind == gt.REACHED


def test_a_waypoint_passed_wide_of_it_is_not_returned_to():
    """The box went past a waypoint more than waypoint_tolerance to its side: it is passed (the
    box is beyond it along the path), and the target is the next one, not the one behind."""
    t, task = with_goal(waypoint_tolerance=0.04)
    w = [np.array([x, -0.10, 0.0]) for x in (0.60, 0.65, 0.70, 0.75)]
    assert t.offer_waypoints([*w, GOAL.copy()]) is None
    d = t.decide(task, np.array([0.66, -0.17, 0.0]), 0.0)            # 7 cm below, past w0, w1
    assert d.index == 2 and np.array_equal(d.target, w[2])
    d = t.decide(task, np.array([0.80, -0.04, 0.0]), 0.0)            # past them all, above
    assert d.index == -1 and np.array_equal(d.target, GOAL)


def test_the_lookahead_aims_at_the_first_waypoint_far_enough_ahead():
    """waypoint_lookahead 0.12 m on a path of waypoints 5 cm apart: the target is the first
    waypoint not passed at least 12 cm from the box (the ones before it are passed), then the
    goal once every waypoint left is nearer than that; the goal can be reached with such
    waypoints left."""
    t, task = with_goal(waypoint_tolerance=0.04, waypoint_lookahead=0.12)
    w = [np.array([x, -0.10, 0.0]) for x in (0.60, 0.65, 0.70, 0.75, 0.80)]
    assert t.offer_waypoints([*w, GOAL.copy()]) is None
    d = t.decide(task, np.array([0.55, -0.10, 0.0]), 0.0)
    assert d.index == 2 and np.array_equal(d.target, w[2]) and task.index == 2
    d = t.decide(task, np.array([0.62, -0.10, 0.0]), 0.0)
    assert d.index == 3 and task.index == 3
    d = t.decide(task, np.array([0.70, -0.10, 0.0]), 0.0)            # w4 10 cm away: the goal
    assert d.index == -1 and np.array_equal(d.target, GOAL) and d.kind == gt.PUSH
    assert t.decide(task, np.array([0.845, -0.10, 0.0]), 0.0).kind == gt.REACHED
    # without it (0: the node's default) the target is the next waypoint not passed
    t0, task0 = with_goal(waypoint_tolerance=0.04)
    t0.offer_waypoints([*w, GOAL.copy()])
    assert t0.decide(task0, np.array([0.55, -0.10, 0.0]), 0.0).index == 0


def test_near_the_goal_the_lookahead_aims_at_the_goal_not_at_a_waypoint_left_behind():
    """The end of the main job's Algorithm 2 path (planar world, goal (0.35, 0.04)): it zig-zags,
    so the box near the goal is not beyond (0.25, 0.139) along the path and that waypoint stays
    unpassed. With a look-ahead of 14 cm, (0.275, 0.203), 16 cm behind the box, was the target
    whenever the box came within 3 cm of the goal; within the look-ahead of the goal the target
    is the goal and every waypoint is passed."""
    goal = np.array([0.35, 0.04, 0.0])
    t, task = with_goal(goal=goal, workspace=(-0.55, 0.55, -0.45, 0.45), waypoint_tolerance=0.04,
                        waypoint_lookahead=0.14)
    path = [(0.223, 0.196), (0.25, 0.139), (0.262, 0.187), (0.275, 0.203), (0.281, 0.137),
            (0.286, 0.071), (0.301, 0.118), (0.315, 0.165), (0.34, 0.105)]
    assert t.offer_waypoints([np.array([x, y, 0.0]) for x, y in path] + [goal.copy()]) is None
    d = t.decide(task, np.array([0.20, 0.20, 0.0]), 0.0)             # 20 cm away: a waypoint
    assert d.index >= 0
    d = t.decide(task, np.array([0.355, 0.062, 0.0]), 0.0)
    assert d.index == -1 and np.array_equal(d.target, goal)
    assert task.index == len(path)
    # back beyond the look-ahead (pushed away), the waypoints stay passed: still the goal
    d = t.decide(task, np.array([0.20, 0.04, 0.0]), 0.0)
    assert d.index == -1
    # the rule needs a look-ahead: with 0 (the paper's), the next waypoint not passed
    t0, task0 = with_goal(goal=goal, workspace=(-0.55, 0.55, -0.45, 0.45),
                          waypoint_tolerance=0.04)
    t0.offer_waypoints([np.array([x, y, 0.0]) for x, y in path] + [goal.copy()])
    assert t0.decide(task0, np.array([0.355, 0.062, 0.0]), 0.0).index >= 0


def test_a_waypoint_the_lookahead_aimed_past_is_not_returned_to():
    """The unseen study's Algorithm 2 path (footprint, seed 2 pair 13) dips 6 cm below its
    start before it turns up and round: the box never came within 4 cm of (0.303, 0.007) nor
    beyond it, so that waypoint stayed unpassed, and each time the box was 14 cm from it, it
    was the target again: the box went back and forth between (0.22, 0.08) and (0.19, 0.12)
    for 60 pushes. Aiming past it passes it: the target only moves on along the path."""
    goal = np.array([-0.271, 0.043, 0.0])
    t, task = with_goal(goal=goal, workspace=(-0.55, 0.55, -0.45, 0.45), waypoint_tolerance=0.04,
                        waypoint_lookahead=0.14)
    path = [(0.302, 0.061), (0.303, 0.007), (0.301, 0.001), (0.294, 0.054), (0.279, 0.105),
            (0.231, 0.085), (0.214, 0.131), (0.181, 0.169), (0.131, 0.182), (0.078, 0.178),
            (0.029, 0.182), (-0.016, 0.21), (-0.063, 0.217), (-0.113, 0.198), (-0.164, 0.182),
            (-0.207, 0.153), (-0.238, 0.138), (-0.269, 0.15), (-0.27, 0.096)]
    assert t.offer_waypoints([np.array([x, y, 0.0]) for x, y in path] + [goal.copy()]) is None
    # the box's poses of that run (the first 12 pushes)
    poses = [(0.302, 0.061), (0.301, 0.089), (0.27, 0.126), (0.231, 0.151), (0.249, 0.152),
             (0.272, 0.128), (0.227, 0.133), (0.232, 0.101), (0.189, 0.114), (0.229, 0.091),
             (0.185, 0.132), (0.226, 0.092)]
    targets = [t.decide(task, np.array([x, y, 0.0]), 0.0).index for x, y in poses]
    assert all(i >= 6 for i in targets[2:]), targets             # never (0.303, 0.007) again
    assert targets == sorted(targets), targets                   # only ever forward


def test_a_goal_reached_past_its_last_waypoint_needs_no_detour():
    t, task = with_goal(waypoint_tolerance=0.04)
    t.offer_waypoints([np.array([0.84, -0.10, 0.0]), GOAL.copy()])
    assert t.decide(task, GOAL.copy(), 0.0).kind == gt.REACHED


def test_a_path_for_another_goal_is_kept_but_not_followed():
    t, task = with_goal()
    other = [np.array([0.7, -0.2, 0.0]), np.array([0.9, 0.1, 0.0])]
    assert t.offer_waypoints(other) is None
    assert task.waypoints == []
    accepted, _ = t.offer_goal(np.array([0.9, 0.1, 0.0]), 1.0)      # its goal arrives later
    assert accepted and len(t.task.waypoints) == 1


def test_waypoints_outside_the_workspace_are_refused_and_not_followed():
    t, task = with_goal()
    reason = t.offer_waypoints([np.array([0.75, -0.2, 0.0]), np.array([5.0, -0.2, 0.0]),
                                GOAL.copy()])
    assert reason.startswith("waypoints refused: waypoint 1 of 3 (5.000, -0.200) lies outside")
    assert reason.endswith("; not followed") and task.waypoints == []


def test_new_waypoints_restart_from_the_first():
    t, task = with_goal()
    path = [np.array([0.70, -0.20, 0.0]), GOAL.copy()]
    t.offer_waypoints(path)
    t.decide(task, np.array([0.70, -0.20, 0.0]), 0.0)
    assert task.index == 1
    t.offer_waypoints(path)
    assert task.index == 0


def test_a_finished_goal_keeps_its_waypoints():
    t, task = with_goal()
    t.decide(task, GOAL.copy(), 0.0)
    t.offer_waypoints([np.array([0.70, -0.20, 0.0]), GOAL.copy()])
    assert task.done and task.waypoints == []


def test_start_is_true_once_per_goal():
    t, task = with_goal()
    assert t.start(task) and not t.start(task)
    t.offer_goal(GOAL, 1.0)
    assert t.start(t.task)


def test_moved_while_planning_uses_both_thresholds():
    t = tracker(replan_distance=0.005, replan_angle=0.05)
    a = np.array([0.7, -0.2, 0.0])
    assert t.moved_while_planning(a, a + [0.004, 0.0, 0.04]) is None
    moved = t.moved_while_planning(a, a + [0.006, 0.0, 0.0])
    assert moved == pytest.approx((0.006, 0.0))
    assert t.moved_while_planning(a, a + [0.0, 0.0, 0.06]) == pytest.approx((0.0, 0.06))


def test_goal_cost_is_q_weighted_with_the_angle_wrapped():
    cost = gt.goal_cost([0.1, 0.2, np.pi + 0.1], np.zeros(3), (1.0, 2.0, 3.0))
    assert cost == pytest.approx(0.01 + 2 * 0.04 + 3 * (-np.pi + 0.1) ** 2)


def test_a_push_box_goal_brings_its_own_budget_tolerances_and_waypoints():
    t = tracker(push_budget=40, position_tolerance=0.02, wait_for_waypoints=0.0)
    w = np.array([0.75, -0.15, 0.0])
    ok, _ = t.offer_goal(GOAL, 0.0, gt.GoalOptions(waypoints=(w,), push_budget=3,
                                                    position_tolerance=0.05))
    task = t.task
    assert ok and len(task.waypoints) == 1 and not task.follow_planned
    near = GOAL + [0.04, 0.0, 0.0]                      # 4 cm off: within the goal's 5 cm
    d = t.decide(task, w.copy(), 0.0)                   # at the waypoint: it is passed
    assert d.kind == gt.PUSH and d.index == -1
    assert t.decide(task, near, 0.0).kind == gt.REACHED
    # a path published for this goal does not replace the waypoints the goal brought
    t.offer_waypoints([np.array([0.7, 0.0, 0.0]), GOAL.copy()])
    assert len(task.waypoints) == 1
    # the goal's budget, not the node's 40
    ok, _ = t.offer_goal(GOAL, 0.0, gt.GoalOptions(push_budget=3))
    task = t.task
    for _ in range(3):
        t.push_sent(task)
    assert t.decide(task, GOAL + [0.2, 0.0, 0.0], 0.0).kind == gt.BUDGET_EXHAUSTED
    # 0: the node's settings; plan_waypoints waits (30 s when the node's wait is 0)
    ok, _ = t.offer_goal(GOAL, 10.0, gt.GoalOptions(plan_waypoints=True))
    task = t.task
    assert task.push_budget is None and task.waypoint_wait == gt.PLANNED_PATH_WAIT
    far = GOAL + [0.2, 0.0, 0.0]
    assert t.decide(task, far, 20.0).kind == gt.WAIT_FOR_WAYPOINTS
    assert t.decide(task, far, 10.0 + gt.PLANNED_PATH_WAIT).kind == gt.PUSH
    # without waypoints or planning, a stored path for the goal is not taken
    t.offer_waypoints([np.array([0.7, 0.0, 0.0]), GOAL.copy()])
    ok, _ = t.offer_goal(GOAL, 0.0, gt.GoalOptions())
    assert ok and t.task.waypoints == [] and t.decide(t.task, far, 0.0).kind == gt.PUSH


@pytest.mark.parametrize("options, words", [
    (gt.GoalOptions(push_budget=-1), "push_budget -1 is negative"),
    (gt.GoalOptions(position_tolerance=float("nan")), "position_tolerance nan"),
    (gt.GoalOptions(angle_tolerance=-0.1), "angle_tolerance -0.1"),
    (gt.GoalOptions(waypoints=(None,)), "waypoint 0 has non-finite values"),
    (gt.GoalOptions(waypoints=(np.array([0.7, 0.0, 0.0]), np.array([2.0, 0.0, 0.0]))),
     "waypoint 1 of 2 (2.000, 0.000) lies outside the workspace"),
])
def test_a_push_box_goal_with_a_bad_field_is_refused_and_the_running_goal_stays(options, words):
    t, task = with_goal()
    ok, message = t.offer_goal(GOAL, 1.0, options)
    assert not ok and words in message and message.startswith("goal #2 refused: ")
    assert t.task is task and t.active


def test_waypoints_inside_a_hazard_are_dropped_the_goal_kept():
    path = [np.array([x, 0.0, 0.0]) for x in (0.1, 0.2, 0.3, 0.4)]   # the last is the goal
    hole = [(0.15, 0.25, -0.05, 0.05)]
    kept, dropped = gt.waypoints_clear_of(path, hole)
    assert dropped == 1 and [p[0] for p in kept] == [0.1, 0.3, 0.4]
    # a goal inside a hazard is still the goal; no hazards, nothing dropped
    kept, dropped = gt.waypoints_clear_of(path, [(0.35, 0.45, -0.05, 0.05)])
    assert dropped == 0 and len(kept) == 4
    assert gt.waypoints_clear_of(path, []) == (path, 0)
