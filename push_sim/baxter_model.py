"""Rethink Robotics' Baxter from the installed ``example-robot-data`` package (pure, no pybullet).

The package ships ``baxter_description`` (BSD-3) with mesh URIs of the form
``package://example-robot-data/robots/...``, which pybullet cannot resolve. :func:`prepare_urdf`
writes a temporary copy with those URIs rewritten to absolute paths into the installed package and
with a pusher tool added to each gripper; the installed file is never modified.

The pusher tool (both arms, identical): a rigid cylinder of radius ``PusherSpec.radius`` and length
``PusherSpec.length`` fixed to the ``<arm>_gripper`` frame (Baxter's own finger-tip end point),
along that frame's +z axis, which points away from the wrist (down when the gripper points down).
Its end is the link ``<arm>_pusher_tip``: the point that inverse kinematics places at the push
height and that touches the box. Why a tool: Baxter's two fingers are 38 mm apart and would touch
the box at two points; with the rod the fingers stay ``length`` above the rod's end, that is above
the box top, and the contact is one vertical line on the rod, as the planar push model assumes.
"""
from __future__ import annotations

import importlib.metadata
import logging
import re
from pathlib import Path

from push_common.world_config import PusherSpec

_LOG = logging.getLogger(__name__)

DISTRIBUTION = "example-robot-data"
URDF_IN_PACKAGE = "robots/baxter_description/urdf/baxter.urdf"
PACKAGE_URI = "package://example-robot-data/"

ARMS = ("right", "left")
ARM_JOINT_SUFFIXES = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")


def arm_joint_names(arm: str) -> list[str]:
    """The seven revolute joints of ``arm`` ('right' or 'left'), shoulder to wrist."""
    if arm not in ARMS:
        raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")
    return [f"{arm}_{s}" for s in ARM_JOINT_SUFFIXES]


def pusher_tip_link(arm: str) -> str:
    """Name of the pusher's end link of ``arm``."""
    if arm not in ARMS:
        raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")
    return f"{arm}_pusher_tip"


def package_share_dir() -> Path:
    """``share/example-robot-data`` of the installed distribution (located through its RECORD)."""
    try:
        dist = importlib.metadata.distribution(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError as exc:
        raise FileNotFoundError(
            f"the Python distribution {DISTRIBUTION!r} is not installed (pip install "
            f"example-robot-data==6.0.0; scripts/setup.sh does it)") from exc
    for entry in dist.files or ():
        text = str(entry).replace("\\", "/")
        if text.endswith("share/example-robot-data/" + URDF_IN_PACKAGE):
            urdf = Path(dist.locate_file(entry))
            return urdf.parents[len(Path(URDF_IN_PACKAGE).parts) - 1]
    raise FileNotFoundError(f"{DISTRIBUTION} is installed but holds no {URDF_IN_PACKAGE}")


def original_urdf_path() -> Path:
    """The installed, unmodified baxter.urdf."""
    path = package_share_dir() / URDF_IN_PACKAGE
    if not path.is_file():
        raise FileNotFoundError(f"{path} is listed by {DISTRIBUTION} but missing on disk")
    return path


def _inertial_xml(origin: str, mass: float, ixx: float, izz: float) -> str:
    return (f'<inertial>{origin}<mass value="{mass:.6f}"/><inertia ixx="{ixx:.3e}" ixy="0" '
            f'ixz="0" iyy="{ixx:.3e}" iyz="0" izz="{izz:.3e}"/></inertial>')


def _fixed_joint_xml(name: str, z: float, parent: str, child: str) -> str:
    return (f'<joint name="{name}" type="fixed"><origin rpy="0 0 0" xyz="0 0 {z:.6f}"/>'
            f'<parent link="{parent}"/><child link="{child}"/></joint>')


def _pusher_xml(arm: str, spec: PusherSpec) -> str:
    """The rod link on ``arm``'s gripper and its tip link (module docstring)."""
    r, h, m = spec.radius, spec.length, spec.mass
    centre = f'<origin rpy="0 0 0" xyz="0 0 {h / 2:.6f}"/>'
    rod = f'{centre}<geometry><cylinder length="{h:.6f}" radius="{r:.6f}"/></geometry>'
    material = '<material name="pusher_orange"><color rgba="1.0 0.5 0.0 1"/></material>'
    tip_origin = '<origin rpy="0 0 0" xyz="0 0 0"/>'
    return "\n".join([
        "  <!-- Pusher rod added by push_sim.baxter_model (not part of baxter_description). -->",
        f'  <link name="{arm}_pusher"><visual>{rod}{material}</visual>'
        f'<collision>{rod}</collision>'
        f'{_inertial_xml(centre, m, m * (3.0 * r * r + h * h) / 12.0, m * r * r / 2.0)}</link>',
        "  " + _fixed_joint_xml(f"{arm}_pusher_joint", 0.0, f"{arm}_gripper", f"{arm}_pusher"),
        f'  <link name="{arm}_pusher_tip">{_inertial_xml(tip_origin, 0.0001, 1e-8, 1e-8)}</link>',
        "  " + _fixed_joint_xml(f"{arm}_pusher_tip_joint", h, f"{arm}_pusher",
                                f"{arm}_pusher_tip"),
        ""])


def prepare_urdf(out_dir: Path | str, pusher: PusherSpec | None = PusherSpec()) -> Path:
    """Write ``baxter.urdf`` with absolute mesh paths (and the pusher tools) into ``out_dir``.

    Args:
        out_dir: an existing folder (typically a ``tempfile.TemporaryDirectory``).
        pusher: the tool to add to both grippers, or None for the plain robot.
    Returns:
        The path of the written file.
    """
    share = package_share_dir()
    text = original_urdf_path().read_text()
    count = text.count(PACKAGE_URI)
    text = text.replace(PACKAGE_URI, share.as_posix().rstrip("/") + "/")
    missing = [m for m in re.findall(r'filename="([^"]+)"', text) if not Path(m).is_file()]
    if missing:
        raise FileNotFoundError(f"baxter.urdf names {len(missing)} missing mesh file(s), "
                                f"first {missing[0]}")
    if pusher is not None:
        extra = "".join(_pusher_xml(arm, pusher) for arm in ARMS)
        closing = text.rfind("</robot>")
        if closing < 0:
            raise ValueError("baxter.urdf has no closing </robot> tag")
        text = text[:closing] + extra + text[closing:]
    out = Path(out_dir) / "baxter.urdf"
    out.write_text(text)
    _LOG.debug("wrote %s (%d package URIs rewritten)", out, count)
    return out
