"""Faults on the running graph (real executables): the model server or the executor dies while
the planner is pushing, and comes back."""
import signal

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile

from push_interfaces.msg import PlannerStatus, PushCommand, PushResult
from push_planner.ros_conversions import state_to_pose_stamped

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
GOAL = (0.68, -0.05, 0.0)
PLANNER = {"num_samples": 48, "decay_steps": 4, "push_budget": 40, "result_timeout": 15.0,
           "position_tolerance": 0.01}


def start_graph(launch):
    launch.start("sim_node", params={"seed": 3, "noise": False})
    launch.start("executor_node", params={"use_sim_time": True})
    server = launch.start("model_server", params={"model_path": "physics"})
    planner = launch.start("mppi_node", params=PLANNER)
    return server, planner


def send_goal(graph):
    pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(pub, 1, 30.0)
    pub.publish(state_to_pose_stamped(GOAL, graph.node.get_clock().now().to_msg()))


def test_model_server_dies_and_comes_back(launch, graph):
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    commands = graph.collect(PushCommand, "/push_command")
    results = graph.collect(PushResult, "/push_result")
    server, planner = start_graph(launch)
    send_goal(graph)
    assert results.wait_count(1, 120.0), planner.log()[-2000:]
    server.stop(sig=signal.SIGKILL)
    assert status.wait_for(lambda m: m[-1].phase == PlannerStatus.PHASE_WAITING_FOR_MODEL,
                           60.0), planner.log()[-2000:]
    # While waiting, whatever was in flight is answered, and then no new push is sent.
    assert results.wait_for(lambda r: len(r) >= len(commands), 30.0)
    sent = len(commands)
    assert not commands.wait_for(lambda c: len(c) > sent, 3.0)
    assert status.last.phase == PlannerStatus.PHASE_WAITING_FOR_MODEL
    launch.start("model_server", params={"model_path": "physics"})
    assert commands.wait_for(lambda c: len(c) > sent, 60.0), planner.log()[-2000:]
    assert results.wait_for(lambda r: len(r) > sent, 60.0)
    assert planner.alive()
    ids = [c.id for c in commands.messages]
    assert len(ids) == len(set(ids))


def test_executor_dies_mid_push_and_comes_back(launch, graph):
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    commands = graph.collect(PushCommand, "/push_command")
    results = graph.collect(PushResult, "/push_result")
    start_graph(launch)
    executor = launch.processes[1]
    send_goal(graph)
    assert commands.wait_count(1, 120.0), launch.processes[3].log()[-2000:]
    executor.stop(sig=signal.SIGKILL)  # the first push never gets its result
    assert status.wait_for(lambda m: "no /push_result" in m[-1].message, 60.0)
    before = len(commands)
    launch.start("executor_node", params={"use_sim_time": True})
    assert results.wait_for(lambda r: any(x.success for x in r), 120.0)
    assert len(commands) > before  # it went on with a new push, not the same one again
    ids = [c.id for c in commands.messages]
    assert len(ids) == len(set(ids))
    assert all(r.command.id != commands.messages[0].id for r in results.messages)
