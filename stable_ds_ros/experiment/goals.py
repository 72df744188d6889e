"""Goal moves on one of the experiment's lanes, and what is measured of them.

:func:`run_goal_moves`: one lane's controller gets new goals on ``stable_ds_controller/goal``;
per goal: accepted or refused (the controller's status reports the active ``goal``), time to
reach it, final error. Skipped, with the reason, when the controller reports no ``goal``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .trials import SERIES, Phase, run_trials


def random_goals(n: int, center, radius: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` points (n, 3) uniform in the ball of ``radius`` [m] around ``center``."""
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = radius * rng.uniform(0.0, 1.0, size=(n, 1)) ** (1.0 / 3.0)
    return np.asarray(center, dtype=float) + directions * radii


@dataclass
class GoalMove:
    """One goal sent to a controller and how the hand got there (times from the publication)."""

    index: int
    goal: np.ndarray
    accepted: bool = False
    reached: bool = False
    seconds_to_reach: float = math.nan
    final_error: float = math.nan
    region: str | None = None
    times: np.ndarray | None = field(default=None, metadata=SERIES)
    path: np.ndarray | None = field(default=None, metadata=SERIES)


def goal_support(lane) -> str | None:
    """None if the lane's controller reports its active ``goal``, else why the phase is skipped."""
    if "goal" not in lane.status:
        return ("the controller's ~/status has no 'goal' (no ~/goal support in this "
                "controller): goal phase skipped")
    return None


def _status_goal(lane):
    goal = lane.status.get("goal")
    return None if goal is None else np.asarray(goal, dtype=float)


def run_goal_moves(system, lane, goals: np.ndarray, *, tolerance: float = 0.005,
                   timeout: float = 20.0, accept_timeout: float = 2.0, settle: float = 1.0,
                   settle_speed: float = 0.002, on_move=None) -> list:
    """Send ``goals`` (n, 3) one after the other to ``lane``'s controller.

    A goal is *accepted* when the controller's status reports it within 1e-6 m before
    ``accept_timeout`` [s] (else refused: the controller keeps its goal); *reached* when the
    hand comes within ``tolerance`` of it before ``timeout``; the final error is taken once the
    hand has stopped (slower than ``settle_speed``, at most ``settle`` s later).

    Returns
    -------
    list of GoalMove
        In the order of ``goals``.
    """
    def send(job, now):
        job.marks["t0"] = now
        system.send_goal(job.lane, job.record.goal)

    def reported(job, now):
        active = _status_goal(job.lane)
        return active is not None and active.shape == (3,) and \
            np.linalg.norm(active - job.record.goal) < 1e-6

    def accepted(job, now, met):
        job.record.accepted = met
        return met  # a refused goal ends its trial

    def there(job, now):
        return np.linalg.norm(job.lane.hand - job.record.goal) < tolerance

    def reached(job, now, met):
        job.record.reached = met
        job.record.seconds_to_reach = now - job.marks["t0"] if met else math.nan

    def stopped(job, now):
        return job.speed(now) < settle_speed and now - job.began > 0.1

    def settled(job, now, met):
        move = job.record
        move.final_error = float(np.linalg.norm(job.lane.hand - move.goal))
        # Where the controller says the hand is (INSIDE_CERTIFIED, INSIDE_OMEGA, OUTSIDE).
        region = job.lane.status.get("region")
        move.region = None if region is None else str(region)

    def finish(job, now):
        if job.lane.path:
            times, points = zip(*job.lane.path, strict=True)
            job.record.times = np.asarray(times) - job.marks["t0"]
            job.record.path = np.asarray(points)

    moves = [GoalMove(k, goal) for k, goal in enumerate(np.asarray(goals, dtype=float))]
    phases = (Phase(reported, accept_timeout, accepted), Phase(there, timeout, reached),
              Phase(stopped, settle, settled))
    return run_trials(system, moves, phases, begin=send, finish=finish, lanes=[lane],
                      on_done=on_move)


__all__ = ["GoalMove", "goal_support", "random_goals", "run_goal_moves"]
