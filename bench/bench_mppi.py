"""Bench: one MPPI control step with the E-MDN, ours against pytorch_mppi and the model's floor.

Run: ``. scripts/env.sh && python -m bench.bench_mppi`` (``--help`` for options).

For each setting (N samples, T horizon, L decay steps; the paper's Experiment 2 is N=150, T=2,
L=20) it times, in the same process and interleaved round by round so that load on the machine
hits all columns alike:

* ``ours``: :meth:`push_planner.mppi.MPPI.step` (L + 1 iterations, T model calls each, shift).
* ``pytorch_mppi``: ``pytorch_mppi.MPPI`` (0.9.1) on the same model callable, N, T and the same
  number of iterations. Its ``command`` does one sample-and-update pass; a control step is
  emulated as ``command(state)`` (which shifts the nominal sequence first, as a step that follows
  an executed action does) followed by L calls of ``command(state, shift_nominal_trajectory=
  False)``. The exploration decay is emulated by scaling its diagonal noise factor
  (``_noise_sigma_sqrt_diag``) by eta before every pass; noise covariance
  diag(action_scale^2) / (rho dt), lambda = h, actions clamped to s in [0, 4], alpha and L to
  their ranges (it has no circular mean for s). Its dynamics
  calls the model once per horizon step and keeps the uncertainty for the running cost, which it
  evaluates on the next state: ``gamma sigma_t + e_{t+1}^T Q e_{t+1} + u_t^T R u_t``; summed over
  t that is our S less the constant x_0 term, so no terminal cost is given (its terminal-cost path
  would also store every state, which only makes it slower).
* ``floor``: (number of model calls = T (L + 1)) x (median time of one model call on N rows),
  the time the model alone needs for one control step.

Targets (printed as ratios): ours at least 3x faster than pytorch_mppi at the paper's setting,
at least 1.5x at N=4000, T=20, and at most 2x the floor everywhere. The line "bound" is
pytorch_mppi's time over floor(lean): no controller that makes the same T (L + 1) model calls can
be faster than floor(lean), so no such controller can show a larger speedup over that baseline.

Timing on a shared machine: ``--clock cpu`` measures process CPU time (with ``--threads 1``, the
default) and so leaves out the time other processes hold the cores; ``--clock wall`` measures
wall time. With 2 intra-op threads and a busy second core, torch's OpenMP workers wait for it
and single calls take many times longer, which is why one thread is the default for every column.

Each is timed with the model's lean path (``predict_mean_uncertainty``, what our MPPI uses)
and, for pytorch_mppi and the floor, also through the ForwardModel interface (``predict()``,
which builds the Prediction with per-dimension world-frame sigmas); the targets are checked
against both and the table says which. ``--threads`` sets torch's intra-op threads for all.

Sweep (``--sweep``): ms per control step of :class:`MPPI` on an N x T grid (``--sweep-n``,
``--sweep-t``; the paper's N=150, T=2 and N=1000, T=10 among the defaults; L = 20), interleaved
with the model's floor: where the planner's own arithmetic costs, against its model calls.

Device (``--device cuda``): ms per control step of :class:`MPPI` with the E-MDN on the GPU at
N=150/T=2, N=1000/T=10 and N=4000/T=20 (L = 20), beside the same step on the CPU and the GPU
model's floor, timed with a CUDA synchronisation after every step. Target: N=4000, T=20, L=20
within 50 ms per control step. Without a usable GPU it says so and prints "not measured".

Hook for other transports: :func:`bench_setting` takes any ``predict(states [N, 3], actions
[N, 3]) -> (mean [N, 3], uncertainty [N])`` callable, e.g. a client of the model service, and
returns the same row; ``main(extra_predicts={"service": fn})`` adds a column of our step time
through each such callable.
"""
from __future__ import annotations

import argparse
import logging
import math
import statistics
import sys
import time
from typing import Callable, Dict, Optional, Sequence

import numpy as np
import torch

from bench.common import write_json
from push_planner.config import MPPIConfig
from push_planner.mppi import MPPI, as_dynamics

LOG = logging.getLogger("bench_mppi")

#: (N, T, L) of the table's rows.
SETTINGS = ((150, 2, 20), (1000, 10, 20), (4000, 20, 20))
TARGET_PAPER_SPEEDUP = 3.0      # vs pytorch_mppi at (150, 2, 20)
TARGET_LARGE_SPEEDUP = 1.5      # vs pytorch_mppi at (4000, 20, 20)
TARGET_FLOOR_RATIO = 2.0        # ours / floor, at most
#: (N, T, L) of the device table, and the GPU target at N=4000, T=20, L=20.
DEVICE_SETTINGS = ((150, 2, 20), (1000, 10, 20), (4000, 20, 20))
TARGET_GPU_MS = 50.0

PredictFn = Callable[[torch.Tensor, torch.Tensor], tuple]


def make_model(name: str = "emdn"):
    """The model to time: an untrained ``EnsembleMDN(EMDNConfig())`` (M=10, hidden (20,20,20)),
    the hybrid (``"hybrid"``: the analytic model of the simulated worlds' box, pusher friction
    0.3 and the uniform limit surface, plus that E-MDN as its residual, weight 1), the analytic
    model alone (``"analytic"``) or the synthetic field model of the planner's tests
    (``"field"``); ``"hybrid_place"`` is the hybrid with a place field (push_models.place_field)
    of the size the study's model has (47 x 40 nodes, 3 cm apart, over the planar table) and
    the data coverage that comes with it (fitted on 600 random starts over that table, its grid
    holding the field's: one table read, as a trained model has)."""
    from push_models.emdn import EMDNConfig, EnsembleMDN
    if name == "emdn":
        return EnsembleMDN(EMDNConfig())
    if name in ("hybrid", "hybrid_place", "analytic"):
        from push_models.hybrid import HybridModel
        from push_models.quasistatic import QuasiStaticConfig, QuasiStaticPushModel
        analytic = QuasiStaticPushModel(QuasiStaticConfig())
        analytic.table()                       # built once, as a loaded model does on first use
        if name == "analytic":
            return analytic
        model = HybridModel(analytic, EnsembleMDN(EMDNConfig()))
        if name == "hybrid_place":
            from push_models.place_field import PlaceField
            values = 1e-5 * torch.rand(3, 40, 47, generator=torch.Generator().manual_seed(0))
            field = PlaceField((-0.68, -0.58), 0.03, values, bandwidth=0.06)
            model.set_place_field(field)
            from push_models.place_field import fit_coverage
            rng = np.random.default_rng(0)
            xy = rng.uniform([-0.5, -0.4], [0.5, 0.4], (600, 2))
            coverage, _ = fit_coverage(xy, rng.normal(0, [0.004, 0.004, 0.05], (600, 3)),
                                       np.full((600, 3), 1e-5), cover=field)
            model.set_coverage(coverage)
        return model
    if name == "field":
        from push_models.field import FieldPushModel, UncertaintyBlob
        return FieldPushModel(blobs=[UncertaintyBlob((0.3, 0.0), 0.1, 0.05)])
    raise ValueError(f"unknown model {name!r}; expected 'emdn', 'hybrid', 'hybrid_place', "
                     "'analytic' or 'field'")


#: The hybrid against the E-MDN alone (issue: forward models): settings and target ratio.
HYBRID_SETTINGS = ((150, 2, 20), (1000, 10, 20))
TARGET_HYBRID_RATIO = 1.3


def bench_hybrid(rounds: int = 20, stat: str = "median", clock: str = "wall") -> list[dict]:
    """ms per MPPI control step with the hybrid and with the E-MDN alone (the same untrained
    network), interleaved round by round, and their ratio, at HYBRID_SETTINGS."""
    measure = _CLOCKS[clock]
    reduce = statistics.median if stat == "median" else min
    rows = []
    for N, T, L in HYBRID_SETTINGS:
        cfg = MPPIConfig(num_samples=N, horizon=T, decay_steps=L, seed=0)
        planners = {name: MPPI(make_model(name), cfg)
                    for name in ("emdn", "hybrid", "hybrid_place")}
        state, goal = [0.6, -0.2, 0.0], [0.8, 0.0, 0.5]
        times = {name: [] for name in planners}
        n = rounds if N * T <= 2000 else max(3, rounds // 3)
        for r in range(n + 1):
            for name, mppi in planners.items():
                t = _timed(lambda m=mppi, s=state, g=goal: m.step(s, g), measure)
                if r:                                              # the first is a warm-up
                    times[name].append(t)
        e, h, hp = (1e3 * reduce(times[k]) for k in ("emdn", "hybrid", "hybrid_place"))
        rows.append({"N": N, "T": T, "L": L, "emdn_ms": e, "hybrid_ms": h, "ratio": h / e,
                     "ok": h / e <= TARGET_HYBRID_RATIO, "hybrid_place_ms": hp,
                     "place_ratio": hp / e, "place_ok": hp / e <= TARGET_HYBRID_RATIO})
        LOG.info("N=%d T=%d L=%d: E-MDN %.2f ms, hybrid %.2f ms per control step: %.2fx "
                 "(target <= %.1fx: %s); with a place field %.2f ms: %.2fx (%s)", N, T, L, e, h,
                 h / e, TARGET_HYBRID_RATIO, "ok" if h / e <= TARGET_HYBRID_RATIO else "MISS",
                 hp, hp / e, "ok" if hp / e <= TARGET_HYBRID_RATIO else "MISS")
    return rows


class _PytorchMPPIStep:
    """One control step of pytorch_mppi emulating our L + 1 iterations (module docstring)."""

    def __init__(self, predict: PredictFn, cfg: MPPIConfig, goal: torch.Tensor,
                 generator_seed: int = 0):
        from pytorch_mppi import MPPI as TorchMPPI

        self.cfg = cfg
        dt = torch.float32
        q = torch.tensor(cfg.q_diag, dtype=dt)
        r = torch.tensor(cfg.r_diag, dtype=dt)
        use_r = any(v != 0.0 for v in cfg.r_diag)
        gamma = cfg.gamma
        cache = {}

        def dynamics(state, action):
            mean, unc = predict(state, action)
            cache["unc"] = unc
            return mean

        def running_cost(state, action):
            e = state - goal
            th = e[:, 2]
            th = th - (2.0 * math.pi) * torch.round(th / (2.0 * math.pi))
            e = torch.stack((e[:, 0], e[:, 1], th), 1)
            c = (e * e) @ q
            if gamma != 0.0:
                c = c + gamma * cache["unc"]
            if use_r:
                c = c + (action * action) @ r
            return c

        torch.manual_seed(generator_seed)  # pytorch_mppi draws from the global generator
        u_init = torch.tensor(cfg.u_init, dtype=dt)
        unit = torch.tensor(cfg.action_scale, dtype=dt)
        lo, hi = cfg.push_length_range
        self.ctrl = TorchMPPI(
            dynamics, running_cost, nx=3,
            noise_sigma=torch.diag(unit * unit) / (cfg.rho * cfg.dt),
            num_samples=cfg.num_samples, horizon=cfg.horizon, lambda_=cfg.temperature,
            u_min=torch.tensor([0.0, -cfg.max_push_angle, lo]),
            u_max=torch.tensor([4.0, cfg.max_push_angle, hi]),
            u_init=u_init, U_init=u_init.repeat(cfg.horizon, 1))
        self.base_sqrt = self.ctrl._noise_sigma_sqrt_diag.clone()
        self.etas = [float(e) for e in cfg.eta_schedule()]

    def __call__(self, state: torch.Tensor):
        ctrl = self.ctrl
        with torch.inference_mode():
            for it, eta in enumerate(self.etas):
                ctrl._noise_sigma_sqrt_diag = self.base_sqrt * eta
                action = ctrl.command(state, shift_nominal_trajectory=(it == 0))
        return action


_CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def _timed(fn: Callable[[], object], clock: Callable[[], float] = time.perf_counter) -> float:
    t0 = clock()
    fn()
    return clock() - t0


def _predict_full(model) -> PredictFn:
    """The ForwardModel interface as a dynamics callable: ``predict()`` and two of its fields."""
    def predict(states, actions):
        p = model.predict(states, actions)
        return p.mean, p.uncertainty
    return predict


def bench_setting(predict: PredictFn, N: int, T: int, L: int, rounds: int = 10,
                  gamma: float = 1.0, baselines: Optional[Dict[str, PredictFn]] = None,
                  floors: Optional[Dict[str, PredictFn]] = None,
                  floor_calls: int = 20, stat: str = "median",
                  clock: str = "wall") -> Dict[str, float]:
    """Median seconds of one control step of ours and of pytorch_mppi, and of model calls.

    Args:
        predict: what our MPPI calls, ``(states [N, 3], actions [N, 3]) -> (mean [N, 3],
            uncertainty [N])`` (the hook for other transports, e.g. a service client).
        rounds: timed rounds after one untimed warm-up round; each round times one step of
            every controller and ``floor_calls`` calls of every floor callable, in turn.
        gamma: uncertainty weight (non-zero so that the uncertainty path is exercised).
        baselines: name -> dynamics callable for a pytorch_mppi column each.
        floors: name -> callable whose one-call time on N rows sets a floor (default
            ``{"call": predict}``).
        stat: "median" or "min" over the rounds (min: the least disturbed round).
        clock: "wall" (perf_counter) or "cpu" (process_time: the CPU time of this process,
            which leaves out the time other processes hold the cores; with one intra-op thread
            it is the uncontended time of the step on a shared machine).
    Returns:
        ``ours``, ``ptmppi_<name>`` per baseline, ``call_<name>`` (one call) and
        ``floor_<name>`` (T (L + 1) calls) per floor, all seconds; ``model_calls``.
    """
    cfg = MPPIConfig(num_samples=N, horizon=T, decay_steps=L, gamma=gamma)
    ours = MPPI(predict, cfg, generator=torch.Generator().manual_seed(0))
    state = np.array([0.0, 0.0, 0.0])
    goal = np.array([0.4, 0.2, 0.5])
    goal_t = torch.tensor(goal, dtype=torch.float32)
    state_t = torch.tensor(state, dtype=torch.float32)
    ctrls = {name: _PytorchMPPIStep(fn, cfg, goal_t) for name, fn in (baselines or {}).items()}
    floors = floors if floors is not None else {"call": predict}
    g = torch.Generator().manual_seed(1)
    s_rows = torch.randn(N, 3, generator=g) * 0.2
    a_rows = torch.randn(N, 3, generator=g)

    def calls(fn):
        def run():
            with torch.inference_mode():
                for _ in range(floor_calls):
                    fn(s_rows, a_rows)
        return run

    jobs = {"ours": lambda: ours.step(state, goal)}
    for name, ctrl in ctrls.items():
        jobs[f"ptmppi_{name}"] = (lambda c=ctrl: c(state_t))
    for name, fn in floors.items():
        jobs[f"call_{name}"] = calls(fn)
    times: Dict[str, list] = {k: [] for k in jobs}
    for k in range(rounds + 1):
        for key, job in jobs.items():
            t = _timed(job, _CLOCKS[clock])
            if k:  # round 0 warms up
                times[key].append(t)
    reduce = {"median": statistics.median, "min": min}[stat]
    out = {key: reduce(v) for key, v in times.items()}
    for name in floors:
        out[f"call_{name}"] /= floor_calls
        out[f"floor_{name}"] = out[f"call_{name}"] * T * (L + 1)
    out["model_calls"] = T * (L + 1)
    return out


#: (N, T) of the sweep, the paper's N=150, T=2 and N=1000, T=10 among them.
SWEEP_NS = (50, 150, 400, 1000, 4000)
SWEEP_TS = (2, 5, 10)


def sweep(predict: PredictFn, Ns: Sequence[int] = SWEEP_NS,
                  Ts: Sequence[int] = SWEEP_TS, L: int = 20, rounds: int = 0,
                  stat: str = "median", clock: str = "cpu", gamma: float = 1.0,
                  floor_calls: int = 20) -> list:
    """Seconds of one control step of :class:`MPPI` on an N x T grid, and the model's floor
    (T (L + 1) calls on N rows) beside it.

    The planner and the floor of one grid point are timed interleaved round by round, so that
    load on the machine hits them alike; ``rounds`` 0 picks 30 / 10 / 3 by N * T. Returns one
    dict per grid point: ``N``, ``T``, ``L``, ``mppi`` and ``floor``, all seconds.
    """
    reduce = {"median": statistics.median, "min": min}[stat]
    state = np.array([0.0, 0.0, 0.0])
    goal = np.array([0.4, 0.2, 0.5])
    rows = []
    for N in Ns:
        for T in Ts:
            ctrl = MPPI(predict, MPPIConfig(num_samples=N, horizon=T, decay_steps=L, gamma=gamma),
                        generator=torch.Generator().manual_seed(0))
            g = torch.Generator().manual_seed(1)
            s_rows, a_rows = torch.randn(N, 3, generator=g) * 0.2, torch.randn(N, 3, generator=g)

            def floor_job(s_rows=s_rows, a_rows=a_rows):
                with torch.inference_mode():
                    for _ in range(floor_calls):
                        predict(s_rows, a_rows)
            jobs = {"mppi": lambda c=ctrl: c.step(state, goal), "floor": floor_job}
            n_rounds = rounds or (30 if N * T <= 2000 else 10 if N * T <= 20000 else 3)
            times = {k: [] for k in jobs}
            for k in range(n_rounds + 1):
                for key, job in jobs.items():
                    t = _timed(job, _CLOCKS[clock])
                    if k:  # round 0 warms up
                        times[key].append(t)
            row = {key: reduce(v) for key, v in times.items()}
            row["floor"] *= T * (L + 1) / floor_calls
            row.update(N=N, T=T, L=L)
            rows.append(row)
            LOG.info("%5d %3d %3d | %8.2f | %8.2f", N, T, L, row["mppi"] * 1e3,
                     row["floor"] * 1e3)
    return rows


def bench_device(device_name: str, settings=DEVICE_SETTINGS, rounds: int = 0,
                 stat: str = "median", floor_calls: int = 20) -> dict:
    """ms per control step of :class:`MPPI` with an untrained paper-size E-MDN on
    ``device_name`` and on the CPU, interleaved round by round, and the model's floor on the
    device. Returns ``{"device": ..., "measured": bool, "note": ..., "rows": [...]}``; without
    the device (push_models.base.resolve_device falls back) nothing is timed."""
    from push_models.base import resolve_device

    device, note = resolve_device(device_name)
    if device.type == "cpu" and device_name != "cpu":
        return {"device": device_name, "measured": False, "rows": [],
                "note": f"{note}; GPU figures not measured"}
    name = (torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu")

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    reduce = {"median": statistics.median, "min": min}[stat]
    state, goal = np.array([0.0, 0.0, 0.0]), np.array([0.4, 0.2, 0.5])
    rows = []
    for N, T, L in settings:
        cfg = MPPIConfig(num_samples=N, horizon=T, decay_steps=L, gamma=1.0)
        model = make_model("emdn")
        on_device = MPPI(model, cfg, device=device)      # moves the model to the device
        on_cpu = MPPI(make_model("emdn"), cfg, device="cpu")
        lean = as_dynamics(model, device)
        g = torch.Generator().manual_seed(1)
        s_rows = (torch.randn(N, 3, generator=g) * 0.2).to(device)
        a_rows = torch.randn(N, 3, generator=g).to(device)

        def floor_job(lean=lean, s_rows=s_rows, a_rows=a_rows):
            with torch.inference_mode():
                for _ in range(floor_calls):
                    lean(s_rows, a_rows)

        jobs = {"device": lambda c=on_device: c.step(state, goal),
                "cpu": lambda c=on_cpu: c.step(state, goal), "floor": floor_job}
        n_rounds = rounds or (30 if N * T <= 2000 else 10)
        times = {k: [] for k in jobs}
        for k in range(n_rounds + 1):
            for key, job in jobs.items():
                sync()
                t0 = time.perf_counter()
                job()
                sync()
                if k:  # round 0 warms up (CUDA context, kernels, caches)
                    times[key].append(time.perf_counter() - t0)
        row = {key: reduce(v) * 1e3 for key, v in times.items()}
        row["floor"] *= T * (L + 1) / floor_calls
        row.update(N=N, T=T, L=L, speedup=row["cpu"] / row["device"])
        rows.append(row)
        LOG.info("%5d %3d %3d | %10.2f | %10.2f | %9.2f | %6.2fx", N, T, L, row["device"],
                 row["floor"], row["cpu"], row["speedup"])
    return {"device": str(device), "name": name, "measured": True, "note": note, "rows": rows}


def _fmt_ms(s: float) -> str:
    return f"{s * 1e3:8.2f}"


def main(argv: Optional[Sequence[str]] = None,
         extra_predicts: Optional[Dict[str, PredictFn]] = None) -> int:
    """Print the table; return 0 if every target is met, 1 otherwise.

    ``extra_predicts``: name -> dynamics callable; adds a column with our step time through it.
    """
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", default="emdn",
                   choices=("emdn", "hybrid", "hybrid_place", "analytic", "field"))
    p.add_argument("--hybrid", action="store_true",
                   help="the MPPI step with the hybrid against the E-MDN alone (target 1.3x)")
    p.add_argument("--rounds", type=int, default=0,
                   help="timed rounds per setting (0: 30 / 10 / 3 by size)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch intra-op threads for every column (default 1: on a shared 2-core "
                        "machine a second OpenMP thread waits for a busy core; 0 = torch default)")
    p.add_argument("--stat", default="median", choices=("median", "min"),
                   help="statistic over the interleaved rounds")
    p.add_argument("--clock", default="wall", choices=("wall", "cpu"),
                   help="wall: perf_counter; cpu: process CPU time (robust to other processes "
                        "on a shared machine; use with --threads 1)")
    p.add_argument("--json", help="also write the rows and verdicts to this file")
    p.add_argument("--settings", default="",
                   help="comma list of N:T:L, e.g. 150:2:20,4000:20:20 (default: the three rows)")
    p.add_argument("--sweep", action="store_true",
                   help="instead of the table: ms per control step on the grid --sweep-n x "
                        "--sweep-t, L = 20, beside the model's floor")
    p.add_argument("--sweep-n", default=",".join(map(str, SWEEP_NS)),
                   help="comma list of N for --sweep")
    p.add_argument("--sweep-t", default=",".join(map(str, SWEEP_TS)),
                   help="comma list of T for --sweep")
    p.add_argument("--device", default="",
                   help="instead of the table: MPPI with the E-MDN on this device ('cuda') at "
                        "N=150/T=2, 1000/T=10, 4000/T=20 (L = 20) beside the CPU; target "
                        f"N=4000 T=20 <= {TARGET_GPU_MS:g} ms; 'not measured' without a GPU")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.device:
        return _main_device(args)
    if args.hybrid:
        LOG.info("the MPPI control step with the hybrid (analytic table + E-MDN residual) and "
                 "with the E-MDN alone, %s %s time of interleaved rounds, %d thread(s)",
                 args.stat, args.clock, torch.get_num_threads())
        rows = bench_hybrid(rounds=args.rounds or 20, stat=args.stat, clock=args.clock)
        write_json(args.json, {"threads": torch.get_num_threads(), "clock": args.clock,
                               "stat": args.stat, "rows": rows,
                               "target_ratio": TARGET_HYBRID_RATIO})
        return 0
    if args.sweep:
        LOG.info("sweep: model %s, %d intra-op thread(s), %s %s time per control step",
                 args.model, torch.get_num_threads(), args.stat, args.clock)
        LOG.info("%5s %3s %3s | %8s | %8s", "N", "T", "L", "mppi ms", "floor ms")
        rows = sweep(as_dynamics(make_model(args.model)),
                     [int(n) for n in args.sweep_n.split(",")],
                     [int(t) for t in args.sweep_t.split(",")], rounds=args.rounds,
                     stat=args.stat, clock=args.clock)
        if args.json:
            write_json(args.json, {"threads": torch.get_num_threads(), "clock": args.clock,
                                   "stat": args.stat, "model": args.model, "rows": rows})
        return 0
    settings = SETTINGS
    if args.settings:
        settings = tuple(tuple(int(x) for x in s.split(":")) for s in args.settings.split(","))
    model = make_model(args.model)
    lean = as_dynamics(model)
    full = _predict_full(model)
    try:
        load = " load average %.2f %.2f %.2f;" % __import__("os").getloadavg()
    except OSError:
        load = ""
    LOG.info("model %s (lean path: %s), torch %s, %d intra-op thread(s);%s %s %s time of "
             "interleaved rounds", args.model, hasattr(model, "predict_mean_uncertainty"),
             torch.__version__, torch.get_num_threads(), load, args.stat, args.clock)
    LOG.info("columns: lean = model.predict_mean_uncertainty, predict = model.predict(); "
             "ptmppi = pytorch_mppi %s driven through that path; floor = calls x one call",
             _pytorch_mppi_version())
    groups = (f"{'':>20} | {'one call, ms':^17} | {'floor, ms':^17} | {'':>8} | "
              f"{'pytorch_mppi, ms':^17} | {'speedup of ours':^17} | {'ours / floor':^15}")
    header = (f"{'N':>5} {'T':>3} {'L':>3} {'calls':>5} | {'predict':>8} {'lean':>8} | "
              f"{'predict':>8} {'lean':>8} | {'ours ms':>8} | {'predict':>8} {'lean':>8} | "
              f"{'vs pred.':>8} {'vs lean':>8} | {'predict':>7} {'lean':>7}")
    extra = dict(extra_predicts or {})
    for name in extra:
        groups += f" | {'ours via':>12}"
        header += f" | {name + ' ms':>12}"
    LOG.info(groups)
    LOG.info(header)
    verdicts, rows = [], []
    for N, T, L in settings:
        rounds = args.rounds or (30 if N * T <= 2000 else 10 if N * T <= 20000 else 3)
        row = bench_setting(lean, N, T, L, rounds=rounds, stat=args.stat, clock=args.clock,
                            baselines={"predict": full, "lean": lean},
                            floors={"predict": full, "lean": lean})
        sp_full = row["ptmppi_predict"] / row["ours"]
        sp_lean = row["ptmppi_lean"] / row["ours"]
        fr_full = row["ours"] / row["floor_predict"]
        fr_lean = row["ours"] / row["floor_lean"]
        line = (f"{N:>5} {T:>3} {L:>3} {row['model_calls']:>5} | {_fmt_ms(row['call_predict'])} "
                f"{_fmt_ms(row['call_lean'])} | {_fmt_ms(row['floor_predict'])} "
                f"{_fmt_ms(row['floor_lean'])} | {_fmt_ms(row['ours'])} | "
                f"{_fmt_ms(row['ptmppi_predict'])} {_fmt_ms(row['ptmppi_lean'])} | "
                f"{sp_full:>7.2f}x {sp_lean:>7.2f}x | {fr_full:>6.2f}x {fr_lean:>6.2f}x")
        row.update(N=N, T=T, L=L, speedup_predict=sp_full, speedup_lean=sp_lean,
                   floor_ratio_predict=fr_full, floor_ratio_lean=fr_lean,
                   bound_lean=row["ptmppi_predict"] / row["floor_lean"])
        for name, fn in extra.items():
            r = bench_setting(fn, N, T, L, rounds=rounds, floors={}, stat=args.stat,
                              clock=args.clock)
            line += f" | {_fmt_ms(r['ours']):>12}"
            row[f"ours_via_{name}"] = r["ours"]
        rows.append(row)
        LOG.info(line)
        verdicts.append((f"N={N} T={T} L={L}: ours <= {TARGET_FLOOR_RATIO:g} x floor(predict)",
                         fr_full <= TARGET_FLOOR_RATIO, f"{fr_full:.2f}x"))
        verdicts.append((f"N={N} T={T} L={L}: ours <= {TARGET_FLOOR_RATIO:g} x floor(lean)",
                         fr_lean <= TARGET_FLOOR_RATIO, f"{fr_lean:.2f}x"))
        target = {(150, 2, 20): TARGET_PAPER_SPEEDUP}.get((N, T, L))
        if (N, T) == (4000, 20):
            target = TARGET_LARGE_SPEEDUP
        if target is not None:
            verdicts.append((f"N={N} T={T} L={L}: >= {target:g}x pytorch_mppi(predict)",
                             sp_full >= target, f"{sp_full:.2f}x"))
            verdicts.append((f"N={N} T={T} L={L}: >= {target:g}x pytorch_mppi(lean)",
                             sp_lean >= target, f"{sp_lean:.2f}x"))
            # No controller that makes the same model calls can beat floor(lean); this is the
            # largest speedup any such controller could show against this baseline.
            verdicts.append((f"N={N} T={T} L={L}: bound pytorch_mppi(predict) / floor(lean)",
                             None, f"{row['ptmppi_predict'] / row['floor_lean']:.2f}x"))
    LOG.info("targets:")
    for text, ok, value in verdicts:
        LOG.info("  %-62s %8s  %s", text, value, "" if ok is None else ("ok" if ok else "MISS"))
    if args.json:
        write_json(args.json, {"threads": torch.get_num_threads(), "clock": args.clock,
                               "stat": args.stat, "pytorch_mppi": _pytorch_mppi_version(),
                               "rows": rows, "verdicts": [{"target": t, "ok": ok, "value": v}
                                                          for t, ok, v in verdicts]})
    return 0 if all(ok for _, ok, _ in verdicts if ok is not None) else 1


def _main_device(args) -> int:
    """``--device``: the device table and its target; 0 when met or not measured."""
    from push_models.base import check_device_name

    check_device_name(args.device)
    LOG.info("device %s: MPPI step with an untrained E-MDN (M=10, 3 x 20), L = 20, %s of "
             "interleaved rounds, CUDA synchronised; torch %s, %d CPU thread(s)", args.device,
             args.stat, torch.__version__, torch.get_num_threads())
    LOG.info("%5s %3s %3s | %10s | %10s | %9s | %7s", "N", "T", "L", "device ms", "floor ms",
             "cpu ms", "cpu/dev")
    out = bench_device(args.device, rounds=args.rounds, stat=args.stat)
    ok = True
    if not out["measured"]:
        LOG.info("%s", out["note"])
        LOG.info("target N=4000 T=20 L=20 <= %g ms on the GPU: not measured", TARGET_GPU_MS)
    else:
        LOG.info("on %s (%s)%s", out["device"], out["name"],
                 f"; {out['note']}" if out["note"] else "")
        big = [r for r in out["rows"] if (r["N"], r["T"], r["L"]) == (4000, 20, 20)]
        if big and out["device"] != "cpu":
            ok = big[0]["device"] <= TARGET_GPU_MS
            LOG.info("target N=4000 T=20 L=20 <= %g ms on the GPU: %.2f ms  %s",
                     TARGET_GPU_MS, big[0]["device"], "ok" if ok else "MISS")
        out["target_ok"] = ok
    if args.json:
        write_json(args.json, out)
    return 0 if ok else 1


def _pytorch_mppi_version() -> str:
    try:
        from importlib.metadata import version
        return version("pytorch-mppi")
    except Exception:  # noqa: BLE001 - only for the header line
        return "?"


if __name__ == "__main__":
    sys.exit(main())
