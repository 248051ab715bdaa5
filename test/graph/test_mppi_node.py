"""mppi_node over DDS against the in-test analytic world (test/fixtures/analytic_world.py)."""

import numpy as np
import torch
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.parameter import Parameter as RclpyParameter

from push_common.commands import command_action
from push_common.qos import LATCHED
from push_interfaces.msg import PlannerStatus, PushCommand
from push_planner.config import MPPIConfig
from push_planner.mppi import action_distance

from fixtures.analytic_world import AnalyticWorld, goal_msg, nan_goal
from ros_helpers import rollout_starts

FAST = {"num_samples": 64, "decay_steps": 5, "push_budget": 40, "result_timeout": 10.0}


def start_planner(launch, **params):
    p = dict(FAST)
    p.update(params)
    return launch.start("mppi_node", params=p)


def phase_is(*phases):
    return lambda msgs: bool(msgs) and msgs[-1].phase in phases


def idle_planner(launch, graph, **params):
    """mppi_node started with FAST and ``params``, our /goal_pose publisher matched to it and the
    planner idle: (status collector, planner process, goal publisher)."""
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    planner = start_planner(launch, **params)
    goal_pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(goal_pub, 1, 20.0)
    assert status.wait_for(phase_is(PlannerStatus.PHASE_IDLE), 20.0), planner.log()
    return status, planner, goal_pub


def test_reaches_goal_and_reports_status(launch, graph):
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0))
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    planner = start_planner(launch)
    goal_pub = graph.publisher(PoseStamped, "/goal_pose")
    assert status.wait_for(phase_is(PlannerStatus.PHASE_IDLE), 20.0), planner.log()
    assert graph.wait_for_subscribers(goal_pub, 1, 10.0)
    goal_pub.publish(goal_msg(graph.node, 0.85, -0.10, 0.0))
    assert status.wait_for(phase_is(PlannerStatus.PHASE_REACHED,
                                    PlannerStatus.PHASE_BUDGET_EXHAUSTED), 90.0), planner.log()
    final = status.last
    assert final.phase == PlannerStatus.PHASE_REACHED, final.message
    assert np.hypot(*(world.state[:2] - [0.85, -0.10])) <= 0.02 + 1e-9
    assert 0 < final.pushes <= 40 and final.pushes == len(world.commands)
    assert len({c.id for c in world.commands}) == len(world.commands)  # no id sent twice
    assert any(m.phase == PlannerStatus.PHASE_PUSHING for m in status.messages)
    assert planner.stop() == 0


def test_bad_goals_and_parameters_are_refused(launch, graph):
    AnalyticWorld(graph.node)
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    planner = start_planner(launch)
    goal_pub = graph.publisher(PoseStamped, "/goal_pose")
    assert status.wait_for(phase_is(PlannerStatus.PHASE_IDLE), 20.0), planner.log()
    assert graph.wait_for_subscribers(goal_pub, 1, 10.0)
    goal_pub.publish(nan_goal(graph.node))
    assert status.wait_for(phase_is(PlannerStatus.PHASE_REFUSED_GOAL), 10.0)
    assert "non-finite" in status.last.message
    n = len(status)
    goal_pub.publish(goal_msg(graph.node, 5.0, 0.0, 0.0))
    assert status.wait_for(lambda m: len(m) > n and m[-1].phase == "refused_goal", 10.0)
    assert "outside the workspace" in status.last.message

    client = graph.client(SetParameters, "/mppi_node/set_parameters")

    def set_param(name, value):
        if isinstance(value, float):
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        elif isinstance(value, int):
            pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                double_array_value=value)
        req = SetParameters.Request(parameters=[Parameter(name=name, value=pv)])
        return graph.call(client, req, 10.0).results[0]

    assert not set_param("num_samples", 0).successful            # below its range
    assert not set_param("gamma", -1.0).successful
    bad_q = set_param("q_diag", [1.0, -1.0, 0.0])
    assert not bad_q.successful and "q_diag" in bad_q.reason
    assert not set_param("workspace", [1.0, 0.0, 0.0, 1.0]).successful
    assert set_param("gamma", 2.0).successful
    assert planner.alive()
    assert planner.stop() == 0


def test_waits_for_the_model_and_resumes(launch, graph):
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0))
    world.stop_serving()
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    commands = graph.collect(PushCommand, "/push_command")
    planner = start_planner(launch)
    goal_pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(goal_pub, 1, 20.0)
    assert status.wait_for(phase_is(PlannerStatus.PHASE_IDLE), 20.0), planner.log()
    goal_pub.publish(goal_msg(graph.node, 0.80, -0.20, 0.0))
    assert status.wait_for(phase_is(PlannerStatus.PHASE_WAITING_FOR_MODEL), 20.0), planner.log()
    assert not commands.wait_for(lambda m: len(m) > 0, 2.0)  # no push without a model
    world.serve()
    assert status.wait_for(phase_is(PlannerStatus.PHASE_REACHED), 90.0), planner.log()
    assert len(commands) > 0
    assert planner.stop() == 0


def test_failed_push_is_not_repeated(launch, graph):
    # Pushing along +x in the box frame fails (like an IK failure); the goal lies along +x.
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0), fail_directions=[(1.0, 0.0)])
    status, planner, goal_pub = idle_planner(launch, graph, push_budget=6)
    goal_pub.publish(goal_msg(graph.node, 0.90, -0.20, 0.0))
    assert status.wait_for(phase_is(PlannerStatus.PHASE_REACHED,
                                    PlannerStatus.PHASE_BUDGET_EXHAUSTED), 60.0), planner.log()
    half = world.model.half_extents
    actions = torch.tensor([command_action(c, half) for c in world.commands])
    assert len(actions) >= 2
    # After the first refusal the planner sends nothing within the exclusion radius of it.
    near = action_distance(actions[1:], actions[:1])[:, 0] < MPPIConfig().exclusion_radius
    assert not bool(near.any()), actions
    assert planner.alive()


def test_a_lost_box_ends_the_goal_and_the_next_goal_is_pursued(launch, graph):
    """A hole between the start and the goal (the model knows nothing of it): the push that
    drops the box ends the goal as failed, naming the loss; nothing more is sent for it; after
    a reset the next goal is reached."""
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0), hole=(0.73, 0.80, -0.25, -0.15))
    status, planner, goal_pub = idle_planner(launch, graph, push_budget=20)
    goal_pub.publish(goal_msg(graph.node, 0.90, -0.20, 0.0))
    assert status.wait_for(phase_is(PlannerStatus.PHASE_FAILED), 60.0), planner.log()
    final = status.last
    assert final.message.startswith(f"the box was lost on push {len(world.commands)}:"), \
        final.message
    assert "fell into the hole" in final.message and "given up" in final.message
    sent = len(world.commands)
    assert not status.wait_for(lambda msgs: len(world.commands) > sent, 1.0)
    with world.lock:
        world.hole, world.state = None, np.array([0.70, -0.20, 0.0])
    goal_pub.publish(goal_msg(graph.node, 0.80, -0.10, 0.0))
    assert status.wait_for(phase_is(PlannerStatus.PHASE_REACHED), 90.0), planner.log()
    assert planner.alive()


def test_plan_script_sends_goal_and_exits_with_final_status(launch, graph):
    from ros_helpers import ROOT, wait_until
    AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0))
    script = launch.start_command(
        ["bash", str(ROOT / "scripts" / "plan.sh"), "--goal", "0.80", "-0.15", "0.0",
         "--timeout", "120", "--param", "num_samples:=64", "--param", "decay_steps:=5"],
        "plan_sh")
    assert wait_until(lambda: not script.alive(), 150.0), script.log()
    assert script.popen.returncode == 0, script.log()
    assert "reached" in script.log()


def test_waypoints_outside_the_workspace_are_reported_and_not_followed(launch, graph):
    from nav_msgs.msg import Path
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0))
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    planner = start_planner(launch)
    goal_pub = graph.publisher(PoseStamped, "/goal_pose")
    path_pub = graph.publisher(Path, "/planner/waypoints", LATCHED)
    assert status.wait_for(phase_is(PlannerStatus.PHASE_IDLE), 20.0), planner.log()
    assert graph.wait_for_subscribers(goal_pub, 1, 10.0)
    assert graph.wait_for_subscribers(path_pub, 1, 10.0)
    path = Path()
    path.header.frame_id = "world"
    path.poses = [goal_msg(graph.node, 0.75, -0.2, 0.0), goal_msg(graph.node, 5.0, -0.2, 0.0),
                  goal_msg(graph.node, 0.85, -0.10, 0.0)]
    path_pub.publish(path)
    assert status.wait_for(lambda m: any("waypoints refused" in s.message for s in m), 10.0)
    refusal = next(s.message for s in status.messages if "waypoints refused" in s.message)
    assert "waypoint 1 of 3 (5.000, -0.200)" in refusal and "outside the workspace" in refusal
    goal_pub.publish(goal_msg(graph.node, 0.85, -0.10, 0.0))
    assert status.wait_for(phase_is(PlannerStatus.PHASE_REACHED,
                                    PlannerStatus.PHASE_BUDGET_EXHAUSTED), 90.0), planner.log()
    assert status.last.phase == PlannerStatus.PHASE_REACHED, status.last.message
    # the refused path was not followed: no status names a waypoint
    assert all(m.waypoint_index < 0 for m in status.messages)
    assert np.hypot(*(world.state[:2] - [0.85, -0.10])) <= 0.02 + 1e-9
    assert planner.stop() == 0


def test_a_refused_parameter_set_changes_nothing_not_even_the_model(launch, graph):
    """A batch (set atomically) of a loadable model_path and a bad num_samples is refused
    whole: the planner keeps planning through the service (also after a later accepted
    change), and with the service away it waits for it. The same model_path alone is taken:
    the planner then pushes with the in-process model although no service answers."""
    AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0)).stop_serving()
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    commands = graph.collect(PushCommand, "/push_command")
    planner = start_planner(launch)
    goal_pub = graph.publisher(PoseStamped, "/goal_pose")
    assert status.wait_for(phase_is(PlannerStatus.PHASE_IDLE), 20.0), planner.log()
    assert graph.wait_for_subscribers(goal_pub, 1, 10.0)
    client = graph.client(SetParametersAtomically, "/mppi_node/set_parameters_atomically")

    def set_atomically(**params):
        msgs = [RclpyParameter(k, value=v).to_parameter_msg() for k, v in params.items()]
        return graph.call(client, SetParametersAtomically.Request(parameters=msgs), 60.0).result

    refused = set_atomically(model_path="box2d", num_samples=0)
    assert not refused.successful and "num_samples" in refused.reason
    getter = graph.client(GetParameters, "/mppi_node/get_parameters")
    values = graph.call(getter, GetParameters.Request(names=["model_path", "num_samples"]),
                        10.0).values
    assert (values[0].string_value, values[1].integer_value) == ("", FAST["num_samples"])
    assert set_atomically(gamma=0.5).successful    # an accepted change applies only itself
    goal_pub.publish(goal_msg(graph.node, 0.80, -0.20, 0.0))
    assert status.wait_for(phase_is(PlannerStatus.PHASE_WAITING_FOR_MODEL), 20.0), planner.log()
    assert not commands.wait_for(lambda m: len(m) > 0, 2.0)   # still the (absent) service
    assert set_atomically(model_path="box2d").successful
    assert commands.wait_for(lambda m: len(m) > 0, 60.0), planner.log()
    assert planner.stop() == 0


def test_poses_stamped_before_a_push_result_are_not_planned_from(launch, graph):
    """After each result the fixture sends 12 /box/pose messages stamped before it, 3 cm off
    the settled pose (poses from while the box still moved, arriving late): every push is
    planned from the settled pose (the rollouts start there) and none is dropped as planned
    from a pose the box had left. Skipping the next two poses, the rule before, planned from
    the third."""
    from visualization_msgs.msg import MarkerArray
    world = AnalyticWorld(graph.node, start=(0.70, -0.20, 0.0), stale_poses=12)
    rollouts = graph.collect(MarkerArray, "/planner/rollouts")
    status, planner, goal_pub = idle_planner(launch, graph, push_budget=5)
    goal_pub.publish(goal_msg(graph.node, 0.95, -0.05, 0.0))
    assert status.wait_for(phase_is(PlannerStatus.PHASE_REACHED,
                                    PlannerStatus.PHASE_BUDGET_EXHAUSTED), 120.0), planner.log()
    assert len(world.commands) == 5, planner.log()
    assert rollouts.wait_count(2, 10.0)
    firsts = [p for m in rollouts.messages for p in rollout_starts(m)]
    assert firsts
    assert "while the push was planned" not in planner.log(), planner.log()
    # every planning pose is a pose the box settled at: the start or one of the results'
    settled = [(0.70, -0.20)] + world.settled_poses
    for x, y in firsts:
        assert min(np.hypot(x - a, y - b) for a, b in settled) < 1e-6, (x, y, settled)
    assert planner.stop() == 0

