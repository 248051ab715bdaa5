"""The simulated push world: Baxter, a table, a box and the floor in one pybullet client (no rclpy).

* One ``BulletClient`` per world, DIRECT unless ``gui=True``; fixed time step
  (``WorldConfig.time_step``, 1/240 s), ``deterministicOverlappingPairs=1``, no real-time mode,
  no sleeping. The simulation only moves in :meth:`PushWorld.step`, so a seed and a sequence of
  calls give the same run every time.
* Baxter (push_sim.baxter_model: the installed baxter.urdf with absolute mesh paths and a pusher
  rod on each gripper) with a fixed base at the world origin. All movable joints are held by
  position motors (URDF velocity limits, ``motor_force_scale`` x the URDF effort limits).
* The table is a static slab whose top is at ``table_height``; the floor a plane below it.
* The robot: Baxter for the "baxter" world; for the "planar" world a free pusher rod on a
  Cartesian gantry (push_sim.gantry), whose joints are the rod tip's world coordinates.
* The box is a multibody: its base is the body (the box minus 1 mm at the bottom, which the
  pusher touches) and a grid of fixed links (WorldConfig.pad_grid, 4 x 3 by default) are 1 mm
  foot pads (10 % of the mass together) tiling the bottom face, which touch the table. The box
  frame is at the centre of the full box. Pybullet multiplies the friction coefficients of two
  touching bodies, so the table and the floor have friction 1, each pad the box-table friction
  of the table tile under its centre (push_sim.surface.TableSurface, updated before every
  physics step), the body 1 and the pusher rod the pusher-box friction. Friction anchors are on
  for the box's links and the pusher: without them pybullet 3.2.7 applies no friction torque at
  a multibody link's contacts (a box on pads set spinning spins on for ever; measured).

Per-push randomness (NoiseConfig; :meth:`PushWorld.begin_push` draws it once per push from the
world's own ``numpy.random.Generator``): new friction for every cell of the unpredictable zones,
a friction jitter of the whole table and of the pusher, and contact-position noise (a small
planar offset of the whole robot).

Shapes: poses [3] = [x, y, theta] (world frame, m, m, rad); joint vectors [J].
"""
from __future__ import annotations

import logging
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from push_common.geometry import yaw_from_quaternion
from push_common.quiet import quiet_c
from push_common.world_config import WorldConfig, table_slabs
from push_sim import baxter_model, gantry
from push_sim.kinematics import close_bullet
from push_sim.surface import TableSurface

with quiet_c():  # pybullet's start-up banner goes to the log, not the terminal
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

_LOG = logging.getLogger(__name__)

GRAVITY = 9.81
PAD_THICKNESS = 0.001
# All foot pads' share of the box mass.
PADS_MASS_FRACTION = 0.10
# Off the table: the box centre is outside the table rectangle, or has dropped this far (m).
OFF_TABLE_DROP = 0.02
# Gains of pybullet's position motors (velocity-level: v = Kp (q* - q) / dt + Kd (v* - v)).
POSITION_GAIN = 0.2
VELOCITY_GAIN = 1.0
# Default thresholds for "the box is at rest".
REST_LINEAR = 1e-3   # m/s
REST_ANGULAR = 1e-2  # rad/s


@dataclass
class PushNoise:
    """What :meth:`PushWorld.begin_push` drew for one push (all nominal when noise is off)."""

    table_jitter: float                 # factor on every tile's friction for this push
    pusher_box_friction: float
    robot_offset: tuple[float, float]
    zone_fraction: float                # share of the box footprint on zone tiles at the start
    zone_cells_drawn: int               # zone cells given new friction for this push


@dataclass
class TrajectoryOutcome:
    """Result of :meth:`PushWorld.run_trajectory`."""

    final_error: float          # largest |q - q_last| at the end, rad
    duration: float             # simulated seconds, trajectory plus settling
    settled: bool               # the box came to rest before the settle time ran out
    box_on_table: bool
    aborted: bool = False


class PushWorld:
    """Baxter, table, box and floor; see the module docstring.

    Args:
        config: the world's numbers (WorldConfig).
        seed: seeds the world's random generator (the only randomness in the simulation).
        gui: open pybullet's GUI instead of DIRECT.
    """

    def __init__(self, config: WorldConfig = WorldConfig(), seed: int = 0, gui: bool = False):
        if not isinstance(config, WorldConfig):
            raise TypeError(f"config must be a WorldConfig, got {type(config).__name__}")
        self.config = config
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self._tmp = tempfile.TemporaryDirectory(prefix="push_sim_world_")
        with quiet_c():  # connecting prints argv[0]=
            self.client = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
        self.steps = 0
        c = self.client
        c.resetSimulation()
        c.setPhysicsEngineParameter(fixedTimeStep=config.time_step, numSubSteps=0,
                                    numSolverIterations=config.solver_iterations,
                                    deterministicOverlappingPairs=1)
        c.setGravity(0.0, 0.0, -GRAVITY)
        c.setRealTimeSimulation(0)
        if gui:
            c.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
            c.resetDebugVisualizerCamera(1.6, 60.0, -35.0, [0.6, -0.2, -0.2])
        self.surface = TableSurface(config.surface, config.table_rectangle)
        self._build_floor_and_table()
        self._build_robot()
        self._build_box()
        self._robot_offset = (0.0, 0.0)
        self.noise = PushNoise(1.0, config.pusher_box_friction, (0.0, 0.0), 0.0, 0)
        self._pad_mu = np.full(len(self._pad_xy), np.nan)
        self._apply_noise(self.noise)
        self.reset_box(config.initial_box_pose)
        # The world as built (bodies, joints, contacts): reseed() starts from it again.
        self._home_targets = dict(self._targets)
        self._initial_state = c.saveState()

    # --- construction -------------------------------------------------------------------------
    def _build_floor_and_table(self) -> None:
        c, cfg = self.client, self.config
        floor_shape = c.createCollisionShape(pybullet.GEOM_PLANE)
        self.floor_id = c.createMultiBody(0.0, floor_shape, -1, [0.0, 0.0, cfg.floor_height])
        # The top as slabs round the holes (one slab without holes), all of them static.
        z = cfg.table_height - cfg.table_thickness / 2
        self.table_ids = []
        for slab in table_slabs(cfg.table_rectangle, [h.region for h in cfg.surface.holes]):
            half = [(slab.x[1] - slab.x[0]) / 2, (slab.y[1] - slab.y[0]) / 2,
                    cfg.table_thickness / 2]
            shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
            visual = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half,
                                         rgbaColor=[0.6, 0.45, 0.3, 1.0])
            self.table_ids.append(c.createMultiBody(0.0, shape, visual, [sum(slab.x) / 2,
                                                                         sum(slab.y) / 2, z]))
        self.table_id = self.table_ids[0]
        colours = {"zone": [0.75, 0.2, 0.15, 1.0], "patch": [0.25, 0.25, 0.3, 1.0]}
        for kind, region in self.surface.regions():
            if kind == "hole":   # nothing to draw: the table has no top there
                continue
            phalf = [(region.x[1] - region.x[0]) / 2, (region.y[1] - region.y[0]) / 2, 0.0005]
            pvis = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=phalf,
                                       rgbaColor=colours[kind])
            # Visual only (no collision shape): their physics is the pads' friction.
            c.createMultiBody(0.0, -1, pvis, [sum(region.x) / 2, sum(region.y) / 2,
                                              cfg.table_height + 0.0002])
        for body in (self.floor_id, *self.table_ids):
            c.changeDynamics(body, -1, lateralFriction=1.0, spinningFriction=0.0,
                             rollingFriction=0.0, restitution=0.0)

    def _build_robot(self) -> None:
        c, cfg = self.client, self.config
        if cfg.name == "planar":
            table = cfg.table_rectangle
            limits = gantry.joint_limits(table.x, table.y, cfg.table_height)
            urdf = gantry.write_urdf(Path(self._tmp.name), limits, cfg.pusher)
            self.arms = {gantry.ARM: list(gantry.JOINT_NAMES)}
            pusher_links = [gantry.PUSHER_LINK]
            home = dict(zip(gantry.JOINT_NAMES,
                            gantry.home_position(cfg.initial_box_pose, cfg.table_height)))
        else:
            urdf = baxter_model.prepare_urdf(Path(self._tmp.name), cfg.pusher)
            self.arms = {arm: baxter_model.arm_joint_names(arm) for arm in baxter_model.ARMS}
            pusher_links = [f"{arm}_pusher" for arm in baxter_model.ARMS]
            home = {}
            home.update(zip(baxter_model.arm_joint_names("right"), cfg.right_home))
            home.update(zip(baxter_model.arm_joint_names("left"), cfg.left_home))
        with quiet_c():  # the importer's warnings (no inertial data for link ...) to the log
            self.robot_id = c.loadURDF(str(urdf), [0.0, 0.0, 0.0], useFixedBase=True)
        self.urdf_path = Path(urdf)  # the robot as loaded (sim_node's /robot_description)
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        self._limits: dict[str, tuple[float, float, float, float]] = {}
        self.movable_joints: list[str] = []
        for j in range(c.getNumJoints(self.robot_id)):
            info = c.getJointInfo(self.robot_id, j)
            name, jtype = info[1].decode(), info[2]
            self.joint_index[name] = j
            self.link_index[info[12].decode()] = j
            if jtype != pybullet.JOINT_FIXED:
                self.movable_joints.append(name)
                self._limits[name] = (info[8], info[9], info[11], info[10])
        self._targets = {name: float(home.get(name, 0.0)) for name in self.movable_joints}
        for name, value in self._targets.items():
            c.resetJointState(self.robot_id, self.joint_index[name], value, 0.0)
        self.pusher_links = [self.link_index[name] for name in pusher_links]
        for pusher in self.pusher_links:
            c.changeDynamics(self.robot_id, pusher, lateralFriction=cfg.pusher_box_friction,
                             spinningFriction=0.0, rollingFriction=0.0, restitution=0.0,
                             frictionAnchor=True)
        self._target_velocities = {name: 0.0 for name in self.movable_joints}
        self._apply_motors()

    def _build_box(self) -> None:
        c, cfg = self.client, self.config
        sx, sy, sz = cfg.box_size
        body_half = [sx / 2, sy / 2, (sz - PAD_THICKNESS) / 2]
        body_offset = [0.0, 0.0, PAD_THICKNESS / 2]
        body_shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=body_half,
                                            collisionFramePosition=body_offset)
        body_visual = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=body_half,
                                          visualFramePosition=body_offset,
                                          rgbaColor=[0.2, 0.4, 0.9, 1.0])
        nx, ny = cfg.pad_grid
        n = nx * ny
        pad_shape = c.createCollisionShape(
            pybullet.GEOM_BOX, halfExtents=[sx / (2 * nx), sy / (2 * ny), PAD_THICKNESS / 2])
        pad_z = -sz / 2 + PAD_THICKNESS / 2
        # A grid of pads 1 mm thick tiling the bottom face, under the body (box frame).
        self._pad_xy = np.array([[(i + 0.5) * sx / nx - sx / 2, (j + 0.5) * sy / ny - sy / 2]
                                 for i in range(nx) for j in range(ny)])
        pad_mass = cfg.box_mass * PADS_MASS_FRACTION / n
        self.box_id = c.createMultiBody(
            baseMass=cfg.box_mass * (1.0 - PADS_MASS_FRACTION), baseCollisionShapeIndex=body_shape,
            baseVisualShapeIndex=body_visual, basePosition=[0.0, 0.0, 1.0],
            linkMasses=[pad_mass] * n, linkCollisionShapeIndices=[pad_shape] * n,
            linkVisualShapeIndices=[-1] * n,
            linkPositions=[[x, y, pad_z] for x, y in self._pad_xy],
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=[0] * n, linkJointTypes=[pybullet.JOINT_FIXED] * n,
            linkJointAxis=[[0, 0, 1]] * n)
        for link in range(-1, n):
            c.changeDynamics(self.box_id, link,
                             lateralFriction=1.0 if link < 0 else cfg.box_table_friction,
                             spinningFriction=0.0, rollingFriction=0.0, restitution=0.0,
                             linearDamping=0.0, angularDamping=0.0, frictionAnchor=True)
        c.changeDynamics(self.box_id, -1,
                         activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING)

    def close(self) -> None:
        """Disconnect the client and delete the temporary URDF copy."""
        close_bullet(self.client, self._tmp)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- time -----------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time since construction (s): steps x time_step."""
        return self.steps * self.config.time_step

    def step(self, n: int = 1) -> None:
        """Advance the simulation by ``n`` fixed time steps; before each, every foot pad takes
        the friction of the tile under it."""
        if n < 0:
            raise ValueError(f"step count must be >= 0, got {n}")
        for _ in range(int(n)):
            self._update_pad_friction()
            self.client.stepSimulation()
            self.steps += 1

    def pad_positions(self) -> np.ndarray:
        """World (x, y) [P, 2] of the foot pads' centres."""
        pose = self.box_pose()
        c, s = math.cos(pose[2]), math.sin(pose[2])
        p = self._pad_xy
        return np.column_stack([pose[0] + c * p[:, 0] - s * p[:, 1],
                                pose[1] + s * p[:, 0] + c * p[:, 1]])

    def _update_pad_friction(self) -> None:
        mu = self.surface.friction_at(self.pad_positions()) * self.noise.table_jitter
        changed = np.flatnonzero(mu != self._pad_mu)
        for link in changed:
            self.client.changeDynamics(self.box_id, int(link), lateralFriction=float(mu[link]))
        self._pad_mu = mu

    # --- box ------------------------------------------------------------------------------------
    def pose_on_table(self, pose: Sequence[float]) -> Optional[str]:
        """None if a box at ``pose`` [3] would lie fully on the table, else why not."""
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            return f"pose must be 3 finite numbers [x, y, theta], got {pose.tolist()}"
        a, b = self.config.half_extents
        c, s = math.cos(pose[2]), math.sin(pose[2])
        corners = [(pose[0] + c * x - s * y, pose[1] + s * x + c * y)
                   for x, y in ((a, b), (-a, b), (-a, -b), (a, -b))]
        table = self.config.table_rectangle
        outside = [p for p in corners if not table.contains(*p)]
        if outside:
            return (f"box at [{pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f}] would not lie on the "
                    f"table (x {table.x[0]:.2f}..{table.x[1]:.2f}, y {table.y[0]:.2f}.."
                    f"{table.y[1]:.2f}): corner ({outside[0][0]:.3f}, {outside[0][1]:.3f}) is off")
        # Over a hole: any point of the footprint (its outline and a grid inside it) in one.
        u = np.linspace(-1.0, 1.0, 9)
        lx, ly = np.meshgrid(u * a, u * b)
        px = pose[0] + c * lx - s * ly
        py = pose[1] + s * lx + c * ly
        for hole in self.config.surface.holes:
            r = hole.region
            if np.any((px >= r.x[0]) & (px <= r.x[1]) & (py >= r.y[0]) & (py <= r.y[1])):
                return (f"box at [{pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f}] would lie over "
                        f"the hole {r}")
        return None

    def reset_box(self, pose: Sequence[float], settle_steps: int = 24) -> np.ndarray:
        """Put the box at rest at ``pose`` [3] on the table and let it settle ``settle_steps``.

        Raises ValueError (and leaves the box where it was) if the pose is not finite, the box
        would not lie fully on the table, or it would overlap the robot.
        Returns the box pose [3] after settling.
        """
        why = self.pose_on_table(pose)
        if why:
            raise ValueError(why)
        c = self.client
        old_pos, old_orn = c.getBasePositionAndOrientation(self.box_id)
        z = self.config.table_height + self.config.box_size[2] / 2 + 1e-4
        orn = c.getQuaternionFromEuler([0.0, 0.0, float(pose[2])])
        c.resetBasePositionAndOrientation(self.box_id, [float(pose[0]), float(pose[1]), z], orn)
        c.resetBaseVelocity(self.box_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        c.performCollisionDetection()
        if c.getClosestPoints(self.box_id, self.robot_id, 0.005):
            c.resetBasePositionAndOrientation(self.box_id, old_pos, old_orn)
            c.resetBaseVelocity(self.box_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
            raise ValueError(f"box at {np.round(pose, 3).tolist()} would touch the robot; "
                             "move the arm away first")
        self.step(settle_steps)
        return self.box_pose()

    def link_poses(self) -> dict[str, tuple[tuple, tuple]]:
        """{link name: (position, quaternion xyzw)} of the robot's base and every link, world
        frame (URDF link frames: what sim_node's /tf carries for RViz's robot model)."""
        c = self.client
        pos, orn = c.getBasePositionAndOrientation(self.robot_id)
        base = c.getBodyInfo(self.robot_id)[0].decode()
        out = {base: (tuple(pos), tuple(orn))}
        for name, index in self.link_index.items():
            state = c.getLinkState(self.robot_id, index, computeForwardKinematics=True)
            out[name] = (tuple(state[4]), tuple(state[5]))  # the URDF link frame
        return out

    def box_pose(self) -> np.ndarray:
        """[x, y, theta] of the box (world frame); theta is the yaw in (-pi, pi]."""
        pos, orn = self.client.getBasePositionAndOrientation(self.box_id)
        return np.array([pos[0], pos[1], yaw_from_quaternion(orn)])

    def box_pose_3d(self) -> tuple[np.ndarray, np.ndarray]:
        """Full box pose: position [3] (m) and quaternion [4] (x, y, z, w), world frame."""
        pos, orn = self.client.getBasePositionAndOrientation(self.box_id)
        return np.array(pos), np.array(orn)

    def box_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear [3] (m/s) and angular [3] (rad/s) velocity of the box."""
        lin, ang = self.client.getBaseVelocity(self.box_id)
        return np.array(lin), np.array(ang)

    def box_at_rest(self, linear: float = REST_LINEAR, angular: float = REST_ANGULAR) -> bool:
        lin, ang = self.box_velocity()
        return bool(np.linalg.norm(lin) < linear and np.linalg.norm(ang) < angular)

    def quiescent(self, linear: float = 1e-4, angular: float = 1e-3,
                  joint: float = 1e-3) -> bool:
        """True when the box (m/s, rad/s) and every robot joint (rad/s) are this still."""
        _, _, qd = self.joint_state()
        return self.box_at_rest(linear, angular) and bool(np.max(np.abs(qd)) < joint)

    def box_on_table(self) -> bool:
        """False once the box has left the table (centre outside it or over a hole, or
        dropped)."""
        pos, _ = self.box_pose_3d()
        cfg = self.config
        dropped = pos[2] < cfg.table_height + cfg.box_size[2] / 2 - OFF_TABLE_DROP
        over_hole = any(h.region.contains(pos[0], pos[1]) for h in cfg.surface.holes)
        return bool(cfg.table_rectangle.contains(pos[0], pos[1]) and not dropped
                    and not over_hole)

    # --- arm ------------------------------------------------------------------------------------
    def arm_joint_names(self, arm: Optional[str] = None) -> list[str]:
        """The joints of ``arm`` (default: the pushing arm, "right", or the planar world's
        "gantry")."""
        arm = self.default_arm if arm is None else arm
        if arm not in self.arms:
            raise ValueError(f"arm must be one of {list(self.arms)}, got {arm!r}")
        return list(self.arms[arm])

    @property
    def default_arm(self) -> str:
        return gantry.ARM if self.config.name == "planar" else "right"

    def joint_limits(self, names: Sequence[str]) -> dict[str, np.ndarray]:
        """URDF limits of ``names`` [J]: arrays ``lower``, ``upper`` (rad), ``velocity`` (rad/s),
        ``effort`` (N m)."""
        self._check_names(names)
        rows = np.array([self._limits[n] for n in names], dtype=float).reshape(-1, 4)
        return {"lower": rows[:, 0], "upper": rows[:, 1], "velocity": rows[:, 2],
                "effort": rows[:, 3]}

    def _check_names(self, names: Sequence[str]) -> None:
        unknown = [n for n in names if n not in self._limits]
        if unknown:
            raise ValueError(f"unknown or fixed joint(s) {unknown}; movable joints are "
                             f"{self.movable_joints}")

    def joint_state(self, names: Optional[Sequence[str]] = None) -> tuple[list[str], np.ndarray,
                                                                          np.ndarray]:
        """(names, positions [J] rad, velocities [J] rad/s); all movable joints by default."""
        names = list(self.movable_joints if names is None else names)
        self._check_names(names)
        states = self.client.getJointStates(self.robot_id, [self.joint_index[n] for n in names])
        return (names, np.array([s[0] for s in states]), np.array([s[1] for s in states]))

    def set_joint_targets(self, names: Sequence[str], positions: Sequence[float],
                          velocities: Optional[Sequence[float]] = None) -> None:
        """Position-control targets (rad) for ``names``, kept until changed. Motor speeds are
        capped at the URDF velocity limits; targets outside the joint limits raise ValueError."""
        self._check_names(names)
        positions = np.asarray(positions, dtype=float).reshape(-1)
        if positions.shape[0] != len(names) or not np.all(np.isfinite(positions)):
            raise ValueError(f"need {len(names)} finite positions, got {positions.tolist()}")
        lim = self.joint_limits(names)
        bad = (positions < lim["lower"] - 1e-6) | (positions > lim["upper"] + 1e-6)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(f"target {positions[i]:.4f} rad of {names[i]} is outside "
                             f"[{lim['lower'][i]:.4f}, {lim['upper'][i]:.4f}]")
        vel = np.zeros_like(positions) if velocities is None else np.asarray(velocities, float)
        for n, q, v in zip(names, positions, vel):
            self._targets[n] = float(q)
            self._target_velocities[n] = float(v)
        self._apply_motors(names)

    def _apply_motors(self, names: Optional[Sequence[str]] = None) -> None:
        names = list(self.movable_joints if names is None else names)
        scale = self.config.motor_force_scale
        for n in names:
            lower, upper, vmax, effort = self._limits[n]
            self.client.setJointMotorControl2(
                self.robot_id, self.joint_index[n], pybullet.POSITION_CONTROL,
                targetPosition=self._targets[n],
                targetVelocity=float(np.clip(self._target_velocities[n], -vmax, vmax)),
                positionGain=POSITION_GAIN, velocityGain=VELOCITY_GAIN, force=effort * scale,
                maxVelocity=vmax)

    def reseed(self, seed: int) -> None:
        """Start again from ``seed``: the random generator, the per-push noise nominal, the
        zones' friction at their layout, and every body, joint and contact as the world was
        built (robot at home, box at its initial pose, at rest), whatever ran before, so that
        what follows depends on the seed alone. ValueError for a negative seed."""
        if isinstance(seed, bool) or int(seed) != seed or seed < 0:
            raise ValueError(f"seed must be a whole number >= 0, got {seed!r}")
        c = self.client
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        c.restoreState(self._initial_state)
        self._targets = dict(self._home_targets)
        self._target_velocities = {name: 0.0 for name in self.movable_joints}
        self._apply_motors()
        self.surface.restore()
        self.noise = PushNoise(1.0, self.config.pusher_box_friction, (0.0, 0.0), 0.0, 0)
        self._robot_offset = None   # _apply_noise puts the robot's base back at the origin
        self._apply_noise(self.noise)

    # --- per-push randomness --------------------------------------------------------------------
    def begin_push(self) -> PushNoise:
        """Draw this push's zone friction, friction jitter and contact noise (NoiseConfig) and
        apply them.

        Call once before each push, with the arm clear of the box. With noise off the world is
        nominal (layout friction everywhere) and no random number is drawn.
        """
        cfg, noise = self.config, self.config.noise
        jitter = (1.0, 1.0)
        offset = (0.0, 0.0)
        drawn = 0
        if noise.enabled:
            drawn = self.surface.redraw(self.rng)
            s = noise.friction_jitter
            jitter = np.clip(1.0 + s * self.rng.standard_normal(2), 1.0 - 3 * s, 1.0 + 3 * s)
            sigma = noise.contact_noise
            d = np.clip(sigma * self.rng.standard_normal(2), -3 * sigma, 3 * sigma)
            offset = (float(d[0]), float(d[1]))
        fraction = float(self.surface.zone_fraction(self.box_pose(), cfg.half_extents)[0])
        self.noise = PushNoise(float(jitter[0]), float(cfg.pusher_box_friction * jitter[1]),
                               offset, fraction, drawn)
        self._apply_noise(self.noise)
        return self.noise

    def _apply_noise(self, noise: PushNoise) -> None:
        c = self.client
        self._update_pad_friction()
        for pusher in self.pusher_links:
            c.changeDynamics(self.robot_id, pusher, lateralFriction=noise.pusher_box_friction)
        if noise.robot_offset != self._robot_offset:
            c.resetBasePositionAndOrientation(self.robot_id, [noise.robot_offset[0],
                                                              noise.robot_offset[1], 0.0],
                                              [0.0, 0.0, 0.0, 1.0])
            self._robot_offset = noise.robot_offset

    # --- trajectories ---------------------------------------------------------------------------
    def check_trajectory(self, names: Sequence[str], times: Sequence[float],
                         positions) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Validate a joint trajectory; returns (names, times [P], positions [P, J]).

        Raises ValueError naming the problem: unknown joints, joints of more than one arm,
        non-finite values, times not strictly increasing from >= 0, positions beyond limits.
        """
        names = list(names)
        if not names:
            raise ValueError("trajectory names no joints")
        if len(set(names)) != len(names):
            raise ValueError(f"trajectory names a joint twice: {names}")
        self._check_names(names)
        if not any(set(names) <= set(joints) for joints in self.arms.values()):
            raise ValueError(f"trajectory joints must all be arm joints of one arm, got {names}")
        t = np.asarray(times, dtype=float).reshape(-1)
        q = np.asarray(positions, dtype=float)
        if t.size == 0:
            raise ValueError("trajectory has no points")
        if q.shape != (t.size, len(names)):
            raise ValueError(f"positions must be [{t.size}, {len(names)}], got {list(q.shape)}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise ValueError("trajectory holds non-finite times or positions")
        if t[0] < 0.0 or np.any(np.diff(t) <= 0.0):
            raise ValueError(f"times from start must be >= 0 and strictly increasing, got "
                             f"{np.round(t, 4).tolist()}")
        lim = self.joint_limits(names)
        bad = (q < lim["lower"] - 1e-6) | (q > lim["upper"] + 1e-6)
        if np.any(bad):
            p, j = np.argwhere(bad)[0]
            raise ValueError(f"point {p}: {names[j]} = {q[p, j]:.4f} rad is outside "
                             f"[{lim['lower'][j]:.4f}, {lim['upper'][j]:.4f}]")
        return names, t, q

    def run_trajectory(self, names: Sequence[str], times: Sequence[float], positions,
                       settle_time: float = 1.0, rest_time: float = 0.1,
                       on_step: Optional[Callable[[], bool]] = None) -> TrajectoryOutcome:
        """Follow a joint trajectory, then let the box settle; steps the world as it goes.

        The targets are interpolated linearly from the current targets (at time 0) through the
        points (times from start, s) and updated every step, rate-limited so that no joint is
        asked to move faster than its URDF velocity limit (a too fast trajectory lags behind and
        ``final_error`` says so). After the last point the world steps until the box has been at
        rest for ``rest_time`` s (or it left the table), at most ``settle_time`` s.

        Args:
            names: J joints of one arm. times: [P]. positions: [P, J] rad.
            on_step: called after every step; returning False aborts the run.
        Raises:
            ValueError if the trajectory is malformed (check_trajectory); nothing moves then.
        """
        names, t, q = self.check_trajectory(names, times, positions)
        if not (math.isfinite(settle_time) and settle_time >= 0.0):
            raise ValueError(f"settle_time must be finite and >= 0, got {settle_time!r}")
        dt = self.config.time_step
        lim = self.joint_limits(names)
        indices = [self.joint_index[n] for n in names]
        forces = (lim["effort"] * self.config.motor_force_scale).tolist()
        max_step = lim["velocity"] * dt
        q0 = np.array([self._targets[n] for n in names])
        knots_t = np.concatenate([[0.0], t]) if t[0] > 0.0 else t
        knots_q = np.vstack([q0, q]) if t[0] > 0.0 else q
        start = self.steps
        n_steps = int(math.ceil(knots_t[-1] / dt - 1e-9))
        aborted = False
        target = q0.copy()
        step_times = np.minimum(np.arange(1, n_steps + 1) * dt, knots_t[-1])
        wanted_all = np.column_stack([np.interp(step_times, knots_t, knots_q[:, j])
                                      for j in range(len(names))])
        for k in range(1, n_steps + 1):
            # Rate-limit the target: no joint is asked to move faster than its URDF limit.
            step = np.clip(wanted_all[k - 1] - target, -max_step, max_step)
            target = target + step
            self.client.setJointMotorControlArray(
                self.robot_id, indices, pybullet.POSITION_CONTROL, targetPositions=target.tolist(),
                targetVelocities=(step / dt if k < n_steps else np.zeros_like(step)).tolist(),
                forces=forces, positionGains=[POSITION_GAIN] * len(names),
                velocityGains=[VELOCITY_GAIN] * len(names))
            self.step()
            if on_step is not None and on_step() is False:
                aborted = True
                break
        # Hold where the targets ended (the last point unless a joint was rate-limited).
        self.set_joint_targets(names, np.clip(target, lim["lower"], lim["upper"]))
        rest_steps_needed = max(1, int(round(rest_time / dt)))
        rest_steps = 0
        settled = False
        settle_steps = int(math.ceil(settle_time / dt - 1e-9))
        for _ in range(settle_steps if not aborted else 0):
            self.step()
            if on_step is not None and on_step() is False:
                aborted = True
                break
            rest_steps = rest_steps + 1 if self.box_at_rest() else 0
            if rest_steps >= rest_steps_needed or not self.box_on_table():
                settled = rest_steps >= rest_steps_needed
                break
        _, q_now, _ = self.joint_state(names)
        return TrajectoryOutcome(final_error=float(np.max(np.abs(q_now - q[-1]))),
                                 duration=(self.steps - start) * dt, settled=settled,
                                 box_on_table=self.box_on_table(), aborted=aborted)
