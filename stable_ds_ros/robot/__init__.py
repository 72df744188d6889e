"""stable_ds_ros.robot: arm kinematics, the ROS-free control step and a simulated arm.

Plain numpy and pinocchio; never rclpy. The names below are imported on first use (PEP 562):
reading demonstrations needs the kinematics, not the controller or the simulated arm.
"""
from __future__ import annotations

from .. import lazy_exports

_HOME = {
    "ArmController": "control", "ControllerConfig": "control", "ControlOutput": "control",
    "ArmKinematics": "kinematics", "IKResult": "kinematics", "DEFAULT_ARM_JOINTS": "kinematics",
    "TORSO_JOINTS": "kinematics", "HOME_POSITIONS": "kinematics", "HOME_POSTURE": "kinematics",
    "SimulatedArm": "sim", "icub_urdf_path": "urdf",
}

__all__ = sorted(_HOME)


__getattr__, __dir__ = lazy_exports(__name__, _HOME, globals())
