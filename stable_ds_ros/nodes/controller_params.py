"""What the controller node is configured with and shows: its parameter table (declaration,
descriptions, ranges; ``config/controller.yaml`` mirrors it), the model loader, the markers."""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from ..learning import StableDS, certificate_gate
from ..robot.control import check_model
from ..robot.description import RobotDescription, rest_posture, velocity_limits
from ..robot.goal import INSIDE_CERTIFIED, INSIDE_OMEGA, OUTSIDE
from ..robot.identity import check_model_robot
from ..robot.kinematics import HOME_POSTURE, ArmKinematics
from ..robot_params import ROBOT_PARAMS
from ._params import describe, spec_from_table


def chain_for(robot: RobotDescription, p: dict) -> ArmKinematics:
    """The controller's chain: ``robot`` with the controller's parameters ``p`` (speed limits
    from the URDF where it states them, :func:`~stable_ds_ros.robot.description.velocity_limits`;
    rest posture from the chain unless ``rest_positions`` is set,
    :func:`~stable_ds_ros.robot.description.rest_posture`)."""
    kin = robot.kinematics(null_space_gain=p["null_space_gain"])
    kin.velocity_limit = velocity_limits(kin, p["joint_velocity_limit"],
                                         p["joint_velocity_scale"])
    rest = rest_posture(kin, p["rest_positions"], HOME_POSTURE)
    if rest is not None:
        if rest.shape != (kin.n,):
            raise ValueError(f"rest_positions must have {kin.n} values (one per joint of "
                             f"{list(kin.joints)}), got {rest.size}")
        kin.rest = kin.clip(rest)
    return kin


def load_model(path: str, verify_certificate: bool = True, certificate_max_seconds: float = 10.0,
               allow_uncertified: bool = False, kinematics: ArmKinematics | None = None):
    """Load and check a StableDS model file and its stability proof; ``(model, certificate)``.

    Raises ValueError naming the file on any problem, including a model learned for another
    chain or frame than ``kinematics`` (:func:`~stable_ds_ros.robot.identity.check_model_robot`;
    a file that records none was learned on the iCub's right arm) and a model that is not proven
    (:func:`~stable_ds_ros.learning.verify.certificate_gate`: with ``verify_certificate`` its
    witness checked, or proven again within ``certificate_max_seconds`` if it has none) unless
    ``allow_uncertified``.
    ``certificate`` is what the status and the diagnostics show: ``status`` ("proven" or
    "uncertified"), ``proven``, ``verified``, ``result`` (the reason), and the stored
    certificate's ``stored_status`` and ``certified_fraction``.
    """
    if not path:
        raise ValueError("model_path is empty")
    try:
        model = check_model(StableDS.load(path))
        if kinematics is not None:
            check_model_robot(StableDS.load_meta(path).get("robot"), kinematics)
        gate = certificate_gate(model, verify_certificate, certificate_max_seconds,
                                allow_uncertified)
    except Exception as exc:  # any failure means: refuse this file
        raise ValueError(f"model_path {path!r} refused: {type(exc).__name__}: {exc}") from exc
    stored = model.report.certificate
    return model, {"status": "proven" if gate["proven"] else "uncertified",
                   "proven": gate["proven"], "verified": gate["verified"],
                   "result": gate["result"],
                   "stored_status": None if stored is None else stored.status,
                   "certified_fraction": None if stored is None else stored.certified_fraction}


def parameter_spec() -> dict:
    """``{name: (default, ParameterDescriptor)}`` of every controller parameter (the robot's
    rows from :data:`~stable_ds_ros.robot_params.ROBOT_PARAMS`)."""
    ro = {"read_only": True}
    return {**spec_from_table(ROBOT_PARAMS),
        "model_path": ("", describe(
            "StableDS .npz model file (metres, base frame); setting it reloads the model off the "
            "control loop: a file that is not a regular model-sized zip is refused by the set, "
            "one that fails the load, the proof or the reach and shift checks afterwards (the "
            "status says so, the parameter returns to the running model); the old model keeps "
            "running meanwhile")),
        "max_model_bytes": (16 * 1024 * 1024, describe(
            "largest model file read [bytes]; a larger one is refused before it is opened",
            int_range=(1024, 2**31 - 1))),
        "max_model_shift": (0.1, describe(
            "farthest x* of a new model (announced or set) from the current goal taken while "
            "enabled [m]; a farther model is taken only while disabled (the arm moves there "
            "after ~/enable)", float_range=(0.0, 1.0))),
        "verify_certificate": (True, describe(
            "check a model's stability proof when it is loaded: its file's witness, or a proof "
            "from scratch for a file without one (the certificate's word is not trusted); a "
            "model that is not proven is refused", **ro)),
        "certificate_max_seconds": (10.0, describe(
            "time budget of a proof from scratch [s]", **ro, float_range=(0.1, 600.0))),
        "allow_uncertified": (False, describe(
            "use a model that is not proven stable anyway (the status says so)", **ro)),
        "model_topic": ("stable_ds_learner/model", describe(
            "std_msgs/String (reliable, transient local) announcing model paths, each loaded "
            "like model_path; empty disables", **ro)),
        "autostart": (False, describe(
            "command the arm as soon as a model and a joint state exist; false: wait for "
            "~/enable (std_srvs/SetBool)", **ro)),
        "enable_ramp": (0.2, describe(
            "after enabling (and after a model swap) the command ramps in over this time [s]",
            float_range=(0.0, 10.0))),
        "rate": (100.0, describe("control loop rate [Hz]", float_range=(1.0, 1000.0), **ro)),
        "rest_positions": (list(HOME_POSTURE), describe(
            "posture the null-space term pulls toward, one value per joint [rad]; this default "
            "(the iCub's home) on another chain means the chain's own: mid-range of the limits",
            **ro)),
        "null_space_gain": (0.5, describe("gain of the null-space pull toward rest_positions "
                                          "[1/s]", float_range=(0.0, 100.0), **ro)),
        "joint_velocity_limit": (1.0, describe(
            "joint speed limit [rad/s] of the iCub (its URDF's are placeholders) and of joints "
            "whose URDF states none", float_range=(0.01, 10.0))),
        "joint_velocity_scale": (0.5, describe(
            "joint speed limits are this fraction of the URDF's, where it states real ones",
            float_range=(0.01, 1.0), **ro)),
        "max_speed": (0.15, describe("hand speed clamp [m/s]", float_range=(0.001, 2.0))),
        "max_goal_shift": (0.1, describe(
            "farthest goal on ~/goal from the learned target x* [m]; farther goals are refused "
            "(0: the goal cannot move)", float_range=(0.0, 1.0))),
        "outside_speed": (0.03, describe(
            "hand speed [m/s] of the straight-line approach to the goal while the hand is "
            "outside Omega, where the learned field is an extrapolation",
            float_range=(0.001, 1.0))),
        "goal_tolerance": (0.005, describe("distance to target counted as CONVERGED [m]",
                                           float_range=(1e-4, 0.5))),
        "state_timeout": (0.1, describe(
            "joint state age that halts the arm [s], on the node clock and on a steady clock",
            float_range=(0.005, 10.0))),
        "max_tracking_error": (0.05, describe(
            "joint drift from the integrated reference that restarts it from the measurement "
            "[rad]", float_range=(1e-3, 3.0))),
        "hold_orientation": (False, describe("hold the hand orientation of the first state",
                                             **ro)),
        "realtime_priority": (0, describe(
            "SCHED_FIFO priority of the loop thread (1..99; 0 keeps the default scheduler); "
            "needs CAP_SYS_NICE, else a warning", int_range=(0, 99), **ro)),
        "status_rate": (10.0, describe("status publishing rate [Hz]; changes are published at "
                                       "once", float_range=(0.1, 1000.0), **ro)),
        "marker_rate": (2.0, describe("predicted-path MarkerArray rate [Hz]",
                                      float_range=(0.1, 100.0), **ro)),
        "prediction_horizon": (3.0, describe("predicted path length [s]",
                                             float_range=(0.1, 30.0), **ro)),
        "prediction_dt": (0.05, describe("predicted path step [s]", float_range=(0.001, 1.0),
                                         **ro)),
        "forward_command_topic": ("forward_position_controller/commands", describe(
            "Float64MultiArray targets for a ros2_control forward position controller "
            "(relative: follows the namespace; remap to rename); empty disables", **ro)),
        "trajectory_topic": ("", describe(
            "one-point JointTrajectory for a joint trajectory controller, e.g. "
            "joint_trajectory_controller/joint_trajectory; empty disables", **ro)),
        "trajectory_time_from_start": (0.05, describe(
            "time_from_start of the trajectory point [s]", float_range=(0.001, 10.0))),
    }


def format_point(x) -> str:
    """A position as ``[x, y, z]`` with 6 significant digits (logs, diagnostics)."""
    return "[" + ", ".join(f"{float(c):.6g}" for c in x) + "]"


#: Colour of the hand sphere by region: certified green-blue, Omega blue, outside red.
REGION_COLOURS = {INSIDE_CERTIFIED: (0.1, 0.7, 0.9), INSIDE_OMEGA: (0.2, 0.4, 1.0),
                  OUTSIDE: (0.9, 0.1, 0.1)}


def build_markers(stamp, frame: str, target: np.ndarray, hand: np.ndarray,
                  path: np.ndarray, learned: np.ndarray | None = None,
                  region: np.ndarray | None = None, where: str = "") -> MarkerArray:
    """Markers in ``frame``: the active goal (id 0, sphere), the hand (1, coloured by ``where``,
    a :data:`~stable_ds_ros.robot.goal.REGIONS` name), the predicted path (2, line strip), the
    learned target x* (3, small grey sphere) and Omega (4, translucent box ``region``)."""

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

    goal = marker(0, Marker.SPHERE, 0.02, (0.1, 0.8, 0.1))
    goal.pose.position = Point(x=float(target[0]), y=float(target[1]), z=float(target[2]))
    tip = marker(1, Marker.SPHERE, 0.015, REGION_COLOURS.get(where, (0.2, 0.4, 1.0)))
    tip.pose.position = Point(x=float(hand[0]), y=float(hand[1]), z=float(hand[2]))
    line = marker(2, Marker.LINE_STRIP, 0.004, (1.0, 0.5, 0.0))
    line.points = [Point(x=a, y=b, z=c) for a, b, c in np.asarray(path).tolist()]
    markers = [goal, tip, line]
    if learned is not None:
        home = marker(3, Marker.SPHERE, 0.01, (0.6, 0.6, 0.6))
        home.pose.position = Point(x=float(learned[0]), y=float(learned[1]), z=float(learned[2]))
        markers.append(home)
    if region is not None:
        box = marker(4, Marker.CUBE, 1.0, (0.3, 0.6, 1.0))
        box.color.a = 0.15
        centre, size = region.mean(axis=0), region[1] - region[0]
        box.pose.position = Point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2]))
        box.scale.x, box.scale.y, box.scale.z = (float(c) for c in size)
        markers.append(box)
    return MarkerArray(markers=markers)
