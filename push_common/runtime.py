"""The one way our nodes run and stop.

``main`` of each node builds its node (after ``rclpy.init``) and hands it to :func:`spin`, which
spins it until SIGINT, SIGTERM, an external shutdown or, for a node that ends by itself (a
collector that made its pushes, a player at the end of its bag), until its ``until()`` is true.
It then calls the node's ``shutdown()`` (if it has one: it stops the node's own threads, closes
its files, and may return the process's exit status), destroys it and shuts rclpy down.

Stopping does not rely on rclpy's own SIGINT handling: with it, an executor_node that was
SIGINTed while it took its 200 messages a second was seen to go on spinning (its context never
shut down, no KeyboardInterrupt), and had to be killed. Here SIGINT and SIGTERM set a flag, and
the executor waits at most ``SPIN_PERIOD`` s at a time, so the flag is seen within that.
If the process has not ended ``EXIT_GRACE`` s after the stop began (a thread blocked in a callback
or in DDS), faulthandler prints every thread's stack to the log and ends it with status 1, so a
stop never hangs and the log says where it was stuck.
"""
from __future__ import annotations

import faulthandler
import signal
import threading
from typing import Callable, Optional

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.signals import uninstall_signal_handlers

SPIN_PERIOD = 0.1   # s, the longest wait before the stop flag is looked at again
EXIT_GRACE = 10.0   # s from the stop (signal or external shutdown) to a forced exit


def spin(node, num_threads: int = 3, until: Optional[Callable[[], bool]] = None) -> int:
    """Spin ``node`` (``num_threads`` > 1: a MultiThreadedExecutor, 1: single-threaded) until a
    stop signal, an external shutdown or ``until()``; return the exit status.

    ``node.shutdown()`` runs in every case, also after an exception; the node is still added to
    the executor then, so it may spin it once more (``node.executor``) to take what already
    arrived. Its return value, when an int, is the status; otherwise 0.
    """
    executor = (MultiThreadedExecutor(num_threads=num_threads) if num_threads > 1
                else SingleThreadedExecutor())
    executor.add_node(node)
    stop = threading.Event()
    uninstall_signal_handlers()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    rc = 0
    try:
        while not stop.is_set() and node.context.ok() and not (until is not None and until()):
            executor.spin_once(timeout_sec=SPIN_PERIOD)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if node.context.ok() and not stop.is_set():
            raise
    finally:
        # Armed until the interpreter exits: it also covers non-daemon threads that would keep
        # the process alive after this function returns.
        faulthandler.dump_traceback_later(EXIT_GRACE, exit=True)
        shutdown = getattr(node, "shutdown", None)
        if callable(shutdown):
            status = shutdown()
            if isinstance(status, int) and not isinstance(status, bool):
                rc = status
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return rc


def construct(factory, name: str, errors=(ValueError, TypeError, ParameterException)):
    """``factory()`` (a node's constructor, after ``rclpy.init``), or None when it raised one of
    ``errors``: a bad parameter stops the node before it serves anything, with the reason in
    its log as "not started: ..." and rclpy shut down; its ``main`` then returns 2."""
    try:
        return factory()
    except errors as exc:
        rclpy.logging.get_logger(name).fatal(f"not started: {exc}")
        rclpy.try_shutdown()
        return None


def stop_worker(thread: Optional[threading.Thread], cond: threading.Condition,
                stop: Optional[threading.Event] = None, timeout: float = 5.0) -> None:
    """End a node's worker thread: set ``stop`` (if given; a node may use its own flag), wake
    the thread waiting on ``cond`` and join it for at most ``timeout`` s (spin's grace covers a
    thread that does not end)."""
    if stop is not None:
        stop.set()
    with cond:
        cond.notify_all()
    if thread is not None and thread.is_alive():
        thread.join(timeout=timeout)


def run_node(factory, name: str, num_threads: int = 1, args=None,
             errors=(ValueError, TypeError, ParameterException)) -> int:
    """A node's whole ``main``: ``rclpy.init(args)``, build it with :func:`construct` and
    :func:`spin` it; returns the exit status (2: its parameters were refused). A node that ends
    by itself has a ``finished()`` method, which spin's ``until`` then polls."""
    rclpy.init(args=args)
    node = construct(factory, name, errors)
    if node is None:
        return 2
    finished = getattr(node, "finished", None)
    return spin(node, num_threads=num_threads, until=finished if callable(finished) else None)


def in_spin_thread(node, fn: Callable, *args, timeout: float = 10.0, **kwargs):
    """``fn(*args, **kwargs)`` run by the executor that spins ``node``, in its thread; its value.

    rclpy's ActionClient (7.1) files a request's future only after it has sent the request, and
    does so without a lock: called from another thread than the spin's, the spin thread can take
    the server's answer in between, drop it ("Ignoring unexpected goal response") and leave the
    future unanswered for ever (ros2/rclpy#1123). Send goals, result and cancel requests through
    this and the answer is taken by the same thread after the future is filed. TimeoutError when
    the executor did not run it within ``timeout`` s (it is not spinning)."""
    executor = node.executor
    if executor is None:
        raise RuntimeError(f"node {node.get_name()} is not added to an executor")
    done, out = threading.Event(), []

    def call():
        # what fn raises is handed back here: raised in the task, it would end the spin
        try:
            out.append((True, fn(*args, **kwargs)))
        except Exception as exc:  # noqa: BLE001 - re-raised in the caller's thread
            out.append((False, exc))
        finally:
            done.set()
    task = executor.create_task(call)
    if not done.wait(timeout):
        task.cancel()
        raise TimeoutError(f"{getattr(fn, '__name__', fn)} was not run by node "
                           f"{node.get_name()}'s executor within {timeout} s")
    ok, value = out[0]
    if not ok:
        raise value
    return value


class BackgroundNode:
    """An rclpy node in a context of its own, spun by a single-threaded executor in a daemon
    thread, for code that is not itself a node (the demo's episode client, the tests' graph
    client). Use as a context manager; :meth:`close` ends the thread and the context."""

    def __init__(self, name: str):
        from rclpy.node import Node

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - the context shut down while spinning
                break

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
