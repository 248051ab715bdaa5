"""Episodes on several graphs at once: K graphs on this machine, each in its own ROS domain, or
tasks on an existing Ray cluster (the study's ``--workers K`` and ``--ray ADDRESS``).

An episode is one start/goal pair pushed by one planner (:class:`Episode`). Episodes of the same
planner and planner seed form a :class:`Chunk`; a worker runs a chunk on one graph (sim_node,
executor_node, mppi_node and, for Algorithm 2, path_optimizer_node:
:func:`push_planner.runs.planar_runs.run_pairs`) in a ROS domain of its own. Every episode starts
with ``/sim/reset_box`` and the episode's world seed (push_interfaces/srv/ResetBox: generator,
per-push noise and robot start again), and mppi_node re-seeds its planner for every goal, so an
episode's record depends on its seeds alone: the same seeds give the same records with one worker,
with K, or through Ray.

:func:`run_chunks` runs the chunks and returns their records in the chunks' order; ``progress``
is called with (episodes done, total, a line) after every episode (after every chunk through Ray)
and :func:`eta_line` makes the line's ETA.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import queue
import signal
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

#: ROS domains of the workers: base + k (k < MAX_WORKERS), base = $PUSH_WORKER_DOMAIN_BASE or
#: BASE_DOMAIN: 80-95, inside Linux's safe range (0-101: higher domains' ports can meet the
#: ephemeral ports) and clear of the scripts' own (scripts/python_job.sh's 71-78). Two studies at
#: once on one machine need bases MAX_WORKERS apart.
BASE_DOMAIN = 80
MAX_WORKERS = 16
MAX_DOMAIN = 101


def base_domain() -> int:
    """The first worker's ROS domain (module constants); ValueError if the variable is bad."""
    text = os.environ.get("PUSH_WORKER_DOMAIN_BASE", str(BASE_DOMAIN))
    try:
        base = int(text)
    except ValueError:
        base = -1
    if not 0 <= base <= MAX_DOMAIN + 1 - MAX_WORKERS:
        raise ValueError(f"PUSH_WORKER_DOMAIN_BASE must be a whole number from 0 to "
                         f"{MAX_DOMAIN + 1 - MAX_WORKERS}, got {text!r}")
    return base


@dataclass(frozen=True)
class Episode:
    """One start/goal pair for one planner: ``key`` names it in the records (planner, seed,
    pair index); ``world_seed`` is given to /sim/reset_box."""

    key: str
    start: tuple
    goal: tuple
    world_seed: int
    pair: int
    seed: int


@dataclass(frozen=True)
class Chunk:
    """Episodes that one graph runs in turn: one planner's parameter file and planner seed.

    Attributes:
        planner: the planner's key (push_planner.runs.aversion.PLANNERS).
        params_file: config/<file> of mppi_node (and path_optimizer_node).
        optimiser: Algorithm 2 (path_optimizer_node) runs first.
        mppi_params: parameters over the file's (budget, tolerances, seed, hazards, ...).
        sim_params: sim_node parameters over the planar world's (holes, ...).
        log_dir: where the graph's node logs go.
        model_path: the model file every node plans with.
        heat: Experiment 1's heat map (grid, xs, ys) for the records' path measures.
        episodes: the episodes, in order.
        optimiser_params: path_optimizer_node parameters over the file's (patience, ...).
    """

    planner: str
    params_file: str
    optimiser: bool
    mppi_params: dict
    sim_params: dict
    log_dir: str
    model_path: str
    heat: tuple
    episodes: tuple = field(default_factory=tuple)
    optimiser_params: dict = field(default_factory=dict)


def check_workers(workers: int) -> int:
    """``workers`` if it is a whole number in [1, MAX_WORKERS], else ValueError with the
    reason (before anything starts)."""
    if isinstance(workers, bool) or int(workers) != workers or not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"--workers must be a whole number from 1 to {MAX_WORKERS}, got "
                         f"{workers!r}")
    return int(workers)


def split(episodes: Sequence[Episode], parts: int) -> list[tuple]:
    """``episodes`` in ``parts`` contiguous runs of nearly equal length (no empty one)."""
    n = len(episodes)
    parts = max(1, min(parts, n))
    bounds = [round(k * n / parts) for k in range(parts + 1)]
    return [tuple(episodes[a:b]) for a, b in zip(bounds, bounds[1:]) if b > a]


def eta_line(done: int, total: int, started: float, now: Optional[float] = None) -> str:
    """``"k/N episodes done, ETA m:ss"`` from the mean time per episode so far."""
    now = time.monotonic() if now is None else now
    if done <= 0:
        return f"0/{total} episodes done, ETA unknown"
    left = (now - started) / done * (total - done)
    return f"{done}/{total} episodes done, ETA {int(left // 60)}:{int(left % 60):02d}"


def run_chunk(chunk: Chunk, domain: int, report: Optional[Callable[[str], None]] = None) -> list:
    """Run the chunk's episodes on one graph (push_planner.runs.planar_runs.run_pairs) in ROS
    domain ``domain`` (this process's rclpy too). Returns one record per episode (with ``key``,
    ``seed``, ``pair`` and ``world_seed``). ``report`` gets one line per finished episode."""
    os.environ["ROS_DOMAIN_ID"] = str(int(domain))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    from push_models.io import load_model
    from push_planner.runs import planar_runs

    def keyed(i: int, rec: dict) -> None:
        ep = chunk.episodes[i]
        rec.update(key=ep.key, seed=ep.seed, pair=ep.pair, world_seed=ep.world_seed)
        if report is not None:
            report(f"{ep.key}: {'reached' if rec['reached'] else 'missed'} in "
                   f"{rec['pushes']} pushes, final error {rec['final_error'] * 1e3:.0f} mm"
                   + (", box lost" if rec["lost"] else ""))
    return planar_runs.run_pairs(
        Path(chunk.log_dir), chunk.model_path, load_model(chunk.model_path), chunk.heat,
        chunk.params_file, chunk.mppi_params, [(ep.start, ep.goal) for ep in chunk.episodes],
        int(chunk.mppi_params.get("seed", 0)), optimiser=chunk.optimiser,
        optimiser_params=chunk.optimiser_params, say=lambda line: None, through_centre=False,
        world_seeds=[ep.world_seed for ep in chunk.episodes], sim_params=chunk.sim_params,
        on_record=keyed)


# --- K workers on this machine -------------------------------------------------------------------
_DOMAINS: Optional["multiprocessing.Queue"] = None
_LINES: Optional["multiprocessing.Queue"] = None
_DOMAIN: Optional[int] = None


def _exit_on_signal(signum, _frame) -> None:
    """SIGTERM as an exception, after the nodes of this process's graphs are stopped here: a
    ``finally`` that stops them may not be on the stack where the signal lands (between a
    graph's start and its ``try``, or in a chunk the pool handed over just before), and a
    worker ends with os._exit, so no ``atexit`` would (push_planner.runs.launching)."""
    from push_planner.runs.launching import stop_every_launcher
    stop_every_launcher()
    raise SystemExit(128 + signum)


def _init_worker(domains, lines) -> None:
    global _DOMAINS, _LINES, _DOMAIN
    # A worker stopped by its parent (SIGTERM) or by Ctrl-C (SIGINT, which a pool started from
    # a background shell would inherit ignored) stops its graph's nodes before it exits.
    signal.signal(signal.SIGTERM, _exit_on_signal)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    _DOMAINS, _LINES = domains, lines
    _DOMAIN = domains.get()          # one domain per worker process, for its whole life


def _run_in_worker(chunk: Chunk) -> list:
    return run_chunk(chunk, _DOMAIN, report=_LINES.put)


def _run_local(chunks: Sequence[Chunk], workers: int, progress, total: int) -> list:
    ctx = multiprocessing.get_context("spawn")   # a fresh interpreter: no rclpy state inherited
    domains, lines = ctx.Queue(), ctx.Queue()
    for k in range(workers):
        domains.put(base_domain() + k)
    started, done = time.monotonic(), 0
    # Stopped with SIGTERM (or Ctrl-C), this process stops its workers, and each its graph.
    main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _exit_on_signal) if main else None
    try:
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                    initializer=_init_worker, initargs=(domains, lines)) as pool:
            try:
                futures = [pool.submit(_run_in_worker, c) for c in chunks]
                pending = set(futures)
                while pending:
                    finished, pending = cf.wait(pending, timeout=0.5,
                                                return_when=cf.FIRST_COMPLETED)
                    for f in finished:
                        if f.exception() is not None:       # a failed chunk stops the rest
                            raise f.exception()
                    while True:
                        try:
                            line = lines.get_nowait()
                        except queue.Empty:
                            break
                        done += 1
                        progress(done, total, f"{line}; {eta_line(done, total, started)}")
                return [f.result() for f in futures]
            except BaseException:
                _stop_workers(pool)
                raise
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


def _stop_workers(pool: cf.ProcessPoolExecutor, timeout: float = 60.0) -> None:
    """Cancel the chunks that have not started, SIGTERM every worker and wait up to ``timeout``
    for the running chunks to end (each stops its graph's nodes on the way out:
    _exit_on_signal), then SIGKILL the workers (the pool would give them the next chunk).
    Reads the pool's ``_pending_work_items`` and ``_processes`` (CPython's executor has no
    public way to stop a running call)."""
    running = []
    for item in list(getattr(pool, "_pending_work_items", {}).values()):
        if not item.future.cancel():
            running.append(item.future)
    procs = [p for p in list((getattr(pool, "_processes", None) or {}).values()) if p.is_alive()]
    for p in procs:
        p.terminate()
    cf.wait(running, timeout=timeout)
    for p in procs:
        p.kill()
        p.join(5.0)


# --- Ray -----------------------------------------------------------------------------------------
def connect_ray(address: str):
    """``ray`` connected to the cluster at ``address`` ("local": start one on this machine);
    RuntimeError with the reason when ray is missing or the cluster cannot be reached."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError(f"--ray needs the ray package ({exc}); scripts/setup.sh installs "
                           "it") from None
    if ray.is_initialized():
        return ray
    if address not in ("local", "auto"):
        # ray.init retries an address that does not answer for minutes: ask it first
        host, _, port = address.split("://")[-1].rpartition(":")
        try:
            with socket.create_connection((host or "127.0.0.1", int(port)), timeout=5.0):
                pass
        except (OSError, ValueError) as exc:
            raise RuntimeError(f"cannot reach a Ray cluster at {address!r} (expected "
                               f"HOST:PORT of its head node, or 'local'): {exc}") from None
    try:
        ray.init(address=None if address == "local" else address, include_dashboard=False,
                 log_to_driver=False, logging_level="ERROR")
    except Exception as exc:  # noqa: BLE001 - ray raises several kinds; all mean "not there"
        raise RuntimeError(f"cannot reach a Ray cluster at {address!r}: {exc}") from None
    return ray


def _run_ray(chunks: Sequence[Chunk], address: str, progress, total: int) -> list:
    ray = connect_ray(address)
    task = ray.remote(num_cpus=1)(run_chunk)
    started, done = time.monotonic(), 0
    # every task its own domain (tasks on one machine run at the same time)
    refs = [task.remote(c, base_domain() + k % MAX_WORKERS) for k, c in enumerate(chunks)]
    index = {ref: k for k, ref in enumerate(refs)}
    results: list = [None] * len(refs)
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        k = index[ready[0]]
        results[k] = ray.get(ready[0])
        done += len(results[k])
        progress(done, total, f"{chunks[k].planner} chunk {k + 1}/{len(chunks)}; "
                              f"{eta_line(done, total, started)}")
    return results


def run_chunks(chunks: Sequence[Chunk], workers: int = 1, ray_address: Optional[str] = None,
               progress: Optional[Callable[[int, int, str], None]] = None) -> list:
    """Records of every chunk (a list per chunk, in order): with ``ray_address`` as Ray tasks,
    else on ``workers`` graphs on this machine (1: in this process, one graph at a time)."""
    workers = check_workers(workers)
    total = sum(len(c.episodes) for c in chunks)
    progress = progress or (lambda done, total, line: None)
    if ray_address is not None:
        return _run_ray(chunks, ray_address, progress, total)
    if workers == 1:
        started, count = time.monotonic(), [0]
        lock = threading.Lock()

        def report(line):
            with lock:
                count[0] += 1
                progress(count[0], total, f"{line}; {eta_line(count[0], total, started)}")
        domain = int(os.environ.get("ROS_DOMAIN_ID", base_domain()))
        return [run_chunk(c, domain, report) for c in chunks]
    return _run_local(chunks, workers, progress, total)
