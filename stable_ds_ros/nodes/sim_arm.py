"""Simulated arm node (stable_ds_sim_arm): a rigid-body arm (or a lag model), joint_states out.

The arm is the iCub's right arm unless the robot parameters
(:data:`~stable_ds_ros.robot_params.ROBOT_PARAMS`) name another URDF. Its parameters are the
table :data:`stable_ds_ros.sim_arm_params.SIM_ARM_PARAMS` (the robot's rows included).

Thin ROS shell around :class:`stable_ds_ros.robot.dynamics.DynamicArm` (``dynamics`` true, the
default: Pinocchio forward dynamics under a joint PD loop with gravity compensation, 1 kHz
sub-steps) or :class:`stable_ds_ros.robot.sim.SimulatedArm` (``dynamics`` false: a first-order
lag on joint targets). Topics are relative, so the arm and its controller share a namespace:
``joint_states`` out (position, velocity, and effort with dynamics), ``stable_ds_controller/
joint_command`` in (positions and, if given, velocities; remap to rename). Perturbations:
``~/push_force`` (``geometry_msgs/WrenchStamped``: force [N] and torque [N m] at the hand, base
frame, acting for ``push_duration``), ``~/push`` (``geometry_msgs/Vector3Stamped``, a hand
displacement [m]) and ``~/joint_offset`` (``sensor_msgs/JointState``, offsets [rad]).
Diagnostics on ``/diagnostics``.
"""
from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ..robot.dynamics import JOINT_DEFAULTS, MAX_FORCE, MAX_TORQUE, DynamicArm
from ..robot.kinematics import DEFAULT_ARM_JOINTS, HOME_POSTURE
from ..robot.sim import SimulatedArm
from ..sim_arm_params import GAINS, SIM_ARM_PARAMS, default_gains
from ._cli import answer_help, run_node
from ._params import declare_all, spec_from_table
from .diagnostics import OK, STALE, Diagnostics, Report
from .robot_source import RobotSource

NODE_NAME = "stable_ds_sim_arm"

_NUMBER_TYPES = (Parameter.Type.DOUBLE, Parameter.Type.INTEGER)
_ARRAY_TYPES = (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.INTEGER_ARRAY)


def gain_values(name: str, value, joints) -> np.ndarray:
    """A ``joint_stiffness`` / ``joint_damping`` parameter value as one gain per joint (n,).

    A number or a 1-element array applies to every joint, an n-element array per joint; the
    declared default (the right arm's table) means :data:`JOINT_DEFAULTS` of ``joints``.

    Raises
    ------
    TypeError
        Not a number or an array of numbers.
    ValueError
        Another length, a negative or non-finite value.
    """
    n = len(joints)
    if isinstance(value, bool) or isinstance(value, str):
        raise TypeError(f"{name} must be a number or an array of numbers, got {value!r}")
    values = np.atleast_1d(np.asarray(value, dtype=float))
    if values.ndim != 1 or values.size not in (1, n):
        raise ValueError(f"{name} must be one number or {n} (one per joint of {list(joints)}), "
                         f"got {values.size}")
    if not (np.isfinite(values).all() and (values >= 0).all()):
        raise ValueError(f"{name} must be finite and >= 0, got {values.tolist()}")
    if values.size == 1:
        return np.full(n, float(values[0]))
    return values


def _resolve_gain(name: str, param: Parameter, joints) -> np.ndarray:
    if param.type_ not in _NUMBER_TYPES + _ARRAY_TYPES:
        raise TypeError(f"{name} must be a double, an integer or an array of them, got "
                        f"{param.type_.name} {param.value!r}")
    value = list(param.value) if param.type_ in _ARRAY_TYPES else param.value
    if (param.type_ in _ARRAY_TYPES and list(joints) != list(DEFAULT_ARM_JOINTS)
            and [float(v) for v in value] == default_gains(name)):
        if any(j not in JOINT_DEFAULTS for j in joints):
            return None  # another arm: DynamicArm takes its gains from the arm's inertia
        return np.array(default_gains(name, joints))  # the declared default, for this chain
    return gain_values(name, value, joints)


class SimArmNode(Node):
    """Publishes the state of a :class:`DynamicArm` (or :class:`SimulatedArm`) and feeds it
    commands and perturbations."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._p = p = declare_all(self, spec_from_table(SIM_ARM_PARAMS))
        joints, positions = list(p["initial_joints"]), list(p["initial_positions"])
        if len(joints) != len(positions):
            raise ValueError(f"initial_joints ({len(joints)}) and initial_positions "
                             f"({len(positions)}) must have equal length")
        self.robot = RobotSource(self, p, self._setup)

    def _setup(self, robot) -> None:
        """Everything that needs the robot: at once, or when robot_description_topic brings it."""
        p = self._p
        joints, positions = list(p["initial_joints"]), list(p["initial_positions"])
        # Pushes are solved to convergence in one go: no speed limit, no posture pull.
        kinematics = robot.kinematics(velocity_limit=100.0, null_space_gain=0.0)
        self.chain = list(kinematics.joints)
        initial = dict(zip(joints, positions))
        if not kinematics.is_icub and (joints, positions) == (list(DEFAULT_ARM_JOINTS),
                                                              list(HOME_POSTURE)):
            initial = {}  # the iCub's default on another robot: start at its rest posture
        self.dynamics = bool(p["dynamics"])
        if self.dynamics:
            gains = {name: _resolve_gain(name, self.get_parameter(name), self.chain)
                     for name in GAINS}
            self.arm = DynamicArm(kinematics, initial=initial, **gains,
                                  gravity_compensation=bool(p["gravity_compensation"]),
                                  time_constant=p["time_constant"],
                                  max_velocity=p["max_velocity"],
                                  bandwidth=p["joint_bandwidth"])
        else:
            self.arm = SimulatedArm(kinematics, time_constant=p["time_constant"],
                                    initial=initial, max_velocity=p["max_velocity"])
        self.push_duration = float(p["push_duration"])
        self.dt = 1.0 / p["rate"]
        self.waiting = bool(p["wait_for_subscriber"])
        self.add_on_set_parameters_callback(self._on_set)
        self.pub_state = self.create_publisher(JointState, "joint_states", 10)
        self.sub_command = self.create_subscription(
            JointState, "stable_ds_controller/joint_command", self._on_command, 10)
        self.create_subscription(Vector3Stamped, "~/push", self._on_push, 10)
        self.create_subscription(WrenchStamped, "~/push_force", self._on_push_force, 10)
        self.create_subscription(JointState, "~/joint_offset", self._on_offset, 10)
        self._names = list(self.arm.names)
        self.counters = {"steps": 0, "commands": 0, "commands_refused": 0, "pushes": 0,
                         "force_pushes": 0, "force_pushes_refused": 0}
        self._wrench = (np.zeros(3), np.zeros(3))
        self._last_command_wall = -math.inf
        self._last_step_wall = time.monotonic()
        self._rate_window = (time.monotonic(), 0)
        self.create_timer(self.dt, self._on_timer)
        self.diagnostics = Diagnostics(self, self._diagnose)
        model = (f"rigid-body dynamics, K {self.arm.joint_stiffness.tolist()}, gravity "
                 f"compensation {self.arm.gravity_compensation}" if self.dynamics
                 else f"first-order lag, tau {p['time_constant']} s")
        self.get_logger().info(f"simulating {len(self.chain)} joints at {p['rate']} Hz, {model}; "
                               f"commands from {self.sub_command.topic_name}")

    # ------------------------------------------------------------------ parameters
    def _on_set(self, params) -> SetParametersResult:
        """Check every changed parameter first, then apply them all (or none)."""
        gains, changes = {}, []
        for param in params:
            try:
                if param.name in GAINS:
                    gains[param.name] = _resolve_gain(param.name, param, self.chain)
            except (TypeError, ValueError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            changes.append(param)
        if gains and self.dynamics:
            self.arm.configure(**gains)
        for param in changes:
            if param.name == "time_constant":
                self.arm.time_constant = float(param.value)
            elif param.name == "max_velocity":
                self.arm.max_velocity = float(param.value)
            elif param.name == "push_duration":
                self.push_duration = float(param.value)
            elif param.name == "gravity_compensation" and self.dynamics:
                self.arm.gravity_compensation = bool(param.value)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ inputs
    def _on_command(self, msg: JointState) -> None:
        try:
            if self.dynamics and len(msg.velocity) == len(msg.name):
                taken = self.arm.command(msg.name, msg.position, msg.velocity)
            else:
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

    def _frame_refusal(self, frame_id: str) -> str | None:
        base = self.arm.kinematics.base_frame
        if frame_id and frame_id != base:
            return f"frame_id {frame_id!r}, expected {base!r} or empty"
        return None

    def _on_push(self, msg: Vector3Stamped) -> None:
        want = [msg.vector.x, msg.vector.y, msg.vector.z]
        refusal = self._frame_refusal(msg.header.frame_id)
        if refusal:
            self.get_logger().error(f"push ignored: {refusal}")
            return
        try:
            moved = self.arm.push(want)
        except ValueError as exc:
            self.get_logger().error(f"push ignored: {exc}")
            return
        self.counters["pushes"] += 1
        self.get_logger().info(f"pushed hand by {[round(float(m), 4) for m in moved]} m "
                               f"(asked {want})")

    def _on_push_force(self, msg: WrenchStamped) -> None:
        w = msg.wrench
        force = [w.force.x, w.force.y, w.force.z]
        torque = [w.torque.x, w.torque.y, w.torque.z]
        refusal = self._frame_refusal(msg.header.frame_id)
        if refusal is None and not self.dynamics:
            refusal = "dynamics is false (the lag model takes no forces; use ~/push)"
        if refusal is None:
            try:
                self.arm.apply_wrench(force, torque, self.push_duration)
            except ValueError as exc:
                refusal = str(exc)
        if refusal:
            self.counters["force_pushes_refused"] += 1
            self.get_logger().error(f"push_force refused: {refusal} (force {force} N, torque "
                                    f"{torque} N m; limits {MAX_FORCE:g} N, {MAX_TORQUE:g} N m)")
            return
        self.counters["force_pushes"] += 1
        self._wrench = (np.array(force), np.array(torque))
        self.get_logger().info(f"push_force {force} N, torque {torque} N m for "
                               f"{self.push_duration:g} s")

    def _on_offset(self, msg: JointState) -> None:
        try:
            self.arm.offset(msg.name, msg.position)
        except ValueError as exc:
            self.get_logger().error(f"joint offset ignored: {exc}")

    # ------------------------------------------------------------------ outputs
    def _diagnose(self) -> Report:
        """SIMULATING (OK), or STALLED (STALE) when no step came for 5 periods of wall time
        (e.g. a stopped /clock under use_sim_time)."""
        wall = time.monotonic()
        since, steps = self._rate_window
        rate = (self.counters["steps"] - steps) / (wall - since) if wall > since else math.nan
        self._rate_window = (wall, self.counters["steps"])
        silent = wall - self._last_step_wall
        stalled = silent > 5 * self.dt
        state = "STALLED" if stalled else "WAITING" if self.waiting else "SIMULATING"
        values = {"state": state, "rate": 1.0 / self.dt,
                  "step_rate": rate, "command_age": wall - self._last_command_wall,
                  "mode": "dynamics" if self.dynamics else "lag",
                  "time_constant": self.arm.time_constant, **self.counters}
        if self.dynamics:
            active = self.arm.wrench_active
            force, torque = self._wrench if active else (np.zeros(3), np.zeros(3))
            values.update({
                "gravity_compensation": self.arm.gravity_compensation,
                "joint_stiffness": str(self.arm.joint_stiffness.tolist()),
                "joint_damping": str(self.arm.joint_damping.tolist()),
                "push_duration": self.push_duration, "wrench_active": active,
                "wrench_force": str(force.tolist()), "wrench_torque": str(torque.tolist())})
        if stalled:
            return Report(STALE, f"no simulation step for {silent:.3g} s", values)
        if self.waiting:
            return Report(OK, "waiting for a joint_states subscriber to start", values)
        return Report(OK, f"{len(self.chain)} joints at {rate:.3g} Hz ({values['mode']})", values)

    def _on_timer(self) -> None:
        self._last_step_wall = time.monotonic()
        if self.waiting and self.pub_state.get_subscription_count() > 0:
            self.waiting = False
        if not self.waiting:
            self.counters["steps"] += 1
            self.arm.step(self.dt)
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = self._names
        msg.position = self.arm.positions.tolist()
        msg.velocity = self.arm.velocities.tolist()
        if self.dynamics:
            msg.effort = self.arm.efforts.tolist()
        self.pub_state.publish(msg)


def main(args=None) -> int:
    """Run the simulated arm until shutdown; the exit status."""
    if answer_help(args, "sim_arm", NODE_NAME,
                   "Simulated iCub arm: rigid-body dynamics under a joint PD loop (or, with\n"
                   "dynamics:=false, a first-order lag), publishes joint_states, takes\n"
                   "~/push_force, ~/push and ~/joint_offset perturbations.",
                   "config/sim_arm.yaml"):
        return 0
    return run_node(SimArmNode, args, prog=NODE_NAME)


if __name__ == "__main__":
    raise SystemExit(main())
