"""Model hand-off without ROS: what a model file and a model must pass before the controller runs
them (:func:`check_model_file`, :func:`accept_model`), and the worker thread that loads and
checks them off the control loop (:class:`ModelWorker`).

A model moves the attractor as a goal does, so it passes the checks of a goal
(:meth:`.control.ArmController.set_goal`): its x* must be in reach, and while the arm is commanded
it must lie within ``max_model_shift`` of the current goal.
"""
from __future__ import annotations

import os
import stat
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from .control import check_model
from .goal import reach_error
from .identity import check_model_robot
from .kinematics import ArmKinematics

#: The first bytes of a ``.npz`` (a zip archive; its first entry's local file header).
ZIP_MAGIC = b"PK\x03\x04"

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def _kind(mode: int) -> str:
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def check_model_file(path: str, max_bytes: int) -> None:
    """Refuse, without blocking, what cannot be a model file.

    The path is examined with ``stat`` before anything opens it, so a device, a folder or a FIFO
    is never read; a regular file is opened non-blocking, checked to be the file just examined,
    and only its first four bytes are read (a ``.npz`` is a zip archive). The full parse, the
    format version and the certificate come later (:func:`read_model_file`, the proof).

    Raises
    ------
    ValueError
        ``model_path '<path>' refused: ...`` with the reason: empty, does not exist, is a
        directory / FIFO / character device / ..., larger than ``max_bytes``, empty file, not a
        model (no zip header).
    """
    _read_checked(path, max_bytes, len(ZIP_MAGIC))


def read_model_file(path: str, max_bytes: int) -> bytes:
    """The whole content of a model file, after the checks of :func:`check_model_file`.

    Read once from one descriptor, never more than ``max_bytes``: the caller parses these bytes
    (a private copy), so the file cannot be swapped for another between checks and use.
    """
    return _read_checked(path, max_bytes, None)


def _read_checked(path: str, max_bytes: int, head: int | None) -> bytes:
    """``head`` bytes (None: all) of ``path`` once it is known to be a regular file no larger
    than ``max_bytes`` starting with the zip header; ValueError naming the reason."""
    if not isinstance(path, str) or not path:
        raise ValueError(f"model_path must be a non-empty path, got {path!r}")

    def refuse(why: str) -> ValueError:
        return ValueError(f"model_path {path!r} refused: {why}")

    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise refuse("the file does not exist") from None
    except OSError as exc:
        raise refuse(f"cannot stat it: {exc.strerror or exc}") from None
    if not stat.S_ISREG(info.st_mode):
        raise refuse(f"it is {_kind(info.st_mode)}, not a regular file")
    if info.st_size > max_bytes:
        raise refuse(f"it is {info.st_size} bytes, larger than max_model_bytes ({max_bytes})")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise refuse(f"cannot open it: {exc.strerror or exc}") from None
    try:
        opened = os.fstat(fd)
        if (opened.st_dev, opened.st_ino) != (info.st_dev, info.st_ino) \
                or not stat.S_ISREG(opened.st_mode):
            raise refuse("it was replaced while being checked")
        chunks, left = [], len(ZIP_MAGIC) if head is not None else max_bytes + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > max_bytes:
        raise refuse(f"it grew beyond max_model_bytes ({max_bytes}) while being read")
    if data[:len(ZIP_MAGIC)] != ZIP_MAGIC:
        what = "an empty file" if not data else f"it starts with {data[:4]!r}"
        raise refuse(f"not a model: {what}, a model file (.npz) is a zip archive")
    return data


@dataclass(frozen=True)
class HandoffContext:
    """What a model is accepted against: the controller as it was when the check was asked for.

    Attributes
    ----------
    enabled : bool
        Whether the arm is commanded (or will be once a first model is accepted: ``autostart``).
    goal : ndarray, shape (3,), or None
        The active goal; None before any model runs.
    start : ndarray, shape (n,)
        Joints the reach check starts from: the measured joints, else the rest posture.
    max_shift : float
        ``max_model_shift`` [m].
    tolerance : float
        ``goal_tolerance`` [m]: a model's x* is in reach if the IK gets this close.
    """

    enabled: bool
    goal: np.ndarray | None
    start: np.ndarray
    max_shift: float
    tolerance: float

    def same(self, other: HandoffContext) -> bool:
        """True if ``other`` decides as this one does (same enable state and goal)."""
        if self.enabled != other.enabled or (self.goal is None) != (other.goal is None):
            return False
        return self.goal is None or bool(np.array_equal(self.goal, other.goal))


def accept_model(model, kinematics: ArmKinematics, context: HandoffContext,
                 robot: Mapping | None = None) -> np.ndarray:
    """Decide whether the controller may run ``model``; return its x* (3,).

    Every check a model must pass before it replaces the running one, in one place (the
    certificate is :func:`load_model`'s): learned for this chain or frame (``robot``, the
    record the model file keeps, :func:`.identity.check_model_robot`; None: a file older than
    those records, learned on the iCub's right arm); a usable 3-D velocity model
    (:func:`.control.check_model`); x* within reach (:func:`.goal.reach_error` from
    ``context.start`` gets within ``context.tolerance``, as for a goal); while
    ``context.enabled`` with a goal, x* within ``context.max_shift`` of it (a model farther
    away is taken only while disabled, so the arm moves there only after ``~/enable``).

    Raises
    ------
    ValueError, TypeError
        The reason, naming the model's x*, the limit and the actual value.
    """
    check_model_robot(robot, kinematics)
    target = np.asarray(check_model(model).target, dtype=float)
    if not np.isfinite(target).all():
        raise ValueError(f"the model's x* must be finite, got {target.tolist()}")
    error = reach_error(kinematics, context.start, target, context.tolerance)
    if error > context.tolerance:
        raise ValueError(f"the model's x* {_fmt(target)} is outside the arm's reach: position IK "
                         f"gets within {error:.4g} m of it (goal_tolerance "
                         f"{context.tolerance:g} m)")
    if context.enabled and context.goal is not None:
        shift = float(np.linalg.norm(target - context.goal))
        if shift > context.max_shift:
            raise ValueError(f"the model's x* {_fmt(target)} is {shift:.4g} m from the current "
                             f"goal {_fmt(context.goal)}; max_model_shift is "
                             f"{context.max_shift:g} m while enabled (disable to take it)")
    return target


@dataclass(frozen=True)
class Job:
    """One model to check: ``path``, the ``context`` to accept it against, a sequence number;
    ``loaded`` ``(model, certificate, robot record)`` when only the acceptance is to be run
    again."""

    number: int
    path: str
    context: HandoffContext
    loaded: tuple | None = None


@dataclass(frozen=True)
class Outcome:
    """What the worker found of a :class:`Job`: the model and certificate, or the refusal."""

    job: Job
    model: object = None
    certificate: dict | None = None
    refused: str = ""
    robot: Mapping | None = None  # the model file's record of its robot


class ModelWorker:
    """Runs ``check(job) -> Outcome`` on a thread of its own; the loop polls for the result.

    :meth:`submit` never waits: the newest job replaces one still queued, and a job submitted
    while another runs makes that one's outcome stale (dropped, never returned). :meth:`poll`
    takes the finished outcome of the newest job, if any, without waiting for a lock held
    longer than a few instructions.
    """

    def __init__(self, check: Callable[[Job], Outcome], name: str = "model_worker") -> None:
        self._check = check
        self._cond = threading.Condition()
        self._queued: Job | None = None
        self._running: Job | None = None
        self._done: Outcome | None = None
        self._latest = 0
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, path: str, context: HandoffContext, loaded: tuple | None = None) -> Job:
        """Queue a check of ``path``; it supersedes every earlier job."""
        with self._cond:
            self._latest += 1
            job = Job(self._latest, path, context, loaded)
            self._queued, self._done = job, None
            self._cond.notify()
        return job

    @property
    def pending(self) -> str:
        """Path of the newest job while it is queued or running; "" when none is."""
        with self._cond:
            for job in (self._queued, self._running):
                if job is not None and job.number == self._latest:
                    return job.path
        return ""

    @property
    def idle(self) -> bool:
        """True when no job is queued or running and no outcome waits for :meth:`poll`."""
        with self._cond:
            return self._queued is None and self._running is None and self._done is None

    def stale(self, job: Job) -> bool:
        """True once a newer job has been submitted: ``job``'s outcome will be dropped."""
        return job.number != self._latest

    def poll(self) -> Outcome | None:
        """The outcome of the newest job once it is done (returned once), else None."""
        with self._cond:
            done, self._done = self._done, None
        return done

    def stop(self) -> None:
        """Let the thread end after its current job (it is a daemon: exit does not wait)."""
        with self._cond:
            self._stop = True
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._queued is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                job, self._queued, self._running = self._queued, None, self._queued
            try:
                outcome = self._check(job)
            except Exception as exc:  # a failing check refuses the model
                outcome = Outcome(job, refused=f"{type(exc).__name__}: {exc}")
            with self._cond:
                self._running = None
                if job.number == self._latest:
                    self._done = outcome


def _fmt(x: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(c):.4f}" for c in x) + "]"
