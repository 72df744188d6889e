"""Simulated arm node in-process: /joint_states of every joint, commands, push, push_force and
offset topics, the dynamics parameters (lag model and rigid-body arm)."""
import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from stable_ds_ros.nodes.sim_arm import SimArmNode, default_gains, gain_values
from stable_ds_ros.robot import ArmKinematics
from stable_ds_ros.robot.dynamics import JOINT_DEFAULTS, DynamicArm
from stable_ds_ros.robot.kinematics import DEFAULT_ARM_JOINTS, TORSO_JOINTS
from stable_ds_ros.robot.sim import SimulatedArm

from support.rostools import in_process_ros
from support.rostools import spin_until as spin_executor_until

pytestmark = pytest.mark.timeout(60)
KIN = ArmKinematics()
START = [-0.5, 1.25, 0.24, 1.32, 0.1, -0.1, 0.05]


@pytest.fixture(params=[False, True], ids=["lag", "dynamics"])
def sim(request):
    """The node (lag model or rigid-body arm), the states it published, the probe's publishers."""
    yield from _sim(request.param)


@pytest.fixture()
def dyn():
    yield from _sim(True)


def _sim(dynamics, extra=()):
    with in_process_ros() as (context, add, spin_until):
        node = add(SimArmNode(context=context, parameter_overrides=[
            Parameter("initial_joints", value=list(KIN.joints) + ["torso_pitch"]),
            Parameter("initial_positions", value=START + [0.2]),
            Parameter("dynamics", value=dynamics), *extra,
        ]))
        probe = add(rclpy.create_node("probe", context=context))
        states = []
        probe.create_subscription(JointState, "/joint_states", states.append, 50)
        pubs = {
            "command": probe.create_publisher(JointState, "/stable_ds_controller/joint_command",
                                              10),
            "push": probe.create_publisher(Vector3Stamped, "/stable_ds_sim_arm/push", 10),
            "offset": probe.create_publisher(JointState, "/stable_ds_sim_arm/joint_offset", 10),
            "force": probe.create_publisher(WrenchStamped, "/stable_ds_sim_arm/push_force", 10),
        }
        diagnostics = []
        probe.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
        # Wait until the probe is matched with the node's subscriptions before publishing.
        assert spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values())
                          and states)
        pubs["diagnostics"] = diagnostics
        yield node, states, pubs, spin_until


def _chain(msg):
    return KIN.select(msg.name, msg.position)


def test_publishes_every_joint_from_the_initial_configuration(sim):
    node, states, _, _ = sim
    msg = states[0]
    assert len(msg.name) == 32 and set(KIN.joints) <= set(msg.name)
    # The first state anyone sees is the initial one (wait_for_subscriber); the gravity-
    # compensated arm holds it.
    np.testing.assert_allclose(_chain(msg), START, atol=1e-6)
    assert msg.position[list(msg.name).index("torso_pitch")] == pytest.approx(0.2)
    assert len(msg.velocity) == 32
    assert isinstance(node.arm, DynamicArm if node.dynamics else SimulatedArm)
    # Efforts: the motor torques of the rigid-body arm; the lag model has none.
    assert len(msg.effort) == (32 if node.dynamics else 0)


def test_follows_commands_inside_limits_passing_intermediate_values(sim):
    node, states, pubs, spin_until = sim
    cmd = JointState()
    cmd.name = ["r_elbow", "r_shoulder_pitch"]
    cmd.position = [1.0, 3.0]  # the pitch target is beyond its 0.087 rad limit
    pubs["command"].publish(cmd)
    elbow, pitch = KIN.joints.index("r_elbow"), KIN.joints.index("r_shoulder_pitch")
    assert spin_until(lambda: abs(_chain(states[-1])[elbow] - 1.0) < 1e-4
                      and abs(_chain(states[-1])[pitch] - KIN.upper[pitch]) < 1e-4)
    assert all(_chain(m)[pitch] <= KIN.upper[pitch] for m in states)
    # Lag: positions passed through intermediate values on the way.
    elbows = [_chain(m)[elbow] for m in states]
    assert any(1.0 + 1e-3 < e < START[3] - 1e-3 for e in elbows)


def test_push_topic_moves_the_hand(sim):
    node, states, pubs, spin_until = sim
    before = KIN.forward(_chain(states[-1]))
    push = Vector3Stamped()
    push.header.frame_id = "root_link"
    push.vector.x, push.vector.y, push.vector.z = 0.02, -0.01, 0.015
    pubs["push"].publish(push)

    def moved():
        hand = KIN.forward(_chain(states[-1]))
        return np.linalg.norm(hand - before - [0.02, -0.01, 0.015]) < 1e-3

    assert spin_until(moved)
    # A push in a different frame is refused (the hand does not move again).
    count = len(states)
    push.header.frame_id = "camera"
    pubs["push"].publish(push)
    assert spin_until(lambda: len(states) > count + 20)
    assert moved()


def test_joint_offset_topic_is_added_and_clipped(sim):
    node, states, pubs, spin_until = sim
    offset = JointState()
    offset.name = ["r_wrist_yaw", "r_shoulder_roll"]
    offset.position = [0.1, -10.0]
    pubs["offset"].publish(offset)
    yaw, roll = KIN.joints.index("r_wrist_yaw"), KIN.joints.index("r_shoulder_roll")
    assert spin_until(lambda: abs(_chain(states[-1])[yaw] - (START[6] + 0.1)) < 1e-9)
    assert _chain(states[-1])[roll] == KIN.lower[roll]


def test_mismatched_initial_parameters_raise():
    with in_process_ros() as (context, _, _), \
            pytest.raises(ValueError, match=r"initial_joints \(7\) and initial_positions \(2\)"):
        SimArmNode(context=context, parameter_overrides=[
            Parameter("initial_positions", value=[0.0, 1.0])])


# ---------------------------------------------------------------------- rigid-body arm


def _wrench(force, torque=(0.0, 0.0, 0.0), frame="root_link"):
    msg = WrenchStamped()
    msg.header.frame_id = frame
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = force
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = torque
    return msg


def _sim_diag(diagnostics):
    """Key-values of the sim arm's last diagnostic status (None before one came)."""
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name.endswith("stable_ds_sim_arm"):
                return {kv.key: kv.value for kv in status.values}
    return None


def test_push_force_moves_the_hand_along_the_force_then_it_returns(dyn):
    node, states, pubs, spin_until = dyn
    before = KIN.forward(_chain(states[-1]))
    count = len(states)
    pubs["force"].publish(_wrench((40.0, 0.0, 0.0), frame=""))  # empty frame: the base frame
    assert spin_until(lambda: np.linalg.norm(KIN.forward(_chain(states[-1])) - before) > 0.005)
    first = next(KIN.forward(_chain(m)) - before for m in states[count:]
                 if np.linalg.norm(KIN.forward(_chain(m)) - before) > 1e-4)
    assert first[0] > 0, first  # the first motion has a +x component (the mobility J M^-1 J^T
    # of this posture turns it mostly upward)
    assert node.counters["force_pushes"] == 1
    # Joint springs pull it back to the (unchanged) targets once the wrench has ended.
    assert spin_until(lambda: not node.arm.wrench_active
                      and np.linalg.norm(KIN.forward(_chain(states[-1])) - before) < 1e-3, 10.0)
    # Efforts are the motor torques: finite, inside the torque limits.
    efforts = np.array([m.effort for m in states[count:]])
    assert np.isfinite(efforts).all() and np.abs(efforts).max() > 0.1
    chain = [list(states[-1].name).index(j) for j in KIN.joints]
    assert (np.abs(efforts[:, chain]) <= node.arm.torque_limit + 1e-9).all()


@pytest.mark.parametrize("force, torque, frame, reason", [
    ((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), "root_link", "finite"),
    ((0.0, 0.0, 0.0), (0.0, math.inf, 0.0), "root_link", "finite"),
    ((10.0, 0.0, 0.0), (0.0, 0.0, 0.0), "camera", "frame_id"),
    ((500.0, 0.0, 0.0), (0.0, 0.0, 0.0), "root_link", "at most 200"),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 50.0), "root_link", "at most 20"),
])
def test_bad_wrenches_are_refused_and_the_arm_holds(dyn, force, torque, frame, reason, caplog):
    node, states, pubs, spin_until = dyn
    before = KIN.forward(_chain(states[-1]))
    logged = []
    node.get_logger().error = lambda text, **kw: logged.append(text)  # the logged reason
    pubs["force"].publish(_wrench(force, torque, frame))
    assert spin_until(lambda: node.counters["force_pushes_refused"] == 1)
    assert node.counters["force_pushes"] == 0 and not node.arm.wrench_active
    assert len(logged) == 1 and reason in logged[0] and "push_force refused" in logged[0]
    count = len(states)
    assert spin_until(lambda: len(states) > count + 10)
    assert np.linalg.norm(KIN.forward(_chain(states[-1])) - before) < 1e-4


def test_lag_model_refuses_push_force():
    setup = _sim(False)
    node, _, pubs, spin_until = next(setup)
    try:
        pubs["force"].publish(_wrench((20.0, 0.0, 0.0)))
        assert spin_until(lambda: node.counters["force_pushes_refused"] == 1)
        assert node.counters["force_pushes"] == 0
    finally:
        setup.close()


def test_command_velocities_are_the_pd_velocity_targets(dyn):
    node, states, pubs, spin_until = dyn
    cmd = JointState()
    cmd.name = ["r_elbow", "r_shoulder_yaw"]
    cmd.position = [1.2, 0.3]
    cmd.velocity = [0.1, -0.2]
    pubs["command"].publish(cmd)
    index = [node.arm.names.index(n) for n in cmd.name]
    assert spin_until(lambda: node.counters["commands"] == 1)
    np.testing.assert_allclose(node.arm.target_velocities[index], [0.1, -0.2])
    np.testing.assert_allclose(node.arm.targets[index], [1.2, 0.3])
    # Without velocities the target velocity is 0 (a position-only command).
    cmd.velocity = []
    pubs["command"].publish(cmd)
    assert spin_until(lambda: node.counters["commands"] == 2)
    np.testing.assert_allclose(node.arm.target_velocities[index], 0.0)


@pytest.mark.parametrize("value, expected", [
    (0.0, [0.0] * 7), (0, [0.0] * 7), (25.5, [25.5] * 7), ([7.0], [7.0] * 7),
    ([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]),
])
def test_gain_parameters_take_one_number_or_one_per_joint(dyn, value, expected):
    node, _, _, _ = dyn
    for name in ("joint_stiffness", "joint_damping"):
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert result.successful, result.reason
        np.testing.assert_allclose(getattr(node.arm, name), expected)


@pytest.mark.parametrize("value, match", [
    ([1.0, 2.0], "one number or 7"), (-1.0, "out of range"), ([-1.0], ">= 0"),
    ([math.nan], "finite"),
    ("stiff", "double, an integer or an array"), (True, "double, an integer or an array"),
])
def test_bad_gain_parameters_are_refused_and_nothing_changes(dyn, value, match):
    node, _, _, _ = dyn
    before = node.arm.joint_stiffness.copy()
    result = node.set_parameters([Parameter("joint_stiffness", value=value)])[0]
    assert not result.successful and match in result.reason
    np.testing.assert_array_equal(node.arm.joint_stiffness, before)


def test_gravity_compensation_and_push_duration_apply_at_run_time(dyn):
    node, states, pubs, spin_until = dyn
    assert node.set_parameters([Parameter("push_duration", value=0.05)])[0].successful
    pubs["force"].publish(_wrench((30.0, 0.0, 0.0)))
    assert spin_until(lambda: node.counters["force_pushes"] == 1)
    assert node.arm._wrench_steps <= 50  # 0.05 s of 1 ms sub-steps
    before = KIN.forward(_chain(states[-1]))
    assert node.set_parameters([Parameter("joint_stiffness", value=0.0),
                                Parameter("gravity_compensation", value=False)])[0].successful
    assert not node.arm.gravity_compensation
    assert spin_until(lambda: before[2] - KIN.forward(_chain(states[-1]))[2] > 0.02, 5.0)


def test_diagnostics_report_the_dynamics_and_the_active_wrench(dyn):
    node, states, pubs, spin_until = dyn
    assert spin_until(lambda: _sim_diag(pubs["diagnostics"]) is not None, 3.0)
    values = _sim_diag(pubs["diagnostics"])
    assert values["mode"] == "dynamics" and values["gravity_compensation"] == "True"
    assert values["wrench_active"] == "False"
    assert values["joint_stiffness"] == str(default_gains("joint_stiffness"))
    node.set_parameters([Parameter("push_duration", value=5.0)])
    pubs["force"].publish(_wrench((10.0, -5.0, 2.0)))
    assert spin_until(lambda: (_sim_diag(pubs["diagnostics"]) or {}).get("wrench_active")
                      == "True", 3.0)
    assert _sim_diag(pubs["diagnostics"])["wrench_force"] == "[10.0, -5.0, 2.0]"


def test_the_simulation_waits_for_a_joint_states_subscriber():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = SimArmNode(context=context, parameter_overrides=[
        Parameter("joint_stiffness", value=0.0), Parameter("gravity_compensation", value=False)])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        start = node.arm.chain_positions
        for _ in range(30):  # timer callbacks run, with nobody listening
            executor.spin_once(timeout_sec=0.02)
        assert node.waiting and node.counters["steps"] == 0
        np.testing.assert_array_equal(node.arm.chain_positions, start)
        probe = rclpy.create_node("probe", context=context)
        probe.create_subscription(JointState, "/joint_states", lambda m: None, 10)
        executor.add_node(probe)
        assert spin_executor_until(executor, lambda: node.counters["steps"] > 5)
        assert not node.waiting  # and the unsupported arm falls from where it was
        assert np.abs(node.arm.chain_positions - start).max() > 0
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_gain_values_and_the_default_of_other_chains():
    joints = list(TORSO_JOINTS) + list(DEFAULT_ARM_JOINTS)
    np.testing.assert_allclose(gain_values("joint_stiffness", 3, joints), [3.0] * 10)
    with pytest.raises(ValueError, match="one number or 10"):
        gain_values("joint_stiffness", [1.0] * 7, joints)
    with pytest.raises(TypeError, match="a number or an array"):
        gain_values("joint_damping", "x", joints)
    # The declared default is the right arm's table, which any other chain gets per joint.
    assert default_gains("joint_stiffness") == [JOINT_DEFAULTS[j][1] for j in DEFAULT_ARM_JOINTS]
    with in_process_ros() as (context, add, _):
        node = add(SimArmNode(context=context, parameter_overrides=[
            Parameter("joints", value=joints)]))
        np.testing.assert_allclose(node.arm.joint_stiffness,
                                   [JOINT_DEFAULTS[j][1] for j in joints])
        np.testing.assert_allclose(node.arm.joint_damping, [JOINT_DEFAULTS[j][2] for j in joints])
