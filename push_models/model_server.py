"""model_server: answers batched forward-model predictions over DDS.

Service ``/forward_model/predict`` (push_interfaces/PredictPush): N states and actions in, the
model's mean next state, total and epistemic sigma and the scalar uncertainty out. Topic
``/forward_model/info`` (push_interfaces/ModelInfo, latched): the loaded model, with what a
planner needs to mirror it in-process (mppi_node's ``model_source: mirror``): the file's path,
its SHA-256, a version that counts the models this server has loaded, the model's kind and box
size, and its description (JSON).

Parameter ``model_path``: a model file written by push_train, ``box2d`` for the built-in Box2D
baseline (nominal parameters), or ``physics`` for the pybullet physics model (the world's own
engine and nominal friction). Setting it at run time loads the new file first and switches
atomically when it loaded; a bad file is refused with the reason and the old model keeps serving.
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from push_common.qos import LATCHED, PREDICT_QOS
from push_common.ros_params import changes, declare, read
from push_common.runtime import run_node
from push_common.settings import setting
from push_interfaces.msg import ModelInfo
from push_interfaces.srv import PredictPush
from push_models.base import box_half_extents, place_model, resolve_device, set_torch_threads
from push_models.io import load_forward_model, sha256_of
from push_models.predict_request import MAX_ROWS, RequestError, parse_request, to_field


@dataclass(frozen=True)
class ServerSettings:
    """model_server's parameters; every one may change while it serves."""

    model_path: str = setting("", "Model file to serve (written by push_train), 'box2d' for the "
                                  "built-in Box2D baseline, or 'physics' ('physics-accurate') "
                                  "for the built-in pybullet physics model. Empty: no model, "
                                  "every request is answered success=false until one is set.")
    max_rows: int = setting(MAX_ROWS, "Largest N accepted in one request.", lo=1, hi=MAX_ROWS)
    stats_period: float = setting(30.0, "Seconds between log lines with request rate and "
                                        "latency (0: off).", lo=0.0)
    model_required: bool = setting(False, "Refuse to start (exit 2 with the reason) when the "
                                   "model_path given at start does not load, instead of "
                                   "serving refusals until a good one is set (the launch files "
                                   "set it: a bad model argument stops the launch).",
                                   read_only=True)
    device: str = setting("cpu", "Where the served model computes: 'cpu', or 'cuda' (the "
                          "first GPU; without one, the CPU and a warning). Only the E-MDN moves "
                          "to a GPU; the GP, Box2D and physics models stay on the CPU.",
                          choices=("cpu", "cuda"), read_only=True)


class ModelServer(Node):
    """Serves PredictPush from one loaded forward model, swappable at run time."""

    def __init__(self):
        super().__init__("model_server")
        self.settings = declare(self, ServerSettings)
        self._model = None
        self._model_name = ""
        self._model_path = ""
        self._sha256 = ""
        self._version = 0  # models loaded so far; the info and every answer carry it
        self._lock = threading.Lock()  # one prediction at a time; swaps happen between them
        self._latencies = deque(maxlen=2000)
        self._requests = 0
        self._refused = 0
        self._stats_since = time.monotonic()
        self._stats_timer = None

        self._info_pub = self.create_publisher(ModelInfo, "/forward_model/info", LATCHED)
        self._device, note = resolve_device(self.settings.device)
        if note:
            self.get_logger().warning(f"device: {note}")

        path = self.settings.model_path
        if path:
            try:
                self._use(*self._load(path))
            except Exception as exc:
                if self.settings.model_required:
                    raise ValueError(f"model_path '{path}' does not load: {exc}") from exc
                self.get_logger().error(f"could not load model_path '{path}': {exc}")
                self._publish_info(error=str(exc))
        elif self.settings.model_required:
            raise ValueError("model_required is set but model_path is empty")
        else:
            self.get_logger().warning("no model_path set: requests are refused until one is set")
            self._publish_info(error="no model loaded")
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._srv = self.create_service(PredictPush, "/forward_model/predict", self._on_predict,
                                        qos_profile=PREDICT_QOS)
        self._start_stats(self.settings.stats_period)
        self.get_logger().info("serving /forward_model/predict")

    # --- model management -----------------------------------------------------------------
    def _load(self, path: str) -> tuple:
        """(announced path, SHA-256, model) of ``path``: a file is announced by its absolute path
        and hashed before it is loaded (a trainer replaces files atomically, so a mirror that
        finds another digest knows a newer file is there); a built-in name as it is, no hash.
        The model is put on the server's device where it can go."""
        if os.path.exists(path):
            path = os.path.abspath(path)
            digest = sha256_of(path)
        else:
            digest = ""
        model = load_forward_model(path)
        device, note = place_model(model, self._device)
        if note:
            self.get_logger().info(note)
        self.get_logger().info(f"{path} computes on {device}")
        return path, digest, model

    def _use(self, path: str, digest: str, model) -> None:
        """Serve ``model`` (loaded from ``path``) from the next request on."""
        with self._lock:
            self._model = model
            self._model_path = path
            self._sha256 = digest
            self._version += 1
            self._model_name = f"{path} ({model.model_type}) v{self._version}"
        self.get_logger().info(f"loaded model {self._model_name}")
        self._publish_info()

    def _start_stats(self, period: float) -> None:
        if self._stats_timer is not None:
            self.destroy_timer(self._stats_timer)
            self._stats_timer = None
        if period > 0:
            self._stats_timer = self.create_timer(period, self._log_stats)

    def _publish_info(self, error: str = "") -> None:
        model = self._model
        info = ModelInfo(loaded=model is not None, model_path=self._model_path,
                         sha256=self._sha256, version=self._version,
                         name=self._model_name or "", error=error,
                         box_half_extents=[math.nan, math.nan])
        info.header.stamp = self.get_clock().now().to_msg()
        if model is not None:
            info.model_kind = str(getattr(model, "model_type", type(model).__name__))
            half = box_half_extents(model, default=(math.nan, math.nan))
            info.box_half_extents = [float(v) for v in half]
            try:
                info.description = json.dumps(model.describe(), default=str)
            except Exception as exc:  # noqa: BLE001 - the info topic reports it, serving goes on
                info.description = json.dumps({"description_error": str(exc)})
        self._info_pub.publish(info)

    def _on_set_parameters(self, params) -> SetParametersResult:
        """The whole change is checked first (the settings, and a new model_path loaded);
        only then is any of it applied, so a refused change leaves the server as it was."""
        changed = changes(params)
        try:
            settings = read(self, ServerSettings, changed)
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        loaded = None
        if "model_path" in changed:
            if not settings.model_path:
                return SetParametersResult(successful=False,
                                           reason="model_path must be a non-empty string")
            try:
                loaded = self._load(settings.model_path)
            except Exception as exc:  # noqa: BLE001 - any failure to load refuses the file
                reason = (f"kept {self._model_name or 'no model'}: cannot load "
                          f"'{settings.model_path}': {exc}")
                self.get_logger().error(reason)
                return SetParametersResult(successful=False, reason=reason)
        if loaded is not None:
            self._use(*loaded)
        if settings.stats_period != self.settings.stats_period:
            self._start_stats(settings.stats_period)
        self.settings = settings
        return SetParametersResult(successful=True)

    # --- service ----------------------------------------------------------------------------
    def _on_predict(self, request, response):
        t0 = time.perf_counter()
        self._requests += 1
        response.model_name = self._model_name
        try:
            states, actions = parse_request(request.states, request.actions,
                                            self.settings.max_rows)
            with self._lock:
                model = self._model
                if model is None:
                    raise RequestError("no model loaded: set the model_path parameter")
                pred = model.predict_numpy(states, actions)
            for name in ("mean", "sigma", "sigma_epistemic"):
                value = getattr(pred, name)
                if not np.isfinite(value).all():
                    raise RequestError(f"the model produced non-finite {name}")
            response.mean = to_field(pred.mean)
            response.sigma = to_field(pred.sigma)
            response.sigma_epistemic = to_field(pred.sigma_epistemic)
            response.uncertainty = to_field(pred.uncertainty)
            response.success = True
            response.message = ""
        except RequestError as exc:
            self._refused += 1
            response.success = False
            response.message = str(exc)
            self.get_logger().warning(f"refused request: {exc}", throttle_duration_sec=5.0)
        except Exception as exc:  # noqa: BLE001 - keep serving whatever happens
            self._refused += 1
            response.success = False
            response.message = f"prediction failed: {type(exc).__name__}: {exc}"
            self.get_logger().error(response.message)
        self._latencies.append(time.perf_counter() - t0)
        return response

    def _log_stats(self) -> None:
        now = time.monotonic()
        dt = max(now - self._stats_since, 1e-9)
        if self._latencies:
            lat = np.array(self._latencies) * 1e3
            self.get_logger().info(
                f"{self._requests} requests ({self._requests / dt:.1f}/s), {self._refused} "
                f"refused; latency p50 {np.percentile(lat, 50):.2f} ms, "
                f"p99 {np.percentile(lat, 99):.2f} ms")
        self._requests = self._refused = 0
        self._latencies.clear()
        self._stats_since = now


def main(args=None):
    set_torch_threads()
    # One request at a time: the model is not shared across threads.
    return run_node(ModelServer, "model_server", num_threads=1, args=args)
