"""A ForwardModel that asks ``model_server`` over DDS (ROS glue, not maths), and the planner
nodes' choice between it and a model loaded in-process.

``predict`` sends one batched PredictPush request and blocks until the answer arrives. The node
that owns the client must be spun by an executor in another thread (mppi_node plans in a worker
thread for this reason).
"""
from __future__ import annotations

import threading

import numpy as np
import torch

from push_common.qos import PREDICT_QOS
from push_interfaces.srv import PredictPush
from push_models.base import ForwardModel, Prediction
from push_models.predict_request import from_field, to_field


def in_process_model(path: str):
    """The model of a planner node's ``model_path``: the file (or built-in name) loaded with
    push_models.io.load_forward_model, or None for "" (ask the service). Raises what loading
    raises."""
    if not path:
        return None
    from push_models.io import load_forward_model  # torch-heavy: only when a file is named
    return load_forward_model(path)


class ModelUnavailable(RuntimeError):
    """The model service is missing, timed out or answered success=false."""


class ServiceForwardModel(ForwardModel):
    """Forward model behind a PredictPush service."""

    model_type = "service"

    def __init__(self, node, service_name: str = "/forward_model/predict",
                 timeout: float = 5.0, callback_group=None):
        self._node = node
        self._client = node.create_client(PredictPush, service_name, qos_profile=PREDICT_QOS,
                                          callback_group=callback_group)
        self.service_name = service_name
        self.timeout = timeout
        self.calls = 0

    def available(self, wait: float = 0.0) -> bool:
        return self._client.wait_for_service(timeout_sec=wait)

    def _call(self, states: np.ndarray, actions: np.ndarray):
        if not self._client.service_is_ready():
            raise ModelUnavailable(f"service {self.service_name} is not available")
        request = PredictPush.Request(states=to_field(states), actions=to_field(actions))
        done = threading.Event()
        future = self._client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(self.timeout):
            self._client.remove_pending_request(future)
            raise ModelUnavailable(
                f"no answer from {self.service_name} within {self.timeout:.1f} s")
        response = future.result()
        if response is None:
            raise ModelUnavailable(f"{self.service_name} returned no response")
        if not response.success:
            raise ModelUnavailable(f"{self.service_name} refused: {response.message}")
        self.calls += 1
        return response

    def predict(self, states: torch.Tensor, actions: torch.Tensor) -> Prediction:
        """[N, 3] tensors in, Prediction of tensors (dtype of ``states``) out."""
        r = self._call(states.detach().cpu().double().numpy(),
                       actions.detach().cpu().double().numpy())
        dtype = states.dtype

        def t(field, cols=3):
            return torch.from_numpy(from_field(field, cols)).to(dtype)

        return Prediction(t(r.mean), t(r.sigma), t(r.sigma_epistemic),
                          t(r.uncertainty, 1).reshape(-1))

    def predict_numpy(self, states, actions) -> Prediction:
        r = self._call(np.asarray(states, float).reshape(-1, 3),
                       np.asarray(actions, float).reshape(-1, 3))
        return Prediction(from_field(r.mean), from_field(r.sigma),
                          from_field(r.sigma_epistemic), from_field(r.uncertainty, 1).ravel())


def model_sources(node, settings, callback_group) -> tuple[ServiceForwardModel, object]:
    """What a planner node plans with: the PredictPush client of ``settings.predict_service``
    and the in-process model of ``settings.model_path`` (None when it is empty, or when it does
    not load: the reason is logged and the node uses the service)."""
    service = ServiceForwardModel(node, settings.predict_service,
                                  timeout=settings.model_timeout, callback_group=callback_group)
    try:
        model = in_process_model(settings.model_path)
    except Exception as exc:  # noqa: BLE001 - any loading error: plan with the service
        node.get_logger().error(f"cannot load model_path '{settings.model_path}': {exc}; "
                                "using the service")
        model = None
    return service, model
