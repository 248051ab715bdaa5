"""Faults on the running graph (real executables): the model server or the executor dies while
the planner is pushing, and comes back; the box is reset under a running planner; a second
planner shares the graph."""
import math
import signal

from geometry_msgs.msg import PoseStamped

from push_common.qos import LATCHED
from push_interfaces.msg import PlannerStatus, PushCommand, PushResult
from push_planner.ros_conversions import state_to_pose_stamped

from ros_helpers import rollout_starts

GOAL = (0.68, -0.05, 0.0)
PLANNER = {"num_samples": 48, "decay_steps": 4, "push_budget": 40, "result_timeout": 15.0,
           "position_tolerance": 0.01}


def start_graph(launch, **planner_params):
    launch.start("sim_node", params={"seed": 3, "noise": False})
    launch.start("executor_node", params={"use_sim_time": True})
    server = launch.start("model_server", params={"model_path": "physics"})
    planner = launch.start("mppi_node", params=dict(PLANNER, **planner_params))
    return server, planner


def send_goal(graph, planners: int = 1):
    """One planner: the goal goes to its /push_box action (the GoalRun is returned). Two: on
    /goal_pose, once both listen (they share no action name). The planners wait for the executor
    themselves (waiting_for_executor, test_start_order.py)."""
    if planners == 1:
        from ros_helpers import send_push_box
        run = send_push_box(graph.push_box(), GOAL, graph.node.get_clock().now().to_msg())
        assert run.accepted()
        return run
    pub = graph.publisher(PoseStamped, "/goal_pose")
    assert graph.wait_for_subscribers(pub, planners, 30.0)
    pub.publish(state_to_pose_stamped(GOAL, graph.node.get_clock().now().to_msg()))
    return None


def test_model_server_dies_and_comes_back(launch, graph):
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    commands = graph.collect(PushCommand, "/push_command")
    results = graph.collect(PushResult, "/push_result")
    # Through the service: a mirrored model (the default) would plan on without the server
    server, planner = start_graph(launch, model_source="service")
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


def test_mirrored_planner_plans_on_when_the_model_server_dies(launch, graph):
    """With model_source mirror the planner holds model_server's model in-process: the server's
    death stops nothing, and every push after it says it was planned with the mirrored file.

    Before the mirror has loaded, the planner may plan through the service (it is the model
    until then; on a slow machine the first push is), so the server is killed once a push was
    planned with the mirror; what its death must not bring back is the service or the wait."""
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    results = graph.collect(PushResult, "/push_result")
    server, planner = start_graph(launch)
    send_goal(graph)
    mirrored = (lambda s: any(m.phase == PlannerStatus.PHASE_PUSHING
                              and m.model == "mirror physics v1" for m in s))
    assert status.wait_for(mirrored, 120.0), planner.log()[-2000:]
    server.stop(sig=signal.SIGKILL)
    killed_at = len(status)
    done = len(results)
    assert results.wait_for(lambda r: len(r) >= done + 2, 120.0), planner.log()[-2000:]
    pushing = [m for m in status.messages[killed_at:] if m.phase == PlannerStatus.PHASE_PUSHING]
    assert pushing and all(m.model == "mirror physics v1" for m in pushing), \
        {m.model for m in pushing}
    after = status.messages[killed_at:]
    assert after and not any(m.phase == PlannerStatus.PHASE_WAITING_FOR_MODEL for m in after), \
        [(m.phase, m.message) for m in after]


def test_executor_dies_mid_push_and_comes_back(launch, graph):
    status = graph.collect(PlannerStatus, "/planner/status", LATCHED)
    commands = graph.collect(PushCommand, "/push_command")
    results = graph.collect(PushResult, "/push_result")
    # 8 s: twice a push's length on a loaded machine; the planner's wait for the lost result is
    # the test's longest step
    start_graph(launch, result_timeout=8.0)
    executor = launch.processes[1]
    run = send_goal(graph)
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
    # the push was retried under the same goal: it is still pursued (or ended with a reason)
    answer = run.wait(0.0)
    assert answer is None or answer.result.message, answer


def test_sim_reset_while_planning_replans_from_the_new_pose(launch, graph):
    from visualization_msgs.msg import MarkerArray

    from push_interfaces.srv import ResetBox
    rollouts = graph.collect(MarkerArray, "/planner/rollouts")
    results = graph.collect(PushResult, "/push_result")
    _, planner = start_graph(launch)
    reset = graph.client(ResetBox, "/sim/reset_box")
    send_goal(graph)
    assert results.wait_count(1, 120.0), planner.log()[-2000:]
    new_pose = (0.58, -0.42, 0.3)
    after = len(rollouts)
    # The sim refuses a reset while the arm moves: then try again once that push has ended.
    for _attempt in range(10):
        done = len(results)
        response = graph.call(reset, ResetBox.Request(pose=list(new_pose)), timeout=60.0)
        assert response is not None, "no answer from /sim/reset_box"
        if response.success or "running" not in response.message:
            break
        assert results.wait_count(done + 1, 60.0), planner.log()[-2000:]
    assert response.success, response

    def planned_from_new_pose(msgs):
        return any(math.hypot(x - new_pose[0], y - new_pose[1]) < 0.01
                   for m in msgs[after:] for x, y in rollout_starts(m))
    assert rollouts.wait_for(planned_from_new_pose, 120.0), planner.log()[-2000:]
    # and the pushes that follow start where the box was put, not where the planner left it
    n = len(results)
    assert results.wait_for(lambda r: any(
        x.success and math.hypot(x.pose_before[0] - new_pose[0], x.pose_before[1] -
                                 new_pose[1]) < 0.02 for x in r[n - 1:]), 120.0)
    assert planner.alive()


def test_second_planner_on_the_graph_gets_busy_refusals_and_no_push_runs_twice(launch, graph):
    """Documented in msg_docs/graph.md: the executor runs one push at a time; a command that
    arrives while one runs is refused with STATUS_BUSY, and that planner backs off and replans."""
    commands = graph.collect(PushCommand, "/push_command")
    results = graph.collect(PushResult, "/push_result")
    # A tolerance no 5 cm push can meet: both planners keep pushing until the budget, so a
    # command of one arrives while the other's runs however fast or slow either plans.
    _, planner_a = start_graph(launch, position_tolerance=0.001)
    planner_b = launch.start("mppi_node", name="planner_b",
                             params=dict(PLANNER, seed=7, position_tolerance=0.001))
    send_goal(graph, planners=2)  # both must have the goal

    def enough(r):
        return (sum(x.success for x in r) >= 4
                and any(x.status == PushResult.STATUS_BUSY for x in r))
    assert results.wait_for(enough, 240.0), (planner_a.log()[-1500:], planner_b.log()[-1500:])
    busy = {x.command.id for x in results.messages if x.status == PushResult.STATUS_BUSY}
    done = [x.command.id for x in results.messages if x.success]
    assert len(done) == len(set(done))                # no push executed twice
    assert not busy & set(done)                       # a refused command never ran later
    ids = [c.id for c in commands.messages]
    assert len(ids) == len(set(ids))                  # the two planners' ids never collide
    # every executed push started where the previous one ended: they never overlapped
    ok = [x for x in results.messages if x.success]
    for prev, nxt in zip(ok, ok[1:]):
        assert math.hypot(nxt.pose_before[0] - prev.pose_after[0],
                          nxt.pose_before[1] - prev.pose_after[1]) < 0.01
    assert planner_a.alive() and planner_b.alive()
