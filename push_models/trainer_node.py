"""trainer_node: learns a forward model from a stream of push results.

Subscribes ``/push_result`` (live collection, or a bag replayed by ``bag_player``) and keeps
every successful transition (the data set's rules, push_models.dataset), and the latched
``/box/info`` for the pushed box's size (without one: the simulated worlds' box, as for a bag
without it; pushes heard before the first one are taken as that box's, since the two topics
are not delivered in order: each push's action is computed from its command when a model is
trained). On ``/trainer/train``
(std_srvs/Trigger), or every ``train_every`` new transitions, it trains the model in a worker
thread, writes the model file atomically, and tells ``model_server`` to load it by setting its
``model_path`` parameter. The Trigger answer says where the file is and how it scored.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import (
    Parameter,
    ParameterDescriptor,
    ParameterType,
    ParameterValue,
    SetParametersResult,
)
from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from push_common.commands import command_action
from push_common.qos import LATCHED
from push_common.ros_params import changes, declare, read
from push_common.runtime import run_node
from push_common.settings import setting
from push_interfaces.msg import BoxInfo, PushResult
from push_models.base import set_torch_threads
from push_models.dataset import (
    DEFAULT_BOX_SIZE,
    DEFAULT_PUSHER_RADIUS,
    DatasetError,
    Transitions,
    check_box_size,
    skip_reason,
)


@dataclass(frozen=True)
class TrainerSettings:
    """trainer_node's parameters (and ``hidden``, a list of any length: HIDDEN)."""

    model_type: str = setting("emdn", "Which model to train: 'emdn', 'gp', 'hybrid' (analytic "
                              "+ E-MDN), 'analytic' or 'box2d' (push_models.training.KINDS).",
                              choices=("emdn", "gp", "hybrid", "analytic", "box2d"))
    output: str = setting("model.pt", "Model file to write.")
    train_every: int = setting(0, "Train after this many new transitions (0: only on "
                                  "/trainer/train).", lo=0, hi=10**9)
    min_transitions: int = setting(10, "Refuse to train on fewer transitions.", lo=3, hi=10**9)
    epochs: int = setting(3000, "E-MDN epochs (paper: 3000) or GP iterations.", lo=1, hi=10**7)
    members: int = setting(10, "E-MDN ensemble size M.", lo=1)
    seed: int = setting(0, "Training seed.", lo=0)
    place_field: bool = setting(False, "hybrid: add a variance over the table fitted on "
                                       "out-of-fold errors (push_models.place_field; five more "
                                       "trainings).")
    place_field_lengths: bool = setting(False, "hybrid, with place_field: the field grows with "
                                               "the push length, (L / L_ref)^q, q chosen by the "
                                               "held-out likelihood (not in the paper).")
    model_server: str = setting("model_server", "Node whose model_path is set after training "
                                                "('': none); read at start-up.")


HIDDEN = ParameterDescriptor(description="E-MDN hidden layer sizes, one integer >= 1 per layer.")


def hidden_sizes(value) -> list[int]:
    """The ``hidden`` parameter as layer sizes; ValueError unless integers >= 1."""
    sizes = list(value or [])
    if not sizes or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1
                            for v in sizes):
        raise ValueError(f"hidden must be one or more integers >= 1, got {sizes}")
    return sizes


class TrainerNode(Node):
    def __init__(self):
        super().__init__("trainer_node")
        self.settings = declare(self, TrainerSettings)
        self.declare_parameter("hidden", [20, 20, 20], HIDDEN)
        self.hidden = hidden_sizes(self.get_parameter("hidden").value)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._lock = threading.Lock()
        self._rows: list = []
        self._seen: set = set()
        self._skipped: dict = {}
        self._since_training = 0
        self._training = threading.Lock()
        self._last_message = ""
        cb = ReentrantCallbackGroup()
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self._box_size, self._pusher_radius = DEFAULT_BOX_SIZE, DEFAULT_PUSHER_RADIUS
        self._box_named = False     # a /box/info has set the box
        group = MutuallyExclusiveCallbackGroup()
        self.create_subscription(PushResult, "/push_result", self._on_result, qos,
                                 callback_group=group)
        self.create_subscription(BoxInfo, "/box/info", self._on_box, LATCHED,
                                 callback_group=group)
        self.create_service(Trigger, "/trainer/train", self._on_train, callback_group=cb)
        server = self.settings.model_server
        self._param_client = self.create_client(
            SetParameters, f"/{server}/set_parameters", callback_group=cb) if server else None
        self.get_logger().info("trainer_node: collecting /push_result; call /trainer/train")

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Checked whole before any of it applies; the next training uses the new values."""
        changed = changes(params)
        if "model_server" in changed:
            return SetParametersResult(successful=False,
                                       reason="model_server can only be set at start-up")
        try:
            settings = read(self, TrainerSettings, changed)
            hidden = hidden_sizes(changed["hidden"]) if "hidden" in changed else self.hidden
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.settings, self.hidden = settings, hidden
        return SetParametersResult(successful=True)

    def _on_box(self, msg: BoxInfo) -> None:
        try:
            size = check_box_size((msg.size_x, msg.size_y))
        except DatasetError as exc:
            self.get_logger().error(f"/box/info refused: {exc}")
            return
        with self._lock:
            if self._box_named and self._rows and size != self._box_size:
                self.get_logger().error(
                    f"/box/info says {size} after {len(self._rows)} transitions of a "
                    f"{self._box_size} box: ignored (train one model per object)")
                return
            before = len(self._rows) if not self._box_named else 0
            self._box_size, self._pusher_radius = size, float(msg.pusher_radius)
            self._box_named = True
        self.get_logger().info(f"box {size[0]:g} x {size[1]:g} m, pusher radius "
                               f"{msg.pusher_radius:g} m ({msg.name}, {msg.source})"
                               + (f"; the {before} transitions heard before it are taken as "
                                  "this box's" if before else ""))

    def _on_result(self, msg: PushResult) -> None:
        with self._lock:
            half = (self._box_size[0] / 2.0, self._box_size[1] / 2.0)
        reason = skip_reason(msg, None, half)
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec, int(msg.command.id))
        with self._lock:
            if not reason and key in self._seen:
                reason = "repeated_message"
            if reason:
                self._skipped[reason] = self._skipped.get(reason, 0) + 1
                return
            self._seen.add(key)
            self._rows.append((list(msg.pose_before), msg.command, list(msg.pose_after),
                               key[0] * 10**9 + key[1], key[2]))
            self._since_training += 1
            every = self.settings.train_every
            due = every > 0 and self._since_training >= every
        if due:
            threading.Thread(target=self._train, daemon=True).start()

    def transitions(self) -> Transitions:
        with self._lock:
            rows = list(self._rows)
            box, radius = self._box_size, self._pusher_radius
        if not rows:
            return Transitions.empty(box, radius)
        s, commands, n, stamp, cid = zip(*rows)
        half = (box[0] / 2.0, box[1] / 2.0)
        a = [command_action(c, half) for c in commands]
        return Transitions(np.array(s), np.array(a), np.array(n), np.full(len(rows), "stream"),
                           np.array(stamp), np.array(cid), box_size=box, pusher_radius=radius)

    def _on_train(self, request, response):
        response.success, response.message = self._train()
        return response

    def _train(self):
        if not self._training.acquire(blocking=False):
            return False, "training already running"
        try:
            data = self.transitions()
            cfg, hidden = self.settings, list(self.hidden)
            need = cfg.min_transitions
            if len(data) < need:
                return False, f"only {len(data)} transitions (need {need}); skipped: " \
                              f"{self._skipped}"
            with self._lock:
                self._since_training = 0
            from push_models.io import save_model
            from push_models.train_cli import SPLIT
            from push_models.training import TrainingConfig, evaluate, train_model
            seed = cfg.seed
            train, val, test = data.split(SPLIT, seed=seed)
            if len(test) == 0:
                test = train
            kind = cfg.model_type
            t0 = time.perf_counter()
            self.get_logger().info(f"training {kind} on {len(train)} transitions")
            # the one training path, as push_train: calibrated on the validation part, or by
            # cross-validation while it is small (the file's metadata says which)
            model, history = train_model(
                kind, train, TrainingConfig(epochs=cfg.epochs, seed=seed, members=cfg.members,
                                            hidden=tuple(hidden),
                                            place_field=cfg.place_field and kind == "hybrid",
                                            place_field_lengths=cfg.place_field_lengths
                                            and cfg.place_field and kind == "hybrid"),
                validation=val)
            metrics = evaluate(model, test.states, test.actions, test.next_states)
            out = Path(cfg.output).resolve()
            out.parent.mkdir(parents=True, exist_ok=True)
            save_model(model, out, metadata={
                "source": "trainer_node /push_result stream", "transitions": len(data),
                "skipped": dict(self._skipped), "held_out": metrics,
                "calibration": history.get("calibration"),
                "place_field": history.get("place_field"),
                "train_seconds": time.perf_counter() - t0})
            message = (f"wrote {out}: {len(train)} training transitions, held-out RMSE "
                       f"{np.round(np.array(metrics['world']['rmse']) * 1e3, 2).tolist()} mm/mrad")
            loaded = self._tell_server(str(out))
            message += f"; {loaded}"
            self.get_logger().info(message)
            return True, message
        except Exception as exc:  # noqa: BLE001 - a failed training must not kill the node
            self.get_logger().error(f"training failed: {type(exc).__name__}: {exc}")
            return False, f"training failed: {exc}"
        finally:
            self._training.release()

    def _tell_server(self, path: str) -> str:
        if self._param_client is None:
            return "no model_server to tell"
        if not self._param_client.wait_for_service(timeout_sec=5.0):
            return f"{self._param_client.srv_name} not available: model not loaded"
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=path)
        req = SetParameters.Request(parameters=[Parameter(name="model_path", value=value)])
        done = threading.Event()
        future = self._param_client.call_async(req)
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(60.0):
            return "model_server did not answer"
        result = future.result().results[0]
        return "model_server loaded it" if result.successful else \
            f"model_server refused it: {result.reason}"


def main(args=None):
    set_torch_threads()
    return run_node(TrainerNode, "trainer_node", num_threads=3, args=args)
