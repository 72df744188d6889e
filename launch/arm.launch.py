"""Simulated arm + controller in one namespace.

    ros2 launch stable_ds_ros arm.launch.py namespace:=/r1 model_path:=/abs/model.npz
    ros2 service call /r1/stable_ds_controller/enable std_srvs/srv/SetBool "{data: true}"

Parameters come from the package's ``config/sim_arm.yaml`` and ``config/controller.yaml``
(keyed ``/**/<node>``, so they apply in any namespace); the arguments override them. The
controller starts disabled unless ``autostart:=true``. For a real arm, leave the sim out and
remap the controller's ``joint_states`` and ``forward_position_controller/commands``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription

PACKAGE = "stable_ds_ros"


def generate_launch_description():
    config = os.path.join(get_package_share_directory(PACKAGE), "config")
    namespace = LaunchConfiguration("namespace")
    use_sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    autostart = ParameterValue(LaunchConfiguration("autostart"), value_type=bool)
    model_path = ParameterValue(LaunchConfiguration("model_path"), value_type=str)
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the arm and its controller, e.g. /r1"),
        DeclareLaunchArgument("model_path", default_value="",
                              description="StableDS .npz; empty: wait for one announced on "
                                          "stable_ds_learner/model"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="follow /clock"),
        DeclareLaunchArgument("autostart", default_value="false",
                              description="command at once instead of waiting for ~/enable"),
        Node(package=PACKAGE, executable="sim_arm", name="stable_ds_sim_arm",
             namespace=namespace, output="screen",
             parameters=[os.path.join(config, "sim_arm.yaml"), {"use_sim_time": use_sim_time}]),
        Node(package=PACKAGE, executable="controller", name="stable_ds_controller",
             namespace=namespace, output="screen",
             parameters=[os.path.join(config, "controller.yaml"),
                         {"model_path": model_path, "autostart": autostart,
                          "use_sim_time": use_sim_time}]),
    ])
