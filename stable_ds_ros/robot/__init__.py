"""stable_ds_ros.robot: arm kinematics and the ROS-free control step (numpy, pinocchio; no rclpy)."""
from stable_ds_ros.robot.kinematics import (
    DEFAULT_ARM_JOINTS,
    HOME_POSITIONS,
    TORSO_JOINTS,
    ArmKinematics,
    IKResult,
)
from stable_ds_ros.robot.urdf import icub_urdf_path

__all__ = [
    "ArmKinematics",
    "IKResult",
    "DEFAULT_ARM_JOINTS",
    "TORSO_JOINTS",
    "HOME_POSITIONS",
    "icub_urdf_path",
]
