"""Rendered frames of the simulated Baxter pushing the box (pure: pybullet, no rclpy).

:func:`render_push_strip` replays a sequence of push commands in a fresh, noise-free
:class:`~push_sim.world.PushWorld` from a start pose, plans every push with the executor's
kinematics, and grabs frames with pybullet's headless renderer (TinyRenderer: no GPU, no display)
while the arm moves. The frames are written as a PNG strip (a grid) and an animated GIF.
"""
from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from push_common.quiet import quiet_c
from push_common.world_config import WorldConfig
from push_sim.kinematics import (
    BaxterKinematics,
    KinematicsConfig,
    PlanningError,
    PushPlanConfig,
    plan_push,
)
from push_sim.world import PushWorld

with quiet_c():  # pybullet's start-up banner goes to the log, not the terminal
    import pybullet

LOG = logging.getLogger(__name__)


def grab(world: PushWorld, width: int = 320, height: int = 240,
         target=(0.5, -0.25, 0.0), distance: float = 1.7, yaw: float = 120.0,
         pitch: float = -32.0) -> np.ndarray:
    """One RGB frame [H, W, 3] uint8 of the world from a camera looking at ``target``."""
    c = world.client
    view = c.computeViewMatrixFromYawPitchRoll(list(target), distance, yaw, pitch, 0.0, 2)
    proj = c.computeProjectionMatrixFOV(55.0, width / height, 0.05, 5.0)
    _, _, rgba, _, _ = c.getCameraImage(width, height, view, proj,
                                        renderer=pybullet.ER_TINY_RENDERER)
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]


def render_pushes(start: Sequence[float], commands: Sequence[Sequence[float]],
                  frames_per_push: int = 4, seed: int = 0, arm: str = "right",
                  size=(320, 240)) -> list:
    """Replay ``commands`` (actions [s, alpha, L] each, push_common.geometry) from ``start``;
    returns the frames (the start, then ``frames_per_push`` per push)."""
    config = replace(WorldConfig(), noise=replace(WorldConfig().noise, enabled=False))
    world = PushWorld(config, seed=seed)
    kin = BaxterKinematics(replace(KinematicsConfig(), arm=arm), config.pusher)
    try:
        world.reset_box(start)
        frames = [grab(world, *size)]
        names = world.arm_joint_names(arm)
        for cmd in commands:
            _, q, _ = world.joint_state(names)
            try:
                traj = plan_push(kin, world.box_pose(), cmd[:3], q,
                                 config.box_size, config.table_height, PushPlanConfig())
            except PlanningError as exc:
                LOG.warning("skipped a push the replay cannot plan: %s", exc)
                continue
            total = int(np.ceil(traj.duration / config.time_step))
            every = max(1, total // frames_per_push)
            count = [0]

            def on_step(count=count, every=every):
                count[0] += 1
                if count[0] % every == 0 and len(frames) < 1 + frames_per_push * len(commands):
                    frames.append(grab(world, *size))
                return True
            world.run_trajectory(traj.joint_names, traj.times, traj.positions, settle_time=0.5,
                                 on_step=on_step)
        return frames
    finally:
        kin.close()
        world.close()


def save_strip(frames: list, png_path, gif_path=None, columns: int = 6) -> Path:
    """Frames as a grid PNG (and an animated GIF, 4 frames per second)."""
    from PIL import Image
    h, w = frames[0].shape[:2]
    rows = int(np.ceil(len(frames) / columns))
    sheet = np.full((rows * h, min(columns, len(frames)) * w, 3), 255, np.uint8)
    for k, f in enumerate(frames):
        r, c = divmod(k, columns)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = f
    Image.fromarray(sheet).save(png_path)
    if gif_path is not None:
        images = [Image.fromarray(f) for f in frames]
        images[0].save(gif_path, save_all=True, append_images=images[1:], duration=250, loop=0)
    return Path(png_path)


def render_push_strip(png_path, start, commands, seed: int = 0, max_pushes: int = 6,
                      gif_path: Optional[str] = None) -> Path:
    """Render the first ``max_pushes`` of ``commands`` from ``start`` into a PNG strip + GIF."""
    frames = render_pushes(start, list(commands)[:max_pushes], seed=seed)
    gif = gif_path if gif_path is not None else Path(png_path).with_suffix(".gif")
    return save_strip(frames, png_path, gif)
