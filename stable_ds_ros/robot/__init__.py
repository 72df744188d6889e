"""stable_ds_ros.robot: arm kinematics, the ROS-free control step and a simulated arm.

Plain numpy and pinocchio; never rclpy.
"""
from .control import ArmController, ControllerConfig, ControlOutput
from .kinematics import (
    DEFAULT_ARM_JOINTS,
    HOME_POSITIONS,
    HOME_POSTURE,
    TORSO_JOINTS,
    ArmKinematics,
    IKResult,
)
from .sim import SimulatedArm
from .urdf import icub_urdf_path

__all__ = [
    "ArmKinematics",
    "IKResult",
    "ArmController",
    "ControllerConfig",
    "ControlOutput",
    "SimulatedArm",
    "DEFAULT_ARM_JOINTS",
    "TORSO_JOINTS",
    "HOME_POSITIONS",
    "HOME_POSTURE",
    "icub_urdf_path",
]
