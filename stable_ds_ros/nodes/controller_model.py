"""What the controller node loads and shows: its chain, the model loader, the markers.

Its parameter table is :data:`stable_ds_ros.controller_params.CONTROLLER_PARAMS`.
"""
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
