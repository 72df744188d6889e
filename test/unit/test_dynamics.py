"""DynamicArm: energy, gravity, holding, pushes by force, torque and joint limits, bad inputs, and
the ROS-free controller closing the loop on it."""
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from stable_ds_ros.robot.control import ArmController
from stable_ds_ros.robot.dynamics import MAX_FORCE, DynamicArm
from stable_ds_ros.robot.kinematics import ArmKinematics

CENTRAL = [-0.5, 1.25, 0.24, 1.32, 0.0, 0.0, 0.0]
"""A posture well inside the joint limits."""

FREE = dict(joint_stiffness=0.0, joint_damping=0.0, viscous_damping=0.0, coulomb_friction=0.0,
            gravity=False, gravity_compensation=False)
"""No joint loop, no friction, no gravity: a free rigid-body chain."""


@pytest.fixture(scope="module")
def kin():
    # As the sim arm node builds it: pushes solved without speed limit or posture pull.
    return ArmKinematics(velocity_limit=50.0, null_space_gain=0.0)


def central(kin):
    return dict(zip(kin.joints, CENTRAL))


def chain(arm, array):
    return array[arm._chain]


def set_velocity(arm, qdot):
    arm.velocities[arm._chain] = qdot


def test_reduced_model_places_the_hand_where_the_kinematics_does(kin):
    arm = DynamicArm(kin)
    rng = np.random.default_rng(0)
    frame = arm.model.getFrameId(kin.ee_frame)
    for _ in range(5):
        q = rng.uniform(kin.lower, kin.upper)
        q_model = np.empty(arm.model.nq)
        q_model[arm._perm] = q
        pin.framesForwardKinematics(arm.model, arm.data, q_model)
        assert np.allclose(arm.data.oMf[frame].translation, kin.forward(q), atol=1e-12)


@pytest.mark.parametrize("armature", [0.0, None])
def test_free_chain_conserves_kinetic_energy(kin, armature):
    arm = DynamicArm(kin, initial=central(kin), armature=armature, **FREE)
    set_velocity(arm, np.random.default_rng(1).uniform(-0.3, 0.3, kin.n))
    e0 = arm.kinetic_energy()
    if armature == 0.0:  # with no armature this is exactly Pinocchio's kinetic energy
        q, v = arm._state()
        assert e0 == pytest.approx(pin.computeKineticEnergy(arm.model, arm.data, q, v), rel=1e-12)
    energies = []
    for _ in range(30):
        arm.step(0.01)
        energies.append(arm.kinetic_energy())
    assert kin.within_limits(arm.chain_positions, tol=-1e-6), "a joint reached a limit"
    assert np.max(np.abs(np.array(energies) / e0 - 1.0)) < 1e-4  # measured: 1e-6 and 4e-6
    assert np.abs(chain(arm, arm.velocities)).max() > 0.05  # it kept moving


@pytest.mark.parametrize("damping", [dict(viscous_damping=0.2), dict(joint_damping=1.0),
                                     dict(coulomb_friction=0.05)])
def test_damping_and_friction_dissipate_energy(kin, damping):
    arm = DynamicArm(kin, initial=central(kin), **{**FREE, **damping})
    set_velocity(arm, np.random.default_rng(2).uniform(-0.3, 0.3, kin.n))
    energies = [arm.kinetic_energy()]
    for _ in range(30):
        arm.step(0.01)
        energies.append(arm.kinetic_energy())
    assert np.all(np.diff(energies) <= 1e-12)
    assert energies[-1] < 0.9 * energies[0]


def test_unsupported_arm_falls(kin):
    arm = DynamicArm(kin, joint_stiffness=0.0, gravity_compensation=False)
    start = arm.hand()
    drop = []
    for _ in range(200):
        arm.step(0.01)
        drop.append(start[2] - arm.hand()[2])
    assert max(drop) >= 0.05
    assert np.isfinite(arm.positions).all() and kin.within_limits(arm.chain_positions)


@pytest.mark.parametrize("initial", ["home", "central"])
def test_compensated_arm_holds_still_without_a_command(kin, initial):
    arm = DynamicArm(kin, initial=None if initial == "home" else central(kin))
    start = arm.hand()
    arm.command(kin.joints, arm.chain_positions)  # command where it is
    worst = 0.0
    for _ in range(300):
        arm.step(0.01)
        worst = max(worst, float(np.linalg.norm(arm.hand() - start)))
    assert worst <= 0.002
    # The motors carry the arm: efforts equal the gravity torques.
    q, _ = arm._state()
    gravity = pin.computeGeneralizedGravity(arm.model, arm.data, q)[arm._perm]
    assert np.allclose(chain(arm, arm.efforts), gravity, atol=1e-3)
    assert np.abs(gravity).max() > 0.5


def test_without_compensation_the_default_gains_sag_little(kin):
    arm = DynamicArm(kin, gravity_compensation=False)
    start = arm.hand()
    arm.step(3.0)
    sag = float(np.linalg.norm(arm.hand() - start))
    assert 0.0005 < sag < 0.02  # the spring alone: K^-1 g(q), a few mm at the hand


def test_push_along_x_first_moves_the_hand_along_x(kin):
    arm = DynamicArm(kin, initial=central(kin))
    start = arm.hand()
    assert arm.apply_wrench([40.0, 0.0, 0.0], duration=0.2) == 200
    path = []
    for _ in range(20):
        arm.step(0.01)
        path.append(arm.hand() - start)
    path = np.array(path)
    assert path[0, 0] > 0 and np.all(path[:20, 0] > 0)
    assert path[:, 0].max() >= 0.003
    assert not arm.wrench_active
    arm.step(3.0)  # the joint loop brings it back once the force is gone
    assert np.linalg.norm(arm.hand() - start) < 0.002


def test_wrench_torque_turns_the_hand_about_its_axis(kin):
    arm = DynamicArm(kin, initial=central(kin), **FREE)
    arm.apply_wrench([0.0, 0.0, 0.0], torque=[0.0, 0.0, 0.5], duration=0.01)
    arm.step(0.01)
    q, v = arm._state()
    J = pin.computeFrameJacobian(arm.model, arm.data, q, arm._ee, pin.LOCAL_WORLD_ALIGNED)
    assert (J @ v)[5] > 0  # angular velocity along +z, as the torque


@pytest.mark.parametrize("limit", [None, 1.0])
def test_torque_limits_are_never_exceeded(kin, limit):
    arm = DynamicArm(kin, initial=central(kin), torque_limit=limit,
                     joint_stiffness=[400, 400, 300, 300, 40, 40, 40])
    bound = arm.torque_limit
    assert limit is not None or np.array_equal(bound, arm.model.effortLimit[arm._perm])
    rng = np.random.default_rng(3)
    touched = np.zeros(kin.n, dtype=bool)
    for _ in range(6):
        arm.command(kin.joints, rng.uniform(kin.lower, kin.upper), rng.uniform(-3, 3, kin.n))
        arm.apply_wrench(rng.uniform(-60, 60, 3), rng.uniform(-2, 2, 3), duration=0.1)
        for _ in range(30):
            arm.step(0.01)
            effort = chain(arm, arm.efforts)
            assert np.all(np.abs(effort) <= bound + 1e-9), (effort, bound)
            touched |= np.abs(effort) >= bound - 1e-9
    assert touched.any(), "no motor ever saturated: the test would not test the limit"


def test_joint_limits_stop_the_joints_without_blowing_up(kin):
    arm = DynamicArm(kin, joint_stiffness=0.0, gravity_compensation=False)
    set_velocity(arm, np.where(np.arange(kin.n) % 2, 8.0, -8.0))
    arm.apply_wrench([100.0, -100.0, -100.0], duration=1.0)
    hits = np.zeros(kin.n, dtype=bool)
    for _ in range(150):
        arm.step(0.01)
        q = arm.chain_positions
        assert np.isfinite(arm.positions).all() and np.isfinite(arm.velocities).all()
        assert kin.within_limits(q)
        hits |= (q <= kin.lower) | (q >= kin.upper)
    assert hits.sum() >= 2


def test_tracks_a_moving_target_with_its_velocity(kin):
    arm = DynamicArm(kin, initial=central(kin))
    q0 = arm.chain_positions
    rate = np.array([0.3, -0.3, 0.3, 0.3, 0.0, 0.0, 0.0])
    worst = 0.0
    for k in range(1, 101):
        arm.command(kin.joints, q0 + rate * 0.01 * k, rate)
        arm.step(0.01)
        if k > 20:
            worst = max(worst, float(np.abs(arm.chain_positions - (q0 + rate * 0.01 * k)).max()))
    assert worst < 0.01  # rad: with the velocity feed-forward only friction is left to lag on


def test_configure_switches_the_joint_loop_at_run_time(kin):
    arm = DynamicArm(kin)
    start = arm.hand()
    with pytest.raises(ValueError, match="joint_damping must be finite and >= 0"):
        arm.configure(joint_stiffness=0.0, joint_damping=-1.0)
    with pytest.raises(TypeError, match="unknown parameters"):
        arm.configure(stiffness=0.0)
    arm.step(1.0)
    assert np.linalg.norm(arm.hand() - start) < 1e-6  # the refused change left the gains alone
    arm.configure(joint_stiffness=0.0)
    arm.gravity_compensation = False
    assert not arm.joint_stiffness.any() and arm.joint_damping[0] == 5.0
    arm.step(2.0)
    assert start[2] - arm.hand()[2] >= 0.05


def test_sub_steps_are_one_millisecond(kin):
    a, b = DynamicArm(kin), DynamicArm(kin, joint_stiffness=0.0)
    c = DynamicArm(kin, joint_stiffness=0.0)
    b.step(0.05)
    for _ in range(50):
        c.step(0.001)
    # Exact: both run the same 1 ms sub-step on the same states the same number of times (the
    # count is Python float arithmetic, IEEE-rounded alike on every machine).
    assert np.array_equal(b.positions, c.positions)
    assert not np.array_equal(a.positions, b.positions)
    # Periods that are not whole milliseconds add up: 40 x 2.5 ms = 100 sub-steps.
    d = DynamicArm(kin, joint_stiffness=0.0)
    for _ in range(40):
        d.step(0.0025)
    b.step(0.05)
    assert np.array_equal(b.positions, d.positions)


def test_push_and_offset_move_and_stop_the_chain(kin):
    arm = DynamicArm(kin, initial=central(kin))
    start = arm.hand()
    moved = arm.push([0.02, 0.0, 0.0])
    assert np.linalg.norm(arm.hand() - start - moved) < 1e-9 and moved[0] > 0.015
    assert not chain(arm, arm.velocities).any()
    arm.step(1.0)
    assert np.linalg.norm(arm.hand() - (start + moved)) < 0.002  # targets moved with it
    arm.offset(["r_elbow"], [0.1])
    assert arm.targets[arm._index["r_elbow"]] == arm.positions[arm._index["r_elbow"]]


def test_joints_outside_the_chain_follow_their_targets(kin):
    arm = DynamicArm(kin)
    i = arm._index["l_elbow"]
    arm.command(["l_elbow"], [1.0])
    arm.step(1.0)
    assert arm.positions[i] == pytest.approx(1.0, abs=1e-3) and arm.efforts[i] == 0.0


def test_command_velocity_handling(kin):
    arm = DynamicArm(kin)
    arm.command(["r_elbow", "r_shoulder_yaw"], [1.0, math.nan], [math.inf, 0.5])
    assert arm.target_velocities[arm._index["r_elbow"]] == 0.0
    assert arm.target_velocities[arm._index["r_shoulder_yaw"]] == 0.0  # position dropped
    with pytest.raises(ValueError, match="velocities"):
        arm.command(["r_elbow"], [1.0], [0.1, 0.2])


@pytest.mark.parametrize("kwargs, match", [
    (dict(force=[math.nan, 0, 0]), "force must be finite"),
    (dict(force=[1.0, 2.0]), r"force must have shape \(3,\)"),
    (dict(force=[0, 0, 1], torque=[0, math.inf, 0]), "torque must be finite"),
    (dict(force=[0, 0, 1], torque=np.zeros((3, 1))), "torque must have shape"),
    (dict(force=[MAX_FORCE + 1, 0, 0]), "force must be at most"),
    (dict(force=[0, 0, 1], torque=[0, 0, 100]), "torque must be at most"),
    (dict(force=[0, 0, 1], duration=0.0), "duration"),
    (dict(force=[0, 0, 1], duration=math.nan), "duration"),
])
def test_bad_wrenches_are_refused(kin, kwargs, match):
    arm = DynamicArm(kin)
    with pytest.raises(ValueError, match=match):
        arm.apply_wrench(**kwargs)
    assert not arm.wrench_active


@pytest.mark.parametrize("kwargs, match", [
    (dict(joint_stiffness=-1.0), "joint_stiffness must be finite and >= 0"),
    (dict(joint_damping=[1.0, 2.0]), r"joint_damping must be a scalar or have shape \(7,\)"),
    (dict(viscous_damping=math.nan), "viscous_damping must be finite"),
    (dict(coulomb_friction=-0.1), "coulomb_friction"),
    (dict(armature=[-1] * 7), "armature"),
    (dict(torque_limit=0.0), "torque_limit must be > 0"),
    (dict(friction_velocity=0.0), "friction_velocity"),
])
def test_bad_parameters_are_refused(kin, kwargs, match):
    with pytest.raises(ValueError, match=match):
        DynamicArm(kin, **kwargs)


def test_bad_parameter_types_and_steps_are_refused(kin):
    with pytest.raises(TypeError, match="gravity_compensation"):
        DynamicArm(kin, gravity_compensation="yes")
    with pytest.raises(TypeError, match="joint_stiffness"):
        DynamicArm(kin, joint_stiffness=True)
    with pytest.raises(ValueError, match="dt"):
        DynamicArm(kin).step(-0.01)
    neck = ArmKinematics(joints=["neck_pitch", "neck_roll"], ee_frame="head")
    with pytest.raises(ValueError, match="bandwidth"):
        DynamicArm(neck, bandwidth=0.0)  # no table for the neck: its gains come from inertia
    with pytest.raises(ValueError, match="base_frame"):
        DynamicArm(ArmKinematics(joints=["torso_pitch", "r_shoulder_pitch"], base_frame="chest"))


@pytest.fixture(scope="module")
def bag_model():
    from stable_ds_ros.bags import BagReader
    from stable_ds_ros.demos import extract_demonstrations
    from stable_ds_ros.learning import LearnerConfig, learn

    bag = Path(__file__).resolve().parents[2] / "bags" / "icub_kinesthetic"
    model = learn(extract_demonstrations([bag]), candidate="quadratic",
                  config=LearnerConfig(n_candidates=5000), seed=0)
    _, first, _ = next(iter(BagReader(bag).messages(["/joint_states"])))
    return model, dict(zip(first.name, first.position))


def test_controller_reaches_the_target_and_recovers_from_a_push(kin, bag_model):
    model, initial = bag_model
    control_kin = ArmKinematics()
    ctrl = ArmController(control_kin, model)
    arm = DynamicArm(kin, initial=initial)
    dt = 1.0 / ctrl.config.rate

    def run(seconds, t0):
        distances = []
        for k in range(int(round(seconds / dt))):
            now = t0 + k * dt
            ctrl.update_state(arm.names, arm.positions, now)
            out = ctrl.step(now)
            if out.command:
                arm.command(control_kin.joints, out.q_target, out.qdot)
            arm.step(dt)
            distances.append(float(np.linalg.norm(arm.hand() - model.target)))
        return np.array(distances)

    reach = run(10.0, 0.0)
    assert reach[0] > 0.15 and reach[-1] < 0.005
    arm.apply_wrench([40.0, 0.0, 0.0], duration=0.2)
    after = run(15.0, 10.0)
    assert after.max() >= 0.01, "the push did not move the converged hand by 1 cm"
    assert after[-1] < 0.005
    assert np.all(after[-100:] < 0.005)  # back and staying there
