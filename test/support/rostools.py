"""ROS helpers of the tests: the one spin loop, in-process nodes, node processes, the probe.

:func:`spin_until` is the suite's only wait on ROS: it spins an executor until a condition holds
or a bounded time passes. :func:`in_process_ros` gives the in-process tests (``nodes/``) a
private context; :class:`NodeProcesses` starts this package's nodes as processes and
:class:`Probe` watches them from the test process (``dds/``)."""
import contextlib
import os
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor

from stable_ds_ros.experiment.processes import stop_processes


def spin_until(executor, condition, timeout=5.0, period=0.02, check=None):
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` seconds pass; return it.

    ``period`` [s] bounds one spin; ``check()`` (optional) runs after each and may raise (a
    node process that died).
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=period)
        if check is not None:
            check()
    return bool(condition())


@contextlib.contextmanager
def probe_node(name: str):
    """``(node, executor)``: a node ``name`` on the default rclpy context, in its own
    single-threaded executor; everything shut down afterwards."""
    rclpy.init()
    node = rclpy.create_node(name)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()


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
    ``log_dir/<name>.log``; :meth:`interrupt` ends one on purpose, :meth:`exited` names those
    that ended otherwise, :meth:`stop` ends them all and closes the logs.
    """

    def __init__(self, log_dir):
        super().__init__()
        self.log_dir = Path(log_dir)
        self._logs = []
        self.ended = set()

    def start(self, name, module, namespace, *ros_args):
        """``python -m stable_ds_ros.nodes.<module> --ros-args -r __ns:=<namespace> ...``."""
        log = open(self.log_dir / f"{name}.log", "w")  # closed by stop()
        self._logs.append(log)
        self[name] = subprocess.Popen(
            [sys.executable, "-m", f"stable_ds_ros.nodes.{module}", "--ros-args",
             "-r", f"__ns:={namespace}", *ros_args], env=dict(os.environ, PYTHONUNBUFFERED="1"),
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        return self[name]

    def interrupt(self, name, timeout=10.0):
        """SIGINT process ``name`` (its group) and wait for its exit: an end on purpose."""
        proc = self[name]
        self.ended.add(name)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=timeout)

    def exited(self) -> list[str]:
        """``"<name> exited with <status>: <end of its log>"`` of each process that ended
        without :meth:`interrupt` or :meth:`stop`."""
        return [f"{name} exited with {proc.returncode}: "
                f"{(self.log_dir / f'{name}.log').read_text()[-2000:]}"
                for name, proc in self.items()
                if name not in self.ended and proc.poll() is not None]

    def stop(self):
        self.ended |= set(self)
        stop_processes(list(self.values()))
        for log in self._logs:
            log.close()


class Probe:
    """A node of the test process in a private rclpy context, watching node processes.

    ``probe.node`` takes the subscriptions, publishers and clients a test needs;
    ``probe.processes`` (:class:`NodeProcesses` logging to ``log_dir``) holds the nodes under
    test, and a wait fails at once when one of them exits uninvited. :meth:`close` stops the
    processes and the node, and shuts the context down.
    """

    def __init__(self, name, log_dir, period=0.02):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.processes = NodeProcesses(log_dir)
        self.period = period

    def _check(self):
        exited = self.processes.exited()
        if exited:
            raise RuntimeError("; ".join(exited))

    def spin_until(self, condition, timeout) -> bool:
        """Spin until ``condition()`` holds or ``timeout`` seconds pass; return it. A node
        process that exits meanwhile raises RuntimeError with the end of its log."""
        return spin_until(self.executor, condition, timeout, self.period, self._check)

    def wait_for(self, condition, timeout, what):
        """:meth:`spin_until`, failing with ``"waited <timeout> s for <what>"``."""
        assert self.spin_until(condition, timeout), f"waited {timeout} s for {what}"

    def watch(self, seconds, track=None):
        """Spin for ``seconds``: an observation window, not a wait. ``track()`` (if given) is
        called between spins, to follow what comes in."""
        def never():
            if track is not None:
                track()
            return False

        self.spin_until(never, seconds)

    def close(self):
        try:
            self.processes.stop()
        finally:
            self.executor.shutdown()
            self.node.destroy_node()
            rclpy.shutdown(context=self.context)
