"""model_server: answers batched forward-model predictions over DDS.

Service ``/forward_model/predict`` (push_interfaces/PredictPush): N states and actions in, the
model's mean next state, total and epistemic sigma and the scalar uncertainty out. Topic
``/forward_model/info`` (std_msgs/String, JSON, latched): the loaded model's description.

Parameter ``model_path``: a model file written by push_train, ``box2d`` for the built-in Box2D
baseline (nominal parameters), or ``physics`` for the pybullet physics model (the world's own
engine and nominal friction). Setting it at run time loads the new file first and switches atomically
when it loaded; a bad file is refused with the reason and the old model keeps serving.
"""
from __future__ import annotations

import json
import threading
import time
from collections import deque

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult, IntegerRange
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from push_models.base import set_torch_threads
from push_planner.node_main import spin
from push_interfaces.srv import PredictPush
from push_models.predict_request import MAX_ROWS, RequestError, parse_request, to_field
from push_models.service_qos import PREDICT_QOS

BUILTIN_PHYSICS = "physics"
BUILTIN_PHYSICS_ACCURATE = "physics-accurate"
BUILTIN_BOX2D = "box2d"


def load_forward_model(path: str):
    """Load ``path``: a model file, or a built-in physics model; raises ValueError with the reason.

    ``physics`` is the pybullet physics baseline with planning settings (time step 1/120 s,
    pusher at 0.4 m/s, 0.08 s settling, 10 solver iterations): 0.09 s for N = 150 rows against
    1.0 s for ``physics-accurate`` (PhysicsConfig's defaults: 1/240 s, 0.1 m/s, 0.3 s, 50), and
    2.7 mm / 2.3 degrees from it on average over the same random pushes. MPPI makes 42 model calls
    per push at the paper's setting, so only the planning settings are usable for it.

    ``box2d`` is the paper's MPPI-Box2D baseline (push_models.box2d_model): a planar Box2D push
    with the world's nominal box and friction numbers and nothing else (not an oracle), about
    26 ms for N = 150 rows. A box2d model fitted on data (push_train --model box2d) is a file.
    """
    if path == BUILTIN_BOX2D:
        from push_models.box2d_model import Box2DConfig, Box2DModel
        return Box2DModel(Box2DConfig.from_world_config())
    if path in (BUILTIN_PHYSICS, BUILTIN_PHYSICS_ACCURATE):
        from push_models.physics import PhysicsConfig, PhysicsModel
        if path == BUILTIN_PHYSICS_ACCURATE:
            return PhysicsModel(PhysicsConfig())
        return PhysicsModel(PhysicsConfig(time_step=1.0 / 120.0, pusher_speed=0.4,
                                          settle_time=0.08, solver_iterations=10))
    from push_models.io import load_model
    return load_model(path)


class ModelServer(Node):
    """Serves PredictPush from one loaded forward model, swappable at run time."""

    def __init__(self):
        super().__init__("model_server")
        self.declare_parameter(
            "model_path", "", ParameterDescriptor(
                description="Model file to serve (written by push_train), 'box2d' for the "
                            "built-in Box2D baseline, or 'physics' ('physics-accurate') for the "
                            "built-in pybullet physics model. "
                            "Empty: no model, every request is answered success=false until "
                            "one is set."))
        self.declare_parameter(
            "max_rows", MAX_ROWS, ParameterDescriptor(
                description="Largest N accepted in one request.",
                integer_range=[IntegerRange(from_value=1, to_value=MAX_ROWS, step=1)]))
        self.declare_parameter(
            "stats_period", 30.0, ParameterDescriptor(
                description="Seconds between log lines with request rate and latency (0: off)."))

        self._model = None
        self._model_name = ""
        self._model_path = ""
        self._lock = threading.Lock()  # one prediction at a time; swaps happen between them
        self._latencies = deque(maxlen=2000)
        self._requests = 0
        self._refused = 0
        self._stats_since = time.monotonic()

        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self._info_pub = self.create_publisher(String, "/forward_model/info", latched)

        path = self.get_parameter("model_path").value
        if path:
            try:
                self._swap(path)
            except Exception as exc:  # noqa: BLE001 - a bad file must not kill the server
                self.get_logger().error(f"could not load model_path '{path}': {exc}")
                self._publish_info(error=str(exc))
        else:
            self.get_logger().warning("no model_path set: requests are refused until one is set")
            self._publish_info(error="no model loaded")
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._srv = self.create_service(PredictPush, "/forward_model/predict", self._on_predict,
                                        qos_profile=PREDICT_QOS)
        period = float(self.get_parameter("stats_period").value)
        if period > 0:
            self.create_timer(period, self._log_stats)
        self.get_logger().info("serving /forward_model/predict")

    # --- model management -----------------------------------------------------------------
    def _swap(self, path: str) -> None:
        model = load_forward_model(path)  # raises on a bad file; the old model stays
        with self._lock:
            self._model = model
            self._model_path = path
            self._model_name = f"{path} ({model.model_type})"
        self.get_logger().info(f"loaded model {self._model_name}")
        self._publish_info()

    def _publish_info(self, error: str = "") -> None:
        info = {"model_path": self._model_path, "loaded": self._model
                is not None, "name": self._model_name, "error": error}
        if self._model is not None:
            try:
                info["description"] = self._model.describe()
            except Exception as exc:  # noqa: BLE001
                info["description_error"] = str(exc)
        self._info_pub.publish(String(data=json.dumps(info, default=str)))

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "model_path":
                if not isinstance(p.value, str) or not p.value:
                    return SetParametersResult(successful=False,
                                               reason="model_path must be a non-empty string")
                try:
                    self._swap(p.value)
                except Exception as exc:  # noqa: BLE001
                    reason = f"kept {self._model_name or 'no model'}: cannot load '{p.value}': {exc}"
                    self.get_logger().error(reason)
                    return SetParametersResult(successful=False, reason=reason)
            elif p.name == "stats_period" and not (isinstance(p.value, float) and p.value >= 0):
                return SetParametersResult(successful=False, reason="stats_period must be >= 0")
        return SetParametersResult(successful=True)

    # --- service ----------------------------------------------------------------------------
    def _on_predict(self, request, response):
        t0 = time.perf_counter()
        self._requests += 1
        response.model_name = self._model_name
        try:
            states, actions = parse_request(request.states, request.actions,
                                            int(self.get_parameter("max_rows").value))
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
    rclpy.init(args=args)
    node = ModelServer()
    spin(node, num_threads=1)  # one request at a time: the model is not shared across threads
