"""The planar world's robot: a free pusher rod on a Cartesian gantry (pybullet URDF; no rclpy).

Three prismatic joints ``pusher_x``, ``pusher_y``, ``pusher_z`` carry a vertical rod (the same
PusherSpec as Baxter's): the joint positions are the world coordinates of the rod's tip, so
forward kinematics is the identity and every Cartesian waypoint is its own joint solution. This
stands in for the paper's simulated pusher, which moved freely with no arm. The rod's yaw is
fixed; it is round, so that does not matter to a push.

:class:`GantryKinematics` has the part of push_sim.kinematics.BaxterKinematics that
``plan_push`` uses (``fk``, ``solve_path``, ``joint_names``, ``velocity``, ``pusher``,
``config.yaw_candidates``), so the executor plans a gantry push with the same waypoints, the
same workspace check and the same timing as a Baxter push.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from push_common.settings import setting
from push_common.world_config import PusherSpec, check_config

JOINT_NAMES = ("pusher_x", "pusher_y", "pusher_z")
ARM = "gantry"
PUSHER_LINK = "pusher"
# Joint speed limits (m/s) and forces (N) of the gantry's axes.
VELOCITY_LIMIT = 1.0
EFFORT_LIMIT = 100.0
# Tip speeds (m/s) between pushes: the transit above the table, and going down and up. The
# stroke itself keeps the executor's push_speed, the same as Baxter's.
TRANSIT_SPEED = 0.8
VERTICAL_SPEED = 0.4
# What the executor's PushPlanConfig takes for the gantry (it is no arm: its axes may go flat out).
PLAN_SPEEDS = dict(transit_speed=TRANSIT_SPEED, vertical_speed=VERTICAL_SPEED, velocity_scale=1.0)


@dataclass(frozen=True)
class GantryConfig:
    """What the executor reads of a kinematics config (push_sim.kinematics.KinematicsConfig)."""

    position_tolerance: float = setting(0.002, "Largest accepted tip position error (m); the "
                                               "gantry's FK is exact.", lo=0.0005, hi=0.05)
    yaw_candidates: tuple = setting((0.0,), "The rod's yaw (rad); fixed.")

    def __post_init__(self):
        check_config(self)


def joint_limits(table_x: Sequence[float], table_y: Sequence[float], table_height: float,
                 margin: float = 0.15) -> dict[str, tuple[float, float]]:
    """(lower, upper) of each joint: the table's extent plus ``margin``, and from 2 mm above the
    table top to 0.5 m above it (m)."""
    return {"pusher_x": (table_x[0] - margin, table_x[1] + margin),
            "pusher_y": (table_y[0] - margin, table_y[1] + margin),
            "pusher_z": (table_height + 0.002, table_height + 0.5)}


def _inertial(mass: float, size: float) -> str:
    i = mass * size * size / 6.0
    return (f'<inertial><mass value="{mass}"/><inertia ixx="{i}" iyy="{i}" izz="{i}" '
            f'ixy="0" ixz="0" iyz="0"/></inertial>')


def urdf_text(limits: dict[str, tuple[float, float]], pusher: PusherSpec = PusherSpec()) -> str:
    """The gantry's URDF: base (fixed at the world origin) -> x -> y -> z -> rod."""
    axes = {"pusher_x": "1 0 0", "pusher_y": "0 1 0", "pusher_z": "0 0 1"}
    links = ["gantry_base", "gantry_x", "gantry_y", PUSHER_LINK]
    parts = ['<?xml version="1.0"?>', '<robot name="gantry_pusher">',
             f'<link name="gantry_base">{_inertial(0.0, 0.1)}</link>',
             f'<link name="gantry_x">{_inertial(0.1, 0.05)}</link>',
             f'<link name="gantry_y">{_inertial(0.1, 0.05)}</link>']
    r, h = pusher.radius, pusher.length
    geometry = f'<geometry><cylinder radius="{r}" length="{h}"/></geometry>'
    # The rod's tip is the z joint's frame; the rod rises from it.
    parts.append(f'<link name="{PUSHER_LINK}">{_inertial(pusher.mass, h)}'
                 f'<visual><origin xyz="0 0 {h / 2}"/>{geometry}'
                 '<material name="grey"><color rgba="0.3 0.3 0.3 1"/></material></visual>'
                 f'<collision><origin xyz="0 0 {h / 2}"/>{geometry}</collision></link>')
    for k, name in enumerate(JOINT_NAMES):
        lo, hi = limits[name]
        parts.append(f'<joint name="{name}" type="prismatic"><parent link="{links[k]}"/>'
                     f'<child link="{links[k + 1]}"/><origin xyz="0 0 0"/>'
                     f'<axis xyz="{axes[name]}"/><limit lower="{lo}" upper="{hi}" '
                     f'velocity="{VELOCITY_LIMIT}" effort="{EFFORT_LIMIT}"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


def write_urdf(out_dir: Path | str, limits: dict[str, tuple[float, float]],
               pusher: PusherSpec = PusherSpec()) -> Path:
    path = Path(out_dir) / "gantry_pusher.urdf"
    path.write_text(urdf_text(limits, pusher))
    return path


class GantryKinematics:
    """Kinematics of the gantry (module docstring). ``limits`` as from :func:`joint_limits`."""

    def __init__(self, limits: dict[str, tuple[float, float]],
                 pusher: PusherSpec = PusherSpec(), config: GantryConfig = GantryConfig()):
        self.joint_names = list(JOINT_NAMES)
        self.lower = np.array([limits[n][0] for n in JOINT_NAMES])
        self.upper = np.array([limits[n][1] for n in JOINT_NAMES])
        self.velocity = np.full(3, VELOCITY_LIMIT)
        self.pusher = pusher
        self.config = config

    def fk(self, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Tip position [3] (m) and the rod's orientation [3, 3] (pointing down) at ``q`` [3]."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (3,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be 3 finite joint positions, got {q.tolist()}")
        return q.copy(), np.diag([1.0, -1.0, -1.0])

    def solve_path(self, waypoints, yaw: float, q_start: Sequence[float]) -> np.ndarray:
        """Joint positions [P, 3] of the waypoints (their own positions); PlanningError
        (STATUS_OUT_OF_WORKSPACE) for a waypoint beyond the joint limits."""
        from push_sim.kinematics import STATUS_OUT_OF_WORKSPACE, check_limits
        q = np.array([np.asarray(wp.position, dtype=float) for wp in waypoints])
        for k, row in enumerate(q):
            check_limits(row, self.lower, self.upper, JOINT_NAMES, "m", STATUS_OUT_OF_WORKSPACE,
                         k, waypoints[k].label)
        return q

    def close(self) -> None:
        """Nothing to release (kept for the executor, which closes its kinematics)."""


def home_position(initial_box_pose: Sequence[float], table_height: float) -> tuple:
    """Where the tip waits: 0.2 m above the table over the box's start."""
    return (float(initial_box_pose[0]), float(initial_box_pose[1]), table_height + 0.2)


def is_gantry_joint(name: str) -> bool:
    return name in JOINT_NAMES

