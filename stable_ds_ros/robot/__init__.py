"""stable_ds_ros.robot: arm kinematics, the ROS-free control step and a simulated arm.

Plain numpy and pinocchio; never rclpy.
"""
from stable_ds_ros.robot.control import ArmController, ControllerConfig, ControlOutput
from stable_ds_ros.robot.kinematics import (
    DEFAULT_ARM_JOINTS,
    HOME_POSITIONS,
    TORSO_JOINTS,
    ArmKinematics,
    IKResult,
)
from stable_ds_ros.robot.sim import SimulatedArm
from stable_ds_ros.robot.urdf import icub_urdf_path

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
    "icub_urdf_path",
]
