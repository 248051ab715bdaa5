"""Nodes started in any order come up working (real executables, the planar world): the planner
sends no push before an executor is matched (``waiting_for_executor``), waits for the pose and the
model, and its first push is answered; no command is lost to a start-order race."""
import random
import re

from geometry_msgs.msg import PoseStamped

from push_common.qos import LATCHED
from push_interfaces.msg import PlannerStatus, PushCommand
from push_planner.ros_conversions import state_to_pose_stamped

from ros_helpers import wait_until

GOAL = (0.80, 0.0, 0.0)
# Small and quick; a lost command would show as "no /push_result" after result_timeout.
PLANNER = {"num_samples": 24, "decay_steps": 2, "push_budget": 2, "result_timeout": 60.0,
           "position_tolerance": 0.005}
NODES = {
    "sim_node": {"seed": 1, "real_time_factor": 0.0, "world": "planar", "noise": False},
    "executor_node": {"world": "planar"},
    "model_server": {"model_path": "box2d"},
    "mppi_node": PLANNER,
}
FINAL = (PlannerStatus.PHASE_REACHED, PlannerStatus.PHASE_BUDGET_EXHAUSTED,
         PlannerStatus.PHASE_FAILED)


def in_graph(graph, name: str) -> bool:
    return name in graph.node.get_node_names()


def send_goal_when_listening(graph):
    pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(pub, 1, 60.0), "mppi_node never subscribed /goal_pose"
    pub.publish(state_to_pose_stamped(GOAL, graph.node.get_clock().now().to_msg()))


def finish_and_check(launch, status):
    """The episode ends, every push the planner sent reached the executor exactly once (its log
    names each push it ran) and none waited for a result that never came."""
    procs = {p.name: p for p in launch.processes}
    planner, executor = procs["mppi_node"], procs["executor_node"]
    assert status.wait_for(lambda m: bool(m) and m[-1].phase in FINAL, 180.0), \
        planner.log()[-3000:]
    final = status.last
    assert final.phase != PlannerStatus.PHASE_FAILED, final.message
    assert final.pushes >= 1

    def executed():
        return re.findall(r"push (\d+): status", executor.log())
    assert wait_until(lambda: len(executed()) >= final.pushes, 30.0), executor.log()[-2000:]
    assert len(executed()) == len(set(executed())) == final.pushes, executor.log()[-2000:]
    assert "no /push_result" not in planner.log(), planner.log()[-3000:]
    for p in launch.processes:
        assert p.alive(), f"{p.name} died: {p.log()[-2000:]}"


def collectors(graph):
    return (graph.collect(PlannerStatus, "/planner/status", LATCHED),
            graph.collect(PushCommand, "/push_command"))


def test_reverse_order_with_the_goal_sent_before_anything_else_runs(launch, graph):
    """mppi_node first, with its goal; then model_server, executor_node and sim_node, each once
    the one before is in the graph."""
    status, commands = collectors(graph)
    launch.start("mppi_node", params=PLANNER)
    send_goal_when_listening(graph)
    assert status.wait_for(lambda m: any(x.phase == PlannerStatus.PHASE_WAITING_FOR_POSE
                                         for x in m), 30.0)
    for name in ("model_server", "executor_node", "sim_node"):
        assert wait_until(lambda: all(in_graph(graph, p.name) for p in launch.processes), 60.0)
        assert not commands.messages  # nothing is sent before the graph is complete
        launch.start(name, params=NODES[name])
    finish_and_check(launch, status)


def test_executor_last_planner_waits_for_it_and_reports_so(launch, graph):
    status, commands = collectors(graph)
    for name in ("sim_node", "model_server", "mppi_node"):
        launch.start(name, params=NODES[name])
    send_goal_when_listening(graph)
    assert status.wait_for(lambda m: bool(m) and m[-1].phase ==
                           PlannerStatus.PHASE_WAITING_FOR_EXECUTOR, 90.0), \
        [(m.phase, m.message) for m in status.messages]
    assert "executor" in status.last.message
    assert not commands.messages
    launch.start("executor_node", params=NODES["executor_node"])
    finish_and_check(launch, status)
    # the planner mirrored the served model: its pushes say which file and version planned them
    pushing = [m for m in status.messages if m.phase == PlannerStatus.PHASE_PUSHING]
    assert pushing and all(m.model.startswith("mirror box2d v1") for m in pushing), \
        [m.model for m in pushing]


def test_all_nodes_at_once_in_shuffled_orders(launch, graph, tmp_path):
    """As a launch file does: every node started at once, in two seeded random orders."""
    from ros_helpers import Launcher
    for seed in (1, 2):
        order = list(NODES)
        random.Random(seed).shuffle(order)
        runner = Launcher(tmp_path / f"order{seed}")
        try:
            status, _ = collectors(graph)
            for name in order:
                runner.start(name, params=NODES[name])
            send_goal_when_listening(graph)
            finish_and_check(runner, status)
        finally:
            codes = runner.stop_all()
        assert all(c == 0 for c in codes.values()), (order, codes)
        assert wait_until(lambda: not graph.node.get_subscriptions_info_by_topic("/goal_pose"),
                          30.0)
