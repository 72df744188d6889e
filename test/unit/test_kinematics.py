"""ArmKinematics: URDF limits, Jacobian vs finite differences, DLS tracking, limits, null space."""
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from stable_ds_ros.robot import DEFAULT_ARM_JOINTS, TORSO_JOINTS, ArmKinematics, icub_urdf_path


@pytest.fixture(scope="module")
def arm():
    return ArmKinematics()


@pytest.fixture(scope="module")
def torso_arm():
    # Base frame on the chest, which the torso joints move: exercises the relative Jacobian.
    return ArmKinematics(joints=TORSO_JOINTS + DEFAULT_ARM_JOINTS, base_frame="chest")


def _random_q(kin, rng, margin=0.0):
    span = kin.upper - kin.lower
    return rng.uniform(kin.lower + margin * span, kin.upper - margin * span)


def test_urdf_is_found_and_limits_match_the_file(arm):
    path = icub_urdf_path()
    assert path.name == "icub.urdf" and path.is_file()
    limits = {
        j.get("name"): (float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
        for j in ET.parse(path).getroot().iter("joint")
        if j.find("limit") is not None
    }
    assert arm.joints == DEFAULT_ARM_JOINTS
    np.testing.assert_allclose(arm.lower, [limits[j][0] for j in arm.joints])
    np.testing.assert_allclose(arm.upper, [limits[j][1] for j in arm.joints])
    assert "l_knee" in arm.model_joint_names and len(arm.model_joint_names) == 32


@pytest.mark.parametrize("which", ["arm", "torso_arm"])
def test_jacobian_equals_finite_differences(which, request):
    kin = request.getfixturevalue(which)
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(20):
        q = _random_q(kin, rng)
        J6 = kin.jacobian6(q)
        np.testing.assert_array_equal(kin.jacobian(q), J6[:3])  # rows of it: a copy, exact
        for i in range(kin.n):
            dq = np.zeros(kin.n)
            dq[i] = h
            R_p, p_p = kin.pose(q + dq)
            R_m, p_m = kin.pose(q - dq)
            lin = (p_p - p_m) / (2 * h)
            # Angular rows: rotation increment expressed in base axes, dR = exp([w] dt) R.
            ang = pin.log3(R_p @ R_m.T) / (2 * h)
            assert np.max(np.abs(J6[:3, i] - lin)) <= 1e-6
            assert np.max(np.abs(J6[3:, i] - ang)) <= 1e-6


def test_locked_joints_move_the_hand():
    moved = ArmKinematics(locked={"torso_pitch": 0.3})
    default = ArmKinematics()
    q = default.home()
    assert np.linalg.norm(moved.forward(q) - default.forward(q)) > 0.01
    assert moved.model_positions["torso_pitch"] == pytest.approx(0.3)


def test_dls_tracks_task_velocity_away_from_singularities(arm):
    rng = np.random.default_rng(2)
    dt, checked = 0.002, 0
    while checked < 200:
        q = _random_q(arm, rng, margin=0.15)
        if arm.manipulability(q) < 2 * arm.manipulability_threshold:
            continue
        v = rng.normal(size=3)
        v *= 0.03 / np.linalg.norm(v)
        res = arm.ik_velocity(q, v, dt)
        if res.saturated.any():
            continue  # a velocity bound bites: tracking is not expected to be exact
        assert not res.near_singularity and res.damping == 0.0
        achieved = arm.jacobian(q) @ res.qdot
        assert np.linalg.norm(achieved - v) <= 0.02 * np.linalg.norm(v)
        # The realised displacement agrees too (first order in dt).
        step = arm.forward(res.q_next) - arm.forward(q)
        assert np.linalg.norm(step - v * dt) <= 0.02 * np.linalg.norm(v * dt)
        checked += 1


def test_straight_line_is_tracked_over_many_steps(arm):
    q = arm.home()
    p0 = arm.forward(q)
    v = np.array([-0.02, 0.01, 0.03])
    dt, steps = 0.005, 100
    for _ in range(steps):
        q = arm.ik_step(q, v, dt)
    travel = v * dt * steps
    assert np.linalg.norm(arm.forward(q) - p0 - travel) <= 0.02 * np.linalg.norm(travel)


def test_damping_grows_near_singularities(arm):
    w0 = arm.manipulability_threshold
    ws = np.linspace(0.0, 2 * w0, 50)
    lam = np.array([arm.damping(w) for w in ws])
    assert lam[0] == pytest.approx(arm.max_damping**2)
    assert np.all(np.diff(lam) <= 0) and np.all(lam[ws >= w0] == 0.0)
    # A near-singular posture: the elbow almost straight, the arm along one direction.
    rng = np.random.default_rng(3)
    qs = [_random_q(arm, rng) for _ in range(3000)]
    q = min(qs, key=arm.manipulability)
    res = arm.ik_velocity(q, np.array([0.05, 0.05, 0.05]), 0.01)
    assert res.near_singularity and res.damping > 0.0
    assert np.all(np.abs(res.qdot) <= arm.velocity_limit + 1e-12)
    assert np.all(np.isfinite(res.qdot))


def test_ten_thousand_random_steps_stay_within_limits(arm):
    rng = np.random.default_rng(4)
    q = arm.home()
    for k in range(10_000):
        if k % 100 == 0:
            # Restart at a random point, sometimes exactly on a bound or outside it.
            q = _random_q(arm, rng)
            edge = rng.integers(arm.n)
            q[edge] = rng.choice([arm.lower[edge], arm.upper[edge], arm.upper[edge] + 0.2])
        v = rng.normal(size=3) * rng.choice([0.01, 0.3, 3.0])
        dt = float(rng.uniform(1e-3, 0.2))
        res = arm.ik_velocity(q, v, dt)
        assert np.all(res.q_next >= arm.lower) and np.all(res.q_next <= arm.upper)
        assert np.all(np.abs(res.qdot) <= arm.velocity_limit + 1e-12)
        q = res.q_next


def test_null_space_pulls_to_rest_without_moving_the_hand(arm):
    q = arm.rest + np.array([0.2, 0.2, 0.3, -0.2, 0.3, 0.0, 0.0])
    p0 = arm.forward(q)
    start = np.linalg.norm(q - arm.rest)
    for _ in range(100):
        q = arm.ik_step(q, np.zeros(3), 0.01)
    assert np.linalg.norm(q - arm.rest) < 0.8 * start
    assert np.linalg.norm(arm.forward(q) - p0) < 1e-3


def test_orientation_hold_keeps_the_hand_rotation(arm):
    q0 = arm.home() + np.array([0.0, 0.0, 0.0, 0.0, 0.2, -0.2, 0.1])
    R0, _ = arm.pose(q0)
    v = np.array([0.0, 0.02, 0.02])
    q_free, q_hold = q0.copy(), q0.copy()
    for _ in range(100):
        q_free = arm.ik_step(q_free, v, 0.01)
        q_hold = arm.ik_step(q_hold, v, 0.01, orientation=R0)
    err_free = np.linalg.norm(pin.log3(arm.pose(q_free)[0] @ R0.T))
    err_hold = np.linalg.norm(pin.log3(arm.pose(q_hold)[0] @ R0.T))
    assert err_hold < 0.02 < err_free
    assert np.linalg.norm(arm.forward(q_hold) - arm.forward(q0) - v) < 0.002


def test_velocity_limit_parameter(arm):
    kin = ArmKinematics(velocity_limit=0.2)
    res = kin.ik_velocity(kin.home(), np.array([0.3, 0.0, 0.0]), 0.01)
    assert np.max(np.abs(res.qdot)) == pytest.approx(0.2)
    kin.velocity_limit = np.linspace(0.1, 0.7, 7)
    np.testing.assert_allclose(kin.velocity_limit, np.linspace(0.1, 0.7, 7))


def test_select_maps_any_joint_order(arm):
    names = ["l_knee", *reversed(arm.joints)]
    positions = [9.0, *range(arm.n, 0, -1)]
    np.testing.assert_array_equal(arm.select(names, positions), np.arange(1, arm.n + 1))
    with pytest.raises(ValueError, match="lacks joints.*r_elbow"):
        arm.select(["r_shoulder_pitch"], [0.0])
    with pytest.raises(ValueError, match="equal length"):
        arm.select(["a", "b"], [0.0])


def test_bad_inputs_raise(arm, tmp_path):
    q = arm.home()
    with pytest.raises(ValueError, match=r"q must have shape \(7,\), got \(6,\)"):
        arm.forward(q[:6])
    with pytest.raises(ValueError, match="q must be finite"):
        arm.jacobian(np.full(7, np.nan))
    with pytest.raises(ValueError, match=r"v_task must have shape \(3,\)"):
        arm.ik_step(q, np.zeros(2), 0.01)
    with pytest.raises(ValueError, match="v_task must be finite"):
        arm.ik_step(q, np.array([0.0, np.inf, 0.0]), 0.01)
    with pytest.raises(ValueError, match="dt must be a finite number > 0"):
        arm.ik_step(q, np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="orientation must be"):
        arm.ik_step(q, np.zeros(3), 0.01, orientation=np.eye(2))
    with pytest.raises(ValueError, match="velocity_limit must be finite and > 0"):
        arm.velocity_limit = -1.0
    with pytest.raises(ValueError, match=r"velocity_limit must be a scalar or have shape \(7,\)"):
        ArmKinematics(velocity_limit=[1.0, 2.0])
    with pytest.raises(ValueError, match="joints: 'r_elbowz' is not a joint"):
        ArmKinematics(joints=["r_elbowz"])
    with pytest.raises(ValueError, match="ee_frame: 'r_paw' is not a frame"):
        ArmKinematics(ee_frame="r_paw")
    with pytest.raises(ValueError, match="locked: unknown joints"):
        ArmKinematics(locked={"tail": 0.0})
    with pytest.raises(FileNotFoundError, match="urdf_path"):
        ArmKinematics(urdf_path=tmp_path / "missing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name=")
    with pytest.raises(ValueError, match="could not parse"):
        ArmKinematics(urdf_path=bad)
