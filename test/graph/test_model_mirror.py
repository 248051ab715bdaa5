"""mppi_node's three model sources over DDS plan alike: model_server's model mirrored in-process
(the default), every call through /forward_model/predict, and the same model from model_path.
The in-test analytic world executes the pushes (its own prediction service is off)."""
import numpy as np
from geometry_msgs.msg import PoseStamped

from push_common.qos import LATCHED
from push_interfaces.msg import PlannerStatus

from fixtures.analytic_world import AnalyticWorld, goal_msg

START, GOAL = (0.70, -0.20, 0.0), (0.85, -0.10, 0.0)
PLANNER = {"num_samples": 32, "decay_steps": 2, "push_budget": 3, "result_timeout": 30.0,
           "position_tolerance": 0.001, "seed": 5}
FINAL = (PlannerStatus.PHASE_REACHED, PlannerStatus.PHASE_BUDGET_EXHAUSTED)


def plan_episode(launch, graph, world, **params):
    """One fresh mppi_node from START to GOAL: (its PUSHING statuses, the commands executed)."""
    world.state = np.array(START, float)
    world.commands.clear()
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    planner = launch.start("mppi_node", params=dict(PLANNER, **params))
    pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(pub, 1, 60.0)
    if params.get("model_source") != "service" and "model_path" not in params:
        # the mirror has loaded the served model before the goal goes out
        assert status.wait_for(lambda m: any(x.model.startswith("mirror ") for x in m), 60.0), \
            planner.log()[-2000:]
    pub.publish(goal_msg(graph.node, *GOAL))
    assert status.wait_for(lambda m: bool(m) and m[-1].phase in FINAL, 120.0), \
        planner.log()[-2000:]
    assert planner.stop() == 0
    pushing = [m for m in status.messages if m.phase == PlannerStatus.PHASE_PUSHING]
    actions = np.array([[c.face, c.direction_x, c.direction_y, c.contact, c.push_length]
                        for c in world.commands])
    return pushing, actions


def test_mirror_service_and_file_give_the_same_plan(launch, graph):
    world = AnalyticWorld(graph.node, start=START)
    world.stop_serving()
    launch.start("model_server", params={"model_path": "box2d"})
    mirror, a_mirror = plan_episode(launch, graph, world)
    service, a_service = plan_episode(launch, graph, world, model_source="service")
    own, a_file = plan_episode(launch, graph, world, model_path="box2d")
    assert len(a_mirror) == 3 and a_mirror.shape == a_service.shape == a_file.shape
    # The file and the mirror are the same model in-process: the same floats.
    np.testing.assert_allclose(a_mirror, a_file, atol=1e-6)
    # Through the service the model answers in float64 over the wire: float tolerance.
    np.testing.assert_allclose(a_mirror, a_service, atol=1e-3)
    assert {m.model for m in mirror} == {"mirror box2d v1"}
    assert {m.model for m in own} == {"file box2d v1"}
    assert all(m.model.startswith("service /forward_model/predict: box2d") for m in service), \
        {m.model for m in service}
