"""Message <-> array conversions for the planner nodes (ROS glue)."""
from __future__ import annotations

import math
from typing import Optional

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from push_common.geometry import yaw_from_quaternion


def state_to_quaternion(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def pose_to_state(pose: Pose) -> Optional[np.ndarray]:
    """[x, y, theta] of a Pose, or None if any value is non-finite or the quaternion is zero."""
    q = pose.orientation
    values = [pose.position.x, pose.position.y, q.x, q.y, q.z, q.w]
    if not all(math.isfinite(v) for v in values) or (q.x * q.x + q.y * q.y + q.z * q.z
                                                     + q.w * q.w) < 1e-12:
        return None
    return np.array([pose.position.x, pose.position.y, yaw_from_quaternion((q.x, q.y, q.z, q.w))])


def state_to_pose(state, z: float = 0.0) -> Pose:
    return Pose(position=Point(x=float(state[0]), y=float(state[1]), z=float(z)),
                orientation=state_to_quaternion(float(state[2])))


def state_to_pose_stamped(state, stamp, frame: str = "world", z: float = 0.0) -> PoseStamped:
    msg = PoseStamped(pose=state_to_pose(state, z))
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    return msg


def _cost_colour(c: float) -> ColorRGBA:
    """0 (lowest cost) green -> 1 (highest) red."""
    return ColorRGBA(r=float(c), g=float(1.0 - c), b=0.1, a=0.8)


def rollout_markers(rollouts: np.ndarray, costs: np.ndarray, uncertainty: np.ndarray, stamp,
                    frame: str = "world", max_rollouts: int = 60, z: float = 0.0) -> MarkerArray:
    """The sampled rollouts as line strips coloured by cost, and circles whose radius is the
    predicted uncertainty at each predicted state (as in the paper's figures).

    Args:
        rollouts: [N, T + 1, 3] sampled states (row 0 the start).
        costs: [N] cost of each sample.
        uncertainty: [N, T] sigma-hat (m) of each sampled transition.
    """
    n = rollouts.shape[0]
    order = np.argsort(costs)[:max_rollouts]
    lo, hi = float(costs[order].min()), float(costs[order].max())
    span = max(hi - lo, 1e-12)
    out = MarkerArray()
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = frame
    clear.header.stamp = stamp
    out.markers.append(clear)
    for k, i in enumerate(order):
        line = Marker(ns="rollouts", id=k, type=Marker.LINE_STRIP, action=Marker.ADD)
        line.header.frame_id = frame
        line.header.stamp = stamp
        line.scale.x = 0.002
        line.color = _cost_colour((float(costs[i]) - lo) / span)
        line.pose.orientation.w = 1.0
        line.points = [Point(x=float(p[0]), y=float(p[1]), z=z) for p in rollouts[i]]
        out.markers.append(line)
    best = int(order[0]) if n else 0
    for t in range(uncertainty.shape[1] if n else 0):
        circle = Marker(ns="uncertainty", id=t, type=Marker.CYLINDER, action=Marker.ADD)
        circle.header.frame_id = frame
        circle.header.stamp = stamp
        p = rollouts[best, t + 1]
        circle.pose = Pose(position=Point(x=float(p[0]), y=float(p[1]), z=z),
                           orientation=Quaternion(w=1.0))
        r = max(float(uncertainty[best, t]), 1e-4)
        circle.scale.x = circle.scale.y = 2.0 * r
        circle.scale.z = 0.001
        circle.color = ColorRGBA(r=0.2, g=0.4, b=1.0, a=0.3)
        out.markers.append(circle)
    return out
