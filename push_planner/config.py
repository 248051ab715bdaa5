"""The planner's parameters: :class:`MPPIConfig` (Algorithm 1), :class:`GammaSchedule` and
:class:`PathOptimizerConfig` (Algorithm 2), the node-only settings of mppi_node and
path_optimizer_node, and the presets of the paper's experiments, read from ``config/*.yaml``.

Every field is a ``push_common.settings.setting``: its description and valid range are written
once, in its metadata. ``check_settings`` validates a config against it; ``__post_init__`` adds
the checks that involve more than one field or one entry. The nodes declare their ROS parameters
from the same metadata (``push_common.ros_params``). Pure: no rclpy, no torch.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import yaml

from push_common.geometry import MAX_PUSH_ANGLE
from push_common.settings import check_settings, setting

TEMPERATURE_MODES = ("normalised", "softmax")
DTYPES = ("float32", "float64")
CONTACT_MODES = ("free", "centre")
SCALINGS = ("mean", "sum", "length", "variance")
WEIGHTINGS = ("path", "cost_to_go")
DEVICES = ("cpu", "cuda")
MAX_SEED = 2**31 - 1


@dataclass
class MPPIConfig:
    """Parameters of :class:`push_planner.mppi.MPPI`; the defaults are the paper's Experiment 2.

    An action is the general point push ``u = [s, alpha, L]`` (push_common.geometry): the
    contact's perimeter coordinate, the angle off the face's inward normal and the push length.
    Its sampled perturbations are the paper's ``eta eps / (sqrt(rho) sqrt(dt))`` (Eq. del_u)
    times ``action_scale``, the unit of each action dimension (the paper's actions were a unit
    direction and a contact in [0, 1], all of unit scale). ``contact_mode="centre"`` is how the
    paper's simulation pushed ("at its CoR"): every push's line through the box centre, for
    models that have only seen such pushes.
    """

    q_diag: tuple = setting((1.5, 1.5, 0.01), "Diagonal of Q, the state cost weights for (x, y, "
                            "theta).", lo=0.0)
    r_diag: tuple = setting((0.0, 0.0, 0.0), "Diagonal of R, the action cost weights for "
                            "(s, alpha, L).", lo=0.0)
    gamma: float = setting(0.0, "Weight of the predicted uncertainty sigma-hat (m) in the running "
                           "cost, 1/m; a gamma schedule (gamma_pushes) overrides it.", lo=0.0)
    horizon: int = setting(2, "T: actions per rollout.", lo=1, hi=100)
    num_samples: int = setting(150, "N: sampled rollouts per iteration.", lo=1, hi=100000)
    decay_steps: int = setting(20, "L: each control step runs L + 1 iterations, eta decaying "
                               "after each.", lo=0, hi=1000)
    temperature: float = setting(1.0, "The paper's h (see temperature_mode).", lo=0.0,
                                 lo_open=True)
    temperature_mode: str = setting("normalised", "'normalised': weights exp(-h (S - S_min) / "
                                    "(S_max - S_min)); 'softmax': exp(-S / h).",
                                    choices=TEMPERATURE_MODES)
    rho: float = setting(1.0, "Exploration scale rho: perturbations eta eps / (sqrt(rho) "
                         "sqrt(dt)) (times action_scale).", lo=0.0, lo_open=True)
    dt: float = setting(0.05, "Delta t of the perturbation formula (Eq. del_u), s.", lo=0.0,
                        lo_open=True)
    eta_init: float = setting(1.0, "Exploration eta at the first iteration of every control "
                              "step.", lo=0.0, lo_open=True)
    eta_decay: float = setting(0.99, "Factor applied to eta after each iteration.", lo=0.0,
                               lo_open=True, hi=1.0)
    action_scale: tuple = setting((0.335, 0.1, 0.0034), "Unit of each action dimension (s, "
                                  "alpha rad, L m) in the perturbations: their standard "
                                  "deviation at eta = 1 is action_scale / sqrt(rho dt) (1.5 "
                                  "faces, 0.45 rad, 1.5 cm at the paper's rho = 1, "
                                  "dt = 0.05).", lo=0.0, lo_open=True)
    max_push_angle: float = setting(math.radians(70.0), "Largest |alpha| planned, rad (the "
                                    "executor takes up to 85 deg).", lo=0.0,
                                    hi=MAX_PUSH_ANGLE)
    push_length_range: tuple = setting((0.01, 0.07), "[shortest, longest] push length planned "
                                       "(m); equal values: a fixed length.", lo=0.001, hi=0.5)
    u_init: tuple = setting((0.5, 0.0, 0.05), "The action (s, alpha, L) that fills new "
                            "sequence slots (s: face -x, centre; alpha 0; 5 cm), stored "
                            "projected (alpha and L clipped into their ranges).")
    exclusion_radius: float = setting(0.1, "Radius around actions excluded after a failed push, "
                                      "in (s, alpha rad, L / 5 cm) units.", lo=0.0,
                                      lo_open=True)
    seed: Optional[int] = setting(0, "Seed of the planner's random generator (also re-seeded "
                                  "at every new goal).", lo=0, hi=MAX_SEED, none_as=-1)
    dtype: str = setting("float32", "dtype of the states and actions given to the model.",
                         choices=DTYPES)
    contact_mode: str = setting("free", "'free': the contact point and the angle are planned; "
                                "'centre': every push's line passes through the box centre "
                                "(the paper's simulation; for models trained on such pushes).",
                                choices=CONTACT_MODES)
    box_half_extents: tuple = setting((0.08, 0.05), "(a, b) of the box, m, for contact_mode "
                                      "'centre'.", lo=0.0, lo_open=True)
    hazards: tuple = setting((), "Where the box is lost (holes in the table, a bin), 4 numbers "
                             "per rectangle [x_min, x_max, y_min, y_max, ...] (m, world): "
                             "every predicted box centre inside one (grown by hazard_margin) "
                             "costs hazard_cost; [] for none (not in the paper).",
                             kind="floats", any_length=True)
    hazard_cost: float = setting(10.0, "Cost of one predicted state in a hazard (Q's units: "
                                 "Q = 1.5 makes a 1 m error cost 1.5).", lo=0.0)
    hazard_margin: float = setting(0.0, "Hazards grow by this on every side for the planner "
                                   "(m).", lo=0.0, hi=0.5)

    def __post_init__(self):
        self.validate()

    def validate(self) -> "MPPIConfig":
        """Check every field; raise ValueError/TypeError naming the bad value. Returns self."""
        check_settings(self)
        lo, hi = self.push_length_range
        if not lo <= hi:
            raise ValueError(f"push_length_range must be [shortest, longest], got "
                             f"{self.push_length_range}")
        check_hazards(self.hazards)
        s, alpha, length = self.u_init
        if not all(math.isfinite(v) for v in self.u_init):
            raise ValueError(f"u_init must be three finite numbers (s, alpha, L), got "
                             f"{self.u_init}")
        # stored projected, as every sampled action is: s modulo 4, alpha and L clipped
        self.u_init = (float(np.mod(s, 4.0)),
                       float(np.clip(alpha, -self.max_push_angle, self.max_push_angle)),
                       float(np.clip(length, lo, hi)))
        return self

    @property
    def noise_scale(self) -> float:
        """1 / (sqrt(rho) sqrt(dt)): the perturbation's standard deviation at eta = 1, in units
        of ``action_scale``."""
        return 1.0 / (math.sqrt(self.rho) * math.sqrt(self.dt))

    def eta_schedule(self) -> np.ndarray:
        """[L + 1] eta of each iteration of one control step: eta_init * eta_decay ** l."""
        return self.eta_init * self.eta_decay ** np.arange(self.decay_steps + 1, dtype=float)


@dataclass(frozen=True)
class GammaSchedule:
    """Uncertainty weight by push count: ``gamma`` for the first ``pushes`` pushes, then 0.

    Experiment 3 is ``GammaSchedule(gamma=115, pushes=150)``. ``pushes=None`` keeps gamma for
    ever. Push k (0-based, as counted by ``MPPI.push_count``) gets ``self(k)``. mppi_node
    declares ``pushes`` as ``gamma_pushes`` (-1: None); its gamma is MPPIConfig.gamma.
    """

    gamma: float = setting(0.0, "Uncertainty weight while the schedule lasts, 1/m.", lo=0.0)
    pushes: Optional[int] = setting(None, "Apply gamma for the first this many pushes of a goal, "
                                    "then 0 (paper Exp. 3: 150).", lo=0, hi=1000000,
                                    none_as=-1, kind="int")

    def __post_init__(self):
        check_settings(self)

    def __call__(self, push_index: int) -> float:
        if self.pushes is None or push_index < self.pushes:
            return float(self.gamma)
        return 0.0


@dataclass
class PathOptimizerConfig:
    """Parameters of :func:`push_planner.path_optimizer.optimise_path` (its module docstring has
    the choices). path_optimizer_node sets ``x_min``/``x_max`` from its ``workspace``."""

    num_waypoints: int = setting(20, "T: waypoints, start and goal included.", lo=3, hi=1000)
    num_samples: int = setting(30, "N: sampled paths per iteration.", lo=1, hi=100000)
    alpha: float = setting(1.0, "Positive multiplier of the uncertainty cost.", lo=0.0,
                           lo_open=True)
    noise_std: float = setting(0.05, "Standard deviation of the waypoint perturbations, m.",
                               lo=0.0, lo_open=True)
    epsilon: float = setting(1e-6, "Stop when the cost changes by less than this (for patience "
                             "iterations in a row).", lo=0.0)
    patience: int = setting(1, "Consecutive iterations under epsilon before stopping.", lo=1,
                            hi=1000000)
    max_iterations: int = setting(300, "Iteration cap.", lo=0, hi=1000000)
    x_min: tuple = setting((-1.0, -1.0), "(x, y) lower workspace bounds, m.")
    x_max: tuple = setting((1.0, 1.0), "(x, y) upper workspace bounds, m.")
    smoothness_weight: float = setting(0.0, "Weight of the squared second differences of the "
                                       "waypoints (0 = the paper's cost).", lo=0.0)
    temperature: float = setting(10.0, "h of the path-integral weights.", lo=0.0, lo_open=True)
    temperature_mode: str = setting("normalised", "'normalised' or 'softmax' (as in MPPI).",
                                    choices=TEMPERATURE_MODES)
    weighting: str = setting("path", "'path': every sample weighted by its whole cost; "
                             "'cost_to_go': each waypoint by the cost from it on.",
                             choices=WEIGHTINGS)
    cost_scaling: str = setting("mean", "'mean' (alpha / P sum) or 'sum' (alpha sum) of the "
                                "sigma-hat along the path, or 'length': alpha times its integral "
                                "along the path (each checked point weighed by the length it "
                                "stands for, so a detour costs its length; not in the paper), "
                                "or 'variance': the same integral of sigma-hat squared (the "
                                "path's expected sum of squared surprises; not in the paper).",
                                choices=SCALINGS)
    densify: int = setting(0, "Extra heat-map checks inside each segment.", lo=0, hi=100)
    ordered: bool = setting(True, "Resample every path at equal arc length (waypoints in order "
                            "from start to goal, evenly spaced); False: the paper's free "
                            "waypoints.")
    max_spacing: float = setting(0.0, "Kinematic constraint: a path whose waypoints lie more "
                                 "than this apart (m, along the path) is infeasible; 0: none.",
                                 lo=0.0)
    hazards: tuple = setting((), "Where the box is lost (holes in the table, a bin), 4 numbers "
                             "per rectangle [x_min, x_max, y_min, y_max, ...] (m, world), as "
                             "mppi_node's: every checked point of a path (waypoints and "
                             "densified points) inside one (grown by hazard_margin) costs "
                             "hazard_cost; [] for none (not in the paper).",
                             kind="floats", any_length=True)
    hazard_cost: float = setting(1.0, "Cost of one checked point in a hazard, in the "
                                 "uncertainty's units before alpha (m of sigma-hat: 1 is about "
                                 "a hundred times a heat map's cell).", lo=0.0)
    hazard_margin: float = setting(0.0, "Hazards grow by this on every side for the path (m).",
                                   lo=0.0, hi=0.5)

    def __post_init__(self):
        self.validate()

    def validate(self) -> "PathOptimizerConfig":
        """Raise ValueError/TypeError naming the bad field and value; return self."""
        check_settings(self)
        if not (self.x_min[0] < self.x_max[0] and self.x_min[1] < self.x_max[1]):
            raise ValueError(f"x_min must be below x_max in x and y, got x_min={self.x_min} "
                             f"x_max={self.x_max}")
        check_hazards(self.hazards)
        return self

    def hazard_rectangles(self) -> list:
        """The hazards as (x0, x1, y0, y1), grown by hazard_margin."""
        return grown_hazards(self.hazards, self.hazard_margin)


def check_hazards(hazards) -> None:
    """ValueError unless ``hazards`` is 4 numbers per rectangle with min < max in x and y."""
    if len(hazards) % 4:
        raise ValueError(f"hazards needs 4 numbers per rectangle [x_min, x_max, y_min, "
                         f"y_max], got {len(hazards)}: {hazards}")
    for k in range(0, len(hazards), 4):
        x0, x1, y0, y1 = hazards[k:k + 4]
        if not (x0 < x1 and y0 < y1):
            raise ValueError(f"hazard {k // 4} must have x_min < x_max and y_min < y_max, "
                             f"got {hazards[k:k + 4]}")


def grown_hazards(hazards, margin: float) -> list:
    """[(x0, x1, y0, y1), ...] of a flat hazards list, each grown by ``margin`` on every side."""
    m, h = float(margin), [float(v) for v in hazards]
    return [(h[k] - m, h[k + 1] + m, h[k + 2] - m, h[k + 3] + m) for k in range(0, len(h), 4)]


def check_workspace(name: str, w) -> None:
    """ValueError unless ``w`` = [x_min, x_max, y_min, y_max] has min < max in x and y."""
    if not (w[0] < w[1] and w[2] < w[3]):
        raise ValueError(f"{name} must be [x_min, x_max, y_min, y_max] with min < max, "
                         f"got {list(w)}")


def in_workspace(w, x: float, y: float) -> bool:
    return w[0] <= x <= w[1] and w[2] <= y <= w[3]


@dataclass(frozen=True)
class ModelSettings:
    """Where a planner node gets its predictions."""

    model_path: str = setting("", "Model file (or 'physics', 'box2d') to load in-process; "
                              "empty: ask the PredictPush service.")
    predict_service: str = setting("/forward_model/predict", "PredictPush service name (read "
                                   "when the node starts).")
    model_timeout: float = setting(5.0, "Seconds to wait for one prediction answer.", lo=0.01,
                                   hi=600.0)

    def __post_init__(self):
        check_settings(self)


@dataclass(frozen=True)
class MPPINodeSettings(ModelSettings):
    """mppi_node's own settings: the goal rules (push_planner.goal_tracker) and the pushes."""

    position_tolerance: float = setting(0.02, "Goal reached when the position error is at most "
                                        "this, m ...", lo=0.0, hi=10.0)
    angle_tolerance: float = setting(0.2, "... and the orientation error at most this, rad.",
                                     lo=0.0, hi=math.pi)
    waypoint_tolerance: float = setting(0.04, "A waypoint counts as passed within this "
                                        "distance, m.", lo=0.0, hi=10.0)
    waypoint_lookahead: float = setting(0.0, "Aim at the first waypoint not yet passed that is "
                                        "at least this far from the box, m (the goal when none "
                                        "is): a look-ahead along the path, so MPPI plans pushes "
                                        "of full length along it (the waypoints before the "
                                        "one aimed at count as passed); within it of the goal, "
                                        "the goal; 0: the next waypoint.",
                                        lo=0.0, hi=10.0)
    push_budget: int = setting(30, "Most pushes sent for one goal.", lo=1, hi=100000)
    result_timeout: float = setting(60.0, "Seconds to wait for /push_result after a push.",
                                    lo=0.1, hi=3600.0)
    busy_backoff: float = setting(0.3, "Seconds to wait before replanning after the executor "
                                  "refused a push as busy (another planner's push is running).",
                                  lo=0.0, hi=60.0)
    replan_distance: float = setting(0.005, "If the box moved more than this (m) while a push "
                                     "was being planned (reset, knocked), the plan is dropped "
                                     "and made again from where the box is.", lo=0.0, hi=1.0)
    replan_angle: float = setting(0.05, "The same for the box's turn, rad.", lo=0.0, hi=3.2)
    workspace: tuple = setting((0.40, 1.10, -0.80, 0.40), "Goals and waypoints outside [x_min, "
                               "x_max, y_min, y_max] (world, m) are refused.")
    wait_for_waypoints: float = setting(0.0, "After a new goal, wait up to this many seconds "
                                        "for /planner/waypoints that end at the goal "
                                        "(path_optimizer_node) before the first push; 0: do not "
                                        "wait.", lo=0.0, hi=3600.0)
    model_source: str = setting("mirror", "With model_path empty: 'mirror' loads the file that "
                                "model_server announces on model_info_topic in-process (and "
                                "swaps it when a new one is announced), planning through the "
                                "service until the first has loaded; 'service' sends every "
                                "prediction to predict_service.", choices=("mirror", "service"))
    model_info_topic: str = setting("/forward_model/info", "model_server's latched model "
                                    "announcement that the mirror follows.", read_only=True)
    publish_rollouts: bool = setting(True, "Publish /planner/rollouts markers.")
    max_rollout_markers: int = setting(60, "Most sampled rollouts drawn.", lo=1, hi=10000)
    device: str = setting("cpu", "Where MPPI and its in-process model compute: 'cpu', or "
                          "'cuda' (the first GPU; without one, the CPU and a warning). A "
                          "CPU-only model (GP, Box2D, physics, the service) stays on the CPU and "
                          "its rows are copied.", choices=DEVICES, read_only=True)

    def __post_init__(self):
        check_settings(self)
        check_workspace("workspace", self.workspace)


@dataclass(frozen=True)
class PathOptimizerNodeSettings(ModelSettings):
    """path_optimizer_node's own settings: the heat map and the path's bounds."""

    model_timeout: float = setting(30.0, "Seconds to wait for one prediction answer.", lo=0.01,
                                   hi=3600.0)
    workspace: tuple = setting((0.45, 1.05, -0.65, 0.25), "Heat-map extent and the path's state "
                               "constraints [x_min, x_max, y_min, y_max] (world, m); goals "
                               "outside it are ignored.")
    resolution: float = setting(0.02, "Heat-map cell size, m.", lo=0.001, hi=1.0)
    num_actions: int = setting(32, "Monte Carlo (action, box yaw) samples per heat-map cell.",
                               lo=1, hi=4096)
    through_centre: bool = setting(False, "Heat-map pushes pass through the box centre (for "
                                   "models trained on such pushes, as the planar experiments' "
                                   "are).")
    seed: int = setting(0, "Seed of the optimiser's and the heat map's random numbers.", lo=0,
                        hi=MAX_SEED)
    footprint: float = setting(0.0, "Radius of the box on the heat map, m: each cell takes the "
                               "largest sigma-hat within it, so a path keeps the box's parts, "
                               "not only its centre, off uncertainty; 0: the box as a point "
                               "(the paper).", lo=0.0, hi=1.0)

    def __post_init__(self):
        check_settings(self)
        check_workspace("workspace", self.workspace)

    def bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(x_min, x_max) of PathOptimizerConfig: the workspace's corners."""
        x0, x1, y0, y1 = self.workspace
        return (x0, y0), (x1, y1)


# --- presets: the paper's experiments live in config/*.yaml only ---------------------------------
def config_dir() -> Path:
    """The folder of the parameter files: ``config/`` of the source tree (or of
    ``$PUSH_PLANNER_ROOT``), else the installed ``share/push_planner/config``."""
    here = Path(__file__).resolve()
    candidates = [here.parents[1] / "config"]
    if os.environ.get("PUSH_PLANNER_ROOT"):
        candidates.insert(0, Path(os.environ["PUSH_PLANNER_ROOT"]) / "config")
    candidates += [p / "share" / "push_planner" / "config" for p in here.parents[2:6]]
    for c in candidates:
        if c.is_dir():
            return c
    raise FileNotFoundError(f"no config folder in {[str(c) for c in candidates]}")


def config_file(name: str) -> Path:
    """``config/<name>.yaml`` (``name`` may end in .yaml)."""
    return config_dir() / (name if name.endswith(".yaml") else name + ".yaml")


def node_parameters(name: str, node: str = "mppi_node") -> dict:
    """The ``ros__parameters`` of ``node`` in the parameter file ``config/<name>.yaml``."""
    path = config_file(name)
    data = yaml.safe_load(path.read_text()) or {}
    try:
        return dict(data[node]["ros__parameters"])
    except (KeyError, TypeError):
        raise ValueError(f"{path}: no {node}.ros__parameters") from None


def mppi_preset(name: str, **overrides) -> MPPIConfig:
    """The MPPIConfig of the parameter file ``config/<name>.yaml`` (its mppi_node settings; the
    node's own parameters are left out), with ``overrides`` applied."""
    params = node_parameters(name)
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in params.items()
          if k in MPPIConfig.__dataclass_fields__}
    kw.update(overrides)
    return MPPIConfig(**kw)


def gamma_schedule(name: str) -> GammaSchedule:
    """The gamma schedule of ``config/<name>.yaml`` (gamma, and gamma_pushes: -1 = always)."""
    params = node_parameters(name)
    pushes = int(params.get("gamma_pushes", -1))
    return GammaSchedule(gamma=float(params.get("gamma", 0.0)),
                         pushes=None if pushes < 0 else pushes)
