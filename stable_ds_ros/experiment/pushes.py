"""Pushes by force and goal moves on the experiment's lanes, and what is measured of them.

* :func:`run_pushes`: each lane's hand, converged (or wherever it is), gets a wrench on
  ``stable_ds_sim_arm/push_force``; the probe records the hand until it is back within the
  tolerance of x* and has stopped. Per push: peak displacement, time to recover, and the tracking
  error against the learned field's own rollout from the hand position at the end of the push
  (:func:`tracking_error`).
* :func:`run_goal_moves`: one lane's controller gets new goals on ``stable_ds_controller/goal``;
  per goal: accepted or refused (the controller's status reports the active ``goal``), time to
  reach it, final error. Skipped, with the reason, when the controller reports no ``goal``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..learning.metrics import rollout


def random_forces(n: int, low: float, high: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` forces (n, 3) [N]: directions uniform on the sphere, magnitudes uniform in
    [``low``, ``high``]."""
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return directions * rng.uniform(low, high, size=(n, 1))


def random_goals(n: int, center, radius: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` points (n, 3) uniform in the ball of ``radius`` [m] around ``center``."""
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = radius * rng.uniform(0.0, 1.0, size=(n, 1)) ** (1.0 / 3.0)
    return np.asarray(center, dtype=float) + directions * radii


def field_rollout(model, x0, times: np.ndarray, max_speed: float | None = None,
                  dt: float = 0.002) -> np.ndarray:
    """The learned field's path from ``x0`` (3,) at ``times`` (m,) [s, from 0]: RK4 of
    ``x' = v(x)``, ``v`` clamped to ``max_speed`` [m/s] as the controller clamps it (None: not)."""
    def velocity(x):
        v = model.velocity(x)
        if max_speed is None:
            return v
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        return v * np.minimum(1.0, max_speed / np.maximum(speed, 1e-12))

    times = np.asarray(times, dtype=float)
    n = int(math.ceil(max(float(times.max(initial=0.0)), dt) / dt))
    path = rollout(velocity, np.asarray(x0, dtype=float), dt, n)[:, 0, :]
    grid = np.arange(n + 1) * dt
    return np.stack([np.interp(times, grid, path[:, k]) for k in range(path.shape[1])], axis=1)


def tracking_error(model, times: np.ndarray, path: np.ndarray, t_end: float,
                   max_speed: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distance between the hand and the field's rollout from where the push left it.

    Parameters
    ----------
    times, path : arrays (m,), (m, 3)
        Hand samples [s, m] (times from the push's onset).
    t_end : float
        End of the push [s]; the rollout starts at the hand position interpolated there.

    Returns
    -------
    (times, errors, rollout)
        The sample times from ``t_end`` on, the distances [m] there and the rollout (k, 3).
    """
    times, path = np.asarray(times, dtype=float), np.asarray(path, dtype=float)
    x_end = np.array([np.interp(t_end, times, path[:, k]) for k in range(3)])
    keep = times >= t_end
    later = np.concatenate(([t_end], times[keep]))
    hand = np.vstack((x_end, path[keep]))
    ideal = field_rollout(model, x_end, later - t_end, max_speed)
    return later, np.linalg.norm(hand - ideal, axis=1), ideal


def _recent_speed(path: list, now: float, window: float = 0.1) -> float:
    """Hand speed [m/s] over the last ``window`` s of ``path`` ((monotonic time, hand) pairs);
    inf with fewer than two samples there. Reads only the tail."""
    k = len(path)
    while k > 0 and path[k - 1][0] >= now - window:
        k -= 1
    if len(path) - k < 2:
        return math.inf
    return float(np.linalg.norm(path[-1][1] - path[k][1])) / window


@dataclass
class Push:
    """One push by force and the recovery after it (times from the push's onset)."""

    index: int
    lane: str
    force: np.ndarray
    start: np.ndarray | None = None
    recovered: bool = False
    peak_displacement: float = math.nan
    seconds_to_recover: float = math.nan
    tracking_max: float = math.nan
    tracking_rms: float = math.nan
    final_error: float = math.nan
    max_gap: float = math.nan
    times: np.ndarray | None = None
    path: np.ndarray | None = None
    ideal: np.ndarray | None = None

    def to_dict(self) -> dict:
        def vec(v):
            return None if v is None else [float(c) for c in v]
        return {"index": self.index, "lane": self.lane, "force": vec(self.force),
                "force_norm": float(np.linalg.norm(self.force)), "start": vec(self.start),
                "recovered": self.recovered, "peak_displacement": self.peak_displacement,
                "seconds_to_recover": self.seconds_to_recover,
                "tracking_max": self.tracking_max, "tracking_rms": self.tracking_rms,
                "final_error": self.final_error, "max_gap": self.max_gap}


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
    forces = np.asarray(forces, dtype=float)
    target = np.asarray(model.target, dtype=float)
    pushes: list[Push | None] = [None] * len(forces)
    queue = list(range(len(forces)))
    active: dict[str, dict] = {}
    waiting: dict[str, float] = {}
    for lane in system.lanes:
        lane.recording = False

    def speed(lane, now):
        return _recent_speed(lane.path, now)

    while queue or active:
        now = time.monotonic()
        for lane in system.lanes:
            job = active.get(lane.namespace)
            if job is None:
                if not queue or lane.hand is None:
                    continue
                if lane.namespace not in waiting:  # watch the hand settle before pushing
                    waiting[lane.namespace] = now
                    lane.path, lane.stamped, lane.recording = [], [], True
                    continue
                calm = speed(lane, now) < settle_speed and \
                    np.linalg.norm(lane.hand - target) < tolerance
                if not calm and now - waiting[lane.namespace] < timeout:
                    continue
                del waiting[lane.namespace]
                k = queue.pop(0)
                push = Push(k, lane.namespace, forces[k], start=lane.hand.copy())
                lane.path, lane.stamped = [], []
                stamp0 = time.time()  # the arms stamp their states with the system clock
                system.push_force(lane, forces[k])
                active[lane.namespace] = {"push": push, "t0": now, "stamp0": stamp0}
                continue
            push, t0 = job["push"], job["t0"]
            near = np.linalg.norm(lane.hand - target) < tolerance
            done = now - t0 >= min_watch and near and speed(lane, now) < settle_speed
            if not done and now - t0 < timeout:
                continue
            lane.recording = False
            stamps, points = zip(*lane.stamped, strict=True)
            measure_push(push, model, np.asarray(stamps) - job["stamp0"], np.asarray(points),
                         push_duration, tolerance, max_speed)
            push.recovered = bool(done)
            if not done:
                push.seconds_to_recover = math.nan
            pushes[push.index] = push
            del active[lane.namespace]
            if on_push is not None:
                on_push(push)
        system.spin_some()
    return pushes


@dataclass
class GoalMove:
    """One goal sent to a controller and how the hand got there (times from the publication)."""

    index: int
    goal: np.ndarray
    accepted: bool = False
    reached: bool = False
    seconds_to_reach: float = math.nan
    final_error: float = math.nan
    times: np.ndarray | None = None
    path: np.ndarray | None = None
    region: str | None = None

    def to_dict(self) -> dict:
        return {"index": self.index, "goal": [float(c) for c in self.goal],
                "accepted": self.accepted, "reached": self.reached,
                "seconds_to_reach": self.seconds_to_reach, "final_error": self.final_error,
                "region": self.region}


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
    """
    moves = []
    for k, goal in enumerate(np.asarray(goals, dtype=float)):
        move = GoalMove(k, goal)
        lane.path, lane.stamped, lane.recording = [], [], True
        t0 = time.monotonic()
        system.send_goal(lane, goal)
        move.accepted = system.spin_until(
            lambda g=goal: (s := _status_goal(lane)) is not None and s.shape == (3,)
            and np.linalg.norm(s - g) < 1e-6, accept_timeout)
        if move.accepted:
            move.reached = system.spin_until(
                lambda g=goal: np.linalg.norm(lane.hand - g) < tolerance, timeout)
            move.seconds_to_reach = time.monotonic() - t0 if move.reached else math.nan
            t_settle = time.monotonic()

            def stopped(t_settle=t_settle):
                now = time.monotonic()
                return _recent_speed(lane.path, now) < settle_speed and now - t_settle > 0.1
            system.spin_until(stopped, settle)
            move.final_error = float(np.linalg.norm(lane.hand - goal))
            # Where the controller says the hand is (INSIDE_CERTIFIED, INSIDE_OMEGA, OUTSIDE).
            region = lane.status.get("region")
            move.region = None if region is None else str(region)
        lane.recording = False
        if lane.path:
            times, points = zip(*lane.path, strict=True)
            move.times, move.path = np.asarray(times) - t0, np.asarray(points)
        moves.append(move)
        if on_move is not None:
            on_move(move)
    return moves


__all__ = ["GoalMove", "Push", "field_rollout", "goal_support", "measure_push", "random_forces",
           "random_goals", "run_goal_moves", "run_pushes", "tracking_error"]
