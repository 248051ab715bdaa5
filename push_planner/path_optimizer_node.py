"""path_optimizer_node: the paper's Algorithm 2 on a live graph.

On every new goal (``/goal_pose``, or ``/planner/path_request``: mppi_node's, latched, for a
``/push_box`` goal that asks for planned waypoints) it computes the uncertainty heat map through
the forward model (``/forward_model/predict``, or in-process from ``model_path``), optimises a
low-uncertainty path of waypoints from the box's current position to the goal, and publishes it on
``/planner/waypoints`` (nav_msgs/Path, latched; the last pose is the goal) and the heat map on
``/planner/heatmap`` (nav_msgs/OccupancyGrid, latched, uncertainty scaled to 0-100 for RViz).
mppi_node follows such a path when its last pose is its goal.
"""
from __future__ import annotations

import threading
import time
from typing import Optional

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node

from push_common.qos import LATCHED
from push_common.ros_params import changes, declare, read
from push_common.runtime import run_node, stop_worker
from push_models.base import set_torch_threads
from push_planner.config import PathOptimizerConfig, PathOptimizerNodeSettings, in_workspace
from push_planner.path_optimizer import Heatmap, heatmap_from_model, optimise_path
from push_planner.ros_conversions import pose_to_state, state_to_pose_stamped
from push_planner.service_model import (
    ModelUnavailable,
    in_process_model,
    model_sources,
)

#: Seconds to wait, after a goal, for a /box/pose newer than it (the path's start).
FRESH_POSE_WAIT = 2.0
#: PathOptimizerConfig's bounds are not parameters of their own: they are ``workspace``'s.
_BOUNDS = ("x_min", "x_max")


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


def declare_parameters(node) -> None:
    """Declare every parameter of path_optimizer_node on ``node`` (from the configs' metadata)."""
    declare(node, PathOptimizerNodeSettings)
    declare(node, PathOptimizerConfig, skip=_BOUNDS)


def read_parameters(node, changed: Optional[dict] = None):
    """(PathOptimizerNodeSettings, PathOptimizerConfig) of ``node``'s parameters with
    ``changed`` applied; the config's x_min/x_max are the workspace's corners. Raises
    ValueError/TypeError naming the first bad one."""
    settings = read(node, PathOptimizerNodeSettings, changed)
    x_min, x_max = settings.bounds()
    config = read(node, PathOptimizerConfig, changed, skip=_BOUNDS,
                  base=PathOptimizerConfig(x_min=x_min, x_max=x_max))
    return settings, config


class PathOptimizerNode(Node):
    """Algorithm 2 as a ROS 2 node (module docstring). Its parameters are every field of
    PathOptimizerConfig (x_min/x_max come from ``workspace``) and PathOptimizerNodeSettings,
    declared from their metadata; a change is validated whole (configs and model file) before
    any of it is applied."""

    def __init__(self):
        super().__init__("path_optimizer_node")
        declare_parameters(self)
        settings, config = read_parameters(self)

        self._path_pub = self.create_publisher(Path, "/planner/waypoints", LATCHED)
        self._grid_pub = self.create_publisher(OccupancyGrid, "/planner/heatmap", LATCHED)
        cb = ReentrantCallbackGroup()
        self.create_subscription(PoseStamped, "/box/pose", self._on_pose, 10, callback_group=cb)
        self.create_subscription(PoseStamped, "/goal_pose", self._on_goal, 10, callback_group=cb)
        # mppi_node's requests for the /push_box goals that ask for planned waypoints
        self.create_subscription(PoseStamped, "/planner/path_request", self._on_goal, LATCHED,
                                 callback_group=cb)
        self._service_model, self._model = model_sources(self, settings,
                                                          MutuallyExclusiveCallbackGroup())
        self._lock = threading.Condition()
        self._settings, self._config = settings, config
        self._pose: Optional[np.ndarray] = None
        self._pose_seq = 0          # /box/pose messages received
        self._pose_seq_at_goal = 0  # ... when the last goal came
        self._goal: Optional[np.ndarray] = None
        self._goal_seq = 0
        self._stop = threading.Event()
        self._service_model.stop = self._stop  # a call in flight ends with the node
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        self.get_logger().info("path_optimizer_node ready")

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate the whole change (both configs, and the model file if model_path is in it)
        and only then apply it; the next goal is planned with it."""
        changed = changes(params)
        try:
            settings, config = read_parameters(self, changed)
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=f"refused: {exc}")
        model = self._model
        if "model_path" in changed:
            try:
                model = in_process_model(settings.model_path)
            except Exception as exc:  # noqa: BLE001 - any loading error refuses the change
                return SetParametersResult(successful=False,
                                           reason=f"cannot load {settings.model_path}: {exc}")
        with self._lock:
            self._settings, self._config, self._model = settings, config, model
            self._service_model.timeout = settings.model_timeout
        return SetParametersResult(successful=True)

    def _on_pose(self, msg):
        s = pose_to_state(msg.pose)
        if s is not None:
            with self._lock:
                self._pose = s
                self._pose_seq += 1
                self._lock.notify_all()

    def _on_goal(self, msg):
        g = pose_to_state(msg.pose)
        with self._lock:
            workspace = self._settings.workspace
        if g is None or not in_workspace(workspace, g[0], g[1]):
            self.get_logger().warning("ignored a goal that is non-finite or outside the workspace")
            return
        with self._lock:
            self._goal = g
            self._goal_seq += 1
            self._pose_seq_at_goal = self._pose_seq
            self._lock.notify_all()

    def _loop(self):
        done_seq = 0
        while not self._stop.is_set():
            with self._lock:
                self._lock.wait_for(lambda done=done_seq: self._goal_seq != done
                                    or self._stop.is_set(), timeout=0.5)
                if self._goal_seq == done_seq or self._stop.is_set():
                    continue
                # The path starts where the box is when the goal came (a goal often follows a
                # reset of the box): a pose that arrived after the goal, if one comes soon.
                fresh = self._lock.wait_for(
                    lambda: self._pose_seq > self._pose_seq_at_goal or self._stop.is_set(),
                    timeout=FRESH_POSE_WAIT)
                seq, goal, pose = self._goal_seq, self._goal.copy(), self._pose
                settings, config, model = self._settings, self._config, self._model
            if pose is None:
                self.get_logger().warning("no /box/pose yet; waiting to plan the path",
                                          throttle_duration_sec=5.0)
                time.sleep(0.2)
                continue
            if not fresh:
                self.get_logger().warning(f"no /box/pose within {FRESH_POSE_WAIT:.0f} s of the "
                                          "goal; the path starts at the last pose received")
            try:
                self._plan(pose.copy(), goal, settings, config, model)
                done_seq = seq
            except ModelUnavailable as exc:
                self.get_logger().warning(f"model unavailable ({exc}); retrying",
                                          throttle_duration_sec=5.0)
                time.sleep(1.0)
            except Exception as exc:  # noqa: BLE001 - keep serving later goals
                self.get_logger().error(f"path optimisation failed: {type(exc).__name__}: {exc}")
                done_seq = seq

    def heatmap(self, settings: Optional[PathOptimizerNodeSettings] = None,
                model=None) -> Heatmap:
        """The heat map of Experiment 1's builder (path_optimizer.heatmap_from_model), dilated
        by the ``footprint``: the map the path is optimised over (and published)."""
        settings = settings or self._settings
        model = model if model is not None else self._model
        return heatmap_from_model(model if model is not None else self._service_model,
                                  list(settings.workspace), settings.resolution,
                                  num_actions=settings.num_actions, seed=settings.seed,
                                  through_centre=settings.through_centre, max_rows=50000,
                                  footprint=settings.footprint)

    def _plan(self, pose: np.ndarray, goal: np.ndarray, settings: PathOptimizerNodeSettings,
              config: PathOptimizerConfig, model) -> None:
        t0 = time.perf_counter()
        hm = self.heatmap(settings, model)
        t1 = time.perf_counter()
        stamp = self.get_clock().now().to_msg()
        self._grid_pub.publish(heatmap_to_grid(hm, stamp))
        start = np.clip(pose[:2], config.x_min, config.x_max)
        result = optimise_path(start, goal[:2], hm, config,
                               rng=np.random.default_rng(settings.seed))
        path = Path()
        path.header.stamp = stamp
        path.header.frame_id = "world"
        # the lowest-cost path seen: on a flat heat map the noisy updates only random-walk, and
        # the last iterate can be worse than the straight line it started from
        wps = result.best_waypoints if result.best_waypoints is not None else result.waypoints
        for xy in wps:
            path.poses.append(state_to_pose_stamped([xy[0], xy[1], goal[2]], stamp))
        path.poses[-1] = state_to_pose_stamped(goal, stamp)
        self._path_pub.publish(path)
        self.get_logger().info(
            f"path of {len(wps)} waypoints from ({start[0]:.3f}, {start[1]:.3f}) to "
            f"({goal[0]:.3f}, {goal[1]:.3f}): cost {result.initial_cost:.4f} (straight line) -> "
            f"{result.best_cost:.4f} (best of {result.iterations} iterations; last "
            f"{result.cost:.4f}) "
            f"(heat map {t1 - t0:.2f} s, optimisation {time.perf_counter() - t1:.2f} s)")

    def shutdown(self) -> None:
        stop_worker(self._thread, self._lock, self._stop)


def main(args=None):
    set_torch_threads()
    return run_node(PathOptimizerNode, "path_optimizer_node", num_threads=1, args=args)
