"""push_common.runtime.in_spin_thread: goals sent through it are answered even when the server's
answer comes back before rclpy's ActionClient has filed the goal's future (ros2/rclpy#1123).

The race is made certain here: the client's handle waits 0.3 s after it sent a goal request, so
the server's answer is always in before the future is filed. Sent from the test's thread, the
spin thread takes that answer, drops it ("Ignoring unexpected goal response") and the future is
never answered (which is how a CI run's /push_box goal was lost); sent from the spin thread, the
answer waits for the filing.
"""
import threading
import time

import pytest
from rclpy.action import ActionClient, ActionServer

from push_common.runtime import BackgroundNode, in_spin_thread
from push_interfaces.action import PushBox


class _SlowHandle:
    """An action client handle that pauses after sending a goal request."""

    def __init__(self, handle, pause: float):
        self._handle, self._pause = handle, pause

    def __getattr__(self, name):
        return getattr(self._handle, name)

    def send_goal_request(self, request):
        sequence = self._handle.send_goal_request(request)
        time.sleep(self._pause)
        return sequence


@pytest.fixture
def slow_client():
    with BackgroundNode("race_server") as server, BackgroundNode("race_client") as client:
        def execute(handle):
            handle.succeed()
            return PushBox.Result(outcome="reached", pushes_sent=3)
        ActionServer(server.node, PushBox, "/race_box", execute)
        action = ActionClient(client.node, PushBox, "/race_box")
        assert action.wait_for_server(timeout_sec=20.0), "no /race_box server"
        action._client_handle = _SlowHandle(action._client_handle, 0.3)
        yield client, action


def _answered(future, timeout: float) -> bool:
    done = threading.Event()
    future.add_done_callback(lambda _f: done.set())
    return done.wait(timeout)


def test_goals_sent_from_the_spin_thread_are_answered_and_their_results_come(slow_client):
    client, action = slow_client
    for _ in range(3):
        sent = in_spin_thread(client.node, action.send_goal_async, PushBox.Goal())
        assert _answered(sent, 10.0), "the goal's answer was lost"
        handle = sent.result()
        assert handle.accepted
        result = in_spin_thread(client.node, handle.get_result_async)
        assert _answered(result, 10.0), "the result did not come"
        assert result.result().result.outcome == "reached"
        assert result.result().result.pushes_sent == 3


def test_the_race_is_real_a_goal_sent_from_another_thread_is_lost(slow_client):
    """The same slowed client without in_spin_thread loses the answer: what the test above
    mends is not a case that never happens."""
    client, action = slow_client
    assert not _answered(action.send_goal_async(PushBox.Goal()), 3.0)


def test_in_spin_thread_runs_there_returns_the_value_and_raises_what_it_raised():
    with BackgroundNode("spin_thread_probe") as probe:
        assert in_spin_thread(probe.node, lambda: threading.current_thread()) is probe._thread
        assert in_spin_thread(probe.node, lambda a, b=0: a + b, 2, b=3) == 5

        def fails():
            raise ValueError("bad goal")
        with pytest.raises(ValueError, match="bad goal"):
            in_spin_thread(probe.node, fails)
        assert in_spin_thread(probe.node, lambda: "still spinning") == "still spinning"


def test_in_spin_thread_says_when_the_node_is_not_spun():
    import rclpy
    from rclpy.node import Node
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = Node("not_spun", context=context)
        with pytest.raises(RuntimeError, match="not added to an executor"):
            in_spin_thread(node, lambda: 1)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
