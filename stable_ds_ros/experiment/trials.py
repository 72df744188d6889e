"""The one trial engine of the experiment: trials run side by side on the lanes, phase by phase.

A trial (a push by force, a goal move, a random start) is a record and a sequence of phases
(:class:`Phase`). :func:`run_trials` gives each free lane the next record, records the lane's
hand from then on, and moves each lane's trial to its next phase when the phase's condition
holds or its timeout passes; the probe spins between the checks, so no lane waits for another.
The kinds of trial are :func:`~.pushes.run_pushes`, :func:`~.goals.run_goal_moves` and
:func:`~.starts.run_starts`.
"""
from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ..learning.modelfile import jsonable

#: Field metadata of a record's sample series (times, paths): kept on the record, not in
#: :func:`as_record` (the figures draw them; ``summary.json`` holds the figures of each trial).
SERIES = {"series": True}


def as_record(record) -> dict:
    """A trial record (a dataclass) as JSON-ready values: every field but its sample series
    (:data:`SERIES`), numpy values as lists and Python numbers
    (:func:`~stable_ds_ros.learning.modelfile.jsonable`; NaN stays NaN)."""
    return {f.name: jsonable(getattr(record, f.name)) for f in fields(record)
            if not f.metadata.get("series")}


def recent_speed(path: list, now: float, window: float = 0.1) -> float:
    """Hand speed [m/s] over the last ``window`` s of ``path`` ((monotonic time, hand) pairs);
    inf with fewer than two samples there. Reads only the tail."""
    k = len(path)
    while k > 0 and path[k - 1][0] >= now - window:
        k -= 1
    if len(path) - k < 2:
        return math.inf
    return float(np.linalg.norm(path[-1][1] - path[k][1])) / window


@dataclass
class Job:
    """A trial under way on a lane: its record, its phase, and what the phases noted."""

    record: Any
    lane: Any
    began: float  # when the current phase began [s, time.monotonic]
    phase: int = 0
    marks: dict = field(default_factory=dict)

    def speed(self, now: float) -> float:
        """The hand's speed [m/s] over the last 0.1 s of what was recorded."""
        return recent_speed(self.lane.path, now)


@dataclass(frozen=True)
class Phase:
    """One stage of a trial.

    It ends when ``until(job, now)`` holds or ``timeout`` [s] after it began; then
    ``then(job, now, met)`` records what it found (``met``: the condition held) and may return
    False to end the trial there.
    """

    until: Callable[[Job, float], bool]
    timeout: float
    then: Callable[[Job, float, bool], bool | None] | None = None


def run_trials(system, records: Sequence, phases: Sequence[Phase], *,
               begin: Callable[[Job, float], None] | None = None,
               finish: Callable[[Job, float], None] | None = None,
               lanes: Sequence | None = None, on_done=None) -> list:
    """Run one trial per record on ``lanes`` (default all of ``system``'s), side by side.

    A free lane whose hand is known takes the next record: its ``path`` and ``stamped`` are
    emptied and recorded from then on, ``begin(job, now)`` starts the trial, and the phases run
    in turn; after the last (or one whose ``then`` returned False) the recording stops,
    ``finish(job, now)`` completes the record and ``on_done(record)`` is called.

    Parameters
    ----------
    system : ArmSystem
        Or any object with ``lanes`` and ``spin_some()`` (the probe's spin).
    records : sequence
        One record per trial, filled in by the phases.
    phases : sequence of Phase

    Returns
    -------
    list
        The records, in the order given.
    """
    if not phases:
        raise ValueError("run_trials needs at least one phase, got none")
    lanes = list(system.lanes if lanes is None else lanes)
    done = [None] * len(records)
    queue = deque(range(len(records)))
    active: dict[str, tuple[int, Job]] = {}
    for lane in lanes:
        lane.recording = False
    while queue or active:
        now = time.monotonic()
        for lane in lanes:
            if lane.namespace not in active:
                if queue and lane.hand is not None:
                    k = queue.popleft()
                    job = Job(records[k], lane, now)
                    lane.path, lane.stamped, lane.recording = [], [], True
                    if begin is not None:
                        begin(job, now)
                    active[lane.namespace] = (k, job)
                continue
            k, job = active[lane.namespace]
            phase = phases[job.phase]
            met = bool(phase.until(job, now))
            if not met and now - job.began < phase.timeout:
                continue
            carry_on = phase.then(job, now, met) if phase.then is not None else True
            job.phase += 1
            job.began = now
            if carry_on is not False and job.phase < len(phases):
                continue
            lane.recording = False
            if finish is not None:
                finish(job, now)
            done[k] = job.record
            del active[lane.namespace]
            if on_done is not None:
                on_done(job.record)
        system.spin_some()
    return done


__all__ = ["SERIES", "Job", "Phase", "as_record", "recent_speed", "run_trials"]
