"""The experiment's push and goal measurements without ROS: forces, goals, rollouts, per-push
figures, goal moves on a fake lane."""
import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from stable_ds_ros.experiment.goals import goal_support, random_goals, run_goal_moves
from stable_ds_ros.experiment.pushes import Push, measure_push, random_forces
from stable_ds_ros.experiment.tracking import field_rollout, tracking_error
from stable_ds_ros.experiment.trials import as_record


class Linear:
    """x' = -k (x - x*): rollouts known in closed form."""

    def __init__(self, target, k=2.0):
        self.target = np.asarray(target, dtype=float)
        self.k = k

    def velocity(self, x):
        return -self.k * (np.atleast_2d(x) - self.target)

    def exact(self, x0, t):
        return self.target + np.exp(-self.k * np.asarray(t))[:, None] * (x0 - self.target)


def test_random_forces_have_the_magnitudes_and_cover_the_directions():
    forces = random_forces(2000, 10.0, 60.0, np.random.default_rng(0))
    norms = np.linalg.norm(forces, axis=1)
    assert forces.shape == (2000, 3) and norms.min() >= 10.0 and norms.max() <= 60.0
    assert norms.min() < 11.0 and norms.max() > 59.0
    directions = forces / norms[:, None]
    assert np.abs(directions.mean(axis=0)).max() < 0.05  # no preferred direction
    assert (directions > 0.9).any(axis=0).all() and (directions < -0.9).any(axis=0).all()


def test_random_goals_fill_the_ball():
    center = np.array([0.1, -0.2, 0.3])
    goals = random_goals(5000, center, 0.1, np.random.default_rng(1))
    r = np.linalg.norm(goals - center, axis=1)
    assert r.max() <= 0.1 and r.max() > 0.099
    # Uniform in volume: half the points lie beyond 0.1 * 0.5^(1/3).
    assert abs(np.mean(r > 0.1 * 0.5 ** (1 / 3)) - 0.5) < 0.03


def test_field_rollout_matches_the_closed_form_and_the_speed_clamp():
    model = Linear([0.0, 0.0, 0.0])
    x0 = np.array([0.05, -0.02, 0.01])
    t = np.linspace(0.0, 2.0, 41)
    np.testing.assert_allclose(field_rollout(model, x0, t), model.exact(x0, t), atol=1e-6)
    clamped = field_rollout(model, x0, t, max_speed=0.01)
    speeds = np.linalg.norm(np.diff(clamped, axis=0), axis=1) / np.diff(t)
    assert speeds.max() <= 0.01 + 1e-6


def test_tracking_error_is_zero_on_the_fields_own_path_and_sees_a_lag():
    model = Linear([0.0, 0.0, 0.0])
    x_end = np.array([0.03, 0.0, 0.0])
    t = np.linspace(0.0, 3.0, 301)
    push = np.column_stack([0.03 * t / 0.2, 0 * t, 0 * t])[t < 0.2]  # out along +x
    after = model.exact(x_end, t[t >= 0.2] - 0.2)
    path = np.vstack((push, after))
    _, errors, ideal = tracking_error(model, t, path, 0.2)
    assert errors.max() < 1e-5 and ideal.shape == (len(errors), 3)
    # A hand that lags the field by 0.1 s shows a tracking error of the lag's size.
    lagging = np.vstack((push, model.exact(x_end, np.maximum(t[t >= 0.2] - 0.3, 0.0))))
    _, errors, _ = tracking_error(model, t, lagging, 0.2)
    gap = np.linalg.norm(model.exact(x_end, [0.1])[0] - x_end)
    assert errors.max() == pytest.approx(gap, rel=0.05)


def test_measure_push_peak_recovery_and_final_error():
    model = Linear([0.0, 0.0, 0.0])
    t = np.arange(0.0, 4.0, 0.01)
    # At rest 1 mm from x* for 0.1 s, pushed out to 21 mm in 0.2 s, then the field.
    rest = np.tile([0.001, 0.0, 0.0], (10, 1))
    out = np.column_stack([0.001 + 0.02 * np.arange(1, 21) / 20, np.zeros(20), np.zeros(20)])
    back = model.exact(out[-1], np.arange(1, len(t) - 29) * 0.01)
    path = np.vstack((rest, out, back))
    push = measure_push(Push(0, "/l", np.array([30.0, 0, 0])), model, t, path, 0.2, 0.005,
                        None)
    assert push.peak_displacement == pytest.approx(0.02, abs=1e-9)
    # Onset at the last sample at rest (t = 0.09); out of 5 mm until exp(-2 t') 0.021 < 0.005.
    expected = 0.2 + math.log(0.021 / 0.005) / 2.0
    assert push.seconds_to_recover == pytest.approx(expected, abs=0.02)
    assert push.final_error == pytest.approx(np.linalg.norm(path[-1]))
    assert push.tracking_max < 1e-3  # the path is the field's own after the push
    # Samples older than the publication (a probe behind its queue) do not change the figures.
    late = measure_push(Push(0, "/l", np.array([30.0, 0, 0])), model, t - 0.05, path, 0.2,
                        0.005, None)
    assert late.seconds_to_recover == pytest.approx(push.seconds_to_recover)
    assert late.peak_displacement == pytest.approx(push.peak_displacement)
    assert late.times[0] >= -0.06
    # A push that never takes the hand out of the tolerance recovers at once.
    small = measure_push(Push(1, "/l", np.array([5.0, 0, 0])), model, t, path * 0.1, 0.2, 0.005,
                         None)
    assert small.seconds_to_recover == 0.0


def test_goal_phase_is_skipped_with_the_reason_when_the_status_has_no_goal():
    assert "no 'goal'" in goal_support(SimpleNamespace(status={"state": "CONVERGED"}))
    assert goal_support(SimpleNamespace(status={"state": "CONVERGED", "goal": [0, 0, 0]})) is None


class FakeGoalSystem:
    """A lane whose controller takes goals within ``max_shift`` of x* (reporting the active one
    in its status, as the controller node does) and whose hand moves 1 mm to it per joint
    state, one state per 10 ms as the simulated arm publishes them (what the probe's
    ``spin_some`` waits for)."""

    def __init__(self, target, max_shift=0.1):
        self.target = np.asarray(target, dtype=float)
        self.max_shift = max_shift
        self.lane = SimpleNamespace(status={"state": "CONVERGED", "goal": list(self.target)},
                                    hand=self.target.copy(), path=[], stamped=[],
                                    recording=False, namespace="/lane0")
        self.lanes = [self.lane]

    def send_goal(self, lane, goal):
        if np.linalg.norm(np.asarray(goal) - self.target) <= self.max_shift:
            lane.status["goal"] = [float(c) for c in goal]

    def spin_some(self):
        time.sleep(0.01)  # the arm's period: the next joint state
        goal = np.asarray(self.lane.status["goal"])
        step = goal - self.lane.hand
        if np.linalg.norm(step) > 1e-3:
            step *= 1e-3 / np.linalg.norm(step)
        self.lane.hand = self.lane.hand + step
        if self.lane.recording:
            self.lane.path.append((time.monotonic(), self.lane.hand.copy()))


def test_goal_moves_accepted_refused_reached_and_recorded():
    system = FakeGoalSystem([0.0, 0.1, 0.2])
    goals = system.target + np.array([[0.03, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -0.05, 0.02]])
    moves = run_goal_moves(system, system.lane, goals, tolerance=0.005, accept_timeout=0.5)
    assert [m.accepted for m in moves] == [True, False, True]
    assert moves[0].reached and moves[2].reached and not moves[1].reached
    assert moves[0].final_error < 0.005 and moves[2].final_error < 0.005
    assert math.isnan(moves[1].seconds_to_reach) and moves[0].seconds_to_reach >= 0
    # The path goes from the previous goal to the next one; a refused goal moves nothing.
    np.testing.assert_allclose(moves[0].path[-1], goals[0], atol=0.005)
    assert moves[1].path is None or np.linalg.norm(moves[1].path - goals[0], axis=1).max() < 0.005
    assert as_record(moves[2])["accepted"] and as_record(moves[1])["goal"] == list(goals[1])
