"""Uncertainty-averse pushing over topics: mppi_node (the installed executable) plans with gamma > 0
and takes the box around a region its model is unsure about, where gamma = 0 goes straight
through. The world is the in-test analytic world (test/fixtures/analytic_world.py), whose model
has one uncertain zone on the straight line from start to goal."""
import numpy as np
from geometry_msgs.msg import PoseStamped

from push_common.qos import LATCHED
from push_interfaces.msg import PlannerStatus, PushResult
from push_models.field import FieldPushModel, UncertaintyBlob

from fixtures.analytic_world import AnalyticWorld, goal_msg

ZONE = (0.75, -0.20)                      # centre of the uncertain zone, on the straight line
START, GOAL = (0.55, -0.20, 0.0), (0.95, -0.20, 0.0)
FAST = {"num_samples": 64, "decay_steps": 5, "push_budget": 40, "result_timeout": 10.0,
        "position_tolerance": 0.02, "angle_tolerance": 3.14}


def _run(launch, graph, world, gamma: float):
    """One goal run with a fresh mppi_node at ``gamma``: (final status, executed positions [K + 1,
    2], mean predicted sigma-hat of the pushes sent)."""
    with world.lock:
        world.state = np.array(START, float)
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    results = graph.collect(PushResult, "/push_result", 10)
    planner = launch.start("mppi_node", params=dict(FAST, gamma=gamma))
    try:
        goal_pub = graph.publisher(PoseStamped, "/goal_pose")
        assert status.wait_for(lambda m: bool(m) and m[-1].phase == PlannerStatus.PHASE_IDLE,
                               20.0), planner.log()
        assert graph.wait_for_subscribers(goal_pub, 1, 10.0)
        goal_pub.publish(goal_msg(graph.node, *GOAL))
        final = (PlannerStatus.PHASE_REACHED, PlannerStatus.PHASE_BUDGET_EXHAUSTED)
        assert status.wait_for(lambda m: bool(m) and m[-1].phase in final, 120.0), planner.log()
        path = np.array([START[:2]] + [r.pose_after[:2] for r in results.messages if r.success])
        sigma = [m.last_uncertainty for m in status.messages
                 if m.phase == PlannerStatus.PHASE_PUSHING]
        return status.last, path, float(np.mean(sigma))
    finally:
        assert planner.stop() == 0


def test_gamma_takes_the_box_around_the_uncertain_zone(launch, graph):
    model = FieldPushModel(blobs=[UncertaintyBlob(ZONE, 0.06, 0.05)])
    world = AnalyticWorld(graph.node, start=START, model=model)
    plain, plain_path, plain_sigma = _run(launch, graph, world, gamma=0.0)
    averse, averse_path, averse_sigma = _run(launch, graph, world, gamma=5.0)
    assert plain.phase == PlannerStatus.PHASE_REACHED, plain.message
    assert averse.phase == PlannerStatus.PHASE_REACHED, averse.message

    def closest(path):
        return float(np.min(np.hypot(path[:, 0] - ZONE[0], path[:, 1] - ZONE[1])))

    # gamma = 0 pushes straight through the zone's centre; gamma > 0 keeps well clear of it
    assert closest(plain_path) < 0.05, plain_path
    assert closest(averse_path) > closest(plain_path) + 0.05, averse_path
    # and the pushes it chose were predicted to be less uncertain
    assert averse_sigma < 0.8 * plain_sigma, (averse_sigma, plain_sigma)
