"""Box2D forward model: the paper's "MPPI-Box2D" physics baseline, with nominal parameters (pure).

Unlike push_models.physics (pybullet, the engine and friction of the simulated world: an oracle),
this model is what one would have for a real box: a planar engine and a few nominal numbers (box
size and mass, one box-table and one pusher-box friction coefficient). It knows nothing about
friction that varies over the table (the world's friction tiles or its unpredictable zone).

Model of a push, top-down, zero gravity (Box2D 2.3, pybox2d 2.3.10):

* the box is a dynamic rectangle of ``box_size[:2]`` and ``box_mass`` (uniform density);
* table friction is a ``b2FrictionJoint`` between the box centre and a static ground body with
  ``maxForce = mu m g`` and ``maxTorque = torque_scale * mu m g r_mean``, mu = ``box_friction``,
  where ``r_mean`` is the mean distance of the box's area from its centre (uniform pressure),
  computed numerically (:func:`mean_radius`, midpoint rule on a 400 x 400 grid: 0.0505 m for
  0.16 x 0.10 m). The joint bounds force and torque separately (Box2D's top-down friction: a
  cylinder rather than an ellipsoid as limit surface). Consequence: a push whose line passes
  closer than ``torque_scale * r_mean`` to the centre barely turns the box (a push on the -x
  face at contact 0.1, 4 cm off centre, turns it 0.13 deg where the pybullet world turns it
  15 deg). ``friction_points = n > 1`` spreads the friction over n x n joints at the centres of
  n x n cells of the box (each with 1/n^2 of the force and its cell's r_mean for the torque),
  whose combined limit surface couples force and torque: at n = 2 the mean difference from the
  pybullet physics model at the nominal friction drops from 9.9 mm / 8.8 deg to 6.2 mm /
  4.8 deg, at twice the cost (bench/bench_box2d.py --vs-physics). The default is n = 2: a box
  pushed off-centre must turn, and N = 150 stays within the 50 ms target (bench/RESULTS.md);
  n = 1 is the single-joint model;
* the pusher is a kinematic circle of ``pusher_radius``; box-pusher friction ``pusher_friction``
  (Box2D mixes sqrt(f_a f_b), and both fixtures carry it); no restitution;
* the pusher's centre follows push_common.geometry.push_stroke (the same stroke as the
  executor's rod: one radius outside the face at the touch, ``standoff`` clear of it before),
  from the stroke's start to its end (the action's length L after the touch) at (at most)
  ``pusher_speed`` in a whole number of steps, stops, and the box settles for ``settle_time``.

Units: Box2D's collision tolerances are fixed lengths tuned for metre-sized bodies (polygon skin
0.01, linear slop 0.005, fat-AABB margin 0.1). A 0.16 m box would then be pushed from 1 cm away.
The world is therefore built in units of ``1 / length_scale`` metres (default 100: centimetres),
so the skin is 0.1 mm; masses stay kg and times s, so forces are scaled by ``length_scale`` and
torques by ``length_scale**2``.

Batching: N rows are N (box, pusher) pairs in ONE b2World, laid out on a grid ``spacing`` metres
apart (they never touch), stepped together, one ``world.Step`` per time step for all rows. The
pushers' velocities are set once at the start and each is zeroed at the end of its own stroke
(rows push for their own lengths; each box is read ``settle_time`` after its own pusher stopped).
Bodies are created once and reused (the pool grows); unused slots are put to sleep (they cost
nothing) and bodies never fall asleep by themselves, so no sleep timer carries over. Before
each call every used pusher is moved clear of its box and a zero-length step is taken, which
destroys all box-pusher contacts; the first real step is taken
with warm starting off, which zeroes the friction joints' accumulated impulses. So no call
depends on the previous one (test/unit/test_models_box2d.py). The grid lies inside [1024, 2048)^2
Box2D units, one float32 binade, so a row gives bit-for-bit the same answer in every slot for up
to floor(1024 / (spacing * length_scale))^2 = 289 rows at the defaults; further slots continue
beyond it, where answers agree to float32 rounding. A push is invariant under planar rigid
motions (the table is uniform), so every row is simulated with the box at its slot's origin and
yaw 0 and the resulting box-frame change is applied to the given state
(push_common.geometry.apply_delta_box).

Stepping (defaults): ``time_step`` 1/60 s, 8 velocity and 3 position iterations, continuous
collision off (the pusher moves 0.8 mm per step, the box is 100 mm long). Against a fine setting
(1/240 s, 50 velocity and 50 position iterations) over 300 random pushes (bench/bench_box2d.py):
position difference mean 0.37 mm, 95th percentile 0.94 mm; angle mean 0.21 deg, 95th percentile
0.9 deg; the largest, 19 mm / 7 deg, is a push 3 % of a face from a corner at 57 deg to it,
where the pusher slips off the corner in one setting and not in the other (chaotic). Time step
1/120 s lowers the mean difference by a third at twice the cost; more iterations do not.

Cost: linear in N (one Box2D world, N slots; 84 push + 9 settle steps at 0.05 m/s), measured by
bench/bench_box2d.py (bench/RESULTS.md). :meth:`Box2DConfig.from_world_config` shortens the time
step for faster pushers.

Uncertainty: deterministic. sigma = ``residual_sigma`` (box frame, constant per output; rotated
to the world as in base.delta_box_to_world), default 0; push_models.box2d_fit.fit_box2d sets it
to the RMS residual on its training rows. It is reported as aleatoric: sigma_epistemic = 0 (the
model has no notion of where it lacks data).

Shapes: N rows, nx = nu = 3.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from push_common.geometry import push_stroke, wrap_angle
from push_models.base import EngineConfig, EngineModel

_LOG = logging.getLogger(__name__)

#: Box2D's b2_maxTranslation: the most a body may move in one step (Box2D units).
_B2_MAX_TRANSLATION = 2.0
#: Slots start here (Box2D units): [1024, 2048) is one float32 binade.
_GRID_LOW = 1024.0
_GRID_WIDTH = 1024.0


def mean_radius(size_x: float, size_y: float, n: int = 400) -> float:
    """Mean distance (m) of a size_x x size_y rectangle's area from its centre (midpoint rule on
    an n x n grid; relative error below 1e-5 at n = 400)."""
    u = (np.arange(n) + 0.5) / n - 0.5
    x, y = np.meshgrid(u * size_x, u * size_y, indexing="ij")
    return float(np.mean(np.hypot(x, y)))


@dataclass
class Box2DConfig(EngineConfig):
    """Parameters of a :class:`Box2DModel`.

    The shared fields are push_models.base.EngineConfig's. The defaults are the nominal box of
    push_common.world_config.WorldConfig at a 0.05 m/s stroke.

    Attributes (the less obvious ones; module docstring for the model):
        box_friction: box-table mu of the friction joint(s): maxForce = mu m g.
        pusher_friction: pusher-box mu.
        torque_scale: factor on the joints' torque limit mu m g r_mean (1: uniform pressure).
        friction_points: n; n x n friction joints over the box (1: one at the centre).
        standoff: gap (m) between the pusher's surface and the face at the start.
        settle_time: simulated time after the pusher stops.
        velocity_iterations, position_iterations: Box2D solver iterations per step.
        length_scale: Box2D units per metre (Box2D's tolerances are fixed lengths).
        spacing: distance between the rows' slots on the grid (m).
        residual_sigma: constant aleatoric sigma (m, m, rad) in the box frame (fit_box2d).
    """

    torque_scale: float = 1.0
    friction_points: int = 2
    gravity: float = 9.81
    time_step: float = 1.0 / 60.0
    settle_time: float = 0.15
    velocity_iterations: int = 8
    position_iterations: int = 3
    length_scale: float = 100.0
    spacing: float = 0.6
    residual_sigma: tuple = (0.0, 0.0, 0.0)

    def reach(self, box_friction: Optional[float] = None) -> float:
        """How far (m) a slot's bodies can get from its origin: the box's half diagonal, the
        pusher's start behind the face and its travel, and the slide after it stops at
        ``pusher_speed`` (v^2 / (2 mu g), mu = ``box_friction``, default the config's)."""
        a, b = self.box_size[0] / 2, self.box_size[1] / 2
        mu = self.box_friction if box_friction is None else box_friction
        slide = self.pusher_speed ** 2 / (2 * mu * self.gravity)
        return math.hypot(a, b) + 2 * self.pusher_radius + 4 * self.standoff \
            + self.max_push_length + slide

    def validate(self) -> None:
        """Raise ValueError naming the bad field and value; non-finite numbers first."""
        finite = all(math.isfinite(float(v)) for v in
                     (*self.box_size, self.box_mass, self.box_friction, self.pusher_friction,
                      self.torque_scale, self.pusher_radius, self.max_push_length, self.standoff,
                      self.pusher_speed, self.gravity, self.time_step, self.settle_time,
                      self.length_scale, self.spacing, *self.residual_sigma,
                      self.angle_length_scale))
        if not finite:
            raise ValueError(f"Box2DConfig: every number must be finite, got {self.to_dict()}")
        super().validate()

    def checks(self) -> list:
        return super().checks() + [
            ("torque_scale", self.torque_scale > 0, "> 0"),
            ("friction_points", int(self.friction_points) == self.friction_points
             and 1 <= self.friction_points <= 5, "an integer in [1, 5]"),
            ("gravity", self.gravity > 0, "> 0"),
            ("velocity_iterations", int(self.velocity_iterations) == self.velocity_iterations
             and self.velocity_iterations >= 1, "an integer >= 1"),
            ("position_iterations", int(self.position_iterations) == self.position_iterations
             and self.position_iterations >= 1, "an integer >= 1"),
            ("length_scale", 10 <= self.length_scale <= 1000,
             "in [10, 1000] Box2D units per metre (the 0.01-unit polygon skin must stay <= 1 mm)"),
            ("pusher_speed", self.pusher_speed * self.time_step * self.length_scale
             < _B2_MAX_TRANSLATION,
             f"pusher_speed * time_step * length_scale < {_B2_MAX_TRANSLATION} (Box2D's largest "
             f"move per step)"),
            ("spacing", self.spacing > 2 * self.reach(),
             f"> {2 * self.reach():.3f} m (twice a slot's reach, so that rows never touch)"),
            ("spacing", self.spacing * self.length_scale <= _GRID_WIDTH / 2,
             f"<= {_GRID_WIDTH / 2 / self.length_scale:.2f} m (two slots per grid side)"),
            ("residual_sigma", len(self.residual_sigma) == 3
             and all(v >= 0 for v in self.residual_sigma), "three values >= 0"),
        ]

    @classmethod
    def from_world_config(cls, world=None, plan=None, **overrides) -> "Box2DConfig":
        """Nominal numbers of a push_common.world_config.WorldConfig (box size and mass, the nominal
        box-table and the pusher-box friction, pusher radius) and the stroke speed of a
        push_common.world_config.PushPlanConfig (defaults: the default ones); ``overrides`` win.
        Nothing about the world's friction tiles is taken.

        The time step keeps the pusher's travel per step at most that of the default (1/60 s at
        0.05 m/s, 0.83 mm): 1 / (60 * ceil(push_speed / 0.05)) s. 300 random pushes differ from
        a fine setting (1/240 s at 0.05 m/s, 1/960 s at 0.4 m/s; 50/50 iterations) by
        0.3 mm / 0.16 deg on average at 0.05 m/s (1/60 s) and 0.2 mm / 0.07 deg at 0.4 m/s
        (1/480 s); at 0.4 m/s with 1/60 s it would be 3.9 mm / 0.9 deg.
        """
        if world is None:
            from push_common.world_config import WorldConfig
            world = WorldConfig()
        if plan is None:
            from push_common.world_config import PushPlanConfig
            plan = PushPlanConfig()
        speed = float(overrides.get("pusher_speed", plan.push_speed))
        values = dict(box_size=tuple(world.box_size), box_mass=world.box_mass,
                      box_friction=world.box_table_friction,
                      pusher_friction=world.pusher_box_friction,
                      pusher_radius=world.pusher.radius, pusher_speed=speed,
                      time_step=1.0 / (60.0 * max(1, math.ceil(speed / 0.05 - 1e-9))))
        values.update(overrides)
        return cls(**values)



class Box2DModel(EngineModel):
    """Box2D push simulation with nominal, uniform parameters as a forward model (module
    docstring).

    Args:
        config: parameters; default :meth:`Box2DConfig.from_world_config`.
    """

    model_type = "box2d"
    config_class = Box2DConfig

    def __init__(self, config: Optional[Box2DConfig] = None):
        self._take_config(config, default=Box2DConfig.from_world_config() if config is None
                          else None)
        n, (sx, sy) = int(self.config.friction_points), self.config.box_size[:2]
        # friction joints at the centres of n x n cells (Box2D units), each with its cell's
        # share of the force and its cell's mean radius for the torque
        self._r_mean = mean_radius(sx / n, sy / n)
        cx, cy = ((np.arange(n) + 0.5) / n - 0.5) * sx, ((np.arange(n) + 0.5) / n - 0.5) * sy
        self._anchors = [(float(x * self.config.length_scale), float(y * self.config.length_scale))
                         for x in cx for y in cy]
        self._world = None
        self._ground = None
        self._boxes: list = []
        self._pushers: list = []
        self._joints: list = []
        self._fixtures: list = []      # (box fixture, pusher fixture) per slot
        self._origins = np.zeros((0, 2))   # Box2D units
        self._slot_params: list = []   # (box_friction, pusher_friction, torque_scale) per slot
        self._awake = 0                # slots [0, _awake) may be awake

    # ------------------------------------------------------------------ world
    def _build_world(self):
        import Box2D
        from Box2D import b2
        self._world = b2.world(gravity=(0.0, 0.0), doSleep=True)
        self._world.continuousPhysics = False
        self._world.warmStarting = True
        self._ground = self._world.CreateStaticBody(position=(0.0, 0.0))
        _LOG.debug("box2d model: pybox2d %s world", Box2D.__version__)

    def _slot_origin(self, i: int) -> np.ndarray:
        """Slot i's box origin (Box2D units) on a grid inside [1024, 2048)^2, half a spacing
        from its edges (module docstring); beyond that the rows continue at larger y."""
        sp = self.config.spacing * self.config.length_scale
        side = max(1, int(_GRID_WIDTH // sp))
        return np.array([_GRID_LOW + sp / 2 + (i % side) * sp,
                         _GRID_LOW + sp / 2 + (i // side) * sp])

    def _park(self, i: int):
        """Where slot i's pusher waits: in the middle between four slots (Box2D units)."""
        o, h = self._origins[i], self.config.spacing * self.config.length_scale / 2
        return (float(o[0] + h), float(o[1] + h))

    def _grow(self, n: int):
        if self._world is None:
            self._build_world()
        c, w, s = self.config, self._world, self.config.length_scale
        a, b = c.box_size[0] / 2 * s, c.box_size[1] / 2 * s
        density = c.box_mass / (4 * a * b)
        for i in range(len(self._boxes), n):
            o = self._slot_origin(i)
            self._origins = np.vstack([self._origins, o])
            box = w.CreateDynamicBody(position=(float(o[0]), float(o[1])), angle=0.0,
                                      linearDamping=0.0, angularDamping=0.0)
            fb = box.CreatePolygonFixture(box=(a, b), density=density, friction=1.0,
                                          restitution=0.0)
            box.sleepingAllowed = False
            pusher = w.CreateKinematicBody(position=self._park(i))
            fp = pusher.CreateCircleFixture(radius=c.pusher_radius * s, density=1.0,
                                            friction=1.0, restitution=0.0)
            pusher.sleepingAllowed = False
            joints = [w.CreateFrictionJoint(bodyA=self._ground, bodyB=box,
                                            localAnchorA=(float(o[0] + px), float(o[1] + py)),
                                            localAnchorB=(px, py), maxForce=0.0, maxTorque=0.0,
                                            collideConnected=False)
                      for px, py in self._anchors]
            self._boxes.append(box)
            self._pushers.append(pusher)
            self._joints.append(joints)
            self._fixtures.append((fb, fp))
            self._slot_params.append(None)
        self._awake = len(self._boxes)
        _LOG.debug("box2d model: %d box/pusher slots", len(self._boxes))

    def _set_slot_params(self, i: int, bf: float, pf: float, ts: float):
        if self._slot_params[i] == (bf, pf, ts):
            return
        c, s = self.config, self.config.length_scale
        fmax = bf * c.box_mass * c.gravity
        k = len(self._anchors)
        for j in self._joints[i]:
            j.maxForce = fmax / k * s
            j.maxTorque = ts * fmax / k * self._r_mean * s * s
        fb, fp = self._fixtures[i]
        fb.friction = pf
        fp.friction = pf
        self._slot_params[i] = (bf, pf, ts)

    # ------------------------------------------------------------------ simulation
    def simulate_delta(self, actions, box_friction=None, pusher_friction=None,
                       torque_scale=None) -> np.ndarray:
        """Simulate one push per row from a box at yaw 0; box-frame deltas [R, 3].

        Args:
            actions: [R, 3] (s, alpha, L) (push_common.geometry), L in (0, max_push_length].
            box_friction, pusher_friction, torque_scale: optional scalars replacing the
                config's for this call (used by :func:`push_models.box2d_fit.fit_box2d`).
        Returns:
            [R, 3] (dx, dy metres along the start box's axes, dtheta rad, wrapped), float64.
        Raises:
            ValueError: actions not finite [R, 3] or a length out of range (the values are
                named).
        """
        c = self.config
        u = np.atleast_2d(np.asarray(actions, dtype=float))
        if u.ndim != 2 or u.shape[1] != 3:
            raise ValueError(f"actions must be [R, 3], got shape {u.shape}")
        bad = ~np.all(np.isfinite(u), axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"actions must be finite: row {i} is {u[i].tolist()} "
                             f"({int(bad.sum())} such rows)")
        long = (u[:, 2] <= 0) | (u[:, 2] > c.max_push_length + 1e-12)
        if long.any():
            i = int(np.flatnonzero(long)[0])
            raise ValueError(f"actions: push length must be in (0, max_push_length = "
                             f"{c.max_push_length:g}] m: row {i} is {u[i].tolist()}")
        R = u.shape[0]
        if R == 0:
            return np.zeros((0, 3))
        bf = c.box_friction if box_friction is None else float(box_friction)
        pf = c.pusher_friction if pusher_friction is None else float(pusher_friction)
        ts = c.torque_scale if torque_scale is None else float(torque_scale)
        if not (bf > 0 and pf >= 0 and ts > 0 and math.isfinite(bf + pf + ts)):
            raise ValueError(f"simulate_delta: box_friction={bf!r} (> 0), pusher_friction={pf!r} "
                             f"(>= 0), torque_scale={ts!r} (> 0) expected finite")
        if c.spacing <= 2 * c.reach(bf):
            raise ValueError(f"simulate_delta: box_friction={bf!r} lets the box slide so far that "
                             f"rows {c.spacing} m apart could touch (need spacing > "
                             f"{2 * c.reach(bf):.3f} m)")
        if R > len(self._boxes):
            self._grow(R)
        w, s = self._world, c.length_scale
        boxes, pushers = self._boxes, self._pushers
        origins = self._origins[:R]
        half = (c.box_size[0] / 2, c.box_size[1] / 2)
        stroke = push_stroke(np.zeros((R, 3)), u, half, c.pusher_radius, c.standoff)
        d = stroke["direction"]
        start = origins + s * stroke["start"]                           # pusher centre, units
        travel = np.linalg.norm(stroke["end"] - stroke["start"], axis=1)
        n_stop = np.ceil(travel / (c.pusher_speed * c.time_step) - 1e-9).astype(int)
        speed = travel / (n_stop * c.time_step)                         # <= pusher_speed
        vel = (s * speed)[:, None] * d
        n_settle = int(round(c.settle_time / c.time_step))
        dt, vi, pi = c.time_step, int(c.velocity_iterations), int(c.position_iterations)

        # 1. Pushers of the used slots clear of their boxes; a zero-length step destroys every
        #    box-pusher contact (Collide drops pairs whose AABBs no longer overlap).
        for i in range(R):
            p = pushers[i]
            p.linearVelocity = (0.0, 0.0)
            p.transform = (self._park(i), 0.0)
        w.Step(0.0, vi, pi)
        # 2. Unused slots asleep (they cost nothing); used ones reset and awake.
        for i in range(R, self._awake):
            boxes[i].awake = False
            pushers[i].awake = False
        self._awake = R
        for i in range(R):
            self._set_slot_params(i, bf, pf, ts)
            b = boxes[i]
            b.transform = ((float(origins[i, 0]), float(origins[i, 1])), 0.0)
            b.linearVelocity = (0.0, 0.0)
            b.angularVelocity = 0.0
            b.awake = True
            p = pushers[i]
            p.transform = ((float(start[i, 0]), float(start[i, 1])), 0.0)
            p.linearVelocity = (float(vel[i, 0]), float(vel[i, 1]))
            p.awake = True
        # 3. The first step without warm starting zeroes the joints' carried impulses.
        w.warmStarting = False
        w.Step(dt, vi, pi)
        w.warmStarting = True
        step = w.Step
        # Row i's pusher stops after its own stroke (n_stop[i] steps) and its box is read
        # n_settle steps later, as if it had been simulated alone: a batch gives the answers of
        # single calls whatever the other rows' lengths.
        stops, reads = {}, {}
        for i in range(R):
            stops.setdefault(int(n_stop[i]), []).append(i)
            reads.setdefault(int(n_stop[i]) + n_settle, []).append(i)
        total = int(n_stop.max()) + n_settle
        out = np.empty((R, 3))
        for k in range(1, total + 1):
            for i in stops.get(k, ()):
                pushers[i].linearVelocity = (0.0, 0.0)
            for i in reads.get(k, ()):
                b = boxes[i]
                pos = b.position
                out[i, 0], out[i, 1], out[i, 2] = pos.x, pos.y, b.angle
            if k < total:
                step(dt, vi, pi)
        out[:, :2] = (out[:, :2] - origins) / s
        out[:, 2] = wrap_angle(out[:, 2])
        return out

    def predict_delta_numpy(self, states, actions):
        """Box-frame (mean [N, 3], var [N, 3]) as float64 arrays; var = residual_sigma^2."""
        mean = self.simulate_delta(actions)
        var = np.broadcast_to(np.square(self.config.residual_sigma), mean.shape).copy()
        return mean, var

    def predict_delta(self, states: torch.Tensor, actions: torch.Tensor):
        """Box-frame (mean [N, 3], var [N, 3], var_epistemic [N, 3]) as tensors (dtype of
        ``states``); var = residual_sigma^2, var_epistemic = 0 (module docstring)."""
        mean, var = self.predict_delta_numpy(states.detach().cpu().double().numpy(),
                                             actions.detach().cpu().double().numpy())
        m = torch.as_tensor(mean, dtype=states.dtype)
        v = torch.as_tensor(var, dtype=states.dtype)
        return m, v, torch.zeros_like(v)

    def close(self) -> None:
        """Drop the Box2D world (a new one is built on the next prediction)."""
        self._world = None
        self._ground = None
        self._boxes, self._pushers, self._joints, self._fixtures = [], [], [], []
        self._origins = np.zeros((0, 2))
        self._slot_params = []
        self._awake = 0

    # ------------------------------------------------------------------ persistence
    def describe(self) -> dict:
        d = super().describe()
        c = self.config
        fitted = self.metadata.get("fit", {}).get("parameters") if isinstance(
            self.metadata.get("fit"), dict) else None
        d.update(knows=("a planar Box2D box of nominal size and mass on a uniform table: one "
                        f"box-table friction ({c.box_friction:.3g}), one pusher-box friction "
                        f"({c.pusher_friction:.3g}), torque limit {c.torque_scale:.3g} x "
                        "mu m g r_mean; nothing about friction that varies over the table"),
                 parameters=("fitted on data: " + ", ".join(fitted)) if fitted else "nominal",
                 uncertainty=("constant aleatoric sigma (box frame) "
                              f"{list(c.residual_sigma)}, epistemic 0"))
        return d
