"""No motion on a stale state: the control step under any schedule of states and periods.

The property, for every step: when the newest accepted joint state is older than
``state_timeout`` on the node clock or on the steady clock, or the node clock has stopped,
the step's status is HALT_STALE_STATE, its velocity and joint speeds are zero and its joint
target is the held one. It is never CONVERGED or MOVING then. The schedules draw states at
100 Hz with jitter that stop at a random time, control periods with random starvation gaps
(a loaded machine), node clocks that freeze while the steady clock runs, and late states.
"""
import numpy as np
import pytest

from stable_ds_ros.robot import ArmKinematics
from stable_ds_ros.robot.control import (
    CONVERGED,
    HALT_STALE_STATE,
    MOVING,
    ArmController,
    ControllerConfig,
)
from stable_ds_ros.robot.sim import SimulatedArm

TIMEOUT = 0.1
RATE = 100.0


class LinearDS:
    """x' = -2 (x - x*): converges inside the 3 s of a schedule."""

    def __init__(self, target):
        self.target = np.asarray(target, dtype=float)

    def velocity(self, X):
        return -2.0 * (np.atleast_2d(X) - self.target)

    def lyapunov(self, X):
        return np.sum((np.atleast_2d(X) - self.target) ** 2, axis=1)


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics()


def _schedule(rng):
    """Events ``(time, kind)`` of one run: states until a stop, steps with starvation gaps."""
    stop = rng.uniform(0.5, 2.5)
    states = np.arange(0.0, stop, 1.0 / RATE) + rng.uniform(0.0, 0.004, int(np.ceil(stop * RATE)))
    steps, t = [], 0.005
    while t < 3.0:
        steps.append(t)
        gap = rng.exponential(0.3) if rng.random() < 0.05 else 0.0  # the loop starved
        t += 1.0 / RATE + rng.normal(0.0, 0.001) ** 2 + gap
    events = [(s, 0) for s in states] + [(s, 1) for s in steps]
    return sorted(events)


@pytest.mark.parametrize("seed", range(12))
def test_a_step_on_a_stale_state_never_moves_the_arm(kin, seed):
    rng = np.random.default_rng(seed)
    target = kin.forward(kin.home()) + rng.uniform(-0.03, 0.03, 3)
    ctrl = ArmController(kin, LinearDS(target), ControllerConfig(state_timeout=TIMEOUT,
                                                                 enable_ramp=0.05))
    sim = SimulatedArm(kin)
    freeze = rng.uniform(0.3, 2.8) if seed % 3 == 0 else np.inf  # the node clock stops here
    newest, newest_wall, held, t_sim = -np.inf, -np.inf, None, 0.0
    seen = set()
    for wall, kind in _schedule(rng):
        now = min(wall, freeze)
        sim.step(wall - t_sim)
        t_sim = wall
        if kind == 0:
            # A state may be delivered late: it is the one measured a little earlier.
            assert ctrl.update_state(sim.names, sim.positions, now, wall=wall)
            newest, newest_wall = now, wall
            continue
        stopped = wall - freeze if wall - freeze > TIMEOUT else None
        out = ctrl.step(now, wall, clock_stopped=stopped)
        seen.add(out.status)
        stale = max(now - newest, wall - newest_wall) > TIMEOUT or stopped is not None
        if stale:
            assert out.status == HALT_STALE_STATE, (wall, out.status, out.message)
            assert out.status not in (CONVERGED, MOVING)
            assert out.command and not out.velocity.any() and not out.qdot.any()
            if held is not None:
                np.testing.assert_array_equal(out.q_target, held)  # a hold copies: exact
            held = out.q_target.copy()
        else:
            held = out.q_target.copy() if out.command else held
        if out.command:
            sim.command(kin.joints, out.q_target)
    assert HALT_STALE_STATE in seen and seen & {CONVERGED, MOVING}, seen


def test_a_state_that_arrives_after_a_halt_resumes_motion(kin):
    ctrl = ArmController(kin, LinearDS(kin.forward(kin.home()) + 0.04),
                         ControllerConfig(state_timeout=TIMEOUT))
    sim = SimulatedArm(kin)
    ctrl.update_state(sim.names, sim.positions, 0.0, wall=0.0)
    assert ctrl.step(0.01, 0.01).status == MOVING
    assert ctrl.step(0.2, 0.2).status == HALT_STALE_STATE
    ctrl.update_state(sim.names, sim.positions, 0.21, wall=0.21)
    assert ctrl.step(0.22, 0.22).status == MOVING
