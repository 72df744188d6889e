"""No motion on a stale state: the control step under any schedule of states and periods.

The property, for every step: when the newest accepted joint state is older than
``state_timeout`` on the node clock or on the steady clock, or the node clock has stopped,
the step's status is HALT_STALE_STATE, its velocity and joint speeds are zero and its joint
target is the held one. It is never CONVERGED or MOVING then. The schedules draw states at
100 Hz with jitter that stop at a random time, control periods with random starvation gaps
(a loaded machine), node clocks that freeze while the steady clock runs, and states that
arrive late (a transport queue drained at once): those are as old as their measurement stamp
says, beyond the least transport lag seen (robot/lateness.py), on a driver clock with an offset.
"""
import numpy as np
import pytest

from stable_ds_ros.robot import ArmKinematics
from stable_ds_ros.robot.control import ArmController, ControllerConfig, State
from stable_ds_ros.robot.lateness import FLOOR_DRIFT, REANCHOR_AFTER, StateLateness
from stable_ds_ros.robot.sim import SimulatedArm

from support.stand_ins import LinearDS

TIMEOUT = 0.1
RATE = 100.0


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics()


def _schedule(rng):
    """Events ``(time, kind, measured)`` of one run: states (kind 0, measured at 100 Hz, some
    delivered late in bursts) until a stop, and steps (kind 1) with starvation gaps."""
    stop = rng.uniform(0.5, 2.5)
    measured = np.arange(0.0, stop, 1.0 / RATE)
    delay = 0.001 + rng.uniform(0.0, 0.003, measured.size)
    late = rng.random(measured.size) < 0.03  # a queue drains: up to 10 states at once, late
    for k in np.flatnonzero(late):
        delay[k:k + 10] += rng.uniform(0.05, 0.4)
    steps, t = [], 0.005
    while t < 3.0:
        steps.append(t)
        gap = rng.exponential(0.3) if rng.random() < 0.05 else 0.0  # the loop starved
        t += 1.0 / RATE + rng.normal(0.0, 0.001) ** 2 + gap
    events = [(m + d, 0, m) for m, d in zip(measured, delay)] + [(s, 1, None) for s in steps]
    return sorted(events, key=lambda e: (e[0], e[1])), delay.min()


@pytest.mark.parametrize("seed", range(12))
def test_a_step_on_a_stale_state_never_moves_the_arm(kin, seed):
    rng = np.random.default_rng(seed)
    target = kin.forward(kin.home()) + rng.uniform(-0.03, 0.03, 3)
    ctrl = ArmController(kin, LinearDS(target), ControllerConfig(state_timeout=TIMEOUT,
                                                                 enable_ramp=0.05))
    sim = SimulatedArm(kin)
    freeze = rng.uniform(0.3, 2.8) if seed % 3 == 0 else np.inf  # the node clock stops here
    offset = rng.uniform(-100.0, 100.0)  # the driver's clock against ours
    events, least_delay = _schedule(rng)
    # The floor is the least lag seen; it drifts up by at most FLOOR_DRIFT over the 3 s.
    slack = 0.004 - least_delay + FLOOR_DRIFT * 3.0
    newest, newest_wall, measured_newest, held, t_sim = -np.inf, -np.inf, -np.inf, None, 0.0
    seen = set()
    for wall, kind, measured in events:
        now = min(wall, freeze)
        sim.step(max(0.0, wall - t_sim))
        t_sim = max(t_sim, wall)
        if kind == 0:
            assert ctrl.update_state(sim.names, sim.positions, now, wall=wall,
                                     measured=measured + offset)
            newest, newest_wall = now, wall
            measured_newest = max(measured_newest, measured)
            continue
        stopped = wall - freeze if wall - freeze > TIMEOUT else None
        out = ctrl.step(now, wall, clock_stopped=stopped)
        seen.add(out.status)
        stale = (max(now - newest, wall - newest_wall) > TIMEOUT or stopped is not None
                 or wall - measured_newest > TIMEOUT + slack + 0.005)
        if stale:
            assert out.status == State.HALT_STALE_STATE, (wall, out.status, out.message)
            assert out.status not in (State.CONVERGED, State.MOVING)
            assert out.command and not out.velocity.any() and not out.qdot.any()
            if held is not None:
                np.testing.assert_array_equal(out.q_target, held)  # a hold copies: exact
            held = out.q_target.copy()
        else:
            held = out.q_target.copy() if out.command else held
        if out.command:
            sim.command(kin.joints, out.q_target)
    assert State.HALT_STALE_STATE in seen and seen & {State.CONVERGED, State.MOVING}, seen


def test_a_state_that_arrives_after_a_halt_resumes_motion(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.04),
                         ControllerConfig(state_timeout=TIMEOUT))
    sim = SimulatedArm(kin)
    ctrl.update_state(sim.names, sim.positions, 0.0, wall=0.0)
    assert ctrl.step(0.01, 0.01).status == State.MOVING
    assert ctrl.step(0.2, 0.2).status == State.HALT_STALE_STATE
    ctrl.update_state(sim.names, sim.positions, 0.21, wall=0.21)
    assert ctrl.step(0.22, 0.22).status == State.MOVING


def test_lateness_ignores_a_clock_offset_and_follows_drift():
    late = StateLateness()
    t = np.arange(0.0, 20.0, 0.01)
    offset = 1234.5 + 2e-4 * t  # an offset that drifts 0.2 ms/s
    got = np.array([late.observe(r, r - 0.002 - o, 0.1) for r, o in zip(t, offset)])
    assert got.max() < 2e-4 * 0.01 + 1e-9  # never more than one sample's drift


def test_a_state_delivered_late_is_as_old_as_its_stamp_says():
    late = StateLateness()
    for r in np.arange(0.0, 1.0, 0.01):
        late.observe(r, r - 0.001 - 50.0, 0.1)
    # Measured at 0.70, received at 1.00: 0.3 s late beyond the 1 ms transport lag.
    got = late.observe(1.0, 0.70 - 50.0, 0.1)
    assert got == pytest.approx(0.299, abs=FLOOR_DRIFT * 0.01 + 1e-9)
    assert late.observe(1.0, None, 0.1) == 0.0 and late.observe(1.0, 0.0, 0.1) == 0.0


def test_a_driver_clock_stepped_back_holds_the_arm_then_reanchors():
    late = StateLateness()
    for r in np.arange(0.0, 1.0, 0.01):
        late.observe(r, r, 0.1)
    after = [late.observe(r, r - 5.0, 0.1) for r in 1.0 + 0.01 * np.arange(REANCHOR_AFTER + 5)]
    assert min(after[:REANCHOR_AFTER - 1]) > 4.9  # late: the arm holds
    assert max(after[REANCHOR_AFTER:]) == 0.0  # re-anchored to the new offset


def test_a_controller_refreshed_by_a_late_state_still_halts(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.04),
                         ControllerConfig(state_timeout=TIMEOUT))
    sim = SimulatedArm(kin)
    for r in np.arange(0.0, 0.5, 0.01):
        ctrl.update_state(sim.names, sim.positions, r, wall=r, measured=r - 0.001)
    assert ctrl.step(0.5, 0.5).status == State.MOVING
    # The loop starved for 0.3 s; the queue delivers a state measured 0.25 s ago.
    ctrl.update_state(sim.names, sim.positions, 0.8, wall=0.8, measured=0.55)
    out = ctrl.step(0.8, 0.8)
    assert out.status == State.HALT_STALE_STATE and not out.velocity.any()
