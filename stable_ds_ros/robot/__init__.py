"""stable_ds_ros.robot: arm kinematics, the ROS-free control step and a simulated arm.

Plain numpy and pinocchio; never rclpy. The names below are imported on first use (PEP 562):
reading demonstrations needs the kinematics, not the controller or the simulated arm.
"""
from __future__ import annotations

import importlib

_HOME = {
    "ArmController": "control", "ControllerConfig": "control", "ControlOutput": "control",
    "ArmKinematics": "kinematics", "IKResult": "kinematics", "DEFAULT_ARM_JOINTS": "kinematics",
    "TORSO_JOINTS": "kinematics", "HOME_POSITIONS": "kinematics", "HOME_POSTURE": "kinematics",
    "SimulatedArm": "sim", "icub_urdf_path": "urdf",
}

__all__ = sorted(_HOME)


def __getattr__(name: str):
    module = _HOME.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
