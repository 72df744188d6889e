"""Helpers shared by the in-process ROS tests."""
import contextlib
import time
from functools import partial

import rclpy
from rclpy.executors import SingleThreadedExecutor


def spin_until(executor, condition, timeout=5.0):
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` seconds pass; return it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not condition():
        executor.spin_once(timeout_sec=0.02)
    return condition()


@contextlib.contextmanager
def in_process_ros():
    """A private rclpy context with one executor: ``(context, add, spin_until)``.

    ``add(node)`` puts a node on the executor (and returns it); ``spin_until(condition,
    timeout)`` spins it. Every node added is destroyed and the context shut down afterwards.
    """
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = []

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node

    try:
        yield context, add, partial(spin_until, executor)
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=context)
