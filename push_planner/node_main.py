"""The one way our multi-threaded nodes run and stop (ROS glue; STYLE 2).

``main`` of each node builds its node (after ``rclpy.init``) and hands it to :func:`spin`, which
spins it in a MultiThreadedExecutor until SIGINT or an external shutdown, then calls the node's
``shutdown()`` (if it has one: it stops the node's own threads), destroys it and shuts rclpy down.
"""
from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor


def spin(node, num_threads: int = 3) -> None:
    executor = MultiThreadedExecutor(num_threads=num_threads)
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop = getattr(node, "shutdown", None)
        if callable(stop):
            stop()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
