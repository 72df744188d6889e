"""Pushes by force on the experiment's lanes, and what is measured of them.

:func:`run_pushes`: each lane's hand, converged (or wherever it is), gets a wrench on
``stable_ds_sim_arm/push_force``; the probe records the hand until it is back within the
tolerance of x* and has stopped. Per push: peak displacement, time to recover, and the tracking
error against the learned field's own rollout from the hand position at the end of the push
(:func:`~.tracking.tracking_error`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .tracking import tracking_error
from .trials import SERIES, Phase, run_trials


def random_forces(n: int, low: float, high: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` forces (n, 3) [N]: directions uniform on the sphere, magnitudes uniform in
    [``low``, ``high``]."""
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return directions * rng.uniform(low, high, size=(n, 1))


@dataclass
class Push:
    """One push by force and the recovery after it (times from the push's onset);
    ``force_norm`` follows from ``force``."""

    index: int
    lane: str
    force: np.ndarray
    force_norm: float = field(init=False, default=math.nan)
    start: np.ndarray | None = None
    recovered: bool = False
    peak_displacement: float = math.nan
    seconds_to_recover: float = math.nan
    tracking_max: float = math.nan
    tracking_rms: float = math.nan
    final_error: float = math.nan
    max_gap: float = math.nan
    times: np.ndarray | None = field(default=None, metadata=SERIES)
    path: np.ndarray | None = field(default=None, metadata=SERIES)
    ideal: np.ndarray | None = field(default=None, metadata=SERIES)

    def __post_init__(self):
        self.force = np.asarray(self.force, dtype=float)
        self.force_norm = float(np.linalg.norm(self.force))


def measure_push(push: Push, model, times, path, push_duration: float, tolerance: float,
                 max_speed: float | None) -> Push:
    """Fill ``push``'s figures from the hand samples (``times`` [s] from the publication).

    The reference is the last sample at or before the publication (the probe may still hold
    older ones); the onset is the last sample before the hand first moves 0.5 mm from it, and
    becomes time 0. The time to recover runs from the onset to the first sample after the last
    one outside ``tolerance`` of x* (0 if it never left); the tracking error from the onset +
    ``push_duration`` on. ``max_gap`` is the largest time between two samples (the probe drops
    states when it falls behind; a peak between two samples is then missed).
    """
    times, path = np.asarray(times, dtype=float), np.asarray(path, dtype=float)
    ref = max(int(np.searchsorted(times, 0.0, side="right")) - 1, 0)
    times, path = times[ref:], path[ref:]
    moved = np.linalg.norm(path - path[0], axis=1)
    first = int(np.argmax(moved > 5e-4)) if (moved > 5e-4).any() else 0
    times = times - times[max(first - 1, 0)]
    push.times, push.path = times, path
    push.peak_displacement = float(moved.max())
    # States the probe missed (a loaded machine): the largest gap between samples [s].
    push.max_gap = float(np.diff(times).max()) if len(times) > 1 else math.nan
    distance = np.linalg.norm(path - model.target, axis=1)
    outside = np.nonzero((distance >= tolerance) & (times >= 0))[0]
    if not len(outside):
        push.seconds_to_recover = 0.0  # never left the tolerance
    elif outside[-1] + 1 < len(times):
        push.seconds_to_recover = float(times[outside[-1] + 1])
    push.final_error = float(distance[-1])
    if times[-1] > push_duration:
        _, errors, push.ideal = tracking_error(model, times, path, push_duration, max_speed)
        push.tracking_max = float(errors.max())
        push.tracking_rms = float(np.sqrt(np.mean(errors ** 2)))
    return push


def run_pushes(system, model, forces: np.ndarray, *, push_duration: float = 0.2,
               tolerance: float = 0.005, timeout: float = 15.0, settle_speed: float = 0.002,
               min_watch: float = 1.0, max_speed: float | None = 0.15, on_push=None) -> list:
    """Push the lanes' hands with ``forces`` (n, 3) [N], in turn, side by side.

    A lane takes the next force once its hand is within ``tolerance`` of x* and slower than
    ``settle_speed`` (or, after ``timeout``, wherever it is). A push *recovers* when, at least
    ``min_watch`` [s] after it, the hand is within ``tolerance`` of x* and has stopped, before
    ``timeout`` [s].

    Returns
    -------
    list of Push
        In the order of ``forces``.
    """
    target = np.asarray(model.target, dtype=float)

    def begin(job, now):
        job.record.lane = job.lane.namespace

    def calm(job, now):
        return job.speed(now) < settle_speed and \
            np.linalg.norm(job.lane.hand - target) < tolerance

    def push(job, now, met):
        lane = job.lane
        job.record.start = lane.hand.copy()
        lane.path, lane.stamped = [], []
        job.marks["stamp0"] = time.time()  # the arms stamp their states with the system clock
        system.push_force(lane, job.record.force)

    def back(job, now):
        return now - job.began >= min_watch and calm(job, now)

    def measure(job, now, met):
        stamps, points = zip(*job.lane.stamped, strict=True)
        measure_push(job.record, model, np.asarray(stamps) - job.marks["stamp0"],
                     np.asarray(points), push_duration, tolerance, max_speed)
        job.record.recovered = met
        if not met:
            job.record.seconds_to_recover = math.nan

    pushes = [Push(k, "", force) for k, force in enumerate(np.asarray(forces, dtype=float))]
    phases = (Phase(calm, timeout, push), Phase(back, timeout, measure))
    return run_trials(system, pushes, phases, begin=begin, on_done=on_push)


__all__ = ["Push", "measure_push", "random_forces", "run_pushes"]
