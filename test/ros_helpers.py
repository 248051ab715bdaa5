"""Helpers for topic-level tests: start the installed executables in their own process groups,
stop them by group, and talk to the graph from the test with a bounded wait everywhere.

Every wait has a timeout; no test sleeps and hopes. Processes are always ended by process group
(SIGINT, then SIGKILL after a grace period), also when a test fails (see the ``launch`` fixture in
conftest.py).
"""
from __future__ import annotations

import threading
import time
from typing import Callable, Optional

from rclpy.node import Node
from rclpy.qos import QoSProfile

from push_common.runtime import BackgroundNode, in_spin_thread

# Re-exported for the tests, which import them from here.
from push_planner.runs.launching import (  # noqa: F401 - re-exported
    LIB_DIR,
    ROOT,
    Launcher,
    NodeProcess,
    executable,
)


class GraphClient(BackgroundNode):
    """An rclpy node in the test process, spun in a background thread.

    Use as a context manager. All waits take a timeout.
    """

    def __init__(self, name: str = "test_client"):
        super().__init__(name)

    # --- topics -----------------------------------------------------------------------------
    def collect(self, msg_type, topic: str, qos: QoSProfile | int = 10) -> "Collector":
        """Subscribe and keep every message received (thread-safe list)."""
        return Collector(self.node, msg_type, topic, qos)

    def push_box(self, timeout: float = 30.0):
        """An action client of mppi_node's /push_box, its server found (AssertionError if not)."""
        from rclpy.action import ActionClient

        from push_interfaces.action import PushBox
        client = ActionClient(self.node, PushBox, "/push_box")
        assert client.wait_for_server(timeout_sec=timeout), "no /push_box server"
        return client

    def publisher(self, msg_type, topic: str, qos: QoSProfile | int = 10):
        return self.node.create_publisher(msg_type, topic, qos)

    def wait_for_subscribers(self, publisher, count: int = 1, timeout: float = 10.0) -> bool:
        return wait_until(lambda: publisher.get_subscription_count() >= count, timeout)

    # --- services ---------------------------------------------------------------------------
    def client(self, srv_type, name: str):
        return self.node.create_client(srv_type, name)

    def call(self, client, request, timeout: float = 10.0, resend_every: float | None = None):
        """Call a service and wait for the answer; raises TimeoutError.

        ``resend_every``: for queries that may be asked twice (list or get parameters), send the
        request again when no answer came in that many seconds, and take whichever answer comes
        first. An answer can be lost while a new node's response writer has not yet matched this
        client (config/dds/fastdds_profiles.xml gives that match 5 s, not forever).
        """
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {client.srv_name} not available after {timeout} s")
        done = threading.Event()
        deadline = time.monotonic() + timeout
        futures = []
        while True:
            futures.append(client.call_async(request))
            futures[-1].add_done_callback(lambda _f: done.set())
            left = deadline - time.monotonic()
            wait = left if resend_every is None else min(left, resend_every)
            if done.wait(max(wait, 0.0)) or time.monotonic() >= deadline:
                break
        answered = [f for f in futures if f.done()]
        for f in futures:
            if not f.done():
                client.remove_pending_request(f)
        if not answered:
            raise TimeoutError(f"no answer from {client.srv_name} within {timeout} s"
                               f" ({len(futures)} request(s) sent)")
        return answered[0].result()


class Collector:
    """Messages of one topic, gathered by a subscription."""

    def __init__(self, node: Optional[Node] = None, msg_type=None, topic: str = "", qos=10):
        """Subscribes ``topic`` on ``node``; without a node, messages come through _on_msg."""
        self.messages: list = []
        self._cond = threading.Condition()
        self.subscription = (None if node is None else
                             node.create_subscription(msg_type, topic, self._on_msg, qos))

    def _on_msg(self, msg):
        with self._cond:
            self.messages.append(msg)
            self._cond.notify_all()

    def wait_for(self, predicate: Callable[[list], bool] = lambda msgs: len(msgs) > 0,
                 timeout: float = 10.0) -> bool:
        """Wait until ``predicate(messages)`` is true; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate(self.messages):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(min(remaining, 0.1))
            return True

    def wait_count(self, n: int, timeout: float = 10.0) -> bool:
        return self.wait_for(lambda msgs: len(msgs) >= n, timeout)

    def wait_new(self, after: int, predicate: Callable = lambda m: True,
                 timeout: float = 10.0):
        """Wait for a message with index >= ``after`` that satisfies ``predicate``; return it."""
        found = []

        def check(msgs):
            for m in msgs[after:]:
                if predicate(m):
                    found.append(m)
                    return True
            return False

        return found[0] if self.wait_for(check, timeout) else None

    def __len__(self):
        with self._cond:
            return len(self.messages)

    @property
    def last(self):
        with self._cond:
            return self.messages[-1] if self.messages else None


class GoalRun:
    """One PushBox goal sent with :func:`send_push_box`: its feedback as it arrives, its handle
    once answered, its result once it ended."""

    def __init__(self, client, request):
        self.feedback = Collector()  # PushBox.Feedback messages
        self._answered, self._ended = threading.Event(), threading.Event()
        self.handle = self.result = None
        # sent from the spin thread (rclpy#1123: see push_common.runtime.in_spin_thread); the
        # result request below is made in the goal's answer callback, in that thread too
        self._node = client._node
        future = in_spin_thread(self._node, client.send_goal_async, request,
                                feedback_callback=lambda m: self.feedback._on_msg(m.feedback))
        future.add_done_callback(self._on_answer)

    def _on_answer(self, future):
        self.handle = future.result()
        self._answered.set()
        if self.handle.accepted:
            self.handle.get_result_async().add_done_callback(self._on_result)
        else:
            self._ended.set()

    def _on_result(self, future):
        self.result = future.result()  # .status (action_msgs GoalStatus) and .result
        self._ended.set()

    def accepted(self, timeout: float = 30.0) -> bool:
        """Whether the server accepted the goal; AssertionError when it did not answer."""
        assert self._answered.wait(timeout), f"no answer to the goal within {timeout} s"
        return self.handle.accepted

    def wait(self, timeout: float):
        """The action's result (GetResult response: .status and .result); None on timeout."""
        return self.result if self._ended.wait(timeout) else None

    def cancel(self, timeout: float = 10.0):
        """Ask for a cancel; the CancelGoal response (its goals_canceling)."""
        done, out = threading.Event(), []
        in_spin_thread(self._node, self.handle.cancel_goal_async).add_done_callback(
            lambda f: (out.append(f.result()), done.set()))
        assert done.wait(timeout), f"no answer to the cancel within {timeout} s"
        return out[0]


def send_push_box(client, target, stamp, **fields) -> GoalRun:
    """Send a PushBox goal to ``target`` [x, y, theta] (frame "world") with ``fields`` (the
    goal's other fields; ``frame`` overrides the target's frame)."""
    from push_planner.runs.episodes import push_box_goal
    frame = fields.pop("frame", "world")
    request = push_box_goal(target, stamp, **fields)
    request.target.header.frame_id = frame
    return GoalRun(client, request)


def rollout_starts(markers) -> list:
    """The first point (the planning pose) of every rollout line in a /planner/rollouts
    MarkerArray, as (x, y)."""
    return [(m.points[0].x, m.points[0].y) for m in markers.markers
            if m.ns == "rollouts" and m.points]


def wait_until(condition: Callable[[], bool], timeout: float, period: float = 0.05) -> bool:
    """Poll ``condition`` until it is true or ``timeout`` s passed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(period)
    return condition()
