"""Simulated arm node in-process: /joint_states of every joint, commands, push and offset topics."""
from functools import partial

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from stable_ds_ros.nodes.sim_arm import SimArmNode
from stable_ds_ros.robot import ArmKinematics
from rostools import spin_until as spin_executor_until

pytestmark = pytest.mark.timeout(60)
KIN = ArmKinematics()
START = [-0.5, 1.25, 0.24, 1.32, 0.1, -0.1, 0.05]


@pytest.fixture()
def sim():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = SimArmNode(context=context, parameter_overrides=[
        Parameter("initial_joints", value=list(KIN.joints) + ["torso_pitch"]),
        Parameter("initial_positions", value=START + [0.2]),
    ])
    probe = rclpy.create_node("probe", context=context)
    states = []
    probe.create_subscription(JointState, "/joint_states", states.append, 50)
    pubs = {
        "command": probe.create_publisher(JointState, "/stable_ds_controller/joint_command", 10),
        "push": probe.create_publisher(Vector3Stamped, "/stable_ds_sim_arm/push", 10),
        "offset": probe.create_publisher(JointState, "/stable_ds_sim_arm/joint_offset", 10),
    }
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(probe)

    spin_until = partial(spin_executor_until, executor)

    # Wait until the probe is matched with the node's subscriptions before publishing.
    assert spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()) and states)
    yield node, states, pubs, spin_until
    executor.shutdown()
    probe.destroy_node()
    node.destroy_node()
    rclpy.shutdown(context=context)


def _chain(msg):
    return KIN.select(msg.name, msg.position)


def test_publishes_every_joint_from_the_initial_configuration(sim):
    node, states, _, _ = sim
    msg = states[0]
    assert len(msg.name) == 32 and set(KIN.joints) <= set(msg.name)
    np.testing.assert_allclose(_chain(msg), START, atol=1e-12)
    assert msg.position[list(msg.name).index("torso_pitch")] == pytest.approx(0.2)
    assert len(msg.velocity) == 32


def test_follows_commands_with_a_lag_inside_limits(sim):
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
    moved = lambda: np.linalg.norm(KIN.forward(_chain(states[-1])) - before - [0.02, -0.01, 0.015]) < 1e-3  # noqa: E731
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
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(ValueError, match=r"initial_joints \(7\) and initial_positions \(2\)"):
            SimArmNode(context=context, parameter_overrides=[Parameter("initial_positions", value=[0.0, 1.0])])
    finally:
        rclpy.shutdown(context=context)
