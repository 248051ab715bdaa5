"""Helpers for topic-level tests: start the installed executables in their own process groups,
stop them by group, and talk to the graph from the test with a bounded wait everywhere.

Every wait has a timeout; no test sleeps and hopes. Processes are always ended by process group
(SIGINT, then SIGKILL after a grace period), also when a test fails (see the ``launch`` fixture in
conftest.py).
"""
from __future__ import annotations

import threading
import time
from typing import Callable

from rclpy.node import Node
from rclpy.qos import QoSProfile

from push_common.runtime import BackgroundNode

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

    def __init__(self, node: Node, msg_type, topic: str, qos):
        self.messages: list = []
        self._cond = threading.Condition()
        self.subscription = node.create_subscription(msg_type, topic, self._on_msg, qos)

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


def wait_until(condition: Callable[[], bool], timeout: float, period: float = 0.05) -> bool:
    """Poll ``condition`` until it is true or ``timeout`` s passed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(period)
    return condition()
