"""mppi_node's /push_box action over DDS (rclpy action clients) against the in-test analytic
world: feedback after every push and the result, goals rejected with the reason, cancel after
the push in flight, preemption by a second goal (from another client, or from /goal_pose),
waypoints given or asked of path_optimizer_node."""
import math

import numpy as np
from action_msgs.msg import GoalStatus, GoalStatusArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.action import get_action_names_and_types
from rclpy.qos import qos_profile_action_status_default

from push_common.qos import LATCHED
from push_interfaces.action import PushBox
from push_interfaces.msg import PlannerStatus, PushResult
from push_planner.ros_conversions import pose_to_state, state_to_pose_stamped

from fixtures.analytic_world import AnalyticWorld, goal_msg
from ros_helpers import send_push_box, wait_until

FAST = {"num_samples": 64, "decay_steps": 5, "push_budget": 40, "result_timeout": 10.0}
R = PushBox.Result


def planner_with_action(launch, graph, **params):
    """mppi_node started with FAST and ``params``, idle, its /push_box server found:
    (status collector, planner process, action client)."""
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    planner = launch.start("mppi_node", params=dict(FAST, **params))
    assert status.wait_for(lambda m: bool(m) and m[-1].phase == PlannerStatus.PHASE_IDLE,
                           20.0), planner.log()
    return status, planner, graph.push_box()


def stamp(graph):
    return graph.node.get_clock().now().to_msg()


def test_a_goal_gets_feedback_after_every_push_and_its_result(launch, graph):
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0))
    status, planner, client = planner_with_action(launch, graph)
    assert ("/push_box", ["push_interfaces/action/PushBox"]) in \
        get_action_names_and_types(graph.node)
    states = graph.collect(GoalStatusArray, "/push_box/_action/status",
                           qos_profile_action_status_default)
    run = send_push_box(client, (0.85, -0.10, 0.0), stamp(graph))
    assert run.accepted()
    answer = run.wait(90.0)
    assert answer is not None, planner.log()[-2000:]
    result = answer.result
    # EXECUTING while the planner pushed, then SUCCEEDED (the goal status topic)
    ours = bytes(run.handle.goal_id.uuid)
    assert states.wait_for(lambda m: any(
        s.status == GoalStatus.STATUS_SUCCEEDED and bytes(s.goal_info.goal_id.uuid) == ours
        for x in m for s in x.status_list), 10.0)
    seen = [s.status for x in states.messages for s in x.status_list
            if bytes(s.goal_info.goal_id.uuid) == ours]
    assert GoalStatus.STATUS_EXECUTING in seen, seen
    assert answer.status == GoalStatus.STATUS_SUCCEEDED and result.outcome == R.OUTCOME_REACHED
    assert result.pushes_sent == len(world.commands) > 0
    assert result.pushes_succeeded == result.pushes_sent
    assert result.position_error <= 0.02 + 1e-9 and "goal reached" in result.message
    np.testing.assert_allclose(result.final_pose, world.state, atol=1e-6)
    assert math.isclose(result.position_error, np.hypot(*(world.state[:2] - [0.85, -0.10])),
                        abs_tol=1e-6)
    feedback = run.feedback.messages
    # a feedback message after every push (counted as sent), the model named in each
    for k in range(1, result.pushes_sent + 1):
        assert any(f.pushes_sent == k and f.phase == PlannerStatus.PHASE_PUSHING
                   for f in feedback), k
    assert all(f.model for f in feedback)
    pushing = [f for f in feedback if f.phase == PlannerStatus.PHASE_PUSHING]
    assert all(math.isfinite(f.last_uncertainty) and f.last_uncertainty > 0 for f in pushing)
    seen = [f.distance_to_go for f in feedback if math.isfinite(f.distance_to_go)]
    assert seen[-1] < seen[0] and seen[-1] <= 0.02 + 1e-9
    assert planner.alive()


def test_bad_goals_are_rejected_with_the_reason_and_a_good_one_is_pursued(launch, graph):
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0))
    status, planner, client = planner_with_action(launch, graph)
    bad = [((math.nan, -0.1, 0.0), {}, "non-finite"),
           ((0.85, -0.10, 0.0), {"frame": "map"}, "frame 'map'"),
           ((5.0, 0.0, 0.0), {}, "outside the workspace"),
           ((0.85, -0.10, 0.0), {"push_budget": -1}, "push_budget -1 is negative"),
           ((0.85, -0.10, 0.0), {"position_tolerance": -0.01}, "position_tolerance"),
           ((0.85, -0.10, 0.0), {"waypoints": [(0.8, -0.15, 0.0), (3.0, 0.0, 0.0)]},
            "waypoint 1 of 2 (3.000, 0.000) lies outside")]
    for target, fields, words in bad:
        n = len(status)
        assert not send_push_box(client, target, stamp(graph), **fields).accepted(), words
        assert status.wait_for(lambda m, k=n, w=words: any(
            x.phase == PlannerStatus.PHASE_REFUSED_GOAL and w in x.message for x in m[k:]),
            10.0), (words, [x.message for x in status.messages[n:]])
    assert not world.commands  # nothing was pushed for them
    # The goal's own budget: two pushes toward a far goal, then budget_exhausted
    run = send_push_box(client, (0.95, 0.05, 0.0), stamp(graph), push_budget=2)
    assert run.accepted()
    answer = run.wait(60.0)
    assert answer is not None, planner.log()[-2000:]
    assert answer.status == GoalStatus.STATUS_ABORTED
    assert answer.result.outcome == R.OUTCOME_BUDGET_EXHAUSTED and answer.result.pushes_sent == 2
    assert len(world.commands) == 2
    # and its own tolerance: 3 cm, reached at or before the node's 2 cm would be
    run = send_push_box(client, (0.80, -0.10, 0.0), stamp(graph), position_tolerance=0.03)
    answer = run.wait(90.0)
    assert answer is not None and answer.result.outcome == R.OUTCOME_REACHED, answer
    assert 0.0 <= answer.result.position_error <= 0.03 + 1e-9
    assert planner.alive()


def test_cancel_ends_the_goal_after_the_push_in_flight(launch, graph):
    """Each push takes 1.5 s from command to result; the cancel arrives while one is in
    flight: that push is answered, no other is sent, and the goal ends cancelled."""
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0), push_time=1.5)
    results = graph.collect(PushResult, "/push_result")
    status, planner, client = planner_with_action(launch, graph)
    run = send_push_box(client, (0.95, 0.05, 0.0), stamp(graph))
    assert run.accepted()
    assert run.feedback.wait_for(lambda f: any(x.phase == PlannerStatus.PHASE_PUSHING
                                               for x in f), 60.0), planner.log()[-2000:]
    # a goal rejected meanwhile leaves the running one alone
    assert not send_push_box(client, (0.85, -0.10, 0.0), stamp(graph), frame="map").accepted()
    assert run.wait(0.5) is None
    in_flight = len(world.commands)
    response = run.cancel()
    assert len(response.goals_canceling) == 1
    answer = run.wait(30.0)
    assert answer is not None, planner.log()[-2000:]
    assert answer.status == GoalStatus.STATUS_CANCELED
    assert answer.result.outcome == R.OUTCOME_CANCELLED
    assert len(world.commands) <= in_flight + 1  # within one push of the cancel
    assert answer.result.pushes_sent == len(world.commands)
    assert results.wait_count(len(world.commands), 10.0)  # the push in flight was answered
    sent = len(world.commands)
    assert not wait_until(lambda: len(world.commands) > sent, 2.0)  # and nothing follows
    assert status.last.phase == PlannerStatus.PHASE_CANCELLED
    assert planner.alive()


def test_a_second_goal_preempts_the_first_and_no_push_runs_twice(launch, graph):
    """Two clients race for one planner; then a pose on /goal_pose (RViz) preempts an action
    goal in the same way."""
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0), push_time=0.3)
    status, planner, first_client = planner_with_action(launch, graph)
    second_client = graph.push_box()
    first = send_push_box(first_client, (0.95, 0.05, 0.0), stamp(graph))
    assert first.accepted()
    assert first.feedback.wait_for(lambda f: any(x.pushes_sent >= 1 for x in f), 60.0)
    second = send_push_box(second_client, (0.80, -0.15, 0.0), stamp(graph))
    assert second.accepted()
    a = first.wait(30.0)
    assert a is not None and a.status == GoalStatus.STATUS_ABORTED
    assert a.result.outcome == R.OUTCOME_PREEMPTED and "preempted by goal" in a.result.message
    b = second.wait(90.0)
    assert b is not None and b.result.outcome == R.OUTCOME_REACHED, planner.log()[-2000:]
    ids = [c.id for c in world.commands]
    assert len(ids) == len(set(ids))  # no push sent twice
    assert a.result.pushes_sent + b.result.pushes_sent == len(ids)
    # /goal_pose stays: it preempts an action goal the same way, and is pursued
    third = send_push_box(first_client, (0.95, 0.05, 0.0), stamp(graph))
    assert third.accepted()
    assert third.feedback.wait_for(lambda f: any(x.pushes_sent >= 1 for x in f), 60.0)
    goal_pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(goal_pub, 1, 10.0)
    goal_pub.publish(goal_msg(graph.node, 0.75, -0.20, 0.0))
    c = third.wait(30.0)
    assert c is not None and c.result.outcome == R.OUTCOME_PREEMPTED, c
    # pursued to its end: reached, or (on a loaded machine, once in a CI run: 1.5 cm but 0.32
    # rad off after 40 pushes) its budget used up; what is tested here is the preemption
    ended = (PlannerStatus.PHASE_REACHED, PlannerStatus.PHASE_BUDGET_EXHAUSTED)
    assert status.wait_for(lambda m: m[-1].phase in ended and math.isclose(m[-1].goal[0], 0.75),
                           120.0), planner.log()[-2000:]
    assert any(m.phase == PlannerStatus.PHASE_PUSHING and math.isclose(m.goal[0], 0.75)
               for m in status.messages), planner.log()[-2000:]
    assert planner.alive()


def test_waypoints_given_or_asked_of_the_path_optimiser(launch, graph):
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0))
    status, planner, client = planner_with_action(launch, graph)
    requests = graph.collect(PoseStamped, "/planner/path_request", LATCHED)
    # given: the first feedback follows waypoint 0, the result is the target's
    run = send_push_box(client, (0.85, -0.10, 0.0), stamp(graph),
                        waypoints=[(0.78, -0.20, 0.0)])
    answer = run.wait(90.0)
    assert answer is not None and answer.result.outcome == R.OUTCOME_REACHED, answer
    indices = [f.waypoint_index for f in run.feedback.messages]
    assert 0 in indices and indices[-1] == -1, indices
    assert not requests.wait_for(lambda m: len(m) > 0, 0.5)  # nothing asked
    # asked: the target goes out on /planner/path_request, the planner waits for the path
    goal = (0.70, -0.05, 0.0)
    run = send_push_box(client, goal, stamp(graph), plan_waypoints=True)
    assert run.accepted()
    assert requests.wait_for(lambda m: bool(m) and np.allclose(
        pose_to_state(m[-1].pose), goal, atol=1e-9), 10.0)
    assert status.wait_for(lambda m: "waiting for /planner/waypoints" in m[-1].message, 10.0)
    assert not world.commands or len(world.commands) == answer.result.pushes_sent
    path = Path()
    path.header.frame_id = "world"
    path.poses = [state_to_pose_stamped(p, stamp(graph)) for p in [(0.78, -0.10, 0.0), goal]]
    path_pub = graph.publisher(Path, "/planner/waypoints", LATCHED)
    assert graph.wait_for_subscribers(path_pub, 1, 10.0)
    path_pub.publish(path)
    answer = run.wait(90.0)
    assert answer is not None and answer.result.outcome == R.OUTCOME_REACHED, answer
    assert 0 in [f.waypoint_index for f in run.feedback.messages]
    assert planner.alive()
