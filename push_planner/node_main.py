"""The one way our nodes run and stop (ROS glue; STYLE 2).

``main`` of each node builds its node (after ``rclpy.init``) and hands it to :func:`spin`, which
spins it until SIGINT, SIGTERM or an external shutdown, then calls the node's ``shutdown()`` (if
it has one: it stops the node's own threads), destroys it and shuts rclpy down.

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

import rclpy
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.signals import uninstall_signal_handlers

SPIN_PERIOD = 0.1   # s, the longest wait before the stop flag is looked at again
EXIT_GRACE = 10.0   # s from the stop (signal or external shutdown) to a forced exit


def spin(node, num_threads: int = 3) -> None:
    """Spin ``node`` (``num_threads`` > 1: a MultiThreadedExecutor, 1: single-threaded)."""
    executor = (MultiThreadedExecutor(num_threads=num_threads) if num_threads > 1
                else SingleThreadedExecutor())
    executor.add_node(node)
    stop = threading.Event()
    uninstall_signal_handlers()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        while not stop.is_set() and node.context.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - an RCLError when the context ended under the wait
        if node.context.ok() and not stop.is_set():
            raise
    finally:
        # Armed until the interpreter exits: it also covers non-daemon threads that would keep
        # the process alive after this function returns.
        faulthandler.dump_traceback_later(EXIT_GRACE, exit=True)
        shutdown = getattr(node, "shutdown", None)
        if callable(shutdown):
            shutdown()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


def construct(factory, name: str, errors=(ValueError,)):
    """``factory()`` (a node's constructor, after ``rclpy.init``), or None when it raised one of
    ``errors``: a bad parameter stops the node before it serves anything, with the reason in
    its log as "not started: ..." and rclpy shut down; its ``main`` then returns 2."""
    try:
        return factory()
    except errors as exc:
        rclpy.logging.get_logger(name).fatal(f"not started: {exc}")
        rclpy.try_shutdown()
        return None


class BackgroundNode:
    """An rclpy node in a context of its own, spun by a single-threaded executor in a daemon
    thread, for code that is not itself a node (the demo's episode client, the tests' graph
    client). Use as a context manager; :meth:`close` ends the thread and the context."""

    def __init__(self, name: str):
        import threading

        from rclpy.executors import SingleThreadedExecutor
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
