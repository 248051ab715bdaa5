"""What sim_node shows RViz and Foxglove (ROS glue): the scene as markers, the robot's links as
transforms.

``/sim/markers`` (visualization_msgs/MarkerArray, latched, frame ``world``):

* ``table``: the table top (its true size and height);
* ``zones`` / ``patches`` / ``holes``: the unpredictable zones (red), fixed friction patches
  (blue) and holes in the table top (black), flat on the table;
* ``box``: the box at its pose, of its true size, coloured by the predicted uncertainty
  sigma-hat of the planner's last push (green 0 mm to red at ``SIGMA_RED`` and above; grey
  before the first push);
* ``goal``: the planner's goal, a flat outline of the box there.

All of them come from /planner/status (goal, last_uncertainty) and the world itself.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

WORLD_FRAME = "world"
SIGMA_RED = 0.05  # m: sigma-hat drawn fully red
GREY = ColorRGBA(r=0.6, g=0.6, b=0.6, a=1.0)


def sigma_colour(sigma: Optional[float]) -> ColorRGBA:
    """Green (0) to red (SIGMA_RED and above); grey when there is none (or it is not finite)."""
    if sigma is None or not math.isfinite(sigma):
        return GREY
    f = min(max(sigma / SIGMA_RED, 0.0), 1.0)
    return ColorRGBA(r=float(f), g=float(1.0 - f), b=0.0, a=1.0)


def _marker(ns: str, kind: int, stamp, mid: int = 0) -> Marker:
    m = Marker(ns=ns, id=mid, type=kind, action=Marker.ADD)
    m.header.frame_id = WORLD_FRAME
    m.header.stamp = stamp
    m.pose.orientation.w = 1.0
    return m


def scene_markers(config, regions: Sequence, stamp) -> list[Marker]:
    """The table and the zones/patches/holes (``regions``: TableSurface.regions()) of
    WorldConfig ``config``."""
    table = _marker("table", Marker.CUBE, stamp)
    (cx, cy), (sx, sy) = config.table_center, config.table_size
    t = config.table_thickness
    table.pose.position = Point(x=float(cx), y=float(cy), z=float(config.table_height - t / 2))
    table.scale = Vector3(x=float(sx), y=float(sy), z=float(t))
    table.color = ColorRGBA(r=0.55, g=0.42, b=0.3, a=1.0)
    out = [table]
    colours = {"zone": ColorRGBA(r=0.9, g=0.1, b=0.1, a=0.45),
               "patch": ColorRGBA(r=0.1, g=0.3, b=0.9, a=0.35),
               "hole": ColorRGBA(r=0.02, g=0.02, b=0.02, a=1.0)}
    names = {"zone": "zones", "patch": "patches", "hole": "holes"}
    for k, (kind, region) in enumerate(regions):
        m = _marker(names[kind], Marker.CUBE, stamp, k)
        m.pose.position = Point(x=float(sum(region.x) / 2), y=float(sum(region.y) / 2),
                                z=float(config.table_height + 0.0005))
        m.scale = Vector3(x=float(region.x[1] - region.x[0]),
                          y=float(region.y[1] - region.y[0]), z=0.001)
        m.color = colours[kind]
        out.append(m)
    return out


def box_marker(position, orientation, box_size, sigma: Optional[float], stamp) -> Marker:
    """The box at ``position`` / ``orientation`` (xyzw), of ``box_size`` [x, y, z] (m)."""
    m = _marker("box", Marker.CUBE, stamp)
    m.pose = Pose(position=Point(x=float(position[0]), y=float(position[1]),
                                 z=float(position[2])),
                  orientation=Quaternion(x=float(orientation[0]), y=float(orientation[1]),
                                         z=float(orientation[2]), w=float(orientation[3])))
    m.scale = Vector3(x=float(box_size[0]), y=float(box_size[1]), z=float(box_size[2]))
    m.color = sigma_colour(sigma)
    return m


def goal_marker(goal, box_size, z: float, stamp) -> Optional[Marker]:
    """The box's outline at ``goal`` [x, y, theta]; None when there is no (finite) goal."""
    if goal is None or not all(math.isfinite(v) for v in goal):
        return None
    m = _marker("goal", Marker.LINE_STRIP, stamp)
    a, b = box_size[0] / 2, box_size[1] / 2
    c, s = math.cos(goal[2]), math.sin(goal[2])
    corners = [(-a, -b), (a, -b), (a, b), (-a, b), (-a, -b)]
    m.points = [Point(x=float(goal[0] + c * x - s * y), y=float(goal[1] + s * x + c * y),
                      z=float(z)) for x, y in corners]
    m.scale.x = 0.004
    m.color = ColorRGBA(r=0.1, g=0.8, b=0.2, a=1.0)
    return m


def marker_array(markers) -> MarkerArray:
    return MarkerArray(markers=[m for m in markers if m is not None])


def tf_message(link_poses: dict, box_pose, stamp, box_frame: str = "box"):
    """A tf2_msgs/TFMessage of world -> every robot link and world -> ``box_frame``; None when
    tf2_msgs is not importable (no ROS install: the PyPI wheels do not carry it)."""
    try:
        from geometry_msgs.msg import TransformStamped
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None
    out = TFMessage()
    items = list(link_poses.items()) + [(box_frame, box_pose)]
    for child, (pos, orn) in items:
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = WORLD_FRAME
        t.child_frame_id = child
        t.transform.translation = Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2]))
        t.transform.rotation = Quaternion(x=float(orn[0]), y=float(orn[1]), z=float(orn[2]),
                                          w=float(orn[3]))
        out.transforms.append(t)
    return out


def tf_available() -> bool:
    try:
        import tf2_msgs.msg  # noqa: F401
    except ImportError:
        return False
    return True
