"""Sec. V's random starts on the experiment's lanes: the hand pushed to a start in Omega by a
``~/push`` displacement, then left to the DS (:func:`run_starts`)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .trials import SERIES, Phase, run_trials


@dataclass
class StartTrial:
    """One perturbation: the hand pushed to ``requested``, then left to the DS."""

    index: int
    lane: str
    requested: np.ndarray
    start: np.ndarray | None = None
    final: np.ndarray | None = None
    converged: bool = False
    seconds: float = math.nan
    final_error: float = math.nan
    start_distance: float = math.nan
    status: str = ""
    times: np.ndarray | None = field(default=None, metadata=SERIES)
    path: np.ndarray | None = field(default=None, metadata=SERIES)


def run_starts(system, starts: np.ndarray, target, *, tolerance: float = 0.005,
               timeout: float = 20.0, push_timeout: float = 1.0, settle: float = 1.0,
               settle_speed: float = 0.002, on_trial=None) -> list:
    """Push each lane's hand to the next start and let the DS bring it back.

    A trial converges when the hand comes within ``tolerance`` [m] of ``target`` before
    ``timeout`` [s] after the push; its final error is the distance once the hand moves
    slower than ``settle_speed`` [m/s] (at most ``settle`` s later; at once when it did not
    converge). Lanes take the starts in order, side by side.

    Returns
    -------
    list of StartTrial
        In the order of ``starts``.
    """
    target = np.asarray(target, dtype=float)

    def push(job, now):
        lane = job.lane
        job.record.lane = lane.namespace
        job.marks["before"] = lane.hand.copy()
        system.push(lane, job.record.requested - job.marks["before"])

    def pushed(job, now):
        hand, before, requested = job.lane.hand, job.marks["before"], job.record.requested
        return (np.linalg.norm(hand - before) >= 0.5 * np.linalg.norm(requested - before)
                or np.linalg.norm(hand - requested) < 0.005)

    def started(job, now, met):
        job.record.start = job.lane.hand.copy()
        job.record.start_distance = float(np.linalg.norm(job.record.start - target))
        job.marks["t1"] = now

    def home(job, now):
        return np.linalg.norm(job.lane.hand - target) < tolerance

    def arrived(job, now, met):
        job.record.converged = met
        job.record.seconds = now - job.marks["t1"]
        return met

    def slow(job, now):
        return job.speed(now) < settle_speed

    def finish(job, now):
        trial, lane = job.record, job.lane
        trial.final = lane.hand.copy()
        trial.final_error = float(np.linalg.norm(lane.hand - target))
        trial.status = str(lane.status.get("state", ""))
        if lane.path:
            times, points = zip(*lane.path, strict=True)
            times = np.asarray(times) - job.marks["t1"]
            keep = times >= 0.0  # from the first sample after the push
            trial.times = times[keep]
            trial.path = np.asarray(points)[keep]

    trials = [StartTrial(k, "", start) for k, start in enumerate(np.asarray(starts, dtype=float))]
    phases = (Phase(pushed, push_timeout, started), Phase(home, timeout, arrived),
              Phase(slow, settle))
    return run_trials(system, trials, phases, begin=push, finish=finish, on_done=on_trial)


__all__ = ["StartTrial", "run_starts"]
