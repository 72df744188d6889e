"""A model knows its robot: the chain or frame it records; the controller refuses another's.

ROS-free checks of :func:`stable_ds_ros.robot.identity.check_model_robot` and of the
controller's loader, then an iCub-configured controller node given a Panda model: refused with
the reason in its status and diagnostics, and no joint command while iCub joint states flow.
"""
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from stable_ds_ros.learning import StableDS
from stable_ds_ros.nodes.controller import ControllerNode
from stable_ds_ros.nodes.controller_model import load_model
from stable_ds_ros.nodes.sim_arm import SimArmNode
from stable_ds_ros.robot import ArmKinematics
from stable_ds_ros.robot.identity import check_model_robot, frame_identity

from support.arms import ARMS, description
from support.rostools import in_process_ros

pytestmark = pytest.mark.timeout(600)


def _recorded(path):
    return StableDS.load_meta(path).get("robot")


def test_a_model_runs_on_its_own_chain_however_it_is_given(arm_models):
    recorded = _recorded(arm_models["panda"][0])
    check_model_robot(recorded, description("panda").kinematics())
    xml = Path(ARMS["panda"]["urdf_path"]).read_text()
    joints = tuple(reversed(description("panda").kinematics().joints))
    check_model_robot(recorded, description("panda", urdf_path="", robot_description=xml,
                                            joints=joints).kinematics())


@pytest.mark.parametrize("model, chain, why", [
    ("panda", "icub", "hand frame 'panda_hand_tcp' of robot 'panda'"),
    ("panda", "ur5", "hand frame 'panda_hand_tcp'"),
    ("ur5", "panda", "hand frame 'tool0' of robot 'ur5'"),
    ("ur5", "icub", "drives 'r_hand' of 'iCub'"),
])
def test_another_robots_model_is_refused_naming_both(arm_models, model, chain, why):
    with pytest.raises(ValueError, match=why):
        check_model_robot(_recorded(arm_models[model][0]), description(chain).kinematics())


def test_the_same_frames_on_another_chain_are_refused(arm_models):
    recorded = _recorded(arm_models["ur5"][0])
    shorter = description("ur5", ee_frame="wrist_3_link").kinematics()
    with pytest.raises(ValueError, match="hand frame"):
        check_model_robot(recorded, shorter)
    # Same names, other kinematics (a UR10 has the UR5's joint and frame names).
    ur10 = description("ur5", urdf_path=ARMS["ur5"]["urdf_path"].replace("ur5", "ur10"))
    with pytest.raises(ValueError, match="another chain: kinematics digest"):
        check_model_robot(recorded, ur10.kinematics())
    fewer = description("ur5", joints=description("ur5").kinematics().joints[1:])
    with pytest.raises(ValueError, match="joints"):
        check_model_robot(recorded, fewer.kinematics())


def test_a_controller_with_more_joints_takes_the_model_of_its_sub_chain(arm_models):
    from stable_ds_ros.robot import DEFAULT_ARM_JOINTS, TORSO_JOINTS

    check_model_robot(None, ArmKinematics(joints=TORSO_JOINTS + DEFAULT_ARM_JOINTS))
    # The torso locked elsewhere moves the arm's base: not the chain the model was learned on.
    bent = ArmKinematics(joints=DEFAULT_ARM_JOINTS, locked={"torso_pitch": 0.3})
    with pytest.raises(ValueError, match="kinematics digest"):
        check_model_robot(None, bent)


def test_files_without_a_record_are_the_icub_arm(model_files):
    path = str(model_files["a"][0])
    assert _recorded(path) is None
    check_model_robot(None, ArmKinematics())
    with pytest.raises(ValueError, match="'r_hand' of robot 'iCub'"):
        check_model_robot(None, description("panda").kinematics())
    model, _ = load_model(path, verify_certificate=False, allow_uncertified=True,
                          kinematics=ArmKinematics())
    assert model.target.shape == (3,)
    with pytest.raises(ValueError, match=f"model_path '{path}' refused: ValueError: model learned"):
        load_model(path, verify_certificate=False, allow_uncertified=True,
                   kinematics=description("panda").kinematics())


def test_a_task_space_model_is_refused_in_another_frame():
    kin = description("panda").kinematics()
    check_model_robot(frame_identity("panda_link0"), kin)
    check_model_robot(frame_identity(""), kin)  # an unnamed frame: the controller's own
    with pytest.raises(ValueError, match="frame 'root_link'.*base_frame 'panda_link0'"):
        check_model_robot(frame_identity("root_link"), kin)
    with pytest.raises(ValueError, match="expected a chain or a frame"):
        check_model_robot({"kind": "planet"}, kin)


def test_an_icub_controller_given_a_panda_model_sends_no_joint_command(arm_models):
    panda = arm_models["panda"][0]
    with in_process_ros() as (context, add, spin_until):
        probe = add(rclpy.create_node("probe", context=context))
        commands, states, diagnostics = [], [], {}
        probe.create_subscription(JointState, "/stable_ds_controller/joint_command",
                                  commands.append, 10)
        probe.create_subscription(JointState, "/joint_states", states.append, 10)
        probe.create_subscription(
            DiagnosticArray, "/diagnostics",
            lambda m: diagnostics.update({s.name: s for s in m.status}), 10)
        ctrl = add(ControllerNode(context=context, parameter_overrides=[
            Parameter("model_path", value=panda), Parameter("autostart", value=True)]))
        # The hand-off checks the file off the loop; the chain check refuses it there.
        assert spin_until(lambda: ctrl.handoff.idle, 60.0), "waited 60 s for the model check"
        assert ctrl.controller is None
        assert "panda_hand_tcp" in ctrl.model_refused and "iCub" in ctrl.model_refused
        add(SimArmNode(context=context))
        assert spin_until(lambda: len(states) >= 50, 30.0)
        assert spin_until(lambda: "/stable_ds_controller" in diagnostics, 10.0)
        status = diagnostics["/stable_ds_controller"]
        assert "model refused" in status.message and "panda" in status.message
        refused = ctrl.counters["models_refused"]
        # The set passes the cheap file checks; the worker then refuses the model for its chain.
        assert ctrl.set_parameters([Parameter("model_path", value=panda)])[0].successful
        assert spin_until(lambda: ctrl.handoff.idle and ctrl.counters["models_refused"] > refused,
                          60.0), "waited 60 s for the set model to be refused"
        assert "panda_hand_tcp" in ctrl.model_refused
        assert spin_until(lambda: len(states) >= 100, 30.0)
        assert commands == []
