"""The robot from the ``robot_description`` topic, in-process: the nodes wait and say so.

The simulated arm publishes nothing until a URDF arrives, shows a refused URDF in its
diagnostics and waits on; the learner, started with a Panda bag, learns it once the Panda's URDF
is published (reliable, transient local, as robot_state_publisher does), and its model records
the Panda's chain.
"""
import json
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from stable_ds_ros.learning import StableDS
from stable_ds_ros.nodes.learner import LearnerNode
from stable_ds_ros.nodes.robot_source import DESCRIPTION_QOS
from stable_ds_ros.nodes.sim_arm import SimArmNode

from support.arms import ARMS, description
from support.rostools import in_process_ros

pytestmark = pytest.mark.timeout(600)

PANDA = ARMS["panda"]


def _frames():
    return [Parameter("ee_frame", value=PANDA["ee_frame"]),
            Parameter("base_frame", value=PANDA["base_frame"])]


def test_the_sim_arm_waits_for_a_urdf_that_holds_its_chain():
    with in_process_ros() as (context, add, spin_until):
        probe = add(rclpy.create_node("probe", context=context))
        states, diagnostics = [], {}
        probe.create_subscription(JointState, "/joint_states", states.append, 10)
        probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diagnostics.update(
            {s.name: s for s in m.status}), 10)
        arm = add(SimArmNode(context=context, parameter_overrides=[
            Parameter("robot_description_topic", value="robot_description"), *_frames()]))
        assert spin_until(lambda: "/stable_ds_sim_arm" in diagnostics, 10.0)
        status = diagnostics["/stable_ds_sim_arm"]
        assert status.level == b"\x01" and "waiting for robot_description on /robot_description" \
            in status.message
        pub = probe.create_publisher(String, "/robot_description", DESCRIPTION_QOS)
        ur5 = Path(ARMS["ur5"]["urdf_path"]).read_text()
        pub.publish(String(data=ur5))  # no panda_hand_tcp there: refused, still waiting
        assert spin_until(lambda: "refused" in diagnostics["/stable_ds_sim_arm"].message, 10.0)
        assert "panda_hand_tcp" in diagnostics["/stable_ds_sim_arm"].message
        assert not states and not arm.robot.ready
        pub.publish(String(data=Path(PANDA["urdf_path"]).read_text()))
        assert spin_until(lambda: len(states) > 3, 20.0)
        assert set(states[-1].name) == set(description("panda").kinematics().model_joint_names)
        assert arm.robot.ready
        assert spin_until(lambda: "waiting" not in diagnostics["/stable_ds_sim_arm"].message, 5.0)


def test_the_learner_learns_its_start_bags_once_the_urdf_arrives(arm_models, tmp_path):
    _, bag, end = arm_models["panda"]
    out = tmp_path / "from_topic.npz"
    with in_process_ros() as (context, add, spin_until):
        probe = add(rclpy.create_node("probe", context=context))
        status = {}
        latched = DESCRIPTION_QOS
        probe.create_subscription(String, "/stable_ds_learner/status",
                                  lambda m: status.update(json.loads(m.data)), latched)
        learner = add(LearnerNode(context=context, parameter_overrides=[
            Parameter("bags", value=[str(bag)]), Parameter("out", value=str(out)),
            Parameter("robot_description_topic", value="robot_description"),
            Parameter("controller_node", value=""), *_frames()]))
        assert learner.state == "IDLE"
        assert "waiting for robot_description" in learner._diagnose().message
        pub = probe.create_publisher(String, "/robot_description", DESCRIPTION_QOS)
        pub.publish(String(data=Path(PANDA["urdf_path"]).read_text()))
        assert spin_until(lambda: status.get("state") in ("DONE", "ERROR") and
                          status.get("model_path"), 300.0), status
        assert status["state"] == "DONE", status
    robot = StableDS.load_meta(out)["robot"]
    assert robot["robot"] == "panda" and robot["ee_frame"] == PANDA["ee_frame"]
