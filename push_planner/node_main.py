"""The one way our multi-threaded nodes run and stop (ROS glue; STYLE 2).

``main`` of each node builds its node (after ``rclpy.init``) and hands it to :func:`spin`, which
spins it in a MultiThreadedExecutor until SIGINT or an external shutdown, then calls the node's
``shutdown()`` (if it has one: it stops the node's own threads), destroys it and shuts rclpy down.
If the process has not ended ``EXIT_GRACE`` s after the stop began (a thread blocked in a callback
or in DDS), faulthandler prints every thread's stack to the log and ends it with status 1, so a
stop never hangs and the log says where it was stuck.
"""
from __future__ import annotations

import faulthandler

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor


EXIT_GRACE = 10.0   # s from the stop (SIGINT or external shutdown) to a forced exit


def spin(node, num_threads: int = 3) -> None:
    executor = MultiThreadedExecutor(num_threads=num_threads)
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # Armed until the interpreter exits: it also covers non-daemon threads that would keep
        # the process alive after this function returns.
        faulthandler.dump_traceback_later(EXIT_GRACE, exit=True)
        stop = getattr(node, "shutdown", None)
        if callable(stop):
            stop()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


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
