"""The controller's parameter table: every parameter of ``stable_ds_controller``, declared once.

One :class:`~stable_ds_ros.param_table.Param` per parameter (name, default, description, range,
read-only), in the learner's form (:mod:`stable_ds_ros.learn_params`): the node declares its ROS
parameters from :data:`CONTROLLER_PARAMS` (:func:`stable_ds_ros.nodes._params.spec_from_table`,
ranges become descriptor ranges), ``config/controller.yaml`` holds :data:`DEFAULTS` (a test
checks it). The robot's rows are the shared :data:`stable_ds_ros.robot_params.ROBOT_PARAMS`; the
control step's rows are :data:`stable_ds_ros.robot.control_config.CONFIG_PARAMS`, from which
:class:`~stable_ds_ros.robot.control_config.ControllerConfig` takes its defaults and its check.
No node code (no rclpy).
"""
from __future__ import annotations

from .param_table import Param, defaults
from .robot.chain import HOME_POSTURE
from .robot.control_config import CONFIG_PARAMS
from .robot_params import ROBOT_PARAMS

_STEP = {p.name: p for p in CONFIG_PARAMS}

CONTROLLER_PARAMS: tuple[Param, ...] = (
    *ROBOT_PARAMS,
    Param("model_path", "", "StableDS .npz model file (metres, base frame); setting it reloads "
          "the model off the control loop: a file that is not a regular model-sized zip is "
          "refused by the set, one that fails the load, the proof or the reach and shift checks "
          "afterwards (the status says so, the parameter returns to the running model); the old "
          "model keeps running meanwhile"),
    Param("max_model_bytes", 16 * 1024 * 1024, "largest model file read [bytes]; a larger one "
          "is refused before it is opened", range=(1024, 2**31 - 1)),
    _STEP["max_model_shift"],
    Param("verify_certificate", True, "check a model's stability proof when it is loaded: its "
          "file's witness, or a proof from scratch for a file without one (the certificate's "
          "word is not trusted); a model that is not proven is refused", read_only=True),
    Param("certificate_max_seconds", 10.0, "time budget of a proof from scratch [s]",
          range=(0.1, 600.0), read_only=True),
    Param("allow_uncertified", False, "use a model that is not proven stable anyway (the "
          "status says so)", read_only=True),
    Param("model_topic", "stable_ds_learner/model", "std_msgs/String (reliable, transient "
          "local) announcing model paths, each loaded like model_path; empty disables",
          read_only=True),
    Param("autostart", False, "command the arm as soon as a model and a joint state exist; "
          "false: wait for ~/enable (std_srvs/SetBool)", read_only=True),
    _STEP["enable_ramp"],
    _STEP["rate"],
    Param("rest_positions", list(HOME_POSTURE), "posture the null-space term pulls toward, one "
          "value per joint [rad]; this default (the iCub's home) on another chain means the "
          "chain's own: mid-range of the limits", read_only=True),
    Param("null_space_gain", 0.5, "gain of the null-space pull toward rest_positions [1/s]",
          range=(0.0, 100.0), read_only=True),
    Param("joint_velocity_limit", 1.0, "joint speed limit [rad/s] of the iCub (its URDF's are "
          "placeholders) and of joints whose URDF states none", range=(0.01, 10.0)),
    Param("joint_velocity_scale", 0.5, "joint speed limits are this fraction of the URDF's, "
          "where it states real ones", range=(0.01, 1.0), read_only=True),
    _STEP["max_speed"],
    _STEP["max_goal_shift"],
    _STEP["outside_speed"],
    _STEP["goal_tolerance"],
    _STEP["state_timeout"],
    _STEP["max_tracking_error"],
    _STEP["hold_orientation"],
    Param("realtime_priority", 0, "SCHED_FIFO priority of the loop thread (1..99; 0 keeps the "
          "default scheduler); needs CAP_SYS_NICE, else a warning", range=(0, 99),
          read_only=True),
    Param("status_rate", 10.0, "status publishing rate [Hz]; changes are published at once",
          range=(0.1, 1000.0), read_only=True),
    Param("marker_rate", 2.0, "predicted-path MarkerArray rate [Hz]", range=(0.1, 100.0),
          read_only=True),
    Param("prediction_horizon", 3.0, "predicted path length [s]", range=(0.1, 30.0),
          read_only=True),
    Param("prediction_dt", 0.05, "predicted path step [s]", range=(0.001, 1.0), read_only=True),
    Param("forward_command_topic", "forward_position_controller/commands", "Float64MultiArray "
          "targets for a ros2_control forward position controller (relative: follows the "
          "namespace; remap to rename); empty disables", read_only=True),
    Param("trajectory_topic", "", "one-point JointTrajectory for a joint trajectory "
          "controller, e.g. joint_trajectory_controller/joint_trajectory; empty disables",
          read_only=True),
    Param("trajectory_time_from_start", 0.05, "time_from_start of the trajectory point [s]",
          range=(0.001, 10.0)),
)

#: ``{name: Param}`` of :data:`CONTROLLER_PARAMS`.
PARAMS: dict[str, Param] = {p.name: p for p in CONTROLLER_PARAMS}

#: ``{name: default}``: what ``config/controller.yaml`` holds.
DEFAULTS: dict = defaults(CONTROLLER_PARAMS)

#: The parameters that are ControllerConfig fields.
CONFIG_FIELDS: tuple[str, ...] = tuple(_STEP)

__all__ = ["CONFIG_FIELDS", "CONTROLLER_PARAMS", "DEFAULTS", "PARAMS"]
