"""push_planner.runs.parallel's local workers: a worker that is stopped (SIGTERM from the study
process, which stops its workers when it is itself stopped or a chunk fails) ends what it
started, as a graph's nodes are ended by run_pairs' ``finally``."""
import concurrent.futures as cf
import multiprocessing
import os
import subprocess
import time
from pathlib import Path

from push_planner.runs import parallel


def _hold_a_child(pid_file: str) -> None:
    """In a worker: start a child process (as a graph's node) and wait; stop it on the way out."""
    child = subprocess.Popen(["sleep", "300"])
    try:
        Path(pid_file).write_text(str(child.pid))
        time.sleep(300)
    finally:
        child.kill()
        child.wait()


def _launch_without_finally(pid_file: str, log_dir: str) -> None:
    """In a worker: start a child through a Launcher and wait, with no ``finally`` to stop it
    (as when the signal lands between a graph's start and its ``try``)."""
    from push_planner.runs.launching import Launcher
    proc = Launcher(Path(log_dir)).start_command(["sleep", "300"], "sleeper")
    Path(pid_file).write_text(str(proc.popen.pid))
    time.sleep(300)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _child_of_a_stopped_worker(tmp_path, target, *args) -> tuple[int, bool]:
    """Run ``target(pid_file, *args)`` in a pool worker, wait for the child pid it writes, stop
    the worker as the study does (parallel._stop_workers); (that pid, whether the future is
    done). The child is killed here if it outlived its worker, after it was looked at."""
    ctx = multiprocessing.get_context("spawn")
    domains, lines = ctx.Queue(), ctx.Queue()
    domains.put(1)
    pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx,
                                  initializer=parallel._init_worker, initargs=(domains, lines))
    pid_file = tmp_path / "child.pid"
    try:
        future = pool.submit(target, str(pid_file), *args)
        deadline = time.monotonic() + 60.0
        while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
            time.sleep(0.1)
        pid = int(pid_file.read_text())
        assert _alive(pid)
        parallel._stop_workers(pool, timeout=30.0)
        deadline = time.monotonic() + 10.0
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        return pid, future.done()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
        if pid_file.exists() and pid_file.read_text():
            survivor = int(pid_file.read_text())
            if _alive(survivor):
                _outlived.append(survivor)
                os.kill(survivor, 9)


#: Children killed by the helper because they outlived their worker.
_outlived: list = []


def test_a_stopped_worker_ends_the_processes_it_started(tmp_path):
    pid, done = _child_of_a_stopped_worker(tmp_path, _hold_a_child)
    assert pid not in _outlived, "the worker's child outlived it"
    assert done


def test_a_stopped_worker_ends_what_its_launchers_started_with_no_finally_on_the_stack(
        tmp_path):
    """The worker's SIGTERM handler stops every Launcher of the process before it exits (a
    worker ends with os._exit: no atexit), so a node started just before the signal, outside
    any ``try``, does not outlive it."""
    pid, done = _child_of_a_stopped_worker(tmp_path, _launch_without_finally,
                                           str(tmp_path / "logs"))
    assert pid not in _outlived, "a Launcher's process outlived its worker"
    assert done
