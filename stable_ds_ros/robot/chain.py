"""The arm chain in a URDF: default joints, the home posture, loading and checking the model.

Plain pinocchio; :class:`~stable_ds_ros.robot.kinematics.ArmKinematics` builds its reduced
model from these. A URDF comes as a file or as XML text (the ``robot_description`` of ROS).
Continuous joints (unbounded revolute) are read as revolute joints without limits, so every
joint of the chain has one angle (Pinocchio would give each two coordinates, cos and sin): the
angle goes in and out as joint states carry it, and :data:`UNBOUNDED` stands for "no limit".
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

DEFAULT_ARM_JOINTS: tuple[str, ...] = (
    "r_shoulder_pitch",
    "r_shoulder_roll",
    "r_shoulder_yaw",
    "r_elbow",
    "r_wrist_prosup",
    "r_wrist_pitch",
    "r_wrist_yaw",
)
"""Right-arm chain used when ``joints`` is not given (shoulder to wrist, 7 DoF)."""

TORSO_JOINTS: tuple[str, ...] = ("torso_pitch", "torso_roll", "torso_yaw")
"""Torso joints; prepend them to ``joints`` to let the torso help the arm."""

HOME_POSITIONS: dict[str, float] = {
    "r_shoulder_pitch": -0.5,
    "r_shoulder_roll": 0.5,
    "r_shoulder_yaw": 0.0,
    "r_elbow": 0.8,
    "l_shoulder_pitch": -0.5,
    "l_shoulder_roll": 0.5,
    "l_shoulder_yaw": 0.0,
    "l_elbow": 0.8,
}
"""Arms-forward home posture [rad]; joints not listed sit at 0 (clipped into their limits)."""

HOME_POSTURE: tuple[float, ...] = tuple(HOME_POSITIONS.get(n, 0.0) for n in DEFAULT_ARM_JOINTS)
"""The home posture of :data:`DEFAULT_ARM_JOINTS`, in their order [rad]."""


UNBOUNDED = 1.0e6
"""Limit [rad] written for a continuous joint; the chain treats it as no limit at all."""


def unbounded_revolute(xml: str, label: str = "robot_description") -> tuple[str, frozenset]:
    """``xml`` with every continuous joint made a revolute joint with limits +-:data:`UNBOUNDED`.

    Returns the new XML text and the names of the joints changed. Raises ValueError naming
    ``label`` if the text is not a URDF (XML with a ``<robot>`` root).
    """
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise ValueError(f"{label}: expected URDF XML, could not parse it: {exc}") from exc
    if root.tag != "robot":
        raise ValueError(f"{label}: expected a URDF with a <robot> root element, got "
                         f"<{root.tag}>")
    changed = []
    for joint in root.iter("joint"):
        if joint.get("type") != "continuous":
            continue
        joint.set("type", "revolute")
        limit = joint.find("limit")
        if limit is None:
            limit = ET.SubElement(joint, "limit")
        limit.set("lower", repr(-UNBOUNDED))
        limit.set("upper", repr(UNBOUNDED))
        limit.set("effort", limit.get("effort", "0"))
        limit.set("velocity", limit.get("velocity", "0"))
        changed.append(joint.get("name"))
    if not changed:
        return xml, frozenset()
    return ET.tostring(root, encoding="unicode"), frozenset(changed)


def read_urdf(path: Path) -> str:
    """The text of URDF file ``path``, or raise FileNotFoundError naming it."""
    if not path.is_file():
        raise FileNotFoundError(f"urdf_path: expected an existing URDF file, got {str(path)!r}")
    return path.read_text(encoding="utf-8")


def load_urdf(path: Path | None = None, xml: str | None = None
              ) -> tuple[pin.Model, frozenset, str]:
    """The full Pinocchio model of a URDF file or XML text (no meshes).

    Returns
    -------
    model : pinocchio.Model
    continuous : frozenset of str
        Joints that are continuous in the URDF (revolute without limits in ``model``).
    xml : str
        The URDF text the model was built from (continuous joints rewritten).

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValueError
        Neither or both of ``path`` and ``xml``, or text that is not a URDF.
    """
    if (path is None) == (xml is None):
        raise ValueError("load_urdf: expected exactly one of a URDF path and URDF XML")
    label = "robot_description" if xml is not None else f"urdf_path {str(path)!r}"
    text = read_urdf(path) if xml is None else xml
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"{label}: expected URDF XML, got {text!r:.60}")
    text, continuous = unbounded_revolute(text, label)
    try:
        return pin.buildModelFromXML(text), continuous, text
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"{label}: could not build a model from the URDF: {exc}") from exc


def reduced_model(full: pin.Model, lock: Sequence[int], q_ref: np.ndarray) -> pin.Model:
    """``full`` with the joints ``lock`` fixed at ``q_ref`` (a copy when none is locked:
    Pinocchio's reduction fails on URDFs where a joint and a link share a name)."""
    return pin.buildReducedModel(full, list(lock), q_ref) if len(lock) else pin.Model(full)


def frame_id(model: pin.Model, name: str) -> int:
    """Id of frame ``name`` in ``model``; the link's where a joint has the same name."""
    for kind in (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT,
                 pin.FrameType.JOINT, pin.FrameType.SENSOR):
        if model.existFrame(name, kind):
            return model.getFrameId(name, kind)
    raise ValueError(f"{name!r} is not a frame of {model.name!r}")


def chain_between(full: pin.Model, base_frame: str, ee_frame: str) -> tuple[str, ...]:
    """Names of the joints that move ``ee_frame`` relative to ``base_frame``, base first.

    Raises ValueError when a frame is missing or the base is not an ancestor of the hand.
    """
    for label, frame in (("ee_frame", ee_frame), ("base_frame", base_frame)):
        if not full.existFrame(frame):
            raise ValueError(f"{label}: {frame!r} is not a frame of {full.name!r}")
    base = full.frames[frame_id(full, base_frame)].parentJoint
    joint = full.frames[frame_id(full, ee_frame)].parentJoint
    path = []
    while joint != base:
        if joint == 0:
            raise ValueError(f"joints: base_frame {base_frame!r} is not on the path from the "
                             f"world to ee_frame {ee_frame!r}; name the joints")
        path.append(full.names[joint])
        joint = full.parents[joint]
    if not path:
        raise ValueError(f"joints: no joint moves {ee_frame!r} relative to {base_frame!r}")
    return tuple(reversed(path))


def root_link(full: pin.Model) -> str:
    """The first body frame of ``full`` (the URDF's root link)."""
    for frame in full.frames:
        if frame.type == pin.FrameType.BODY:
            return frame.name
    raise ValueError(f"{full.name!r} has no link")


def check_chain(full: pin.Model, path: Path | str, joints: Sequence[str], ee_frame: str,
                 base_frame: str) -> tuple[str, ...]:
    """``joints`` as a tuple of distinct 1-DoF joints of ``full``; both frames exist."""
    joints = tuple(joints)
    if not joints:
        raise ValueError("joints: expected at least one joint name, got an empty list")
    if len(set(joints)) != len(joints):
        raise ValueError(f"joints: expected distinct names, got {list(joints)}")
    names = list(full.names)
    where = getattr(path, "name", path)
    for name in joints:
        if name not in names:
            raise ValueError(f"joints: {name!r} is not a joint of {where}")
        if full.joints[full.getJointId(name)].nq != 1:
            raise ValueError(f"joints: {name!r} is not a 1-DoF joint (revolute, continuous or "
                             f"prismatic)")
    for label, frame in (("ee_frame", ee_frame), ("base_frame", base_frame)):
        if not full.existFrame(frame):
            raise ValueError(f"{label}: {frame!r} is not a frame of {where}")
    return joints


def one_dof_joints(full: pin.Model) -> dict[str, int]:
    """``{name: index in q}`` of the 1-DoF joints of ``full``, in model order."""
    return {n: full.joints[full.getJointId(n)].idx_q for n in full.names[1:]
            if full.joints[full.getJointId(n)].nq == 1}


def locked_configuration(full: pin.Model, locked: Mapping[str, float] | None) -> np.ndarray:
    """Full-model ``q``: :data:`HOME_POSITIONS`, then ``locked`` [rad], clipped into the limits.

    Joints named in neither sit at 0 (clipped). Raises ValueError naming a non-finite or an
    unknown joint of ``locked``.
    """
    lower, upper = full.lowerPositionLimit, full.upperPositionLimit
    index = one_dof_joints(full)
    q_ref = np.clip(pin.neutral(full), lower, upper)
    for name, i in index.items():
        value = HOME_POSITIONS.get(name, q_ref[i])
        if locked is not None and name in locked:
            value = float(locked[name])
            if not np.isfinite(value):
                raise ValueError(f"locked[{name!r}] must be finite, got {value}")
        q_ref[i] = np.clip(value, lower[i], upper[i])
    unknown = sorted(set(locked or ()) - set(index))
    if unknown:
        raise ValueError(f"locked: unknown joints {unknown}")
    return q_ref


def unwrap_turns(q: np.ndarray, reference: np.ndarray, unbounded: np.ndarray) -> np.ndarray:
    """``q`` (n,) with each ``unbounded`` joint moved by whole turns to lie within pi of
    ``reference`` (n,): a continuous joint reported in (-pi, pi] does not jump by 2 pi."""
    if not unbounded.any():
        return q
    turns = np.round((np.asarray(reference, dtype=float) - q) / (2 * np.pi))
    return np.where(unbounded, q + 2 * np.pi * turns, q)
