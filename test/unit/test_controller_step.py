"""ArmController (ROS-free step) and SimulatedArm: convergence, safety, limits, model swaps."""
import math
import re

import numpy as np
import pytest

from stable_ds_ros.robot import ArmKinematics
from stable_ds_ros.robot.control import ArmController, ControllerConfig, State, check_model
from stable_ds_ros.robot.prediction import PathPredictor
from stable_ds_ros.robot.sim import SimulatedArm

from support.stand_ins import LinearDS, step_together


class NaNDS(LinearDS):
    def velocity(self, X):
        return np.full_like(np.atleast_2d(X), np.nan)


# A posture well inside the joint limits: boxes around its hand position are mostly reachable.
CENTRAL = dict(zip(ArmKinematics().joints, [-0.5, 1.25, 0.24, 1.32, 0.0, 0.0, 0.0]))


@pytest.fixture(scope="module")
def central_kin():
    return ArmKinematics(rest=list(CENTRAL.values()))


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics()


@pytest.fixture(scope="module")
def push_kin():
    return ArmKinematics(velocity_limit=50.0, null_space_gain=0.0)


def test_no_command_before_a_state(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home())))
    out = ctrl.step(0.0)
    assert out.status == State.WAITING_FOR_STATE and not out.command and out.q_target is None


def test_hand_reaches_target_from_random_starts(central_kin, push_kin):
    kin = central_kin
    rng = np.random.default_rng(0)
    target = kin.forward(kin.rest)
    ctrl = ArmController(kin, LinearDS(target), ControllerConfig(goal_tolerance=0.005))
    for _ in range(5):
        sim = SimulatedArm(push_kin, time_constant=0.05, initial=CENTRAL)
        sim.push(rng.uniform(-0.05, 0.05, size=3))
        ctrl.reset()
        outs = step_together(ctrl, sim, 4.0)
        assert np.linalg.norm(sim.hand() - target) < 0.01
        assert outs[-1].status == State.CONVERGED
        for out in outs:
            assert kin.within_limits(out.q_target)
            assert np.linalg.norm(out.velocity) <= ctrl.config.max_speed + 1e-12


def test_push_mid_motion_is_recovered(central_kin, push_kin):
    kin = central_kin
    target = kin.forward(kin.rest)
    ctrl = ArmController(kin, LinearDS(target))
    sim = SimulatedArm(push_kin, initial=CENTRAL)
    sim.push([0.05, -0.04, 0.03])
    step_together(ctrl, sim, 0.5)
    moved = sim.push([0.0, 0.0, 0.06])
    assert np.linalg.norm(moved - [0.0, 0.0, 0.06]) < 1e-3
    assert np.linalg.norm(sim.hand() - target) > 0.04
    step_together(ctrl, sim, 4.0, t0=0.5)
    assert np.linalg.norm(sim.hand() - target) < 0.01


def test_stale_state_halts_with_zero_velocity(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.05),
                         ControllerConfig(state_timeout=0.1))
    sim = SimulatedArm(kin)
    step_together(ctrl, sim, 0.2)
    moving = ctrl.step(0.2)
    assert moving.command and np.linalg.norm(moving.velocity) > 0
    last_target = moving.q_target.copy()
    out = ctrl.step(0.2 + 0.11)
    assert out.status == State.HALT_STALE_STATE and out.command
    assert not out.velocity.any() and not out.qdot.any()
    np.testing.assert_array_equal(out.q_target, last_target)  # a hold copies: exact
    # Fresh state again: motion resumes.
    ctrl.update_state(sim.names, sim.positions, 0.4)
    assert ctrl.step(0.4).status != State.HALT_STALE_STATE


def test_nan_state_is_ignored_and_reported(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.03))
    sim = SimulatedArm(kin)
    step_together(ctrl, sim, 0.1)
    before = ctrl.q_meas.copy()
    bad = sim.positions.copy()
    bad[sim.names.index("r_elbow")] = math.nan
    assert not ctrl.update_state(sim.names, bad, 0.1)
    bad[sim.names.index("r_elbow")] = math.inf
    assert not ctrl.update_state(sim.names, bad, 0.1)
    out = ctrl.step(0.1)
    assert out.status == State.INVALID_STATE and "r_elbow" in out.message
    assert ctrl.invalid_states == 2
    np.testing.assert_array_equal(ctrl.q_meas, before)
    assert np.isfinite(out.q_target).all() and np.isfinite(out.velocity).all()
    # A state lacking chain joints is refused the same way.
    assert not ctrl.update_state(["l_knee"], [0.0], 0.1)
    assert "lacks joints" in ctrl.last_invalid


def test_an_invalid_state_during_a_halt_is_reported_once_the_arm_moves_again(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.03),
                         ControllerConfig(state_timeout=0.1))
    sim = SimulatedArm(kin)
    step_together(ctrl, sim, 0.1)
    bad = sim.positions.copy()
    bad[sim.names.index("r_elbow")] = math.nan
    assert not ctrl.update_state(sim.names, bad, 0.5)
    assert ctrl.step(0.5).status == State.HALT_STALE_STATE  # stale: the halt is what it says
    ctrl.update_state(sim.names, sim.positions, 0.6)
    out = ctrl.step(0.6)
    assert out.status == State.INVALID_STATE and "r_elbow" in out.message
    assert ctrl.step(0.61).status != State.INVALID_STATE  # reported once


def test_nan_state_before_any_valid_one_gives_no_command(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home())))
    names = list(kin.joints)
    assert not ctrl.update_state(names, [math.nan] * kin.n, 0.0)
    out = ctrl.step(0.0)
    assert out.status == State.INVALID_STATE and not out.command


def test_targets_stay_in_limits_when_the_field_pulls_out_of_reach(kin):
    far = kin.forward(kin.home()) + np.array([0.0, 1.0, 0.0])  # a metre away: unreachable
    ctrl = ArmController(kin, LinearDS(far, gain=5.0), ControllerConfig(max_speed=0.3))
    sim = SimulatedArm(kin)
    outs = step_together(ctrl, sim, 3.0)
    assert all(kin.within_limits(o.q_target) for o in outs)
    assert any(o.status == State.JOINT_LIMIT for o in outs)
    assert all(np.linalg.norm(o.velocity) <= 0.3 + 1e-12 for o in outs)


def test_model_error_gives_zero_velocity(kin):
    target = kin.forward(kin.home())
    ctrl = ArmController(kin, LinearDS(target))
    ctrl.model = NaNDS(target)  # bypass the check to simulate a model failing at run time
    ctrl.update_state(list(kin.joints), kin.home(), 0.0)
    out = ctrl.step(0.0)
    assert out.status == State.MODEL_ERROR and not out.velocity.any()
    # It holds the joints: no null-space motion either.
    assert not out.qdot.any()
    np.testing.assert_array_equal(out.q_target, ctrl.step(0.01).q_target)  # held: a copy


def test_set_model_refuses_bad_models_and_keeps_the_old(kin):
    good = LinearDS(kin.forward(kin.home()))
    ctrl = ArmController(kin, good)
    with pytest.raises(ValueError, match=r"target must have shape \(3,\), got \(2,\)"):
        ctrl.set_model(LinearDS(np.zeros(2)))
    with pytest.raises(ValueError, match="must be finite"):
        ctrl.set_model(NaNDS(np.zeros(3)))
    with pytest.raises(TypeError, match="velocity"):
        check_model(object())
    assert ctrl.model is good


def _rollout(ctrl, x0, horizon, dt):
    """The whole predicted path from ``x0`` in one call."""
    predictor = PathPredictor(ctrl, horizon, dt)
    predictor.restart(x0)
    predictor.advance(predictor.steps)
    return predictor.path


def test_lyapunov_and_predicted_path(kin):
    target = kin.forward(kin.home())
    ctrl = ArmController(kin, LinearDS(target))
    x0 = target + 0.05
    assert ctrl.lyapunov(x0) == pytest.approx(3 * 0.05**2)
    path = _rollout(ctrl, x0, horizon=5.0, dt=0.02)
    assert np.linalg.norm(path[-1] - target) <= ctrl.config.goal_tolerance
    assert np.all(np.diff(np.linalg.norm(path - target, axis=1)) < 0)


def test_config_and_sim_validation(kin):
    with pytest.raises(ValueError,
                       match=r"ControllerConfig.rate must be in \[1.0, 1000.0\], got 0.0"):
        ControllerConfig(rate=0.0)
    with pytest.raises(TypeError, match="max_speed must be a number"):
        ControllerConfig(max_speed="fast")
    with pytest.raises(ValueError, match="time_constant"):
        SimulatedArm(kin, time_constant=-1.0)
    sim = SimulatedArm(kin)
    with pytest.raises(ValueError, match=r"unknown joints \['tail'\]"):
        sim.command(["tail"], [0.0])
    with pytest.raises(ValueError, match="displacement"):
        sim.push([0.0, 0.0])


def test_sim_arm_lag_limits_and_offsets(kin):
    sim = SimulatedArm(kin, time_constant=0.1, initial={"r_elbow": 1.0})
    i = sim.names.index("r_elbow")
    assert sim.positions[i] == 1.0
    sim.command(["r_elbow"], [5.0])  # beyond the limit: clipped
    for _ in range(300):
        sim.step(0.01)
    assert sim.positions[i] == pytest.approx(kin.upper[kin.joints.index("r_elbow")])
    sim.command(["r_elbow"], [1.7])
    start = sim.positions[i]
    sim.step(0.1)  # one time constant: 63 % of the way
    assert (start - sim.positions[i]) / (start - 1.7) == pytest.approx(1 - math.exp(-1), rel=1e-6)
    sim.offset(["r_elbow"], [-10.0])
    assert sim.positions[i] == kin.lower[kin.joints.index("r_elbow")]
    n_taken = sim.command(["r_elbow", "r_wrist_yaw"], [math.nan, 0.1])
    assert n_taken == 1 and np.isfinite(sim.targets).all()


def test_path_predictor_in_chunks_equals_one_rollout(kin):
    target = kin.forward(kin.home())
    ctrl = ArmController(kin, LinearDS(target, gain=0.5))
    x0 = target + np.array([0.05, -0.02, 0.03])
    whole = _rollout(ctrl, x0, horizon=2.0, dt=0.05)
    predictor = PathPredictor(ctrl, horizon=2.0, dt=0.05)
    predictor.restart(x0)
    chunks = 0
    while not predictor.advance(3):
        chunks += 1
        assert predictor.path is None  # nothing published until a rollout is complete
    assert chunks == 40 // 3 and predictor.idle
    # One call of advance runs the same steps: the same floats, in order.
    np.testing.assert_array_equal(predictor.path, whole)
    assert len(whole) == 41


def test_hold_orientation_keeps_the_first_hand_rotation(central_kin, push_kin):
    import pinocchio as pin

    kin = central_kin
    target = kin.forward(kin.rest) + np.array([0.02, -0.02, 0.02])
    start = dict(CENTRAL, r_wrist_prosup=0.3, r_wrist_pitch=-0.3)
    sim_free = SimulatedArm(push_kin, initial=start)
    sim_hold = SimulatedArm(push_kin, initial=start)
    R0, _ = kin.pose(sim_free.chain_positions)
    free = ArmController(kin, LinearDS(target))
    hold = ArmController(kin, LinearDS(target), ControllerConfig(hold_orientation=True))
    step_together(free, sim_free, 3.0)
    step_together(hold, sim_hold, 3.0)
    for sim in (sim_free, sim_hold):
        assert np.linalg.norm(sim.hand() - target) < 0.005
    err = lambda sim: np.linalg.norm(pin.log3(kin.pose(sim.chain_positions)[0] @ R0.T))  # noqa: E731
    assert err(sim_hold) < 0.02 < err(sim_free)


def test_singular_posture_is_reported_and_joint_speeds_stay_bounded(kin):
    rng = np.random.default_rng(5)
    candidates = [kin.clip(rng.uniform(kin.lower, kin.upper)) for _ in range(3000)]
    q = min(candidates, key=kin.manipulability)
    assert kin.manipulability(q) < 0.1 * kin.manipulability_threshold
    x = kin.forward(q)
    ctrl = ArmController(kin, LinearDS(x + np.array([0.05, 0.05, -0.05]), gain=3.0))
    ctrl.update_state(list(kin.joints), q, 0.0)
    out = ctrl.step(0.0)
    assert out.status == State.SINGULARITY
    assert out.manipulability < kin.manipulability_threshold
    assert np.all(np.abs(out.qdot) <= kin.velocity_limit + 1e-12)
    assert kin.within_limits(out.q_target)


def test_model_raising_gives_zero_velocity_and_a_message(kin):
    class Raising(LinearDS):
        def velocity(self, X):
            if np.atleast_2d(X)[0, 0] > self.target[0]:
                raise RuntimeError("outside the fitted region")
            return super().velocity(X)

    target = kin.forward(kin.home())
    ctrl = ArmController(kin, Raising(target - np.array([0.05, 0.0, 0.0])))
    ctrl.update_state(list(kin.joints), kin.home(), 0.0)
    out = ctrl.step(0.0)
    assert out.status == State.MODEL_ERROR and "outside the fitted region" in out.message
    assert not out.velocity.any() and kin.within_limits(out.q_target)
    assert len(_rollout(ctrl, target, 1.0, 0.1)) == 1


def test_model_learned_from_the_icub_bag_drives_the_arm_to_its_target(kin, push_kin):
    from pathlib import Path

    from stable_ds_ros.bags import BagReader
    from stable_ds_ros.demos import extract_demonstrations
    from stable_ds_ros.learning import LearnerConfig, learn

    bag = Path(__file__).resolve().parents[2] / "bags" / "icub_kinesthetic"
    demos = extract_demonstrations([bag])
    model = learn(demos, candidate="quadratic", config=LearnerConfig(n_candidates=5000), seed=0)
    _, first, _ = next(iter(BagReader(bag).messages(["/joint_states"])))
    initial = dict(zip(first.name, first.position))
    ctrl = ArmController(kin, model)
    rng = np.random.default_rng(3)
    for k in range(3):
        sim = SimulatedArm(push_kin, initial=initial)
        if k:
            sim.push(rng.uniform(-0.02, 0.02, size=3))
        start = np.linalg.norm(sim.hand() - model.target)
        ctrl.reset()
        outs = step_together(ctrl, sim, 10.0)
        assert start > 0.15
        assert np.linalg.norm(sim.hand() - model.target) < 0.01, outs[-1].status
        assert all(kin.within_limits(o.q_target) for o in outs)


def test_state_codes_are_stable_and_every_status_has_one():
    # The documented values (docs/robot.md): monitors rely on them never changing.
    assert {s.name: int(s) for s in State} == {
        "CONVERGED": 0, "MOVING": 1, "DISABLED": 2, "NO_MODEL": 3, "WAITING_FOR_STATE": 4,
        "JOINT_LIMIT": 5, "SINGULARITY": 6, "INVALID_STATE": 7, "HALT_STALE_STATE": 8,
        "MODEL_ERROR": 9, "INTERNAL_ERROR": 10, "LOADING": 11}
    assert State.MOVING.level == 0 and State.HALT_STALE_STATE.level == 3
    assert State.MODEL_ERROR.level == 2 and State.NO_MODEL.level == 1
    # docs/robot.md's table is the enum's map: one row per state, the same level.
    from pathlib import Path

    from stable_ds_ros.robot.states import LEVEL_NAMES, MEANINGS

    doc = (Path(__file__).resolve().parents[2] / "docs" / "robot.md").read_text()
    rows = re.findall(r"^\| (\d+) \| `(\w+)` \| (\w+)", doc, flags=re.M)
    assert {(int(code), name, level) for code, name, level in rows} == {
        (int(s), s.name, LEVEL_NAMES[s.level]) for s in State}
    assert set(MEANINGS) == set(State) and all(s.meaning for s in State)


def test_disabled_step_commands_nothing_and_enable_ramps_in_from_the_measurement(kin):
    target = kin.forward(kin.home()) + 0.05
    ctrl = ArmController(kin, LinearDS(target), ControllerConfig(enable_ramp=0.2), enabled=False)
    sim = SimulatedArm(kin)
    outs = step_together(ctrl, sim, 0.3)
    assert all(o.status == State.DISABLED and not o.command for o in outs)
    assert outs[-1].distance == pytest.approx(np.linalg.norm(kin.forward(kin.home()) - target))
    ctrl.enable()
    outs = step_together(ctrl, sim, 0.5, t0=0.3)
    np.testing.assert_allclose(outs[0].q_target, kin.home(), atol=1e-12)
    speeds = np.array([np.linalg.norm(o.velocity) for o in outs])
    assert speeds[0] == 0.0 and np.all(np.diff(speeds[:20]) >= -1e-12)
    assert speeds[25] > 5 * speeds[3]
    hold = ctrl.disable()
    np.testing.assert_array_equal(hold, ctrl.q_meas)
    assert ctrl.step(0.9).status == State.DISABLED


def test_model_swap_while_enabled_blends_the_fields(kin):
    home = kin.forward(kin.home())
    ctrl = ArmController(kin, LinearDS(home + 0.04), ControllerConfig(enable_ramp=0.2))
    sim = SimulatedArm(kin)
    before = step_together(ctrl, sim, 0.5)
    ctrl.set_model(LinearDS(home - 0.04), now=0.5)
    after = step_together(ctrl, sim, 0.3, t0=0.5)
    v = np.array([o.velocity for o in before[-1:] + after])
    jumps = np.linalg.norm(np.diff(v, axis=0), axis=1)
    swing = np.linalg.norm(v[-1] - v[0])
    assert swing > 0.05  # the fields point in opposite directions
    assert jumps.max() < 0.15 * swing, (jumps.max(), swing)


def test_a_stopped_node_clock_still_ages_the_state_on_the_steady_clock(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.05),
                         ControllerConfig(state_timeout=0.1))
    sim = SimulatedArm(kin)
    ctrl.update_state(sim.names, sim.positions, 5.0, wall=100.0)
    assert ctrl.step(5.0, wall=100.05).status != State.HALT_STALE_STATE
    out = ctrl.step(5.0, wall=100.2)  # sim time stands still, the wall clock does not
    assert out.status == State.HALT_STALE_STATE and not out.velocity.any()
    assert ctrl.state_age == pytest.approx(0.2)


def test_a_stopped_node_clock_halts_even_while_fresh_states_arrive(kin):
    # Joint states on the wall clock keep coming, the node clock (sim time) stands still: the
    # caller says so and the step halts instead of commanding motion with a frozen clock.
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.05),
                         ControllerConfig(state_timeout=0.1))
    sim = SimulatedArm(kin)
    step_together(ctrl, sim, 0.3)
    moving = ctrl.step(0.3)
    ctrl.update_state(sim.names, sim.positions, 0.3, wall=50.0)
    out = ctrl.step(0.3, wall=50.01, clock_stopped=0.15)
    assert out.status == State.HALT_STALE_STATE and out.command
    assert not out.velocity.any() and not out.qdot.any()
    np.testing.assert_array_equal(out.q_target, moving.q_target)  # a hold copies: exact
    assert "clock" in out.message


def test_leaving_a_halt_ramps_the_command_in_from_rest(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.05),
                         ControllerConfig(state_timeout=0.1, enable_ramp=0.2))
    sim = SimulatedArm(kin)
    before = step_together(ctrl, sim, 0.5)
    full = np.linalg.norm(before[-1].velocity)
    assert full > 0.02
    assert ctrl.step(0.5 + 0.15).status == State.HALT_STALE_STATE
    after = step_together(ctrl, sim, 0.3, t0=0.7)
    speeds = np.array([np.linalg.norm(o.velocity) for o in after])
    assert speeds[0] < 0.05 * full  # no jump back to full speed
    assert np.all(np.diff(speeds[:15]) >= -1e-9) and speeds[-1] > 0.5 * speeds.max()


def test_a_measurement_past_a_joint_limit_never_becomes_a_target(kin):
    q = kin.home().copy()
    elbow = list(kin.joints).index("r_elbow")
    q[elbow] = kin.upper[elbow] + 0.05  # encoder noise at the stop
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.03),
                         ControllerConfig(state_timeout=0.1))
    ctrl.update_state(list(kin.joints), q, 0.0)
    targets = [ctrl.step(0.01 * k).q_target for k in range(3)]
    targets.append(ctrl.step(0.2).q_target)  # the halt hold
    targets.append(ctrl.disable())
    for t in targets:
        assert kin.within_limits(t, tol=1e-12), t
