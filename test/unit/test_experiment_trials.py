"""The experiment's one trial engine (``experiment.trials.run_trials``) without ROS: records in
their order, lanes side by side, phases ended by their condition or their timeout, a trial ended
early by a phase, the lanes' recording."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from stable_ds_ros.experiment.trials import Phase, recent_speed, run_trials


class CountingSystem:
    """Lanes whose hand moves 1 mm along x per spin; ``spins`` counts the probe's spins."""

    def __init__(self, n_lanes):
        self.lanes = [SimpleNamespace(namespace=f"/lane{i}", hand=np.zeros(3), path=[],
                                      stamped=[], recording=False, status={})
                      for i in range(n_lanes)]
        self.spins = 0

    def spin_some(self):
        self.spins += 1
        for lane in self.lanes:
            if lane.hand is None:  # no joint state yet
                continue
            lane.hand = lane.hand + np.array([1e-3, 0.0, 0.0])
            if lane.recording:
                lane.path.append((float(self.spins), lane.hand.copy()))


def moved(mm):
    """A condition: the hand moved ``mm`` millimetres since the trial began."""
    return lambda job, now: job.lane.hand[0] - job.marks["x0"] >= mm * 1e-3 - 1e-12


def test_records_come_back_in_order_and_the_lanes_share_the_work():
    system = CountingSystem(2)
    records = [SimpleNamespace(index=k, lane=None, steps=None) for k in range(5)]
    order = []

    def begin(job, now):
        job.record.lane = job.lane.namespace
        job.marks["x0"] = job.lane.hand[0]
        job.marks["spin0"] = system.spins

    def finish(job, now):
        job.record.steps = system.spins - job.marks["spin0"]

    out = run_trials(system, records, [Phase(moved(3), math.inf)], begin=begin, finish=finish,
                     on_done=lambda r: order.append(r.index))
    assert [r.index for r in out] == list(range(5)) and out == records
    assert {r.lane for r in out} == {"/lane0", "/lane1"}  # both lanes took trials
    assert all(r.steps == 3 for r in out)  # each ended when its condition first held
    assert sorted(order) == list(range(5))
    assert not any(lane.recording for lane in system.lanes)


def test_a_phase_ends_at_its_timeout_and_then_may_end_the_trial():
    system = CountingSystem(1)
    seen = []

    def never(job, now):
        return False

    def note(name, carry_on):
        def then(job, now, met):
            seen.append((name, met))
            return carry_on
        return then

    phases = [Phase(never, 0.0, note("first", None)), Phase(never, 0.0, note("second", False)),
              Phase(never, 0.0, note("third", None))]
    run_trials(system, [object(), object()], phases)
    # Timed out (not met) each time; "second" ends the trial, "third" never runs.
    assert seen == [("first", False), ("second", False)] * 2


def test_the_lane_is_recorded_from_the_start_of_a_trial_only():
    system = CountingSystem(1)
    system.lanes[0].path = [(-1.0, np.ones(3))]  # left over from before
    paths = []

    def begin(job, now):
        job.marks["x0"] = job.lane.hand[0]

    run_trials(system, [object()], [Phase(moved(4), math.inf)], begin=begin,
               finish=lambda job, now: paths.append(list(job.lane.path)))
    assert len(paths[0]) == 4 and paths[0][0][0] >= 0.0


def test_a_lane_without_a_hand_waits_and_no_phase_is_refused():
    system = CountingSystem(2)
    system.lanes[1].hand = None

    def begin(job, now):
        job.marks["x0"] = job.lane.hand[0]
        job.record.lane = job.lane.namespace

    records = [SimpleNamespace(lane=None) for _ in range(3)]
    run_trials(system, records, [Phase(moved(1), math.inf)], begin=begin)
    assert [r.lane for r in records] == ["/lane0"] * 3
    with pytest.raises(ValueError, match="at least one phase"):
        run_trials(system, records, [])


def test_recent_speed_over_the_window_and_inf_without_two_samples():
    path = [(t, np.array([0.01 * t, 0.0, 0.0])) for t in np.arange(0.0, 1.0, 0.01)]
    assert recent_speed(path, now=path[-1][0] + 0.001) == pytest.approx(0.009)  # 9 of 10 steps
    assert math.isinf(recent_speed(path[:1], now=0.0))
    assert math.isinf(recent_speed(path, now=5.0))


class _Future:
    def __init__(self, answer=None):
        self.answer = answer

    def done(self):
        return self.answer is not None

    def result(self):
        return self.answer


class _LosingClient:
    """A service client whose first ``lost`` requests are answered into the void."""

    def __init__(self, lost):
        self.lost, self.sent, self.removed = lost, [], []

    def call_async(self, request):
        self.sent.append(request)
        return _Future(None if len(self.sent) <= self.lost else f"answer {len(self.sent)}")

    def remove_pending_request(self, future):
        self.removed.append(future)


def _probe():
    import time

    def spin_until(condition, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not condition():
            time.sleep(0.001)  # a stand-in for spinning: nothing else arrives here
        return bool(condition())
    return SimpleNamespace(spin_until=spin_until)


def test_a_lost_answer_is_asked_again_and_a_silent_server_gives_none():
    from stable_ds_ros.experiment.system import ArmSystem

    client = _LosingClient(lost=2)
    assert ArmSystem.call(_probe(), client, "req", timeout=5.0, resend=0.05) == "answer 3"
    assert client.sent == ["req"] * 3 and len(client.removed) == 2  # no request left pending
    silent = _LosingClient(lost=10**6)
    assert ArmSystem.call(_probe(), silent, "req", timeout=0.2, resend=0.05) is None
    # at most one request per resend period (and one more at the start); each one withdrawn
    assert 1 <= len(silent.sent) <= 5 and len(silent.removed) == len(silent.sent)
