"""Helpers shared by the in-process ROS tests."""
import contextlib
import os
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor

from stable_ds_ros.cli.demo_system import stop_processes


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


class NodeProcesses(dict):
    """Nodes of this package, each in a process of its own, by name.

    The processes inherit this run's DDS domain (set by conftest) and log to
    ``log_dir/<name>.log``; :meth:`stop` ends them all and closes the logs.
    """

    def __init__(self, log_dir):
        super().__init__()
        self.log_dir = Path(log_dir)
        self._logs = []

    def start(self, name, module, namespace, *ros_args):
        """``python -m stable_ds_ros.nodes.<module> --ros-args -r __ns:=<namespace> ...``."""
        log = open(self.log_dir / f"{name}.log", "w")  # closed by stop()
        self._logs.append(log)
        self[name] = subprocess.Popen(
            [sys.executable, "-m", f"stable_ds_ros.nodes.{module}", "--ros-args",
             "-r", f"__ns:={namespace}", *ros_args], env=dict(os.environ, PYTHONUNBUFFERED="1"),
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        return self[name]

    def stop(self):
        stop_processes(list(self.values()))
        for log in self._logs:
            log.close()
