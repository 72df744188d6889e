"""Teaching: the recorder or the live learner, and the controller that runs what is learned.

    ros2 launch stable_ds_ros teach.launch.py mode:=learn          # live learner + controller
    ros2 launch stable_ds_ros teach.launch.py mode:=record         # recorder + controller
    ros2 launch stable_ds_ros teach.launch.py sim:=true            # with the simulated arm

``mode:=learn`` starts the learner in live mode (``config/learner.yaml``): it records between
``/demonstration`` markers or ``~/start_recording`` / ``~/stop_recording`` calls, learns on
``~/learn`` and announces the model on ``stable_ds_learner/model``; the controller, in the same
namespace, loads it from there (transient local, so also when it starts later). ``controller_node``
is set empty: the hand-off goes over the topic, which follows the namespace. ``mode:=record``
starts the bag recorder (``record``) instead: it records ``joint_states`` and ``demonstration``
of the namespace into ``bag`` (``ros2 launch ... mode:=record bag:=session1``; markers by
``stable_ds_recorder/mark_start`` / ``mark_stop``), to be learned from afterwards with
``stable-ds-learn --bag session1`` (with ``--topic /r1/joint_states --marker-topic
/r1/demonstration`` when recorded in ``namespace:=r1``). The controller waits for ``~/enable``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription

PACKAGE = "stable_ds_ros"


def generate_launch_description():
    config = os.path.join(get_package_share_directory(PACKAGE), "config")
    mode = LaunchConfiguration("mode")
    namespace = LaunchConfiguration("namespace")
    use_sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    autostart = ParameterValue(LaunchConfiguration("autostart"), value_type=bool)
    model_path = ParameterValue(LaunchConfiguration("model_path"), value_type=str)
    out = ParameterValue(LaunchConfiguration("out"), value_type=str)

    def is_mode(name):
        return IfCondition(PythonExpression(["'", mode, f"' == '{name}'"]))

    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="learn", choices=["learn", "record"],
                              description="learn: live learner; record: bag recorder only"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of all nodes"),
        DeclareLaunchArgument("model_path", default_value="",
                              description="model the controller starts with (empty: none yet)"),
        DeclareLaunchArgument("out", default_value="model.npz",
                              description="where the learner writes each model"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="follow /clock"),
        DeclareLaunchArgument("autostart", default_value="false",
                              description="command at once instead of waiting for ~/enable"),
        DeclareLaunchArgument("bag", default_value="teaching_session",
                              description="mode:=record: bag folder to create (new or empty)"),
        DeclareLaunchArgument("sim", default_value="false",
                              description="also start the simulated arm"),
        Node(package=PACKAGE, executable="learner", name="stable_ds_learner",
             namespace=namespace, output="screen", condition=is_mode("learn"),
             parameters=[os.path.join(config, "learner.yaml"),
                         {"out": out, "controller_node": "", "use_sim_time": use_sim_time}]),
        Node(package=PACKAGE, executable="record", name="stable_ds_recorder",
             namespace=namespace, output="screen", condition=is_mode("record"),
             arguments=["--topics", "joint_states", "demonstration", "--marker-topic",
                        "demonstration", "--out", LaunchConfiguration("bag")],
             parameters=[{"use_sim_time": use_sim_time}]),
        Node(package=PACKAGE, executable="sim_arm", name="stable_ds_sim_arm",
             namespace=namespace, output="screen",
             condition=IfCondition(LaunchConfiguration("sim")),
             parameters=[os.path.join(config, "sim_arm.yaml"), {"use_sim_time": use_sim_time}]),
        Node(package=PACKAGE, executable="controller", name="stable_ds_controller",
             namespace=namespace, output="screen",
             parameters=[os.path.join(config, "controller.yaml"),
                         {"model_path": model_path, "autostart": autostart,
                          "use_sim_time": use_sim_time}]),
    ])
