"""path_optimizer_node: the paper's Algorithm 2 on a live graph.

On every new goal (``/goal_pose``) it computes the uncertainty heat map through the forward model
(``/forward_model/predict``, or in-process from ``model_path``), optimises a low-uncertainty path
of waypoints from the box's current position to the goal, and publishes it on
``/planner/waypoints`` (nav_msgs/Path, latched; the last pose is the goal) and the heat map on
``/planner/heatmap`` (nav_msgs/OccupancyGrid, latched, uncertainty scaled to 0-100 for RViz).
mppi_node follows such a path when its last pose is its goal.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Optional

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from push_planner.node_main import spin
from push_models.base import set_torch_threads
from push_planner.path_optimizer import (Heatmap, PathOptimizerConfig, heatmap_from_model,
                                         optimise_path)
from push_planner.ros_conversions import pose_to_state, state_to_pose_stamped
from push_planner.service_model import ModelUnavailable, ServiceForwardModel


def heatmap_to_grid(heatmap: Heatmap, stamp, frame: str = "world") -> OccupancyGrid:
    """OccupancyGrid of a heat map, values scaled linearly so that the maximum is 100."""
    grid = OccupancyGrid()
    grid.header.stamp = stamp
    grid.header.frame_id = frame
    xs, ys = heatmap.xs, heatmap.ys
    res = float(xs[1] - xs[0])
    grid.info.resolution = res
    grid.info.width = len(xs)
    grid.info.height = len(ys)
    grid.info.origin.position.x = float(xs[0] - res / 2)
    grid.info.origin.position.y = float(ys[0] - res / 2)
    grid.info.origin.orientation.w = 1.0
    g = np.nan_to_num(np.asarray(heatmap.grid, float), nan=0.0, posinf=0.0)
    top = float(g.max()) or 1.0
    grid.data = np.clip(np.rint(100.0 * g / top), 0, 100).astype(np.int8).ravel().tolist()
    return grid


class PathOptimizerNode(Node):
    def __init__(self):
        super().__init__("path_optimizer_node")
        d = PathOptimizerConfig()

        def declare(name, default, description, floats=None, ints=None):
            desc = ParameterDescriptor(description=description)
            if floats:
                desc.floating_point_range = [FloatingPointRange(from_value=float(floats[0]),
                                                                to_value=float(floats[1]))]
            if ints:
                desc.integer_range = [IntegerRange(from_value=int(ints[0]),
                                                   to_value=int(ints[1]), step=1)]
            self.declare_parameter(name, default, desc)

        declare("model_path", "", "Model file to load in-process; empty: ask the PredictPush "
                "service.")
        declare("predict_service", "/forward_model/predict", "PredictPush service name.")
        declare("model_timeout", 30.0, "Seconds to wait for one prediction answer.",
                floats=(0.01, 3600.0))
        declare("workspace", [0.45, 1.05, -0.65, 0.25], "Heat-map extent and the path's state "
                "constraints [x_min, x_max, y_min, y_max] (world, m).")
        declare("resolution", 0.02, "Heat-map cell size, m.", floats=(0.001, 1.0))
        declare("num_actions", 32, "Monte Carlo (action, box yaw) samples per heat-map cell.",
                ints=(1, 4096))
        declare("through_centre", False, "Heat-map pushes pass through the box centre (for "
                "models trained on such pushes, as the planar experiments' are).")
        declare("num_waypoints", d.num_waypoints, "T: waypoints, start and goal included.",
                ints=(3, 1000))
        declare("num_samples", d.num_samples, "N: sampled paths per iteration.",
                ints=(1, 100000))
        declare("alpha", d.alpha, "Positive multiplier of the uncertainty cost.",
                floats=(1e-9, 1e9))
        declare("noise_std", d.noise_std, "Standard deviation of waypoint perturbations, m.",
                floats=(1e-6, 10.0))
        declare("epsilon", d.epsilon, "Stop when the cost changes by less than this.",
                floats=(0.0, 1e9))
        declare("max_iterations", d.max_iterations, "Iteration cap.", ints=(1, 1000000))
        declare("smoothness_weight", d.smoothness_weight, "Weight of the squared second "
                "differences (0 = the paper's cost).", floats=(0.0, 1e9))
        declare("temperature", d.temperature, "h of the path-integral weights (normalised).",
                floats=(1e-6, 1e6))
        declare("densify", d.densify, "Extra heat-map checks per segment.", ints=(0, 100))
        declare("seed", 0, "Seed of the optimiser's and the heat map's random numbers.",
                ints=(0, 2**31 - 1))
        self.add_on_set_parameters_callback(self._check_parameters)

        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self._path_pub = self.create_publisher(Path, "/planner/waypoints", latched)
        self._grid_pub = self.create_publisher(OccupancyGrid, "/planner/heatmap", latched)
        cb = ReentrantCallbackGroup()
        self.create_subscription(PoseStamped, "/box/pose", self._on_pose, 10, callback_group=cb)
        self.create_subscription(PoseStamped, "/goal_pose", self._on_goal, 10, callback_group=cb)
        self._service_model = ServiceForwardModel(
            self, self.get_parameter("predict_service").value,
            timeout=self.get_parameter("model_timeout").value,
            callback_group=MutuallyExclusiveCallbackGroup())
        self._model = None
        path = self.get_parameter("model_path").value
        if path:
            from push_models.model_server import load_forward_model
            try:
                self._model = load_forward_model(path)
            except Exception as exc:  # noqa: BLE001
                self.get_logger().error(f"cannot load model_path '{path}': {exc}; using the "
                                        "service")
        self._lock = threading.Condition()
        self._pose: Optional[np.ndarray] = None
        self._goal: Optional[np.ndarray] = None
        self._goal_seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        self.get_logger().info("path_optimizer_node ready")

    def _check_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "workspace":
                w = list(p.value)
                if len(w) != 4 or w[0] >= w[1] or w[2] >= w[3] or not all(map(math.isfinite, w)):
                    return SetParametersResult(successful=False, reason=f"workspace must be "
                                               f"[x_min, x_max, y_min, y_max], got {w}")
        return SetParametersResult(successful=True)

    def _p(self, name):
        return self.get_parameter(name).value

    def _on_pose(self, msg):
        s = pose_to_state(msg.pose)
        if s is not None:
            with self._lock:
                self._pose = s

    def _on_goal(self, msg):
        g = pose_to_state(msg.pose)
        x0, x1, y0, y1 = self._p("workspace")
        if g is None or not (x0 <= g[0] <= x1 and y0 <= g[1] <= y1):
            self.get_logger().warning("ignored a goal that is non-finite or outside the workspace")
            return
        with self._lock:
            self._goal = g
            self._goal_seq += 1
            self._lock.notify_all()

    def _loop(self):
        done_seq = 0
        while not self._stop.is_set():
            with self._lock:
                self._lock.wait_for(lambda: self._goal_seq != done_seq or self._stop.is_set(),
                                    timeout=0.5)
                if self._goal_seq == done_seq or self._stop.is_set():
                    continue
                seq, goal, pose = self._goal_seq, self._goal.copy(), self._pose
            if pose is None:
                self.get_logger().warning("no /box/pose yet; waiting to plan the path",
                                          throttle_duration_sec=5.0)
                time.sleep(0.2)
                continue
            try:
                self._plan(pose.copy(), goal)
                done_seq = seq
            except ModelUnavailable as exc:
                self.get_logger().warning(f"model unavailable ({exc}); retrying",
                                          throttle_duration_sec=5.0)
                time.sleep(1.0)
            except Exception as exc:  # noqa: BLE001 - keep serving later goals
                self.get_logger().error(f"path optimisation failed: {type(exc).__name__}: {exc}")
                done_seq = seq

    def heatmap(self) -> Heatmap:
        """The heat map of Experiment 1's builder (path_optimizer.heatmap_from_model)."""
        model = self._model if self._model is not None else self._service_model
        return heatmap_from_model(model, self._p("workspace"), float(self._p("resolution")),
                                  num_actions=int(self._p("num_actions")),
                                  seed=int(self._p("seed")),
                                  through_centre=bool(self._p("through_centre")),
                                  max_rows=50000)

    def _plan(self, pose: np.ndarray, goal: np.ndarray) -> None:
        t0 = time.perf_counter()
        hm = self.heatmap()
        t1 = time.perf_counter()
        stamp = self.get_clock().now().to_msg()
        self._grid_pub.publish(heatmap_to_grid(hm, stamp))
        x0, x1, y0, y1 = self._p("workspace")
        config = PathOptimizerConfig(
            num_waypoints=int(self._p("num_waypoints")), num_samples=int(self._p("num_samples")),
            alpha=float(self._p("alpha")), noise_std=float(self._p("noise_std")),
            epsilon=float(self._p("epsilon")), max_iterations=int(self._p("max_iterations")),
            x_min=(x0, y0), x_max=(x1, y1), smoothness_weight=float(self._p("smoothness_weight")),
            temperature=float(self._p("temperature")), densify=int(self._p("densify")))
        start = np.clip(pose[:2], [x0, y0], [x1, y1])
        result = optimise_path(start, goal[:2], hm, config,
                               rng=np.random.default_rng(int(self._p("seed"))))
        path = Path()
        path.header.stamp = stamp
        path.header.frame_id = "world"
        # the lowest-cost path seen: on a flat heat map the noisy updates only random-walk, and
        # the last iterate can be worse than the straight line it started from
        wps = result.best_waypoints if result.best_waypoints is not None else result.waypoints
        for i, xy in enumerate(wps):
            theta = goal[2]
            path.poses.append(state_to_pose_stamped([xy[0], xy[1], theta], stamp))
        path.poses[-1] = state_to_pose_stamped(goal, stamp)
        self._path_pub.publish(path)
        self.get_logger().info(
            f"path of {len(wps)} waypoints: cost {result.initial_cost:.4f} (straight line) -> "
            f"{result.best_cost:.4f} (best of {result.iterations} iterations; last "
            f"{result.cost:.4f}) "
            f"(heat map {t1 - t0:.2f} s, optimisation {time.perf_counter() - t1:.2f} s)")

    def shutdown(self):
        self._stop.set()
        with self._lock:
            self._lock.notify_all()
        self._thread.join(timeout=5.0)


def main(args=None):
    set_torch_threads()
    rclpy.init(args=args)
    node = PathOptimizerNode()
    spin(node, num_threads=1)  # every callback is short: one thread is enough
