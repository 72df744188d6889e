"""Model hand-off without ROS: the acceptance checks a model passes before the controller runs it,
the file checks that never block, and the worker whose newest job wins."""
import os
import threading
import time

import numpy as np
import pytest

from stable_ds_ros.robot import ArmKinematics
from stable_ds_ros.robot.handoff import (
    HandoffContext,
    ModelWorker,
    Outcome,
    accept_model,
    check_model_file,
    read_model_file,
)

pytestmark = pytest.mark.timeout(60)


class Field:
    """A linear field to ``target``: enough of a model for the acceptance checks."""

    def __init__(self, target):
        self.target = np.asarray(target, dtype=float)

    def velocity(self, X):
        return self.target - X


def _outcome(worker, timeout=10.0):
    """The worker's next outcome, polled as the loop does, or None after ``timeout`` seconds."""
    deadline, tick = time.monotonic() + timeout, threading.Event()
    while time.monotonic() < deadline:
        outcome = worker.poll()
        if outcome is not None:
            return outcome
        tick.wait(0.01)
    return None


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics()


def _context(kin, enabled, goal=None, max_shift=0.1):
    return HandoffContext(enabled=enabled, goal=None if goal is None else np.asarray(goal),
                          start=kin.rest.copy(), max_shift=max_shift, tolerance=0.005)


def test_a_reachable_model_near_the_goal_is_accepted_while_enabled(kin):
    hand = kin.forward(kin.rest)
    x_star = hand + [0.0, 0.0, 0.02]
    goal = x_star + [0.03, 0.0, 0.0]
    np.testing.assert_array_equal(accept_model(Field(x_star), kin, _context(kin, True, goal)),
                                  x_star)
    # The first model (no goal yet) is judged by its reach alone, enabled (autostart) or not.
    accept_model(Field(x_star), kin, _context(kin, True))


def test_a_model_out_of_reach_is_refused_enabled_or_not(kin):
    far = kin.forward(kin.rest) + [0.6, 0.0, 0.0]
    for enabled in (True, False):
        with pytest.raises(ValueError, match="outside the arm's reach: position IK gets within"):
            accept_model(Field(far), kin, _context(kin, enabled, far))


def test_a_model_far_from_the_goal_is_taken_only_while_disabled(kin):
    hand = kin.forward(kin.rest)
    x_star = hand + [0.0, 0.0, 0.02]
    goal = x_star + [0.0, 0.15, 0.0]  # x* is in reach, but 0.15 m from where the arm goes
    with pytest.raises(ValueError, match=r"0\.15 m from the current goal .* max_model_shift is "
                                         r"0\.1 m while enabled"):
        accept_model(Field(x_star), kin, _context(kin, True, goal))
    accept_model(Field(x_star), kin, _context(kin, False, goal))
    accept_model(Field(x_star), kin, _context(kin, True, goal, max_shift=0.2))


def test_what_is_not_a_usable_model_is_refused(kin):
    with pytest.raises(TypeError, match="velocity"):
        accept_model(object(), kin, _context(kin, False))
    with pytest.raises(ValueError, match="shape"):
        accept_model(Field([0.1, 0.2]), kin, _context(kin, False))
    with pytest.raises(ValueError, match="finite"):
        accept_model(Field([np.nan, 0.0, 0.0]), kin, _context(kin, False))


def test_contexts_differ_by_enable_state_and_goal(kin):
    a = _context(kin, True, [0.1, 0.2, 0.3])
    assert a.same(_context(kin, True, [0.1, 0.2, 0.3], max_shift=0.5))
    assert not a.same(_context(kin, False, [0.1, 0.2, 0.3]))
    assert not a.same(_context(kin, True, [0.1, 0.2, 0.31]))
    assert not a.same(_context(kin, True))


def test_file_checks_name_what_the_file_is_and_never_read_a_device_or_fifo(tmp_path):
    model = tmp_path / "model.npz"
    np.savez(model, x=np.arange(3.0))
    check_model_file(str(model), 1 << 20)
    assert read_model_file(str(model), 1 << 20) == model.read_bytes()
    fifo = tmp_path / "fifo.npz"
    os.mkfifo(fifo)  # nobody writes to it: opening it for reading would block forever
    (tmp_path / "empty.npz").write_bytes(b"")
    (tmp_path / "text.npz").write_text("not a model")
    for path, reason in [("/dev/zero", "it is a character device, not a regular file"),
                         (str(tmp_path), "it is a directory, not a regular file"),
                         (str(fifo), "it is a FIFO (named pipe), not a regular file"),
                         (str(tmp_path / "missing.npz"), "the file does not exist"),
                         (str(tmp_path / "empty.npz"), "not a model: an empty file"),
                         (str(tmp_path / "text.npz"), "not a model: it starts with b'not '")]:
        for check in (check_model_file, read_model_file):
            with pytest.raises(ValueError, match="refused: " + reason.replace("(", r"\(")
                               .replace(")", r"\)")):
                check(path, 1 << 20)
    size = model.stat().st_size
    for check in (check_model_file, read_model_file):
        with pytest.raises(ValueError, match=f"it is {size} bytes, larger than max_model_bytes "
                                             f"\\({size - 1}\\)"):
            check(str(model), size - 1)
        with pytest.raises(ValueError, match="non-empty path"):
            check("", 1 << 20)


def test_the_newest_job_supersedes_one_being_checked(kin):
    started, release = threading.Event(), threading.Event()
    seen = []

    def check(job):
        seen.append(job.path)
        if job.path == "first":
            started.set()
            assert release.wait(10.0)
        return Outcome(job, model=job.path, certificate={})

    worker = ModelWorker(check)
    try:
        context = _context(kin, False)
        assert worker.idle and worker.pending == ""
        first = worker.submit("first", context)
        assert started.wait(10.0)
        assert worker.pending == "first" and not worker.stale(first)
        worker.submit("second", context)
        assert worker.stale(first) and worker.pending == "second"
        assert worker.poll() is None  # nothing finished yet
        release.set()
        outcome = _outcome(worker)
        assert outcome.job.path == "second" and outcome.model == "second"
        assert seen == ["first", "second"]  # first was checked, its outcome dropped
        assert worker.poll() is None and worker.idle
    finally:
        worker.stop()


def test_a_check_that_raises_refuses_the_model(kin):
    def check(job):
        raise RuntimeError("boom")

    worker = ModelWorker(check)
    try:
        worker.submit("x", _context(kin, False))
        outcome = _outcome(worker)
        assert outcome.refused == "RuntimeError: boom" and outcome.model is None
    finally:
        worker.stop()
