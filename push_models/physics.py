"""Physics-simulation forward model: the paper's Box2D baseline, here in pybullet (pure).

Each prediction simulates the push of the box alone on a plane (no arm): a kinematic pusher (a
vertical cylinder held by a fixed constraint whose pivot is moved every step) follows
push_common.geometry.push_stroke (the executor's stroke: its centre one radius outside the face
at the touch, ``standoff`` clear before it), from the stroke's start to its end (the action's
length L after the touch) at ``pusher_speed``, stops, and the box settles for ``settle_time``
after its own stroke. The box's pose then gives the next state.

Batching: N rows are N (box, pusher) pairs in ONE DIRECT pybullet client, laid out on a grid
``spacing`` metres apart so that they never touch, stepped together. Bodies are created once
and reused (the pool grows when a call needs more); before each call the used bodies are lifted
clear and collision detection is run, which empties their contact manifolds, so no answer
depends on what a slot simulated before. The grid lies inside [64, 128)^2 m, one floating-point
binade, so a row's answer is bit-for-bit the same in every slot: a batch of N gives exactly the
answers of N single calls (test/unit/test_models_physics.py), for up to (64 / spacing)^2 = 1024 rows
at the default spacing. A push is invariant under planar rigid
motions of the scene (the table is uniform), so every row is simulated with the box at its
slot's origin and yaw 0, and the resulting box-frame change is applied to the given state
(push_common.geometry.apply_delta_box). The regression target of the learned models is that same
box-frame change.

Friction: Bullet multiplies the two bodies' lateral friction coefficients. The plane has 1.0,
the box ``box_friction`` (so box-table mu = box_friction) and the pusher
``pusher_friction / box_friction`` (so pusher-box mu = pusher_friction).

Uncertainty: by default the model is deterministic and reports sigma = 0. With
``uncertainty_samples = K > 1`` every row is simulated K times with the box-table and
pusher-box friction each multiplied by a factor ~ U[1 - friction_spread, 1 + friction_spread]
and the contact along its face shifted by N(0, contact_sigma^2) (clipped to [0, 1]); mean and
standard deviation over the K results (box frame, rotated to the world as in
base.delta_box_to_world) are returned. That spread comes from not knowing the physical
parameters, so it is reported as epistemic (sigma_epistemic = sigma).

Cost: linear in N*K; every row is a whole simulated push (240 Bullet steps at the defaults:
0.7 s of pushing plus 0.3 s of settling at 240 Hz). At the defaults it is too slow for MPPI's
T (L + 1) calls per control step at N = 150 (bench/bench_models.py; bench/RESULTS.md); the
planning settings of push_models.io.load_forward_model("physics") are the usable ones.

Shapes: N rows, K samples, nx = nu = 3.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from push_common.geometry import CONTACT_MAX, push_stroke, split_perimeter, wrap_angle
from push_common.quiet import quiet_c
from push_models.base import EngineConfig, EngineModel

with quiet_c():  # pybullet's start-up banner goes to the log, not the terminal
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

_LOG = logging.getLogger(__name__)


@dataclass
class PhysicsConfig(EngineConfig):
    """Parameters of a :class:`PhysicsModel` (defaults match the simulated world); the shared
    fields are push_models.base.EngineConfig's."""

    pusher_speed: float = 0.1
    solver_iterations: int = 50
    pusher_max_force: float = 200.0
    spacing: float = 2.0
    uncertainty_samples: int = 0
    friction_spread: float = 0.3
    contact_sigma: float = 0.05
    seed: int = 0

    def checks(self) -> list:
        return super().checks() + [
            ("solver_iterations", self.solver_iterations >= 1, ">= 1"),
            ("pusher_max_force", self.pusher_max_force > 0, "> 0"),
            ("spacing", self.spacing > 2 * (max(self.box_size[:2]) + self.max_push_length
                                            + 4 * self.standoff), "larger than two push reaches"),
            ("uncertainty_samples", self.uncertainty_samples >= 0, ">= 0"),
            ("friction_spread", 0 <= self.friction_spread < 1, "in [0, 1)"),
            ("contact_sigma", self.contact_sigma >= 0, ">= 0"),
        ]

    @classmethod
    def from_world_config(cls, world=None, **overrides) -> "PhysicsConfig":
        """The box, friction and stepping numbers of a push_common.world_config.WorldConfig (default
        one), so that the physics model and the simulated world agree; ``overrides`` win."""
        if world is None:
            from push_common.world_config import WorldConfig
            world = WorldConfig()
        values = dict(box_size=tuple(world.box_size), box_mass=world.box_mass,
                      box_friction=world.box_table_friction,
                      pusher_friction=world.pusher_box_friction,
                      pusher_radius=world.pusher.radius, time_step=world.time_step,
                      solver_iterations=world.solver_iterations)
        values.update(overrides)
        return cls(**values)



class PhysicsModel(EngineModel):
    """pybullet push simulation as a forward model (module docstring).

    Args:
        config: parameters; default :class:`PhysicsConfig()`.
        rng: numpy Generator for the perturbation samples (default seeded by ``config.seed``).
    """

    model_type = "physics"
    config_class = PhysicsConfig
    epistemic_variance = True  # the spread over sampled frictions and contacts

    def __init__(self, config: Optional[PhysicsConfig] = None,
                 rng: Optional[np.random.Generator] = None):
        self._take_config(config)
        self.rng = rng if rng is not None else np.random.default_rng(self.config.seed)
        self._client = None
        self._boxes: list = []
        self._pushers: list = []
        self._constraints: list = []
        self._origins = np.zeros((0, 2))
        self._friction_dirty = np.zeros(0, dtype=bool)

    # ------------------------------------------------------------------ world
    def _connect(self):
        c = self.config
        with quiet_c():  # connecting prints argv[0]=
            cl = BulletClient(connection_mode=pybullet.DIRECT)
        cl.setGravity(0.0, 0.0, -9.81)
        cl.setTimeStep(c.time_step)
        cl.setPhysicsEngineParameter(deterministicOverlappingPairs=1,
                                     numSolverIterations=c.solver_iterations)
        plane = cl.createMultiBody(0.0, cl.createCollisionShape(pybullet.GEOM_PLANE))
        cl.changeDynamics(plane, -1, lateralFriction=1.0, restitution=0.0)
        self._client = cl
        half = [s / 2 for s in c.box_size]
        self._box_shape = cl.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        self._pusher_shape = cl.createCollisionShape(
            pybullet.GEOM_CYLINDER, radius=c.pusher_radius, height=c.box_size[2] / 2)

    def _slot_origin(self, i: int) -> np.ndarray:
        """Slot origins on a grid inside [64, 128)^2 m, half a spacing from its edges.

        Every coordinate a slot's bodies reach then lies in one binade (the same floating-point
        spacing), so a row gives bit-for-bit the same answer in any slot; otherwise a push near
        a corner, which is chaotic, shows each slot's rounding. Beyond (64 / spacing)^2 rows
        the slots continue at y > 128, where that no longer holds exactly.
        """
        sp = self.config.spacing
        side = max(1, int(64.0 // sp))
        return np.array([64.0 + sp / 2 + (i % side) * sp, 64.0 + sp / 2 + (i // side) * sp])

    def _park(self, i: int):
        """Pusher of slot i away from its box (the box rests at the slot origin)."""
        o = self._origins[i]
        return [o[0], o[1] + self.config.spacing / 2, self.config.box_size[2] / 2]

    def _grow(self, n: int):
        if self._client is None:
            self._connect()
        cl, c = self._client, self.config
        z = c.box_size[2] / 2
        for i in range(len(self._boxes), n):
            o = self._slot_origin(i)
            self._origins = np.vstack([self._origins, o])
            box = cl.createMultiBody(c.box_mass, self._box_shape, basePosition=[o[0], o[1], z])
            cl.changeDynamics(box, -1, lateralFriction=c.box_friction, restitution=0.0,
                              linearDamping=0.0, angularDamping=0.0, rollingFriction=0.0,
                              spinningFriction=0.0)
            park = self._park(i)
            pusher = cl.createMultiBody(1.0, self._pusher_shape, basePosition=park)
            cl.changeDynamics(pusher, -1, lateralFriction=c.pusher_friction / c.box_friction,
                              restitution=0.0, linearDamping=0.0, angularDamping=0.0)
            cid = cl.createConstraint(pusher, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0],
                                      [0, 0, 0], park)
            cl.changeConstraint(cid, park, maxForce=c.pusher_max_force)
            self._boxes.append(box)
            self._pushers.append(pusher)
            self._constraints.append(cid)
        self._friction_dirty = np.concatenate(
            [self._friction_dirty, np.zeros(n - len(self._friction_dirty), dtype=bool)])
        _LOG.debug("physics model: %d box/pusher slots", len(self._boxes))

    # ------------------------------------------------------------------ simulation
    def simulate_delta(self, actions, box_friction=None, pusher_friction=None) -> np.ndarray:
        """Simulate one push per row from a box at yaw 0; box-frame deltas [R, 3].

        Args:
            actions: [R, 3] (s, alpha, L) (push_common.geometry), L in (0, max_push_length].
            box_friction, pusher_friction: optional [R] per-row friction coefficients
                (default the config's).
        Returns:
            [R, 3] (dx, dy metres along the start box's axes, dtheta rad, wrapped).
        """
        c = self.config
        u = np.atleast_2d(np.asarray(actions, dtype=float))
        R = u.shape[0]
        if u.shape[1] != 3 or not np.all(np.isfinite(u)):
            raise ValueError(f"actions must be finite [R, 3], got shape {u.shape}")
        if np.any(u[:, 2] <= 0) or np.any(u[:, 2] > c.max_push_length + 1e-12):
            raise ValueError(f"actions: push lengths must be in (0, max_push_length = "
                             f"{c.max_push_length:g}] m, got {u[:, 2].min():g}-"
                             f"{u[:, 2].max():g}")
        if R > len(self._boxes):
            self._grow(R)
        cl = self._client
        origins = self._origins[:R]
        z = c.box_size[2] / 2
        half = (c.box_size[0] / 2, c.box_size[1] / 2)
        slot_states = np.column_stack([origins, np.zeros(R)])
        stroke = push_stroke(slot_states, u, half, c.pusher_radius, c.standoff)
        d = stroke["direction"]
        start = stroke["start"]                                          # pusher centre
        travel = np.linalg.norm(stroke["end"] - start, axis=1)          # [R], each its own
        n_push = int(math.ceil(travel.max() / (c.pusher_speed * c.time_step) - 1e-9))
        n_settle = int(round(c.settle_time / c.time_step))
        perturbed = box_friction is not None or pusher_friction is not None
        bf = np.full(R, c.box_friction) if box_friction is None else np.asarray(box_friction, float)
        pf = np.full(R, c.pusher_friction) if pusher_friction is None else \
            np.asarray(pusher_friction, float)
        # Forget the contacts of the previous call: lift every used body clear of everything and
        # run collision detection, which empties their contact manifolds (otherwise Bullet
        # warm-starts from old impulses and a slot's answer depends on its history).
        for i in range(R):
            lift = [origins[i, 0], origins[i, 1], 1.0]
            cl.resetBasePositionAndOrientation(self._boxes[i], lift, [0, 0, 0, 1])
            cl.resetBasePositionAndOrientation(self._pushers[i], [lift[0], lift[1] + 0.5, 1.0],
                                               [0, 0, 0, 1])
        cl.performCollisionDetection()
        for i in range(R):
            b, p, cid = self._boxes[i], self._pushers[i], self._constraints[i]
            if perturbed or self._friction_dirty[i]:
                cl.changeDynamics(b, -1, lateralFriction=float(bf[i]))
                cl.changeDynamics(p, -1, lateralFriction=float(pf[i] / bf[i]))
                self._friction_dirty[i] = perturbed
            cl.resetBasePositionAndOrientation(b, [origins[i, 0], origins[i, 1], z], [0, 0, 0, 1])
            cl.resetBaseVelocity(b, [0, 0, 0], [0, 0, 0])
            sp = [start[i, 0], start[i, 1], z]
            cl.resetBasePositionAndOrientation(p, sp, [0, 0, 0, 1])
            cl.resetBaseVelocity(p, [0, 0, 0], [0, 0, 0])
            cl.changeConstraint(cid, sp, maxForce=c.pusher_max_force)
        change, step = cl.changeConstraint, cl.stepSimulation
        cids = self._constraints[:R]
        fmax = c.pusher_max_force
        # Row i's pusher reaches its stroke's end after its own number of steps and its box is
        # read n_settle steps later, as if simulated alone (a batch gives single calls' answers).
        own = np.ceil(travel / (c.pusher_speed * c.time_step) - 1e-9).astype(int)
        reads = {}
        for i in range(R):
            reads.setdefault(int(own[i]) + n_settle, []).append(i)
        out = np.empty((R, 3))
        for k in range(1, n_push + n_settle + 1):
            if k <= n_push:
                s = np.minimum(k * c.pusher_speed * c.time_step, travel)
                targets = (start + s[:, None] * d).tolist()
                for cid, t in zip(cids, targets):
                    change(cid, [t[0], t[1], z], maxForce=fmax)
            step()
            for i in reads.get(k, ()):
                pos, orn = cl.getBasePositionAndOrientation(self._boxes[i])
                out[i, 0], out[i, 1] = pos[0] - origins[i, 0], pos[1] - origins[i, 1]
                out[i, 2] = cl.getEulerFromQuaternion(orn)[2]
        # park the pushers again so that the next call starts from free boxes
        for i in range(R):
            park = self._park(i)
            cl.resetBasePositionAndOrientation(self._pushers[i], park, [0, 0, 0, 1])
            cl.changeConstraint(self._constraints[i], park, maxForce=fmax)
        out[:, 2] = wrap_angle(out[:, 2])
        return out

    def predict_delta_numpy(self, states, actions):
        """Box-frame (mean [N, 3], var [N, 3]) as float64 arrays (var 0 unless sampling)."""
        c = self.config
        u = np.atleast_2d(np.asarray(actions, dtype=float))
        N = u.shape[0]
        K = c.uncertainty_samples
        if K <= 1:
            return self.simulate_delta(u), np.zeros((N, 3))
        uu = np.repeat(u, K, axis=0)
        face, contact = split_perimeter(uu[:, 0])       # the contact moves along its own face
        uu[:, 0] = face + np.clip(contact + self.rng.normal(0.0, c.contact_sigma, N * K), 0.0,
                                  CONTACT_MAX)
        lo, hi = 1.0 - c.friction_spread, 1.0 + c.friction_spread
        bf = c.box_friction * self.rng.uniform(lo, hi, N * K)
        pf = c.pusher_friction * self.rng.uniform(lo, hi, N * K)
        deltas = self.simulate_delta(uu, bf, pf).reshape(N, K, 3)
        return deltas.mean(1), deltas.var(1)

    def predict_delta(self, states: torch.Tensor, actions: torch.Tensor):
        """Box-frame (mean [N, 3], var [N, 3], var_epistemic [N, 3]) as tensors (dtype of
        ``states``); var_epistemic = var (module docstring)."""
        mean, var = self.predict_delta_numpy(states.detach().cpu().double().numpy(),
                                             actions.detach().cpu().double().numpy())
        m = torch.as_tensor(mean, dtype=states.dtype)
        v = torch.as_tensor(var, dtype=states.dtype)
        return m, v, v.clone()

    def close(self) -> None:
        """Disconnect the pybullet client (the model reconnects on the next prediction)."""
        if self._client is not None:
            try:
                self._client.disconnect()
            except pybullet.error:
                pass
        self._client = None
        self._boxes, self._pushers, self._constraints = [], [], []
        self._origins = np.zeros((0, 2))
        self._friction_dirty = np.zeros(0, dtype=bool)

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - at interpreter shutdown pybullet may be gone already
            pass

