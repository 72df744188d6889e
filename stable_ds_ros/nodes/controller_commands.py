"""What the controller publishes each step: the command topics (hand velocity, joint targets,
the optional ros2_control forward-position and joint-trajectory commands, all published
together) and the status body both ``~/status`` and ``/diagnostics`` report."""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ..robot.states import State


class CommandPublishers:
    """Every command publisher of the controller node, created on ``node``.

    Parameters
    ----------
    node : rclpy.node.Node
        Owns the publishers; its ``trajectory_time_from_start`` parameter is read per command.
    joints : list of str
        Joint names in command order.
    frame : str
        Frame of the velocity command (the base frame).
    forward_topic, trajectory_topic : str
        Topics of the ros2_control commands; empty: not published.
    """

    def __init__(self, node, joints: list[str], frame: str, forward_topic: str,
                 trajectory_topic: str) -> None:
        self.node, self.joints, self.frame = node, list(joints), frame
        self.twist = node.create_publisher(TwistStamped, "~/velocity_command", 10)
        self.joint = node.create_publisher(JointState, "~/joint_command", 10)
        self.forward = (node.create_publisher(Float64MultiArray, forward_topic, 10)
                        if forward_topic else None)
        self.trajectory = (node.create_publisher(JointTrajectory, trajectory_topic, 10)
                           if trajectory_topic else None)

    def publish(self, velocity: np.ndarray, q_target: np.ndarray, qdot: np.ndarray,
                stamp: float | None = None) -> None:
        """One command on every topic: hand ``velocity`` (3,), joint targets and speeds (n,).

        ``stamp`` [s, node clock] is the time the step computed the command for, which the
        status of the same step carries too (so a command's stamp says where in the enable
        ramp or after which state it was made, however long the step took); None: now.
        """
        stamp = self.node.get_clock().now().to_msg() if stamp is None else time_msg(stamp)
        twist = TwistStamped()
        twist.header.stamp = stamp
        twist.header.frame_id = self.frame
        linear = twist.twist.linear
        linear.x, linear.y, linear.z = (float(c) for c in velocity)
        self.twist.publish(twist)
        positions, velocities = q_target.tolist(), qdot.tolist()
        js = JointState()
        js.header.stamp = stamp
        js.name = self.joints
        js.position = positions
        js.velocity = velocities
        self.joint.publish(js)
        if self.forward is not None:
            self.forward.publish(Float64MultiArray(data=positions))
        if self.trajectory is not None:
            traj = JointTrajectory()
            traj.header.stamp = stamp
            traj.joint_names = self.joints
            seconds = self.node.get_parameter("trajectory_time_from_start").value
            start = Duration(sec=int(seconds), nanosec=int((seconds % 1.0) * 1e9))
            traj.points = [JointTrajectoryPoint(positions=positions, velocities=velocities,
                                                time_from_start=start)]
            self.trajectory.publish(traj)

    def hold(self, q: np.ndarray) -> None:
        """One last command on every topic: stay at ``q``, zero velocity."""
        self.publish(np.zeros(3), q, np.zeros_like(q))


def time_msg(seconds: float) -> Time:
    """``builtin_interfaces/Time`` of ``seconds`` (>= 0), to the nanosecond."""
    total = int(round(seconds * 1e9))
    return Time(sec=total // 1_000_000_000, nanosec=total % 1_000_000_000)


def status_body(node, state: State, message: str, out=None) -> dict:
    """The controller node's status, built once for both outputs.

    ``~/status`` publishes it as JSON (with its ``stamp``); ``/diagnostics`` takes its key-value
    pairs from it. ``out`` is the step's ``ControlOutput``, None for the states without one
    (``NO_MODEL``, ``LOADING``, ``INTERNAL_ERROR``): then the step's fields are left out.
    """
    ctrl = node.controller
    body = {"state": state.name, "code": int(state), "message": message}
    if out is not None:
        body.update(
            position=None if out.position is None else out.position.tolist(),
            distance=None if math.isnan(out.distance) else out.distance, lyapunov=None,
            manipulability=None if math.isnan(out.manipulability) else out.manipulability,
            speed=float(np.linalg.norm(out.velocity)))
        if out.position is not None:
            value = ctrl.lyapunov(out.position)
            body["lyapunov"] = None if math.isnan(value) else value
    body.update(
        enabled=node.enabled, model_path=node.model_path, model_refused=node.model_refused,
        loading=node.handoff.loading or None, models_loaded=node.counters["models_loaded"],
        models_refused=node.counters["models_refused"], certificate=node.model_certificate,
        invalid_states=0 if ctrl is None else ctrl.invalid_states,
        region=None if out is None else out.region or None,
        goal=None if ctrl is None else ctrl.target.tolist(),
        learned_target=None if ctrl is None else ctrl.learned.target.tolist(),
        goal_refused=node.goal_refused)
    return body
