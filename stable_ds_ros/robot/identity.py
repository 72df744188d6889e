"""What a model knows of its robot, and the check that a model fits the chain it is to drive.

A model learned from joint states records its chain (:func:`chain_identity`: the robot's name,
joint names, base and hand frames, and a digest of the chain's kinematics); one learned from
poses or points records their frame (:func:`frame_identity`). :func:`check_model_robot` refuses
a model for another chain or frame. Model files older than these records were all learned on
the bundled iCub's right arm, and are checked as such.
"""
from __future__ import annotations

import hashlib
from collections.abc import Mapping
from functools import lru_cache

import numpy as np

from .chain import frame_id
from .kinematics import ArmKinematics

CHAIN = "chain"
FRAME = "frame"


def chain_digest(kinematics: ArmKinematics) -> str:
    """Hex digest (16 characters) of the chain's kinematics.

    Hashes, in the kinematic tree's order (so the order of ``joints`` does not matter), each
    joint's type and placement in its parent, then the placements of the hand and base frames,
    rounded to 1e-6 (m, and rotation matrix entries). Two URDFs that move the hand the same way
    relative to the base give the same digest; names are compared separately.
    """
    model = kinematics.model
    parts = []
    for i in range(1, model.njoints):
        placement = model.jointPlacements[i]
        parts.append((model.joints[i].shortname(), int(model.parents[i]),
                      placement.rotation, placement.translation))
    for name in (kinematics.ee_frame, kinematics.base_frame):
        frame = model.frames[frame_id(model, name)]
        parts.append(("frame", int(frame.parentJoint), frame.placement.rotation,
                      frame.placement.translation))
    text = ";".join(f"{kind},{parent},{_numbers(R)},{_numbers(t)}" for kind, parent, R, t in parts)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _numbers(a: np.ndarray) -> str:
    # + 0.0 turns -0.0 into 0.0, so a sign of zero does not change the digest.
    return ",".join(f"{v:.6f}" for v in (np.round(np.asarray(a, dtype=float), 6) + 0.0).ravel())


def chain_identity(kinematics: ArmKinematics) -> dict:
    """The record of a chain a model is learned on (JSON-serialisable)."""
    return {"kind": CHAIN, "robot": kinematics.full_model.name,
            "joints": list(kinematics.joints), "ee_frame": kinematics.ee_frame,
            "base_frame": kinematics.base_frame, "digest": chain_digest(kinematics)}


def frame_identity(frame: str) -> dict:
    """The record of a task-space source: the frame its poses or points are in ("" unknown)."""
    return {"kind": FRAME, "frame": str(frame)}


@lru_cache(maxsize=1)
def icub_identity() -> dict:
    """The record of the bundled iCub's right arm: what a model file without one was learned on."""
    return chain_identity(ArmKinematics())


def check_model_robot(recorded: Mapping | None, kinematics: ArmKinematics) -> None:
    """Raise ValueError saying why a model that recorded ``recorded`` cannot drive ``kinematics``.

    Parameters
    ----------
    recorded : mapping or None
        The model's record (:func:`chain_identity` or :func:`frame_identity`); None for a file
        older than these records: the iCub's right arm (:func:`icub_identity`).
    kinematics : ArmKinematics
        The chain the controller drives.

    Raises
    ------
    ValueError
        Another robot, hand or base frame, joints the controller does not drive or other
        kinematics (chain), another frame (task-space source), or a record of an unknown kind.
        A controller that drives more joints than the model's chain (the torso too) is
        accepted when that chain, cut out of its robot, has the recorded digest.
    """
    recorded = icub_identity() if recorded is None else recorded
    kind = recorded.get("kind") if isinstance(recorded, Mapping) else None
    if kind == FRAME:
        frame = str(recorded.get("frame", ""))
        if frame and frame != kinematics.base_frame:
            raise ValueError(f"model learned in frame {frame!r}, this controller works in "
                             f"base_frame {kinematics.base_frame!r}")
        return
    if kind != CHAIN:
        raise ValueError(f"model records its robot as {recorded!r}; expected a chain or a frame")
    mine = chain_identity(kinematics)
    for key, what in (("ee_frame", "hand frame"), ("base_frame", "base frame")):
        if recorded.get(key) != mine[key]:
            raise ValueError(f"model learned for {what} {recorded.get(key)!r} of robot "
                             f"{recorded.get('robot')!r}, this controller drives {mine[key]!r} "
                             f"of {mine['robot']!r}")
    joints = list(recorded.get("joints", ()))
    if not joints or not set(joints) <= set(mine["joints"]):
        raise ValueError(f"model learned for joints {joints} of {recorded.get('robot')!r}, "
                         f"this controller drives {mine['joints']} of {mine['robot']!r}")
    if set(joints) != set(mine["joints"]):
        # More joints than the learner's (the iCub's torso with its arm): the same hand in the
        # same frame if the learner's chain, cut out of this robot, has the recorded kinematics.
        mine["digest"] = chain_digest(ArmKinematics(
            urdf_xml=kinematics.urdf_xml, joints=joints, ee_frame=kinematics.ee_frame,
            base_frame=kinematics.base_frame))
    if recorded.get("digest") != mine["digest"]:
        raise ValueError(f"model learned on another chain: kinematics digest "
                         f"{recorded.get('digest')!r} of {recorded.get('robot')!r}, this "
                         f"controller's chain has {mine['digest']!r} ({mine['robot']!r})")


__all__ = ["chain_digest", "chain_identity", "check_model_robot", "frame_identity",
           "icub_identity"]
