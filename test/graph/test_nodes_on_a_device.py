"""device:=cuda on model_server and mppi_node: on a machine without a GPU both fall back to the
CPU, say so in their logs, and go on serving and planning (with a GPU they say where they
compute). The in-test analytic world executes the pushes (its own prediction service is off)."""
import numpy as np
import torch
from geometry_msgs.msg import PoseStamped

from push_common.qos import LATCHED, PREDICT_QOS
from push_interfaces.msg import PlannerStatus
from push_interfaces.srv import PredictPush
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.io import save_model
from push_models.predict_request import to_field

from fixtures.analytic_world import AnalyticWorld, goal_msg

HAS_GPU = torch.cuda.is_available()
START, GOAL = (0.70, -0.20, 0.0), (0.85, -0.10, 0.0)
FINAL = (PlannerStatus.PHASE_REACHED, PlannerStatus.PHASE_BUDGET_EXHAUSTED)


def expect_device_lines(proc, where: str) -> None:
    if HAS_GPU:
        assert proc.wait_for_log(f"{where} cuda:0", 60.0), proc.log()[-2000:]
    else:
        assert proc.wait_for_log("device 'cuda' requested but no GPU is usable here", 60.0), \
            proc.log()[-2000:]
        assert proc.wait_for_log(f"{where} cpu", 60.0), proc.log()[-2000:]


def test_cuda_requested_without_a_gpu_falls_back_and_says_so(launch, graph, tmp_path):
    path = save_model(EnsembleMDN(EMDNConfig(n_members=3, hidden=(8,))), tmp_path / "emdn.pt")
    world = AnalyticWorld(graph.node, start=START)
    world.stop_serving()
    server = launch.start("model_server", params={"model_path": str(path), "device": "cuda"})
    expect_device_lines(server, "computes on")
    predict = graph.node.create_client(PredictPush, "/forward_model/predict",
                                       qos_profile=PREDICT_QOS)
    answer = graph.call(predict, PredictPush.Request(states=to_field(np.array([START])),
                                                     actions=to_field(np.array([[1, 0, 0.5]]))),
                        30.0, resend_every=5.0)
    assert answer.success, answer.message
    assert np.isfinite(answer.uncertainty).all()

    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    planner = launch.start("mppi_node", params={
        "device": "cuda", "num_samples": 16, "decay_steps": 1, "push_budget": 1,
        "position_tolerance": 0.001, "result_timeout": 30.0})
    expect_device_lines(planner, "planning on")
    assert status.wait_for(lambda m: any(x.model.startswith("mirror ") for x in m), 60.0), \
        planner.log()[-2000:]
    pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(pub, 1, 60.0)
    pub.publish(goal_msg(graph.node, *GOAL))
    assert status.wait_for(lambda m: bool(m) and m[-1].phase in FINAL, 120.0), \
        planner.log()[-2000:]
    assert len(world.commands) == 1
    assert server.alive() and planner.alive()
