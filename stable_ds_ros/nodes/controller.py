"""Controller node: ``joint_states`` -> learned DS at the hand -> joint targets.

Thin ROS shell around :class:`stable_ds_ros.robot.control.ArmController` (node
``stable_ds_controller``): parameters, topics, a loop timer at ``rate``, ``~/enable``
(``std_srvs/SetBool``), model hand-off through the ``model_path`` parameter and the learner's
transient-local ``stable_ds_learner/model`` topic (checked on a worker thread, taken by the loop
at a period boundary: :mod:`.controller_handoff`), the goal on ``~/goal``
(``geometry_msgs/PointStamped``), ``/diagnostics``. Every topic name is relative
or private, so ``-r __ns:=/r1`` moves the whole pair; rename with ROS remapping.
"""
from __future__ import annotations

import gc
import json
import math
import time
from dataclasses import replace

import numpy as np
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool
from visualization_msgs.msg import MarkerArray

from ..controller_params import CONFIG_FIELDS, CONTROLLER_PARAMS, PARAMS
from ..robot.control import ArmController, ControllerConfig, State
from ..robot.description import velocity_limits
from ..robot.prediction import PathPredictor
from ..robot.realtime import set_realtime_priority
from ._cli import answer_help, run_node
from ._params import declare_all, spec_from_table
from .controller_commands import CommandPublishers, status_body
from .controller_handoff import ModelHandoff
from .controller_model import build_markers, chain_for, format_point
from .diagnostics import WARN, Diagnostics, Report
from .robot_source import RobotSource

NODE_NAME = "stable_ds_controller"

# Parameters that map one-to-one onto ControllerConfig fields and may change at run time.
_CONFIG_PARAMS = tuple(name for name in CONFIG_FIELDS if not PARAMS[name].read_only)
# Reliable, transient local, depth 1: what the learner's ~/model publisher offers.
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class ControllerNode(Node):
    """Learned-DS servo: joint states in; velocity, joint targets, status, markers out.

    Starts disabled unless ``autostart``: no command on any command topic until ``~/enable``
    (``std_srvs/SetBool``) is called with true. While ``HALT_STALE_STATE`` the node keeps
    publishing the held joint target (the last reference, zero velocity, zero twist); when the
    node's own clock stops (``use_sim_time`` and no ``/clock``), a steady-clock watchdog takes
    over the loop, so the halt and the diagnostics still come within ``state_timeout``.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_all(self, spec_from_table(CONTROLLER_PARAMS))
        self._p = p
        # This thread spins the loop: SCHED_FIFO if asked for and allowed.
        refused = p["realtime_priority"] > 0 and set_realtime_priority(p["realtime_priority"])
        if refused:
            self.get_logger().warning(f"realtime_priority not applied: {refused}")
        self.robot = RobotSource(self, p, self._setup)

    def _setup(self, robot) -> None:
        """Everything that needs the robot: at once, or when robot_description_topic brings it."""
        p = self._p
        self.kinematics = chain_for(robot, p)
        self.config = ControllerConfig(**{name: p[name] for name in CONFIG_FIELDS})
        self._next_config = self.config  # what a set of parameters being applied makes it
        self.controller: ArmController | None = None
        self.predictor: PathPredictor | None = None
        self._enabled = bool(p["autostart"])  # enable the first model accepted
        # Predicted-path steps per control period: one full rollout per marker period.
        steps = max(1, int(round(p["prediction_horizon"] / p["prediction_dt"])))
        self._predict_chunk = max(1, math.ceil(steps * p["marker_rate"] / p["rate"]))
        self.model_path, self.model_certificate = "", None
        self.model_refused = ""  # why the latest model offered was refused ("" after a load)
        self.counters = {"commands": 0, "models_loaded": 0, "models_refused": 0,
                         "enables": 0, "watchdog_ticks": 0, "goals_accepted": 0,
                         "goals_refused": 0}
        self.goal_refused = ""  # why the latest goal was refused ("" after an accepted one)
        # Its own chain: the worker's reach checks must not share Pinocchio data with the loop.
        self.handoff = ModelHandoff(self, chain_for(robot, p), p["max_model_bytes"])
        if p["model_path"]:
            self.handoff.request(p["model_path"], "model_path")

        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.commands = CommandPublishers(self, list(self.kinematics.joints),
                                          self.kinematics.base_frame,
                                          p["forward_command_topic"], p["trajectory_topic"])
        self.pub_status = self.create_publisher(String, "~/status", 10)
        self.pub_markers = self.create_publisher(MarkerArray, "~/markers", 1)
        # Depth 1: the loop steps on the newest state, never on a queue of older ones (a
        # starved loop would take those first, and they are late: robot/lateness.py).
        self.create_subscription(JointState, "joint_states", self._on_joint_state, 1)
        if p["model_topic"]:
            self.sub_model = self.create_subscription(String, p["model_topic"],
                                                      self._on_model_announced, LATCHED)
        self.create_service(SetBool, "~/enable", self._srv_enable)
        self.create_subscription(PointStamped, "~/goal", self._on_goal, 10)

        self._last_status: State | None = None
        self._last_region, self._last_message = None, ""
        self._last_status_time, self._last_out = -math.inf, None
        self._status_period = 1.0 / p["status_rate"]
        self._joint_names = list(self.kinematics.joints)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_tick_wall, self._ticks = time.monotonic(), 0
        self._rate_window = (self._last_tick_wall, 0)
        self.loop_rate = math.nan
        self.create_timer(1.0 / self.config.rate, self._on_timer)
        self.create_timer(min(0.05, self.config.state_timeout / 2), self._on_watchdog,
                          clock=self._steady)
        self.create_timer(1.0 / p["marker_rate"], self._publish_markers)
        self.diagnostics = Diagnostics(self, self._diagnose)
        self.get_logger().info(
            f"controlling {self._joint_names} at {self.config.rate} Hz, model "
            f"{self.handoff.loading or '(none)'}, "
            f"{'enabled once the model is accepted' if self._enabled else 'disabled'}")

    @property
    def enabled(self) -> bool:
        """True while the node commands the arm (never before a model is accepted)."""
        return self.controller is not None and self.controller.enabled

    def destroy_node(self) -> None:
        handoff = getattr(self, "handoff", None)  # none before the robot is known
        if handoff is not None:
            handoff.stop()
        super().destroy_node()

    # ------------------------------------------------------------------ model hand-off
    def set_model(self, model, certificate: dict, path: str) -> None:
        """Use ``model`` (already checked) from now on; ``certificate`` is what
        :func:`load_model` found of its proof; ``path`` labels it in the status.

        A swap while enabled blends the old field into the new one over ``enable_ramp``.
        """
        if self.controller is None:
            self.controller = ArmController(self.kinematics, model, self.config,
                                            enabled=self._enabled)
        else:
            moved = self.controller.model is not self.controller.learned
            self.controller.set_model(model, now=self._now())
            if moved:  # decision (docs/robot.md): a new model starts at its own x*
                self.get_logger().info(f"goal reset to the new model's x* "
                                       f"{format_point(self.controller.target)}")
        self._new_prediction()
        self.model_path = path
        self.model_refused = ""
        self.counters["models_loaded"] += 1
        self.model_certificate = certificate

    def _new_prediction(self) -> None:
        """A fresh predicted path (of a new model or goal): the one place it is built."""
        self.predictor = PathPredictor(self.controller, self._p["prediction_horizon"],
                                       self._p["prediction_dt"])

    def refused(self, why: str) -> None:
        """Count a model refused for ``why`` (the status and diagnostics show it)."""
        self.model_refused = why
        self.counters["models_refused"] += 1

    def _validate_parameters(self, params) -> SetParametersResult:
        """Check a batch of changes (the descriptors have checked types and ranges).
        ``model_path``: the cheap file checks refuse the set; the load, proof and acceptance
        follow on the worker (docs/robot.md, "Model hand-off"). ControllerConfig fields: the
        new ControllerConfig (its own check) is built here and taken by the apply step."""
        changes = {}
        for param in params:
            if param.name == "model_path" and not self.handoff.reverting:
                try:
                    self.handoff.check(param.value)
                except ValueError as exc:
                    self.get_logger().error(str(exc))
                    self.refused(str(exc))
                    return SetParametersResult(successful=False, reason=str(exc))
            elif param.name in _CONFIG_PARAMS:
                changes[param.name] = param.value
        try:
            self._next_config = replace(self.config, **changes) if changes else self.config
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        for param in params:
            if param.name == "model_path" and not self.handoff.reverting:
                self.handoff.request(param.value, "model_path set")
            elif param.name == "joint_velocity_limit":
                for kin in (self.kinematics, self.handoff.kinematics):
                    kin.velocity_limit = velocity_limits(kin, param.value,
                                                         self._p["joint_velocity_scale"])
            elif param.name == "max_model_bytes":
                self.handoff.max_bytes = int(param.value)
        if self._next_config is not self.config:
            self.config = self._next_config
            if self.controller is not None:
                self.controller.config = self.config

    def _on_model_announced(self, msg: String) -> None:
        """A path on ``model_topic``: set as ``model_path`` (same checks, one path)."""
        path = msg.data.strip()  # the same path again is a new file there (the learner's out)
        self.get_logger().info(f"model announced on {self.sub_model.topic_name}: {path}")
        result = self.set_parameters([Parameter("model_path", value=path)])[0]
        if not result.successful:
            self.get_logger().error(f"announced model kept out: {result.reason}")

    # ------------------------------------------------------------------ goal
    def _on_goal(self, msg: PointStamped) -> None:
        """``~/goal``: move the attractor there (base frame or empty frame), or refuse and log
        why, keeping the current goal (:meth:`ArmController.set_goal`)."""
        frame = msg.header.frame_id
        point = [msg.point.x, msg.point.y, msg.point.z]
        try:
            if frame not in ("", self.kinematics.base_frame):
                raise ValueError(f"unknown frame {frame!r}: goals are in "
                                 f"{self.kinematics.base_frame!r} (or an empty frame_id)")
            if self.controller is None:
                raise ValueError("no model loaded: set model_path or announce one")
            goal = self.controller.set_goal(point, now=self._now())
        except ValueError as exc:
            self.goal_refused = str(exc)
            self.counters["goals_refused"] += 1
            kept = "none" if self.controller is None else format_point(self.controller.target)
            self.get_logger().warning(f"goal {point} refused: {exc}; keeping the goal {kept}")
            return
        self.goal_refused = ""
        self.counters["goals_accepted"] += 1
        self._new_prediction()
        shift = float(np.linalg.norm(goal - self.controller.learned.target))
        self.get_logger().info(f"goal {format_point(goal)} accepted ({shift:.4f} m from the "
                               f"learned x*)")

    # ------------------------------------------------------------------ enable
    def _srv_enable(self, request, response):
        """``~/enable`` (SetBool): true arms from the measured state, false stops there.

        ``success`` tells whether the controller is now in the requested state (or will be once
        the first model, being checked, is accepted); ``message`` says why (or why not).
        """
        if request.data:
            if self.controller is None and not self.handoff.idle:
                self._enabled = True  # as autostart: armed once the model is accepted
                response.success = True
                response.message = (f"enabled once the model {self.handoff.loading or ''} is "
                                    f"accepted (LOADING); no command until then")
            elif self.controller is None:
                response.success = False
                response.message = "no model loaded: set model_path or announce one"
            elif self.controller.enabled:
                response.success, response.message = True, "already enabled"
            else:
                self.controller.enable()
                self.counters["enables"] += 1
                response.success = True
                response.message = (f"enabled: commands start at the measured joints and ramp "
                                    f"in over {self.config.enable_ramp} s")
        else:
            if not self.enabled:
                self._enabled = False  # and not once a model is accepted (autostart)
                response.success, response.message = True, "already disabled"
            else:
                self._enabled = False
                hold = self.controller.disable() if self.controller is not None else None
                if hold is not None:
                    self.commands.hold(hold)
                    self.counters["commands"] += 1
                response.success = True
                response.message = ("disabled: holding the measured joints" if hold is not None
                                    else "disabled")
        self.get_logger().info(f"~/enable {request.data}: {response.message}")
        self._tick(self._now(), time.monotonic())  # the new state is published at once
        return response

    # ------------------------------------------------------------------ loop
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_joint_state(self, msg: JointState) -> None:
        if self.controller is None:
            return
        stamp = msg.header.stamp
        if not self.controller.update_state(msg.name, msg.position, self._now(),
                                            wall=time.monotonic(),
                                            measured=stamp.sec + 1e-9 * stamp.nanosec):
            self.get_logger().warning(f"joint state ignored: {self.controller.last_invalid}",
                                      throttle_duration_sec=1.0)

    def _on_timer(self) -> None:
        self._last_tick_wall = time.monotonic()
        self._ticks += 1
        self.handoff.swap()  # between two periods, never in the middle of one
        self._tick(self._now(), self._last_tick_wall)

    def _on_watchdog(self) -> None:
        """Steady clock: run the loop when its own timer has stopped (a stopped /clock)."""
        wall = time.monotonic()
        stopped = wall - self._last_tick_wall
        if stopped > self.config.state_timeout:
            self.counters["watchdog_ticks"] += 1
            self.handoff.swap()
            self._tick(self._now(), wall, clock_stopped=stopped)

    def _tick(self, now: float, wall: float, clock_stopped: float | None = None) -> None:
        if self.controller is None:
            loading = self.handoff.loading
            if loading:
                self._status(now, State.LOADING, f"checking the model {loading}")
            else:
                self._status(now, State.NO_MODEL,
                             "no model loaded (set model_path or announce one)")
            return
        try:
            out = self.controller.step(now, wall, clock_stopped)
            if out.command and not all(np.isfinite(a).all() for a in
                                       (out.velocity, out.q_target, out.qdot)):
                raise FloatingPointError("non-finite command")  # last guard: never publish it
        except Exception as exc:  # log, command nothing, keep the node alive
            self.get_logger().error(f"control step failed: {type(exc).__name__}: {exc}",
                                    throttle_duration_sec=1.0)
            self._status(now, State.INTERNAL_ERROR, str(exc))
            return
        self._last_out = out
        if out.command:
            self.commands.publish(out.velocity, out.q_target, out.qdot, stamp=now)
            self.counters["commands"] += 1
        if out.status == State.HALT_STALE_STATE and self._last_status != out.status:
            self.get_logger().warning(out.message)
        self._status(now, out.status, out.message, out)
        if out.position is not None and out.status != State.DISABLED:
            # A few rollout steps per period instead of a whole rollout in the marker callback.
            if self.predictor.idle:
                self.predictor.restart(out.position)
            self.predictor.advance(self._predict_chunk)

    def _diagnose(self) -> Report:
        """The diagnostic status: level from the state, and what a monitor plots."""
        wall = time.monotonic()
        since, ticks = self._rate_window
        if wall - since >= 0.25:  # updates on state changes come between the timer's
            self.loop_rate = (self._ticks - ticks) / (wall - since)
            self._rate_window = (wall, self._ticks)
        state = State.NO_MODEL if self._last_status is None else self._last_status
        body = status_body(self, state, self._last_message or state.name, self._last_out)
        level, message = state.level, body["message"]
        ctrl = self.controller
        age = math.inf if ctrl is None else ctrl.state_age
        if ctrl is not None and ctrl.q_meas is not None:
            age = max(age, wall - ctrl.state_wall_time)
        if state == State.DISABLED and age > self.config.state_timeout:
            level, message = max(level, WARN), f"{message}; joint state {age:.3g} s old"
        loading = self.handoff.loading
        if loading and state != State.LOADING:
            message = f"{message}; LOADING {loading}"
        if self.model_refused:
            level, message = max(level, WARN), f"{message}; model refused: {self.model_refused}"
        cert = body["certificate"] or {}
        values = {key: body[key] for key in ("state", "code", "enabled", "model_path",
                                             "model_refused", "loading")}
        values.update({
            "max_model_shift": self.config.max_model_shift,
            "certificate": cert.get("status", "none"), "certificate_result": cert.get("result", ""),
            "certified_fraction": cert.get("certified_fraction"),
            "loop_rate": self.loop_rate, "rate": self.config.rate, "state_age": age,
            "state_timeout": self.config.state_timeout, "distance": body.get("distance"),
            "invalid_states": body["invalid_states"],
            "goal": None if ctrl is None else format_point(body["goal"]),
            "learned_target": None if ctrl is None else format_point(body["learned_target"]),
            "region": body["region"], "goal_refused": self.goal_refused,
            "max_goal_shift": self.config.max_goal_shift, **self.counters,
        })
        return Report(level, message, values)

    def _status(self, now: float, state: State, message: str, out=None) -> None:
        """Publish the status (at once on a change of state, region or model being checked,
        else at status_rate)."""
        region = (None if out is None else out.region, self.handoff.loading)
        if (state, region) == (self._last_status, self._last_region) \
                and now - self._last_status_time < self._status_period:
            return
        changed = state != self._last_status
        self._last_status, self._last_status_time = state, now
        self._last_region = region
        self._last_message = message
        body = status_body(self, state, message, out)
        body["stamp"] = now
        self.pub_status.publish(String(data=json.dumps(body)))
        if changed:
            self.diagnostics.update()  # a new state reaches /diagnostics at once, too

    def _publish_markers(self) -> None:
        if self.controller is None or self._last_out is None or self._last_out.position is None:
            return
        x = self._last_out.position
        path = self.predictor.path if self.predictor.path is not None else x[None, :]
        ctrl = self.controller
        self.pub_markers.publish(build_markers(
            self.get_clock().now().to_msg(), self.kinematics.base_frame, ctrl.target, x, path,
            learned=ctrl.learned.target, region=ctrl.guarantee.region,
            where=self._last_out.region))


def main(args=None) -> int:
    """Run the controller until shutdown; the exit status."""
    if answer_help(args, "controller", NODE_NAME,
                   "Evaluates the learned stable DS at the hand position from joint_states and\n"
                   "publishes the velocity command, joint targets, status and markers once\n"
                   "enabled (~/enable, std_srvs/SetBool; or autostart:=true).",
                   "config/controller.yaml"):
        return 0
    # Everything built with the node (model, Pinocchio data, message types) lives for the whole
    # run: gc.freeze keeps it out of the collector's scans, so collections stay short in the loop.
    return run_node(ControllerNode, args, prog=NODE_NAME, before_spin=gc.freeze)


if __name__ == "__main__":
    raise SystemExit(main())
