"""The robot table's description: URDF sources, the chain, and defaults that follow the robot.

ROS-free: :class:`~stable_ds_ros.robot.description.RobotDescription` from a file, from XML or
from nothing (the iCub); bad input named; the rest posture, the joint speed limits and the
simulated arm's gains of a chain other than the iCub's come from its URDF, the iCub's stay.
"""
from pathlib import Path

import numpy as np
import pytest

from stable_ds_ros.robot import DEFAULT_ARM_JOINTS, HOME_POSTURE, ArmKinematics
from stable_ds_ros.robot.chain import UNBOUNDED, unbounded_revolute
from stable_ds_ros.robot.description import RobotDescription, rest_posture, velocity_limits
from stable_ds_ros.robot.dynamics import JOINT_DEFAULTS, DynamicArm

from support.arms import ARMS, KINOVA, description


def test_nothing_given_is_the_icub_right_arm_as_before():
    kin = RobotDescription().kinematics()
    assert kin.is_icub and kin.joints == DEFAULT_ARM_JOINTS
    assert (kin.ee_frame, kin.base_frame) == ("r_hand", "root_link")
    assert np.allclose(kin.rest, HOME_POSTURE)
    assert np.allclose(velocity_limits(kin, 1.0, 0.5), 1.0)  # its URDF's are placeholders
    assert rest_posture(kin, HOME_POSTURE, HOME_POSTURE) is not None
    arm = DynamicArm(kin)
    assert np.allclose(arm.joint_stiffness, [JOINT_DEFAULTS[j][1] for j in kin.joints])


def test_a_file_and_its_xml_give_the_same_chain_and_the_chain_follows_the_frames():
    arm = ARMS["ur5"]
    from_file = description("ur5").kinematics()
    xml = Path(arm["urdf_path"]).read_text()
    from_xml = RobotDescription(robot_description=xml, ee_frame="tool0").kinematics()
    assert from_file.joints == from_xml.joints == (
        "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
        "wrist_2_joint", "wrist_3_joint")
    assert from_xml.base_frame == "world"  # the URDF's root link when none is named
    q = np.random.default_rng(0).uniform(-1.0, 1.0, 6)
    base = from_file.forward(q)
    assert np.allclose(description("ur5", base_frame="world").kinematics().forward(q),
                       from_xml.forward(q))
    assert np.linalg.norm(base) > 0.1


@pytest.mark.parametrize("fields, error, match", [
    ({"urdf_path": "/no/such.urdf", "ee_frame": "x"}, FileNotFoundError, "urdf_path"),
    ({"robot_description": "<robot name='a'><link name='l'/>", "ee_frame": "l"}, ValueError,
     "robot_description: expected URDF XML"),
    ({"robot_description": "<launch/>", "ee_frame": "l"}, ValueError, "<robot> root"),
    ({"robot_description": "/no/file.urdf"}, FileNotFoundError, "robot_description"),
    ({"urdf_path": ARMS["panda"]["urdf_path"]}, ValueError, "ee_frame: expected the hand"),
    ({"urdf_path": ARMS["panda"]["urdf_path"], "ee_frame": "r_hand"}, ValueError,
     "ee_frame: 'r_hand' is not a frame"),
    ({"urdf_path": ARMS["panda"]["urdf_path"], "ee_frame": "panda_link0",
      "base_frame": "panda_hand"}, ValueError, "not on the path"),
])
def test_bad_descriptions_are_refused_naming_the_parameter(fields, error, match):
    with pytest.raises(error, match=match):
        RobotDescription(**fields).kinematics()


def test_two_sources_or_wrong_types_are_refused():
    with pytest.raises(ValueError, match="both given"):
        RobotDescription(robot_description="<robot/>", urdf_path="a.urdf")
    with pytest.raises(TypeError, match="joints"):
        RobotDescription(joints="panda_joint1")
    with pytest.raises(TypeError, match="ee_frame"):
        RobotDescription(ee_frame=3)
    with pytest.raises(ValueError, match="urdf_path and urdf_xml"):
        ArmKinematics(urdf_path=ARMS["ur5"]["urdf_path"], urdf_xml="<robot/>")


def test_continuous_joints_become_revolute_without_limits():
    xml, changed = unbounded_revolute(Path(KINOVA["urdf_path"]).read_text())
    assert changed == {"j2s6s200_joint_1", "j2s6s200_joint_4", "j2s6s200_joint_6"}
    assert 'type="continuous"' not in xml and repr(UNBOUNDED) in xml
    same, none = unbounded_revolute(Path(ARMS["panda"]["urdf_path"]).read_text())
    assert none == frozenset()


def test_another_chains_defaults_come_from_its_urdf():
    kin = description("panda").kinematics()
    mid = 0.5 * (kin.lower + kin.upper)
    assert np.allclose(kin.rest, mid) and kin.within_limits(kin.rest)
    stated = kin.urdf_velocity_limits
    assert np.allclose(stated, [2.175] * 4 + [2.61] * 3)
    assert np.allclose(velocity_limits(kin, 1.0, 0.5), 0.5 * stated)
    assert rest_posture(kin, HOME_POSTURE, HOME_POSTURE) is None  # the iCub's default: ignored
    assert np.allclose(rest_posture(kin, [0.1] * 7, HOME_POSTURE), 0.1)
    with pytest.raises(ValueError, match="joint_velocity_scale"):
        velocity_limits(kin, 1.0, 0.0)


def test_a_singular_mid_range_posture_is_moved_off_the_singularity():
    kin = description("kinova").kinematics()  # mid-range: the Jaco stretched straight up
    lo, hi = (np.where(kin.unbounded, 0.0, b) for b in (kin.lower, kin.upper))
    assert kin.manipulability(0.5 * (lo + hi)) < kin.manipulability_threshold
    assert kin.manipulability(kin.rest) >= kin.manipulability_threshold


def test_the_sim_arms_gains_follow_its_inertia_and_hold_it_still():
    import pinocchio as pin

    kin = description("panda").kinematics()
    arm = DynamicArm(kin, bandwidth=30.0)
    q = arm.chain_positions[np.argsort(arm._perm)]  # model order for Pinocchio
    mass = pin.crba(arm.model, arm.model.createData(), q).diagonal()[arm._perm]
    assert np.allclose(arm.joint_stiffness, 1.1 * mass * 30.0 ** 2)
    assert np.allclose(arm.joint_damping, 2 * 1.1 * mass * 30.0)
    start = arm.hand()
    for _ in range(100):
        arm.step(0.01)
    assert np.linalg.norm(arm.hand() - start) < 1e-3  # gravity compensated, held at rest


def test_a_prismatic_joint_in_the_chain_has_a_finite_difference_jacobian():
    joints = (*description("panda").kinematics().joints, "panda_finger_joint1")
    kin = description("panda", joints=joints, ee_frame="panda_leftfinger").kinematics()
    assert kin.n == 8 and (kin.lower[-1], kin.upper[-1]) == (0.0, 0.04)
    assert np.allclose(velocity_limits(kin, 1.0, 1.0)[-1], 0.2)  # m/s from the URDF
    q = kin.rest.copy()
    J = kin.jacobian(q)
    h = 1e-6
    numeric = np.column_stack([(kin.forward(q + h * e) - kin.forward(q - h * e)) / (2 * h)
                               for e in np.eye(kin.n)])
    assert np.allclose(J, numeric, atol=1e-6)
    assert np.linalg.norm(J[:, -1]) == pytest.approx(1.0)  # a unit slide


def test_the_gravity_torque_bound_holds_at_random_postures_and_lifts_the_pr2s_limits():
    import pinocchio as pin

    from stable_ds_ros.robot.inertial import gravity_torque_bound
    from stable_ds_ros.robot.urdf import resolve_package_uri

    pr2 = RobotDescription(
        urdf_path="package://example-robot-data/robots/pr2_description/urdf/pr2.urdf",
        ee_frame="r_gripper_tool_frame", base_frame="torso_lift_link").kinematics()
    assert resolve_package_uri("package://example-robot-data/robots").is_dir()
    rng = np.random.default_rng(5)
    for kin in (description("panda").kinematics(), pr2):
        model = kin.model
        bound = gravity_torque_bound(model, pin.neutral(model))
        for _ in range(50):
            lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -3)
            hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, 3)
            q = rng.uniform(np.maximum(lo, -3), np.minimum(hi, 3))
            g = pin.computeGeneralizedGravity(model, model.createData(), q)
            assert (np.abs(g) <= bound + 1e-9).all()
    arm = DynamicArm(pr2)
    stated = pr2.model.effortLimit[arm._perm]
    assert stated[1] == 30.0 and arm.torque_limit[1] > 80.0  # the shoulder lift could not hold
    assert np.allclose(arm.torque_limit[-2:], stated[-2:])    # the wrist's are enough
