"""The arm chain in a URDF: default joints, the home posture, loading and checking the model.

Plain pinocchio; :class:`~stable_ds_ros.robot.kinematics.ArmKinematics` builds its reduced
model from these.
"""
from __future__ import annotations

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


def load_urdf(path: Path) -> pin.Model:
    """The full Pinocchio model of a URDF file (no meshes), or raise naming the file."""
    if not path.is_file():
        raise FileNotFoundError(f"urdf_path: expected an existing URDF file, got {str(path)!r}")
    try:
        return pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"urdf_path: could not parse {str(path)!r} as URDF: {exc}") from exc


def check_chain(full: pin.Model, path: Path, joints: Sequence[str], ee_frame: str,
                 base_frame: str) -> tuple[str, ...]:
    """``joints`` as a tuple of distinct 1-DoF joints of ``full``; both frames exist."""
    joints = tuple(joints)
    if not joints:
        raise ValueError("joints: expected at least one joint name, got an empty list")
    if len(set(joints)) != len(joints):
        raise ValueError(f"joints: expected distinct names, got {list(joints)}")
    names = list(full.names)
    for name in joints:
        if name not in names:
            raise ValueError(f"joints: {name!r} is not a joint of {path.name}")
        if full.joints[full.getJointId(name)].nq != 1:
            raise ValueError(f"joints: {name!r} is not a 1-DoF joint")
    for label, frame in (("ee_frame", ee_frame), ("base_frame", base_frame)):
        if not full.existFrame(frame):
            raise ValueError(f"{label}: {frame!r} is not a frame of {path.name}")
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
