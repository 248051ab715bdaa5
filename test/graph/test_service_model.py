"""push_planner.service_model.ServiceForwardModel against a PredictPush server that does not
answer: the call gives up at its timeout with the reason, and at once when the node stops (a
planner shutting down mid-call must not sit out the timeout: mppi_node's SIGINT took 6 s)."""
import threading
import time

import numpy as np
import pytest

from push_common.runtime import BackgroundNode
from push_interfaces.srv import PredictPush
from push_planner.service_model import ModelUnavailable, ServiceForwardModel

from ros_helpers import wait_until

NAME = "/test_service_model/predict"


@pytest.fixture
def silent_server():
    """A PredictPush server whose callback waits for ``release`` (at most 30 s)."""
    release = threading.Event()
    called = threading.Event()
    node = BackgroundNode("silent_predict_server")

    def handle(_request, response):
        called.set()
        release.wait(30.0)
        response.success = False
        response.message = "released"
        return response
    node.node.create_service(PredictPush, NAME, handle)
    yield called
    release.set()
    node.close()


def call_in_thread(model):
    """predict_numpy in a thread; returns (thread, outcome list: [(seconds, exception)])."""
    out = []

    def run():
        t0 = time.monotonic()
        try:
            model.predict_numpy(np.zeros((1, 3)), np.zeros((1, 3)))
            out.append((time.monotonic() - t0, None))
        except ModelUnavailable as exc:
            out.append((time.monotonic() - t0, exc))
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, out


def test_a_call_without_answer_gives_up_at_its_timeout(silent_server):
    with BackgroundNode("service_model_client") as client:
        model = ServiceForwardModel(client.node, NAME, timeout=1.5)
        assert model.available(wait=20.0)
        thread, out = call_in_thread(model)
        thread.join(20.0)
        assert out and silent_server.is_set(), out
        seconds, exc = out[0]
        assert f"no answer from {NAME} within 1.5 s" in str(exc)
        assert 1.4 <= seconds < 5.0, seconds


def test_a_call_in_flight_ends_when_the_node_stops(silent_server):
    with BackgroundNode("service_model_client") as client:
        model = ServiceForwardModel(client.node, NAME, timeout=60.0)
        assert model.available(wait=20.0)
        thread, out = call_in_thread(model)
        assert wait_until(silent_server.is_set, 20.0), "the request never reached the server"
        model.stop.set()
        thread.join(5.0)
        assert out, "the call did not end within 5 s of the stop (its timeout is 60 s)"
        _seconds, exc = out[0]
        assert f"stopped while waiting for {NAME}" in str(exc)
