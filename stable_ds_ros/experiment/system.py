"""Controller + simulated arm processes over DDS, and a probe that pushes and watches them.

Used by the experiment (``stable-ds-demo``), the DDS tests and the soak benchmark. Each *lane*
is one controller and one simulated arm, started as separate processes in their own namespace
(``/lane0``, ``/lane1``, ...); lanes run trials side by side so the 75 starts of Sec. V fit the
time budget at the arm's real speed.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped, Vector3Stamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..robot.description import RobotDescription
from .lanes import CHAIN, lane_params
from .processes import die_with_parent, stop_processes


@dataclass
class Lane:
    """One controller + simulated arm pair and what the probe knows about it."""

    namespace: str
    processes: dict = field(default_factory=dict)
    hand: np.ndarray | None = None
    hand_time: float = -math.inf
    status: dict = field(default_factory=dict)
    path: list = field(default_factory=list)
    stamped: list = field(default_factory=list)
    recording: bool = False

    def topic(self, name: str) -> str:
        return f"{self.namespace}/{name}"


class ArmSystem:
    """Start ``n_lanes`` lanes, watch them from a probe node; ``close()`` stops everything.

    Parameters
    ----------
    model_path : path or None
        Model every controller loads at start (None: no model, NO_MODEL until one is set).
    posture : array_like, shape (n,)
        Start posture of the simulated arms and the controllers' null-space rest.
    workdir : path
        Parameter files and process logs go here.
    env : dict
        Environment of the processes (and of this process's rclpy context): see
        :func:`~.lanes.isolated_environment`.
    joints : sequence of str
        The controlled chain (default torso + right arm).
    controller, sim_arm : dict, optional
        Extra parameters of the controllers and the simulated arms.
    robot : RobotDescription, optional
        The arm (default the bundled iCub); ``joints`` replaces its chain.
    """

    def __init__(self, model_path, posture, workdir, env: dict, n_lanes: int = 1,
                 joints: Sequence[str] = CHAIN, controller: dict | None = None,
                 sim_arm: dict | None = None, robot: RobotDescription | None = None):
        if n_lanes < 1:
            raise ValueError(f"n_lanes must be >= 1, got {n_lanes}")
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        robot = replace(robot or RobotDescription(), joints=tuple(joints))
        self.kinematics = robot.kinematics()
        self.env = env
        self.lanes = [Lane(f"/lane{i}") for i in range(n_lanes)]
        self._logs = []
        self._all: list[subprocess.Popen] = []
        self._watched: dict[str, subprocess.Popen] = {}
        self.context = None
        self.received = 0  # messages the probe took (joint states and statuses)
        try:
            for lane in self.lanes:
                params = self.workdir / f"{lane.namespace[1:]}_params.yaml"
                params.write_text(lane_params(lane.namespace, model_path, joints, posture,
                                              controller, sim_arm, robot))
                for name, module in (("sim_arm", "stable_ds_ros.nodes.sim_arm"),
                                     ("controller", "stable_ds_ros.nodes.controller")):
                    lane.processes[name] = self.spawn(
                        f"{lane.namespace[1:]}_{name}",
                        [sys.executable, "-m", module, "--ros-args", "-r",
                         f"__ns:={lane.namespace}", "--params-file", str(params)], watch=True)
            # rcl reads the domain when its context is initialised: match the processes.
            saved = {k: os.environ.get(k)
                     for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
            os.environ.update({k: env[k] for k in saved if k in env})
            self.context = rclpy.Context()
            rclpy.init(context=self.context)
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
            self.node = rclpy.create_node("stable_ds_experiment_probe", context=self.context)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self._push_pubs, self._force_pubs, self._goal_pubs = {}, {}, {}
            for lane in self.lanes:
                self.node.create_subscription(JointState, lane.topic("joint_states"),
                                              lambda m, ln=lane: self._on_state(ln, m), 50)
                self.node.create_subscription(String, lane.topic("stable_ds_controller/status"),
                                              lambda m, ln=lane: self._on_status(ln, m), 20)
                self._push_pubs[lane.namespace] = self.node.create_publisher(
                    Vector3Stamped, lane.topic("stable_ds_sim_arm/push"), 10)
                self._force_pubs[lane.namespace] = self.node.create_publisher(
                    WrenchStamped, lane.topic("stable_ds_sim_arm/push_force"), 10)
                self._goal_pubs[lane.namespace] = self.node.create_publisher(
                    PointStamped, lane.topic("stable_ds_controller/goal"), 10)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ processes
    def spawn(self, name: str, argv: Sequence[str], watch: bool = False) -> subprocess.Popen:
        """Start ``argv`` in its own process group, output to ``workdir/name.log``.

        ``watch``: :meth:`check_processes` raises if it exits. Every spawned process is
        stopped by :meth:`close`.
        """
        log = open(self.workdir / f"{name}.log", "w")  # noqa: SIM115 -- closed in close()
        self._logs.append(log)
        proc = subprocess.Popen(list(argv), env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True, preexec_fn=die_with_parent)
        self._all.append(proc)
        if watch:
            self._watched[name] = proc
        return proc

    def log_tail(self, name: str, chars: int = 2000) -> str:
        path = self.workdir / f"{name}.log"
        return path.read_text()[-chars:] if path.exists() else ""

    def close(self) -> None:
        stop_processes(self._all)
        for log in self._logs:
            log.close()
        if self.context is not None:
            self.executor.shutdown()
            self.node.destroy_node()
            rclpy.shutdown(context=self.context)
            self.context = None

    def __enter__(self) -> ArmSystem:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ probe
    def _on_state(self, lane: Lane, msg) -> None:
        self.received += 1
        try:
            q = self.kinematics.select(msg.name, msg.position)
        except ValueError:
            return
        if not np.isfinite(q).all():
            return
        lane.hand = self.kinematics.forward(q)
        lane.hand_time = time.monotonic()
        if lane.recording:
            lane.path.append((lane.hand_time, lane.hand))
            # The arm's own stamp: when it computed the state (not when the probe got it).
            lane.stamped.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                                 lane.hand))

    def _on_status(self, lane: Lane, msg) -> None:
        self.received += 1
        try:
            lane.status = json.loads(msg.data)
        except ValueError:
            pass

    def check_processes(self) -> None:
        """Raise naming the first watched process (a lane's node) that has exited."""
        for name, proc in self._watched.items():
            if proc.poll() is not None:
                raise RuntimeError(f"{name} exited with {proc.returncode}: "
                                   f"{self.log_tail(name)}")

    def spin_some(self, wait: float = 0.005, most: int = 100) -> None:
        """Run the probe's ready callbacks, up to ``most`` (``spin_once`` runs one; the count of
        messages taken, :attr:`received`, tells when none was left), so that the probe keeps up
        with the arms' 100 Hz joint states; then :meth:`check_processes`."""
        self.executor.spin_once(timeout_sec=wait)
        for _ in range(most):
            before = self.received
            self.executor.spin_once(timeout_sec=0.0)
            if self.received == before:
                break
        self.check_processes()

    def spin_until(self, condition, timeout: float) -> bool:
        """Spin the probe until ``condition()`` holds or ``timeout`` [s] passes."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.spin_some(wait=0.01)
        return bool(condition())

    def push(self, lane: Lane, displacement) -> None:
        msg = Vector3Stamped()
        msg.header.frame_id = self.kinematics.base_frame
        msg.vector.x, msg.vector.y, msg.vector.z = (float(c) for c in displacement)
        self._push_pubs[lane.namespace].publish(msg)

    def push_force(self, lane: Lane, force, torque=(0.0, 0.0, 0.0)) -> None:
        """Publish a wrench (force [N], torque [N m], base frame) on the lane's
        ``stable_ds_sim_arm/push_force``; the arm applies it for its ``push_duration``."""
        msg = WrenchStamped()
        msg.header.frame_id = self.kinematics.base_frame
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(c) for c in force)
        msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = (float(c) for c in torque)
        self._force_pubs[lane.namespace].publish(msg)

    def send_goal(self, lane: Lane, goal) -> None:
        """Publish ``goal`` (3,) [m, base frame] on the lane's ``stable_ds_controller/goal``."""
        msg = PointStamped()
        msg.header.frame_id = self.kinematics.base_frame
        msg.point.x, msg.point.y, msg.point.z = (float(c) for c in goal)
        self._goal_pubs[lane.namespace].publish(msg)

    def enable(self, timeout: float = 20.0) -> None:
        """Call every lane's ``stable_ds_controller/enable`` (SetBool true); raise unless accepted.

        The controllers start disabled (``autostart`` false): nothing moves before this.
        """
        from std_srvs.srv import SetBool

        for lane in self.lanes:
            client = self.node.create_client(SetBool, lane.topic("stable_ds_controller/enable"))
            try:
                if not self.spin_until(client.service_is_ready, timeout):
                    raise RuntimeError(f"{client.srv_name} not available after {timeout} s")
                answer = self.call(client, SetBool.Request(data=True), timeout)
                if answer is None or not answer.success:
                    why = "no answer" if answer is None else answer.message
                    raise RuntimeError(f"{client.srv_name} refused: {why}")
            finally:
                self.node.destroy_client(client)

    def call(self, client, request, timeout: float, resend: float = 2.0):
        """The answer of an idempotent service ``request``, or None after ``timeout`` [s].

        The request is sent again every ``resend`` seconds without an answer: a server that
        answers before it has discovered the client's reply reader drops the answer ("failed
        to send response (timeout)", ros2/rclc#390: a service is two topics, each matched on
        its own), and a client that is ready only knows its request path is matched.
        """
        deadline = time.monotonic() + timeout
        while True:
            future = client.call_async(request)
            wait = min(resend, deadline - time.monotonic())
            if self.spin_until(future.done, max(wait, 0.0)):
                return future.result()
            client.remove_pending_request(future)
            if time.monotonic() >= deadline:
                return None

    def wait_ready(self, target, tolerance: float, timeout: float = 60.0) -> None:
        """Every lane's controller runs a model, is enabled, and its hand is within
        ``tolerance`` of target.

        A controller still checking its first model reports ``LOADING`` (and ``enabled``
        false): not ready, although the hand may already be at the target.
        """
        target = np.asarray(target, dtype=float)

        def ready():
            return all(ln.hand is not None
                       and ln.status.get("state") not in (None, "NO_MODEL", "DISABLED", "LOADING")
                       and ln.status.get("enabled") is not False
                       and np.linalg.norm(ln.hand - target) < tolerance for ln in self.lanes)
        if not self.spin_until(ready, timeout):
            raise RuntimeError("lanes not ready: " + "; ".join(
                f"{ln.namespace}: hand {ln.hand}, status {ln.status.get('state')}"
                for ln in self.lanes))


__all__ = ["ArmSystem", "Lane"]
