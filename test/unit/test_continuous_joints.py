"""Continuous joints (the Kinova Jaco's 1, 4 and 6): angles in and out, no clipping, no jumps.

Properties on seeded random postures: a wrapped angle maps to the same hand (angles in), is
unwrapped to the whole turn nearest a reference, and is never clipped; the control step, fed
joint states whose continuous angles wrap at +-pi while the arm turns through many revolutions,
sees a measurement and sends targets without a 2 pi jump.
"""
import numpy as np
import pytest

from stable_ds_ros.robot.control import ArmController, ControllerConfig

from support.arms import description


class Reaching:
    """A field pulling the hand toward ``target`` (enough for the control step)."""

    def __init__(self, target):
        self.target = np.asarray(target, dtype=float)

    def velocity(self, X):
        return 0.5 * (self.target - np.asarray(X))


@pytest.fixture(scope="module")
def kin():
    return description("kinova").kinematics()


def _wrap(q, mask):
    return np.where(mask, np.angle(np.exp(1j * q)), q)


def test_the_jaco_has_three_unbounded_joints(kin):
    assert kin.unbounded.tolist() == [True, False, False, True, False, True]
    assert np.isinf(kin.lower[kin.unbounded]).all() and np.isinf(kin.upper[kin.unbounded]).all()
    assert np.isfinite(kin.lower[~kin.unbounded]).all()


def test_wrapped_angles_give_the_same_hand_and_unwrap_to_the_nearest_turn(kin):
    rng = np.random.default_rng(3)
    mask = kin.unbounded
    for _ in range(200):
        q = kin.clip(rng.uniform(kin.lower.clip(-20, None), kin.upper.clip(None, 20)))
        wrapped = _wrap(q, mask)
        assert np.allclose(kin.forward(wrapped), kin.forward(q), atol=1e-9)
        reference = q + np.where(mask, rng.uniform(-3.0, 3.0, kin.n), 0.0)
        unwrapped = kin.unwrap(wrapped, reference)
        assert np.allclose(unwrapped, q, atol=1e-9)
        assert np.array_equal(kin.clip(q)[mask], q[mask])  # never clipped


def test_ik_turns_a_continuous_joint_past_pi_without_stopping():
    kin = description("kinova").kinematics(null_space_gain=0.0)
    q = kin.rest.copy()
    q[0] = np.pi - 1e-3
    J = kin.jacobian(q)
    v = 0.05 * J[:, 0] / np.linalg.norm(J[:, 0])  # the hand along the base joint's motion
    result = kin.ik_velocity(q, v, 0.5)
    assert result.qdot[0] > 0.01 and not result.at_joint_limit
    assert result.q_next[0] == pytest.approx(q[0] + 0.5 * result.qdot[0]) and \
        result.q_next[0] > np.pi


def test_the_control_step_sees_no_jump_when_reported_angles_wrap(kin):
    rng = np.random.default_rng(7)
    dt = 0.01
    t = np.arange(0.0, 40.0, dt)
    true = np.tile(kin.rest, (t.size, 1))
    # The continuous joints turn through several revolutions, one of them back and forth.
    true[:, 0] += 1.3 * t
    true[:, 3] += 2.0 * np.sin(0.4 * t) + 0.3 * t
    true[:, 5] -= 0.9 * t
    reported = _wrap(true, kin.unbounded)
    assert (np.abs(np.diff(reported, axis=0)) > np.pi).any(axis=0)[kin.unbounded].all()
    model = Reaching(kin.forward(kin.rest) + rng.normal(0.0, 0.02, 3))
    ctl = ArmController(kin, model, ControllerConfig(rate=1.0 / dt), enabled=True)
    measured, targets = [], []
    names = list(kin.joints)
    for k in range(t.size):
        assert ctl.update_state(names, reported[k].tolist(), t[k])
        out = ctl.step(t[k])
        measured.append(ctl.q_meas.copy())
        if out.command:
            targets.append(out.q_target.copy())
    measured, targets = np.array(measured), np.array(targets)
    assert np.allclose(measured, true, atol=1e-9)  # the whole turns come back
    assert len(targets) > t.size // 2
    assert np.abs(np.diff(targets, axis=0)).max() < 0.5  # re-anchoring, never 2 pi
