"""Which robot: a URDF (file or ``robot_description`` XML), its chain and the defaults it implies.

One :class:`RobotDescription` is what the robot parameter table
(:data:`stable_ds_ros.robot_params.ROBOT_PARAMS`) holds, for the learner, the controller and the
simulated arm alike. With no URDF given it is the bundled iCub's right arm. For any other chain
the defaults follow the robot: the rest posture from the chain
(:meth:`~stable_ds_ros.robot.kinematics.ArmKinematics.home`), joint speed limits from the URDF
(:func:`velocity_limits`). What a model records of its robot and the check of a model against
a chain are in :mod:`stable_ds_ros.robot.identity`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .chain import load_urdf, root_link
from .kinematics import ArmKinematics
from .urdf import resolve_package_uri

#: Hand and base frame of the bundled iCub's right arm.
ICUB_FRAMES = ("r_hand", "root_link")


def urdf_text(value: str, label: str = "robot_description") -> str:
    """URDF XML from ``value``: the XML itself, or the path of a file holding it.

    Raises FileNotFoundError for a path that does not exist, ValueError for an empty value.
    """
    text = str(value).strip()
    if not text:
        raise ValueError(f"{label}: expected URDF XML or a URDF file, got an empty string")
    if text.startswith("<"):
        return text
    path = resolve_package_uri(text)
    if not path.is_file():
        raise FileNotFoundError(f"{label}: expected URDF XML (starting with '<') or an existing "
                                f"URDF file, got {text!r:.80}")
    return path.read_text(encoding="utf-8")


@dataclass(frozen=True)
class RobotDescription:
    """The robot and its chain, as the robot parameter table gives them.

    Parameters
    ----------
    robot_description : str
        URDF XML ("" : none).
    urdf_path : str
        URDF file, or a ``package://`` URI (:func:`~stable_ds_ros.robot.urdf.resolve_package_uri`;
        "" : none). Neither given: the bundled iCub.
    joints : tuple of str
        The chain in command order; empty: the iCub's right arm, or the joints between
        ``base_frame`` and ``ee_frame``.
    ee_frame, base_frame : str
        Hand and base frames; empty: the iCub's ``r_hand`` and ``root_link``, or (base) the
        URDF's root link. Another robot's hand frame must be named.
    """

    robot_description: str = ""
    urdf_path: str = ""
    joints: tuple[str, ...] = ()
    ee_frame: str = ""
    base_frame: str = ""

    def __post_init__(self) -> None:
        for name in ("robot_description", "urdf_path", "ee_frame", "base_frame"):
            if not isinstance(getattr(self, name), str):
                raise TypeError(f"{name} must be a string, got "
                                f"{type(getattr(self, name)).__name__}")
        joints = self.joints
        if isinstance(joints, str) or not all(isinstance(j, str) for j in joints):
            raise TypeError(f"joints must be a list of joint names, got {joints!r}")
        object.__setattr__(self, "joints", tuple(j for j in joints if j))
        if self.robot_description and self.urdf_path:
            raise ValueError("robot_description and urdf_path both given: expected one URDF")

    @classmethod
    def from_values(cls, values: Mapping) -> RobotDescription:
        """From ``{name: value}`` of the robot parameter table (other keys are ignored)."""
        return cls(robot_description=str(values.get("robot_description", "") or ""),
                   urdf_path=str(values.get("urdf_path", "") or ""),
                   joints=tuple(values.get("joints", ()) or ()),
                   ee_frame=str(values.get("ee_frame", "") or ""),
                   base_frame=str(values.get("base_frame", "") or ""))

    def with_xml(self, xml: str) -> RobotDescription:
        """The same chain on the URDF ``xml`` (e.g. received on a topic)."""
        return RobotDescription(xml, "", self.joints, self.ee_frame, self.base_frame)

    @property
    def given(self) -> bool:
        """True when a URDF is named (else the bundled iCub)."""
        return bool(self.robot_description or self.urdf_path)

    def frames(self) -> tuple[str, str]:
        """``(ee_frame, base_frame)`` with the defaults filled in.

        Raises ValueError when another robot's hand frame is not named.
        """
        if not self.given:
            return self.ee_frame or ICUB_FRAMES[0], self.base_frame or ICUB_FRAMES[1]
        if self.ee_frame and self.base_frame:
            return self.ee_frame, self.base_frame
        full = load_urdf(*self._source())[0]
        if full.name == "iCub":
            return self.ee_frame or ICUB_FRAMES[0], self.base_frame or ICUB_FRAMES[1]
        if not self.ee_frame:
            raise ValueError(f"ee_frame: expected the hand frame of {full.name!r}, got none")
        return self.ee_frame, root_link(full)

    def _source(self) -> tuple[Path | None, str | None]:
        if self.robot_description:
            return None, urdf_text(self.robot_description)
        return resolve_package_uri(self.urdf_path), None

    def kinematics(self, **kwargs) -> ArmKinematics:
        """:class:`ArmKinematics` of this chain; ``kwargs`` go to it (gains, ``rest``, ...)."""
        ee_frame, base_frame = self.frames()
        path, xml = self._source() if self.given else (None, None)
        return ArmKinematics(urdf_path=path, urdf_xml=xml, joints=self.joints or None,
                             ee_frame=ee_frame, base_frame=base_frame, **kwargs)


def velocity_limits(kinematics: ArmKinematics, fallback: float, scale: float = 1.0
                    ) -> np.ndarray:
    """Joint speed limits (n,): ``scale`` times the URDF's where it states real ones.

    The iCub's URDF states placeholders only, so the iCub (and any joint whose URDF states
    none, :attr:`~ArmKinematics.urdf_velocity_limits`) gets ``fallback``.

    Raises ValueError for a ``fallback`` or ``scale`` that is not finite and > 0.
    """
    for name, value in (("joint_velocity_limit", fallback), ("joint_velocity_scale", scale)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if kinematics.is_icub:
        return np.full(kinematics.n, float(fallback))
    stated = kinematics.urdf_velocity_limits
    return np.where(np.isfinite(stated), scale * stated, float(fallback))


def rest_posture(kinematics: ArmKinematics, values: Sequence[float], icub_default: Sequence[float]
                 ) -> np.ndarray | None:
    """The ``rest_positions`` parameter for this chain: None (the chain's own,
    :meth:`ArmKinematics.home`) when it is the iCub's default on another chain, else ``values``.
    """
    values = [float(v) for v in values]
    if not kinematics.is_icub and values == [float(v) for v in icub_default]:
        return None
    return np.asarray(values)


__all__ = ["ICUB_FRAMES", "RobotDescription", "rest_posture", "urdf_text", "velocity_limits"]
