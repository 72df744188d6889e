"""Controller node ``stable_ds_controller``: joint states -> learned DS at the hand -> targets.

Thin ROS shell around :class:`stable_ds_ros.robot.control.ArmController`: parameters, topics,
a timer at ``rate``, model hot-reload through the ``model_path`` parameter.
"""
from __future__ import annotations

import gc
import json
import math

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from ..learning import StableDS, certificate_gate
from ..robot.control import (
    HALT_STALE_STATE,
    ArmController,
    ControllerConfig,
    PathPredictor,
    check_model,
)
from ..robot.kinematics import DEFAULT_ARM_JOINTS, HOME_POSTURE, ArmKinematics
from ..robot.realtime import set_realtime_priority
from ._cli import answer_help, run_node
from ._params import declare_all, describe

NODE_NAME = "stable_ds_controller"
NO_MODEL = "NO_MODEL"

# Parameters that map one-to-one onto ControllerConfig fields and may change at run time.
_CONFIG_PARAMS = ("max_speed", "goal_tolerance", "state_timeout", "max_tracking_error")


def load_model(path: str, verify_certificate: bool = True, certificate_max_seconds: float = 10.0,
               allow_uncertified: bool = False):
    """Load and check a StableDS model file and its stability proof; ``(model, certificate
    status)``. Raises ValueError naming the file on any problem, including a model that is not
    proven (:func:`~stable_ds_ros.learning.verify.certificate_gate`: proven again within
    ``certificate_max_seconds`` when ``verify_certificate``) unless ``allow_uncertified``."""
    if not path:
        raise ValueError("model_path is empty")
    try:
        model = check_model(StableDS.load(path))
        gate = certificate_gate(model, verify_certificate, certificate_max_seconds,
                                allow_uncertified)
    except Exception as exc:  # noqa: BLE001 -- any failure means: refuse this file
        raise ValueError(f"model_path {path!r} refused: {type(exc).__name__}: {exc}") from exc
    cert = model.report.certificate
    stored = None if cert is None else {"status": cert.status, "proven": cert.proven,
                                        "certified_fraction": cert.certified_fraction}
    return model, {"stored": stored, **gate}


def _parameter_spec() -> dict:
    ro = {"read_only": True}
    return {
        "model_path": ("", describe(
            "StableDS .npz model file (metres, base frame); setting it reloads the model, a bad "
            "file is refused and the old model keeps running")),
        "verify_certificate": (True, describe(
            "prove a model's stability again when it is loaded (its file's certificate is not "
            "trusted); a model that is not proven is refused", **ro)),
        "certificate_max_seconds": (10.0, describe(
            "time budget of that proof [s]", **ro, float_range=(0.1, 600.0))),
        "allow_uncertified": (False, describe(
            "use a model that is not proven stable anyway (the status says so)", **ro)),
        "rate": (100.0, describe("control loop rate [Hz]", **ro, float_range=(1.0, 1000.0))),
        "joints": (list(DEFAULT_ARM_JOINTS), describe(
            "joints of the kinematic chain, in command order", **ro)),
        "urdf_path": ("", describe("URDF file; empty: the iCub of example-robot-data", **ro)),
        "rest_positions": (list(HOME_POSTURE), describe(
            "posture the null-space term pulls toward, one value per joint [rad]", **ro)),
        "null_space_gain": (0.5, describe(
            "gain of the null-space pull toward rest_positions [1/s]", **ro,
            float_range=(0.0, 100.0))),
        "ee_frame": ("r_hand", describe("end-effector frame", **ro)),
        "base_frame": ("root_link", describe("frame of the model, commands and markers", **ro)),
        "joint_velocity_limit": (1.0, describe("joint speed limit [rad/s]",
                                               float_range=(0.01, 10.0))),
        "max_speed": (0.15, describe("hand speed clamp [m/s]", float_range=(0.001, 2.0))),
        "goal_tolerance": (0.005, describe("distance to target counted as CONVERGED [m]",
                                           float_range=(1e-4, 0.5))),
        "state_timeout": (0.1, describe("joint state age that halts the arm [s]",
                                        float_range=(0.005, 10.0))),
        "max_tracking_error": (0.05, describe(
            "joint drift from the integrated reference that restarts it from the measurement "
            "[rad]", float_range=(1e-3, 3.0))),
        "hold_orientation": (False, describe("hold the hand orientation of the first state",
                                             **ro)),
        "realtime_priority": (0, describe(
            "SCHED_FIFO priority of the loop thread (1..99; 0 keeps the default scheduler); "
            "needs CAP_SYS_NICE, else a warning", **ro, int_range=(0, 99))),
        "status_rate": (10.0, describe(
            "status publishing rate [Hz]; changes are published at once", **ro,
            float_range=(0.1, 1000.0))),
        "marker_rate": (2.0, describe("predicted-path MarkerArray rate [Hz]", **ro,
                                      float_range=(0.1, 100.0))),
        "prediction_horizon": (3.0, describe("predicted path length [s]", **ro,
                                             float_range=(0.1, 30.0))),
        "prediction_dt": (0.05, describe("predicted path step [s]", **ro,
                                         float_range=(0.001, 1.0))),
        "joint_states_topic": ("/joint_states", describe("joint state input topic", **ro)),
        "velocity_command_topic": ("~/velocity_command", describe(
            "TwistStamped DS velocity at the hand", **ro)),
        "joint_command_topic": ("~/joint_command", describe(
            "JointState joint targets (position, velocity)", **ro)),
        "forward_command_topic": ("/forward_position_controller/commands", describe(
            "Float64MultiArray targets for a ros2_control forward position controller; empty "
            "disables", **ro)),
        "trajectory_topic": ("", describe(
            "one-point JointTrajectory for a joint trajectory controller; empty disables", **ro)),
        "trajectory_time_from_start": (0.05, describe(
            "time_from_start of the trajectory point [s]", float_range=(0.001, 10.0))),
        "status_topic": ("~/status", describe("std_msgs/String with a JSON status", **ro)),
        "markers_topic": ("~/markers", describe(
            "MarkerArray of target, hand and predicted path", **ro)),
    }


class ControllerNode(Node):
    """Learned-DS servo: joint states in; velocity, joint targets, status and markers out."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_all(self, _parameter_spec())
        self._p = p
        if p["realtime_priority"] > 0:
            self._set_realtime(p["realtime_priority"])
        self.kinematics = ArmKinematics(
            urdf_path=p["urdf_path"] or None,
            joints=list(p["joints"]),
            ee_frame=p["ee_frame"],
            base_frame=p["base_frame"],
            velocity_limit=p["joint_velocity_limit"],
            rest=list(p["rest_positions"]),
            null_space_gain=p["null_space_gain"],
        )
        self.config = ControllerConfig(
            rate=p["rate"], hold_orientation=p["hold_orientation"],
            **{name: p[name] for name in _CONFIG_PARAMS},
        )
        self.controller: ArmController | None = None
        self.predictor: PathPredictor | None = None
        # Predicted-path steps per control period: one full rollout per marker period.
        steps = max(1, int(round(p["prediction_horizon"] / p["prediction_dt"])))
        self._predict_chunk = max(1, math.ceil(steps * p["marker_rate"] / p["rate"]))
        self.model_path = ""
        self.model_certificate = None
        self._pending_model = None
        if p["model_path"]:
            try:
                self.set_model(*self._load(p["model_path"]), p["model_path"])
            except ValueError as exc:
                self.get_logger().error(f"{exc}; running without a model (no commands)")

        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.pub_twist = self.create_publisher(TwistStamped, p["velocity_command_topic"], 10)
        self.pub_joint = self.create_publisher(JointState, p["joint_command_topic"], 10)
        self.pub_forward = (self.create_publisher(Float64MultiArray, p["forward_command_topic"], 10)
                            if p["forward_command_topic"] else None)
        self.pub_traj = (self.create_publisher(JointTrajectory, p["trajectory_topic"], 10)
                         if p["trajectory_topic"] else None)
        self.pub_status = self.create_publisher(String, p["status_topic"], 10)
        self.pub_markers = self.create_publisher(MarkerArray, p["markers_topic"], 1)
        self.create_subscription(JointState, p["joint_states_topic"], self._on_joint_state, 10)

        self._last_status = ""
        self._last_status_time = -math.inf
        self._last_out = None
        self._status_period = 1.0 / p["status_rate"]
        self._joint_names = list(self.kinematics.joints)
        self.create_timer(1.0 / self.config.rate, self._on_timer)
        self.create_timer(1.0 / p["marker_rate"], self._publish_markers)
        self.get_logger().info(
            f"controlling {self._joint_names} at {self.config.rate} Hz, model "
            f"{self.model_path or '(none)'}"
        )

    def _set_realtime(self, priority: int) -> None:
        """Run this thread (the one that will spin the loop) under SCHED_FIFO, if allowed."""
        refused = set_realtime_priority(priority)
        if refused:
            self.get_logger().warning(f"realtime_priority {priority} not applied: {refused}")
        else:
            self.get_logger().info(f"loop thread runs SCHED_FIFO priority {priority}")

    # ------------------------------------------------------------------ parameters
    def _load(self, path: str):
        """:func:`load_model` with this node's certificate parameters; logs the result."""
        p = self._p
        model, certificate = load_model(path, p["verify_certificate"],
                                        p["certificate_max_seconds"], p["allow_uncertified"])
        log = self.get_logger().info if certificate["proven"] else self.get_logger().warning
        log(f"model {path}: certificate {certificate['result']}")
        return model, certificate

    def set_model(self, model, certificate, path: str) -> None:
        """Use ``model`` (already checked) from now on; ``certificate`` is its status from
        :func:`load_model`; ``path`` labels it in the status."""
        if self.controller is None:
            self.controller = ArmController(self.kinematics, model, self.config)
        else:
            self.controller.set_model(model)
        self.predictor = PathPredictor(self.controller, self._p["prediction_horizon"],
                                       self._p["prediction_dt"])
        self.model_path = path
        self.model_certificate = certificate

    def _validate_parameters(self, params) -> SetParametersResult:
        """Check a batch of changes; load a new model here so a bad file is refused up front."""
        self._pending_model = None
        for param in params:
            if param.name == "model_path":
                try:
                    self._pending_model = (*self._load(param.value), param.value)
                except ValueError as exc:
                    self.get_logger().error(str(exc))
                    return SetParametersResult(successful=False, reason=str(exc))
            elif param.name in _CONFIG_PARAMS or param.name == "joint_velocity_limit":
                value = param.value
                if not (isinstance(value, float) and math.isfinite(value) and value > 0):
                    return SetParametersResult(
                        successful=False,
                        reason=f"{param.name} must be a finite float > 0, got {value!r}")
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        changes = {}
        for param in params:
            if param.name == "model_path" and self._pending_model is not None:
                self.set_model(*self._pending_model)
                path = self._pending_model[-1]
                self.get_logger().info(f"model reloaded from {path}")
            elif param.name in _CONFIG_PARAMS:
                changes[param.name] = param.value
            elif param.name == "joint_velocity_limit":
                self.kinematics.velocity_limit = param.value
        self._pending_model = None
        if changes:
            fields = {name: getattr(self.config, name)
                      for name in ControllerConfig.__dataclass_fields__}
            fields.update(changes)
            self.config = ControllerConfig(**fields)
            if self.controller is not None:
                self.controller.config = self.config

    # ------------------------------------------------------------------ loop
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_joint_state(self, msg: JointState) -> None:
        if self.controller is None:
            return
        if not self.controller.update_state(msg.name, msg.position, self._now()):
            self.get_logger().warning(f"joint state ignored: {self.controller.last_invalid}",
                                      throttle_duration_sec=1.0)

    def _on_timer(self) -> None:
        now = self._now()
        if self.controller is None:
            self._status(now, {"state": NO_MODEL, "message": "no model loaded (set model_path)"})
            return
        try:
            out = self.controller.step(now)
        except Exception as exc:  # noqa: BLE001 -- log, command nothing, keep the node alive
            self.get_logger().error(f"control step failed: {type(exc).__name__}: {exc}",
                                    throttle_duration_sec=1.0)
            self._status(now, {"state": "INTERNAL_ERROR", "message": str(exc)})
            return
        self._last_out = out
        if out.command:
            self._publish_commands(out)
        if out.status == HALT_STALE_STATE and self._last_status != HALT_STALE_STATE:
            self.get_logger().warning(out.message)
        self._status(now, out)
        if out.position is not None:
            # A few rollout steps per period instead of a whole rollout in the marker callback.
            if self.predictor.idle:
                self.predictor.restart(out.position)
            self.predictor.advance(self._predict_chunk)

    def _publish_commands(self, out) -> None:
        stamp = self.get_clock().now().to_msg()
        twist = TwistStamped()
        twist.header.stamp = stamp
        twist.header.frame_id = self.kinematics.base_frame
        linear = twist.twist.linear
        linear.x, linear.y, linear.z = (float(c) for c in out.velocity)
        self.pub_twist.publish(twist)
        positions = out.q_target.tolist()
        velocities = out.qdot.tolist()
        js = JointState()
        js.header.stamp = stamp
        js.name = self._joint_names
        js.position = positions
        js.velocity = velocities
        self.pub_joint.publish(js)
        if self.pub_forward is not None:
            self.pub_forward.publish(Float64MultiArray(data=positions))
        if self.pub_traj is not None:
            traj = JointTrajectory()
            traj.header.stamp = stamp
            traj.joint_names = self._joint_names
            seconds = self.get_parameter("trajectory_time_from_start").value
            since = Duration(sec=int(seconds), nanosec=int((seconds % 1.0) * 1e9))
            point = JointTrajectoryPoint(positions=positions, velocities=velocities,
                                         time_from_start=since)
            traj.points = [point]
            self.pub_traj.publish(traj)

    def _status(self, now: float, out) -> None:
        state = out["state"] if isinstance(out, dict) else out.status
        if state == self._last_status and now - self._last_status_time < self._status_period:
            return
        self._last_status, self._last_status_time = state, now
        if isinstance(out, dict):
            body = dict(out)
        else:
            body = {
                "state": out.status,
                "message": out.message,
                "position": None if out.position is None else out.position.tolist(),
                "distance": None if math.isnan(out.distance) else out.distance,
                "lyapunov": None,
                "manipulability": None if math.isnan(out.manipulability) else out.manipulability,
                "speed": float(np.linalg.norm(out.velocity)),
            }
            if out.position is not None:
                value = self.controller.lyapunov(out.position)
                body["lyapunov"] = None if math.isnan(value) else value
        body["stamp"] = now
        body["model_path"] = self.model_path
        body["certificate"] = self.model_certificate
        body["invalid_states"] = 0 if self.controller is None else self.controller.invalid_states
        self.pub_status.publish(String(data=json.dumps(body)))

    def _publish_markers(self) -> None:
        if self.controller is None or self._last_out is None or self._last_out.position is None:
            return
        stamp = self.get_clock().now().to_msg()
        frame = self.kinematics.base_frame

        def marker(mid: int, kind: int, scale: float, rgb: tuple[float, float, float]) -> Marker:
            m = Marker()
            m.header.stamp = stamp
            m.header.frame_id = frame
            m.ns = "stable_ds"
            m.id = mid
            m.type = kind
            m.action = Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = scale
            m.color.r, m.color.g, m.color.b = rgb
            m.color.a = 1.0
            return m

        target = marker(0, Marker.SPHERE, 0.02, (0.1, 0.8, 0.1))
        goal = self.controller.target
        target.pose.position = Point(x=float(goal[0]), y=float(goal[1]), z=float(goal[2]))
        hand = marker(1, Marker.SPHERE, 0.015, (0.2, 0.4, 1.0))
        x = self._last_out.position
        hand.pose.position = Point(x=float(x[0]), y=float(x[1]), z=float(x[2]))
        path = marker(2, Marker.LINE_STRIP, 0.004, (1.0, 0.5, 0.0))
        pred = self.predictor.path if self.predictor.path is not None else x[None, :]
        path.points = [Point(x=a, y=b, z=c) for a, b, c in pred.tolist()]
        self.pub_markers.publish(MarkerArray(markers=[target, hand, path]))


def main(args=None) -> int:
    """Run the controller until shutdown; the exit status."""
    if answer_help(args, "controller", NODE_NAME,
                   "Evaluates the learned stable DS at the hand position from /joint_states and\n"
                   "publishes the velocity command, joint targets, status and markers.",
                   "config/controller.yaml"):
        return 0
    # Everything built with the node (model, Pinocchio data, message types) lives for the whole
    # run: gc.freeze keeps it out of the collector's scans, so collections stay short in the loop.
    return run_node(ControllerNode, args, prog=NODE_NAME, before_spin=gc.freeze)


if __name__ == "__main__":
    raise SystemExit(main())
