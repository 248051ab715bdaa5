"""path_optimizer_node over DDS: waypoints around an uncertain region, followed by mppi_node."""
import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path

from push_common.qos import LATCHED
from push_interfaces.msg import PlannerStatus
from push_models.field import FieldPushModel, UncertaintyBlob
from push_planner.ros_conversions import pose_to_state

from fixtures.analytic_world import AnalyticWorld, goal_msg

START, GOAL = (0.60, -0.20, 0.0), (0.95, -0.20, 0.0)
BLOB = UncertaintyBlob(center=(0.775, -0.20), width=0.05, peak=0.05)


def path_cost(model, xy):
    return float(model.field_numpy(np.asarray(xy)).sum())


def test_waypoints_avoid_uncertainty_and_planner_follows_them(launch, graph):
    model = FieldPushModel(blobs=[BLOB])
    world = AnalyticWorld(graph.node, start=START, model=model)
    paths = graph.collect(Path, "/planner/waypoints", LATCHED)
    grids = graph.collect(OccupancyGrid, "/planner/heatmap", LATCHED)
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    optimiser = launch.start("path_optimizer_node", params={
        "workspace": [0.5, 1.05, -0.45, 0.05], "resolution": 0.025, "num_actions": 8,
        "num_waypoints": 12, "num_samples": 30, "max_iterations": 150, "noise_std": 0.03,
        "smoothness_weight": 1.0})
    planner = launch.start("mppi_node", params={
        "num_samples": 64, "decay_steps": 5, "push_budget": 60, "wait_for_waypoints": 60.0,
        "waypoint_tolerance": 0.05, "position_tolerance": 0.03})
    goal_pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(goal_pub, 2, 20.0), optimiser.log() + planner.log()
    goal_pub.publish(goal_msg(graph.node, *GOAL))
    assert paths.wait_count(1, 60.0), optimiser.log()
    poses = np.array([pose_to_state(p.pose) for p in paths.last.poses])
    np.testing.assert_allclose(poses[0, :2], START[:2], atol=0.01)
    np.testing.assert_allclose(poses[-1], GOAL, atol=1e-9)
    straight = np.linspace(START[:2], GOAL[:2], len(poses))
    assert path_cost(model, poses[:, :2]) < 0.7 * path_cost(model, straight)
    assert np.all(poses[:, 0] >= 0.5 - 1e-9) and np.all(poses[:, 1] <= 0.05 + 1e-9)
    assert grids.wait_count(1, 10.0)
    data = np.array(grids.last.data)
    assert data.max() == 100 and data.min() >= 0
    assert status.wait_for(lambda m: bool(m) and m[-1].phase in ("reached", "budget_exhausted"),
                           120.0), planner.log()
    assert status.last.phase == "reached", status.last.message
    assert any(m.waypoint_index >= 0 for m in status.messages)
    assert optimiser.stop() == 0 and planner.stop() == 0
    del world
