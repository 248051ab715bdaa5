"""A ForwardModel that asks ``model_server`` over DDS (ROS glue, not maths), the mirror of
model_server's model in-process, and the planner nodes' choice between them and a model file.

``predict`` sends one batched PredictPush request and blocks until the answer arrives. The node
that owns the client must be spun by an executor in another thread (mppi_node plans in a worker
thread for this reason).
"""
from __future__ import annotations

import threading
import time

import numpy as np
import torch

from push_common.qos import LATCHED, PREDICT_QOS
from push_interfaces.msg import ModelInfo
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
        self.model_name = "no answer yet"  # model_name of the last answer
        # set by the node when it stops: a call waiting for an answer gives up at once
        self.stop = threading.Event()

    def available(self, wait: float = 0.0) -> bool:
        return self._client.wait_for_service(timeout_sec=wait)

    def _call(self, states: np.ndarray, actions: np.ndarray):
        if not self._client.service_is_ready():
            raise ModelUnavailable(f"service {self.service_name} is not available")
        request = PredictPush.Request(states=to_field(states), actions=to_field(actions))
        done = threading.Event()
        future = self._client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        # in slices, so that a node shutting down (SIGINT) does not sit out the timeout
        deadline = time.monotonic() + self.timeout
        while not done.wait(min(0.1, max(0.0, deadline - time.monotonic()))):
            stopping = self.stop.is_set() or not self._node.context.ok()
            if stopping or time.monotonic() >= deadline:
                self._client.remove_pending_request(future)
                if stopping:
                    raise ModelUnavailable(f"stopped while waiting for {self.service_name}")
                raise ModelUnavailable(
                    f"no answer from {self.service_name} within {self.timeout:.1f} s")
        response = future.result()
        if response is None:
            raise ModelUnavailable(f"{self.service_name} returned no response")
        if not response.success:
            raise ModelUnavailable(f"{self.service_name} refused: {response.message}")
        self.calls += 1
        self.model_name = response.model_name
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


class ModelMirror:
    """model_server's model, loaded in-process: plans at in-process speed with the one served
    model (the paper's MPPI makes T (L + 1) model calls per push; through the service each is a
    round trip).

    Subscribes ``info_topic`` (model_server's latched ``/forward_model/info``, ModelInfo); an
    announcement of a model the mirror does not hold yet is kept as pending, and :meth:`poll`,
    called by the planning thread before every step, loads it there, so a model announced before
    a push is planned is the one that plans it. The file must have the SHA-256 that the server
    announced (a newer file in its place is not the served model); a file that is missing, has
    another digest or does not load is refused with the reason, and the last good model stays.
    """

    def __init__(self, node, info_topic: str = "/forward_model/info", callback_group=None):
        self._lock = threading.Lock()
        self._pending: dict | None = None
        self.model = None          # the mirrored model, None until one loaded
        self.announced: dict = {}  # the info of ``model``
        self.error = ""            # why the last announcement was not taken ("" when it was)
        self.info_topic = info_topic
        node.create_subscription(ModelInfo, info_topic, self._on_info, LATCHED,
                                 callback_group=callback_group)

    def _on_info(self, msg) -> None:
        info = {"loaded": bool(msg.loaded), "model_path": msg.model_path, "sha256": msg.sha256,
                "version": int(msg.version), "error": msg.error, "model_kind": msg.model_kind}
        with self._lock:
            self._pending = info

    def _key(self, info: dict) -> tuple:
        return info.get("model_path"), info.get("version"), info.get("sha256")

    def poll(self) -> tuple[bool, str]:
        """Adopt a pending announcement: (whether the model changed, what happened: '' when
        nothing was pending)."""
        with self._lock:
            info, self._pending = self._pending, None
        if info is None:
            return False, ""
        if not info.get("loaded") or not info.get("model_path"):
            return False, (f"model_server announces no model ({info.get('error') or 'none'});"
                           " planning with " + (self.describe() or "nothing yet"))
        if self.model is not None and self._key(info) == self._key(self.announced):
            return False, ""
        path, digest = str(info["model_path"]), str(info.get("sha256") or "")
        try:
            if digest:
                from push_models.io import sha256_of  # torch-heavy, as in_process_model
                found = sha256_of(path)
                if found != digest:
                    raise ValueError(f"its SHA-256 is {found[:12]}, model_server loaded "
                                     f"{digest[:12]} (replaced since; a newer announcement "
                                     "follows)")
            model = in_process_model(path)
        except Exception as exc:  # noqa: BLE001 - any failure keeps the last good model
            self.error = (f"cannot mirror {path} v{info.get('version')}: {exc}; kept "
                          f"{self.describe() or 'no model'}")
            return False, self.error
        self.model, self.announced, self.error = model, info, ""
        return True, f"mirroring {self.describe()}"

    def describe(self) -> str:
        """'<file> v<server version>' of the mirrored model, '' before the first."""
        if self.model is None:
            return ""
        return f"{self.announced.get('model_path')} v{self.announced.get('version')}"
