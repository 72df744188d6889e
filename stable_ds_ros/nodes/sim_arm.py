"""Simulated arm node (stable_ds_sim_arm): follows joint targets with a lag, publishes joint_states.

Thin ROS shell around :class:`stable_ds_ros.robot.sim.SimulatedArm`. Topics are relative, so the
arm and its controller share a namespace: ``joint_states`` out, ``stable_ds_controller/
joint_command`` in (remap to rename). Perturbations arrive on ``~/push``
(``geometry_msgs/Vector3Stamped``, a hand displacement in the base frame, metres) and
``~/joint_offset`` (``sensor_msgs/JointState``, position offsets in radians). Diagnostics on
``/diagnostics``.
"""
from __future__ import annotations

import math
import time

from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..robot.kinematics import DEFAULT_ARM_JOINTS, HOME_POSTURE, ArmKinematics
from ..robot.sim import SimulatedArm
from ._cli import answer_help, run_node
from ._params import declare_all, describe
from .diagnostics import OK, STALE, Diagnostics, Report

NODE_NAME = "stable_ds_sim_arm"


def _parameter_spec() -> dict:
    return {
        "rate": (100.0, describe("simulation and /joint_states rate [Hz]", read_only=True,
                                 float_range=(1.0, 2000.0))),
        "time_constant": (0.05, describe("first-order lag of every joint [s]", float_range=(0.001, 10.0))),
        "max_velocity": (3.0, describe("joint speed cap of the simulated motors [rad/s]",
                                       float_range=(0.01, 100.0))),
        "initial_joints": (list(DEFAULT_ARM_JOINTS), describe("joints given an initial position",
                                                              read_only=True)),
        "initial_positions": (list(HOME_POSTURE), describe("initial positions of initial_joints [rad]",
                                                    read_only=True)),
        "joints": (list(DEFAULT_ARM_JOINTS), describe("chain moved by ~/push", read_only=True)),
        "urdf_path": ("", describe("URDF file; empty: the iCub of example-robot-data", read_only=True)),
        "ee_frame": ("r_hand", describe("frame displaced by ~/push", read_only=True)),
        "base_frame": ("root_link", describe("frame of ~/push displacements", read_only=True)),
    }


class SimArmNode(Node):
    """Publishes the state of a :class:`SimulatedArm` and feeds it commands and perturbations."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_all(self, _parameter_spec())
        joints, positions = list(p["initial_joints"]), list(p["initial_positions"])
        if len(joints) != len(positions):
            raise ValueError(f"initial_joints ({len(joints)}) and initial_positions ({len(positions)}) "
                             f"must have equal length")
        # Pushes are solved to convergence in one go: no speed limit, no posture pull.
        kinematics = ArmKinematics(urdf_path=p["urdf_path"] or None, joints=list(p["joints"]),
                                   ee_frame=p["ee_frame"], base_frame=p["base_frame"],
                                   velocity_limit=100.0, null_space_gain=0.0)
        self.arm = SimulatedArm(kinematics, time_constant=p["time_constant"],
                                initial=dict(zip(joints, positions)), max_velocity=p["max_velocity"])
        self.dt = 1.0 / p["rate"]
        self.add_on_set_parameters_callback(self._on_set)
        self.pub_state = self.create_publisher(JointState, "joint_states", 10)
        self.sub_command = self.create_subscription(
            JointState, "stable_ds_controller/joint_command", self._on_command, 10)
        self.create_subscription(Vector3Stamped, "~/push", self._on_push, 10)
        self.create_subscription(JointState, "~/joint_offset", self._on_offset, 10)
        self._names = list(self.arm.names)
        self.counters = {"steps": 0, "commands": 0, "commands_refused": 0, "pushes": 0}
        self._last_command_wall = -math.inf
        self._last_step_wall = time.monotonic()
        self._rate_window = (time.monotonic(), 0)
        self.create_timer(self.dt, self._on_timer)
        self.diagnostics = Diagnostics(self, self._diagnose)
        self.get_logger().info(f"simulating {len(self._names)} joints at {p['rate']} Hz, "
                               f"tau {p['time_constant']} s; commands from "
                               f"{self.sub_command.topic_name}")

    def _on_set(self, params) -> SetParametersResult:
        for param in params:
            if param.name == "time_constant":
                self.arm.time_constant = float(param.value)
            elif param.name == "max_velocity":
                self.arm.max_velocity = float(param.value)
        return SetParametersResult(successful=True)

    def _on_command(self, msg: JointState) -> None:
        try:
            taken = self.arm.command(msg.name, msg.position)
        except ValueError as exc:
            self.counters["commands_refused"] += 1
            self.get_logger().error(f"joint command ignored: {exc}", throttle_duration_sec=1.0)
            return
        self.counters["commands"] += 1
        self._last_command_wall = time.monotonic()
        if taken < len(msg.name):
            self.get_logger().warning("joint command had non-finite positions; those were dropped",
                                      throttle_duration_sec=1.0)

    def _on_push(self, msg: Vector3Stamped) -> None:
        want = [msg.vector.x, msg.vector.y, msg.vector.z]
        if msg.header.frame_id and msg.header.frame_id != self.arm.kinematics.base_frame:
            self.get_logger().error(f"push ignored: frame_id {msg.header.frame_id!r}, expected "
                                    f"{self.arm.kinematics.base_frame!r} or empty")
            return
        try:
            moved = self.arm.push(want)
        except ValueError as exc:
            self.get_logger().error(f"push ignored: {exc}")
            return
        self.counters["pushes"] += 1
        self.get_logger().info(f"pushed hand by {[round(float(m), 4) for m in moved]} m (asked {want})")

    def _on_offset(self, msg: JointState) -> None:
        try:
            self.arm.offset(msg.name, msg.position)
        except ValueError as exc:
            self.get_logger().error(f"joint offset ignored: {exc}")

    def _diagnose(self) -> Report:
        """SIMULATING (OK), or STALLED (STALE) when no step came for 5 periods of wall time
        (e.g. a stopped /clock under use_sim_time)."""
        wall = time.monotonic()
        since, steps = self._rate_window
        rate = (self.counters["steps"] - steps) / (wall - since) if wall > since else math.nan
        self._rate_window = (wall, self.counters["steps"])
        silent = wall - self._last_step_wall
        stalled = silent > 5 * self.dt
        values = {"state": "STALLED" if stalled else "SIMULATING", "rate": 1.0 / self.dt,
                  "step_rate": rate, "command_age": wall - self._last_command_wall,
                  "time_constant": self.arm.time_constant, **self.counters}
        if stalled:
            return Report(STALE, f"no simulation step for {silent:.3g} s", values)
        return Report(OK, f"{len(self._names)} joints at {rate:.3g} Hz", values)

    def _on_timer(self) -> None:
        self._last_step_wall = time.monotonic()
        self.counters["steps"] += 1
        self.arm.step(self.dt)
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = self._names
        msg.position = self.arm.positions.tolist()
        msg.velocity = self.arm.velocities.tolist()
        self.pub_state.publish(msg)


def main(args=None) -> int:
    """Run the simulated arm until shutdown; the exit status."""
    if answer_help(args, "sim_arm", NODE_NAME,
                   "Simulated iCub arm: follows joint position commands with a first-order lag,\n"
                   "publishes joint_states, takes ~/push and ~/joint_offset perturbations.",
                   "config/sim_arm.yaml"):
        return 0
    return run_node(SimArmNode, args, prog=NODE_NAME)


if __name__ == "__main__":
    raise SystemExit(main())
