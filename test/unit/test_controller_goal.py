"""ArmController (ROS-free): moving the goal, refusing goals, and where the guarantee holds."""
import math

import numpy as np
import pytest

from stable_ds_ros.learning import Demonstration, LearnerConfig, learn
from stable_ds_ros.learning.certify import certify
from stable_ds_ros.robot import ArmKinematics, SimulatedArm
from stable_ds_ros.robot.control import ArmController, ControllerConfig, State
from stable_ds_ros.robot.goal import (
    INSIDE_CERTIFIED,
    INSIDE_OMEGA,
    OUTSIDE,
    Guarantee,
    reach_error,
)
from stable_ds_ros.robot.prediction import PathPredictor

from support.reaching import TARGET, TARGET_POSTURE
from support.stand_ins import LinearDS, step_together


def straight_demos(target, gain=1.5):
    """Four exponential approaches from the corners of a tetrahedron (4 cm) to ``target``."""
    t = np.linspace(0.0, 4.0, 120)
    demos = []
    for corner in np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * 0.04:
        P = corner[None, :] * np.exp(-gain * t)[:, None]
        demos.append(Demonstration(t, target + P, -gain * P))
    return demos


@pytest.fixture(scope="module")
def model():
    """A learned field around the hand position of TARGET_POSTURE, its certificate proven."""
    fitted = learn(straight_demos(TARGET), candidate="quadratic",
                   config=LearnerConfig(n_hidden=20, n_candidates=5000), seed=0)
    cert = certify(fitted, max_seconds=30)
    assert cert.proven and cert.level > 0, cert.summary()
    return fitted.with_report(fitted.report.with_changes(certificate=cert))


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics(rest=TARGET_POSTURE)


def _sim(kin):
    return SimulatedArm(kin, initial=dict(zip(kin.joints, TARGET_POSTURE)))


def _hand_error(sim, goal):
    return float(np.linalg.norm(sim.hand() - goal))


def test_goal_moves_the_attractor_and_the_learned_target_restores_it(model, kin):
    learned = model.target.copy()
    ctrl = ArmController(kin, model)
    sim = _sim(kin)
    step_together(ctrl, sim, 1.0)
    assert _hand_error(sim, learned) < 0.005
    goal = learned + np.array([0.03, -0.02, 0.01])  # 3.7 cm away
    np.testing.assert_array_equal(ctrl.set_goal(goal, now=1.0), goal)
    np.testing.assert_array_equal(ctrl.target, goal)
    assert ctrl.learned is model and ctrl.model is not model
    np.testing.assert_array_equal(model.target, learned)  # the learned model is untouched
    outs = step_together(ctrl, sim, 10.0, t0=1.0)
    assert _hand_error(sim, goal) < 0.005 and outs[-1].status == State.CONVERGED
    assert outs[-1].distance == pytest.approx(_hand_error(sim, goal), abs=1e-3)
    np.testing.assert_array_equal(ctrl.set_goal(learned, now=11.0), learned)
    assert ctrl.model is model  # the learned field itself, not a translation by zero
    step_together(ctrl, sim, 10.0, t0=11.0)
    assert _hand_error(sim, learned) < 0.005


def test_refused_goals_name_the_reason_and_keep_the_current_goal(model, kin):
    ctrl = ArmController(kin, model, ControllerConfig(max_goal_shift=0.1))
    goal = model.target + np.array([0.0, 0.03, 0.0])
    ctrl.set_goal(goal)
    active = ctrl.model
    bad = {
        "max_goal_shift is 0.1 m": model.target + np.array([0.0, 0.0, 0.2]),
        "goal must be finite": [math.nan, 0.0, 0.0],
        "goal must be finite ": [math.inf, 0.0, 0.0],
        r"goal must have shape \(3,\)": [0.1, 0.2],
    }
    for reason, point in bad.items():
        with pytest.raises(ValueError, match=reason.strip()):
            ctrl.set_goal(point)
        assert ctrl.model is active
        np.testing.assert_array_equal(ctrl.target, goal)
    far = ArmController(kin, model, ControllerConfig(max_goal_shift=1.0))
    with pytest.raises(ValueError, match="outside the arm's reach"):
        far.set_goal(model.target + np.array([0.0, -0.8, 0.0]))
    assert far.model is model
    fixed = ArmController(kin, model, ControllerConfig(max_goal_shift=0.0))
    fixed.set_goal(model.target)  # x* itself is always allowed
    with pytest.raises(ValueError, match="max_goal_shift is 0 m"):
        fixed.set_goal(model.target + 1e-3)


def test_a_model_without_translated_cannot_move_but_restores(kin):
    field = LinearDS(TARGET)
    ctrl = ArmController(kin, field)
    with pytest.raises(ValueError, match="cannot be moved"):
        ctrl.set_goal(TARGET + 0.01)
    ctrl.set_goal(TARGET)
    assert ctrl.model is field
    # Without a region the whole space counts as Omega.
    assert Guarantee.of(field).classify(field, TARGET + 10.0) == INSIDE_OMEGA


def test_reach_check_accepts_nearby_postures_and_refuses_beyond_the_arm(kin):
    rng = np.random.default_rng(11)
    start = np.array(TARGET_POSTURE)
    for _ in range(10):
        q = kin.clip(start + rng.uniform(-0.3, 0.3, size=kin.n))
        assert reach_error(kin, start, kin.forward(q), 1e-3) <= 1e-3
    for direction in np.eye(3):
        assert reach_error(kin, start, TARGET + 0.8 * direction, 1e-3) > 0.1


def test_a_goal_move_while_enabled_blends_in(model, kin):
    ctrl = ArmController(kin, model, ControllerConfig(enable_ramp=0.2))
    sim = _sim(kin)
    step_together(ctrl, sim, 1.0)
    ctrl.set_goal(model.target + np.array([-0.03, 0.0, 0.02]), now=1.0)
    outs = step_together(ctrl, sim, 0.6, t0=1.0)
    speeds = np.array([np.linalg.norm(o.velocity) for o in outs])
    steps = np.linalg.norm(np.diff([o.velocity for o in outs], axis=0), axis=1)
    assert speeds.max() > 0.02  # the moved field does drive the hand
    assert speeds[0] < 0.05 * speeds.max() and steps.max() < 0.15 * speeds.max()


def test_regions_follow_omega_and_the_certified_sublevel_set(model, kin):
    ctrl = ArmController(kin, model, ControllerConfig(outside_speed=0.03))
    sim = _sim(kin)
    assert step_together(ctrl, sim, 0.2)[-1].region == INSIDE_CERTIFIED
    # Omega spans 4.4 cm either side of x*: with the goal 6 cm away the hand is outside.
    goal = model.target + np.array([0.06, 0.0, 0.0])
    ctrl.set_goal(goal, now=0.2)
    moved, level = ctrl.model, model.report.certificate.level
    outs = step_together(ctrl, sim, 12.0, t0=0.2)
    regions = [o.region for o in outs]
    assert regions[0] == OUTSIDE and regions[-1] == INSIDE_CERTIFIED
    assert _hand_error(sim, goal) < 0.005
    for o in outs:  # the classification is Omega and {L < level} of the moved model
        inside = np.all(o.position >= moved.region[0]) and np.all(o.position <= moved.region[1])
        expected = (OUTSIDE if not inside else INSIDE_CERTIFIED
                    if moved.lyapunov(o.position)[0] < level else INSIDE_OMEGA)
        assert o.region == expected
    # Outside: straight to the goal at no more than outside_speed, never the field.
    outside = [o for o in outs if o.region == OUTSIDE]
    assert len(outside) > 20
    for o in outside:
        speed = np.linalg.norm(o.velocity)
        assert speed <= 0.03 + 1e-12
        if speed > 1e-6:
            to_goal = (goal - o.position) / np.linalg.norm(goal - o.position)
            assert o.velocity @ to_goal / speed > 0.999
    assert max(np.linalg.norm(o.velocity) for o in outside) > 0.025
    # Entering Omega the command blends into the field: no jump.
    v = np.array([o.velocity for o in outs])
    assert np.linalg.norm(np.diff(v, axis=0), axis=1).max() < 0.01


def test_predicted_path_outside_omega_is_the_straight_approach(model, kin):
    ctrl = ArmController(kin, model)
    goal = model.target + np.array([0.0, 0.05, 0.0])
    ctrl.set_goal(goal)
    start = goal + np.array([0.0, -0.1, 0.0])
    assert ctrl.guarantee.classify(ctrl.model, start) == OUTSIDE
    predictor = PathPredictor(ctrl, horizon=0.5, dt=0.05)
    predictor.restart(start)
    predictor.advance(predictor.steps)
    path = predictor.path
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    np.testing.assert_allclose(steps, 0.03 * 0.05, rtol=1e-9)
    np.testing.assert_allclose(path[:, [0, 2]], np.repeat(start[None, [0, 2]], len(path), 0),
                               atol=1e-12)


def test_disabled_steps_report_the_region_and_a_new_model_resets_the_goal(model, kin):
    ctrl = ArmController(kin, model, enabled=False)
    sim = _sim(kin)
    out = step_together(ctrl, sim, 0.05)[-1]
    assert out.status == State.DISABLED and out.region == INSIDE_CERTIFIED
    ctrl.set_goal(model.target + np.array([0.06, 0.0, 0.0]))
    assert step_together(ctrl, sim, 0.05)[-1].region == OUTSIDE
    other = model.translated(model.target + 0.01)
    ctrl.set_model(other)
    assert ctrl.learned is other and ctrl.model is other
    np.testing.assert_array_equal(ctrl.target, other.target)


def test_goal_config_validation():
    with pytest.raises(ValueError, match=r"max_goal_shift must be in \[0.0, 1.0\], got -0.1"):
        ControllerConfig(max_goal_shift=-0.1)
    with pytest.raises(ValueError, match=r"outside_speed must be in \[0.001, 1.0\], got 0.0"):
        ControllerConfig(outside_speed=0.0)
    with pytest.raises(TypeError, match="outside_speed must be a number"):
        ControllerConfig(outside_speed="slow")


def test_a_goal_set_while_halted_blends_in_from_rest(model, kin):
    ctrl = ArmController(kin, model, ControllerConfig(enable_ramp=0.2, state_timeout=0.1))
    sim = _sim(kin)
    step_together(ctrl, sim, 0.5)
    ctrl.set_goal(model.target + np.array([0.0, 0.03, 0.0]), now=0.5)
    step_together(ctrl, sim, 0.1, t0=0.5)  # moving toward the new goal
    assert ctrl.step(1.0).status == State.HALT_STALE_STATE  # no state since 0.59 s
    ctrl.set_goal(model.target + np.array([0.0, -0.03, 0.0]), now=1.0)
    outs = step_together(ctrl, sim, 0.4, t0=1.0)
    speeds = np.array([np.linalg.norm(o.velocity) for o in outs])
    assert speeds.max() > 0.02 and speeds[0] < 0.1 * speeds.max()
