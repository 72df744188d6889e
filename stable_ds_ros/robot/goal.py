"""Moving the attractor at run time, and where the stability guarantee of the field holds.

A learned field moved to a goal ``g`` is ``x' = v(x - g + x*)`` (:meth:`StableDS.translated`):
its candidate, its region Omega and its certificate move with it. This module holds what the
controller adds around that: the checks a goal must pass (:func:`check_goal_shift`,
:func:`reach_error`) and the region a hand position lies in (:class:`Guarantee`), with the
straight-line approach used outside Omega (:func:`approach_velocity`). No ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kinematics import ArmKinematics

INSIDE_CERTIFIED = "INSIDE_CERTIFIED"
"""In the certified sublevel set ``{x in Omega : L(x) < level}``: convergence is proven."""
INSIDE_OMEGA = "INSIDE_OMEGA"
"""In Omega (where L-dot < 0 is proven if the certificate is), not in the sublevel set."""
OUTSIDE = "OUTSIDE"
"""Outside Omega: the field there is an extrapolation, nothing is known about it."""
REGIONS = (INSIDE_CERTIFIED, INSIDE_OMEGA, OUTSIDE)

#: A goal closer than this [m] to the learned target restores the learned model itself.
RESTORE_DISTANCE = 1e-9
#: :func:`reach_error` stops once ``STALL_STEPS`` steps in a row got no closer than
#: ``STALL_PROGRESS`` [m]: the chain is stuck on a limit or at the edge of its workspace.
STALL_STEPS, STALL_PROGRESS = 25, 1e-4


@dataclass(frozen=True)
class Guarantee:
    """Where a model's proof holds: its box Omega and the certified level of L.

    Attributes
    ----------
    region : ndarray, shape (2, d), or None
        Omega as ``[lower; upper]``; None for a model without one (an analytic field, a test
        double): then every point counts as inside Omega.
    level : float or None
        ``{x in Omega : L(x) < level}`` is the certified region of attraction; None unless the
        model's certificate is proven.
    """

    region: np.ndarray | None
    level: float | None

    @classmethod
    def of(cls, model) -> Guarantee:
        """Omega and the certified level of ``model`` (a StableDS, translated or not)."""
        region = getattr(model, "region", None)
        if region is not None:
            region = np.asarray(region, dtype=float)
        report = getattr(model, "report", None)
        cert = getattr(report, "certificate", None)
        level = None
        if cert is not None and cert.proven and cert.level is not None and cert.level > 0:
            level = float(cert.level)
        return cls(region, level)

    def inside(self, x: np.ndarray) -> bool:
        """True if ``x`` (d,) lies in Omega (boundary included)."""
        if self.region is None:
            return True
        return bool(np.all(x >= self.region[0]) and np.all(x <= self.region[1]))

    def classify(self, model, x: np.ndarray) -> str:
        """One of :data:`REGIONS` for the hand position ``x`` (d,)."""
        if not self.inside(x):
            return OUTSIDE
        if self.level is None:
            return INSIDE_OMEGA
        try:
            value = float(model.lyapunov(x[None, :])[0])
        except Exception:  # a candidate failing here proves nothing
            return INSIDE_OMEGA
        return INSIDE_CERTIFIED if value < self.level else INSIDE_OMEGA


def approach_velocity(x: np.ndarray, goal: np.ndarray, speed: float) -> np.ndarray:
    """``speed`` [m/s] along the straight line from ``x`` to ``goal`` (zero at the goal).

    Omega is a box that contains the goal, so the segment ends inside Omega: a hand outside
    enters it on this line.
    """
    delta = goal - x
    norm = math.sqrt(float(delta @ delta))
    if norm == 0.0:
        return np.zeros_like(x)
    return delta * (speed / norm)


def check_goal_shift(goal, learned_target: np.ndarray, max_shift: float) -> np.ndarray:
    """``goal`` as a finite (3,) array within ``max_shift`` [m] of the learned target x*.

    Raises
    ------
    ValueError
        Wrong shape, NaN/inf, or farther than ``max_shift`` from x*.
    """
    goal = np.asarray(goal, dtype=float)
    if goal.shape != learned_target.shape:
        raise ValueError(f"goal must have shape {learned_target.shape}, got {goal.shape}")
    if not np.isfinite(goal).all():
        raise ValueError(f"goal must be finite, got {goal.tolist()}")
    shift = float(np.linalg.norm(goal - learned_target))
    if shift > max_shift:
        raise ValueError(f"goal {_fmt(goal)} is {shift:.4g} m from the learned target x* "
                         f"{_fmt(learned_target)}; max_goal_shift is {max_shift:g} m")
    return goal


def reach_error(kinematics: ArmKinematics, q0: np.ndarray, goal: np.ndarray,
                tolerance: float, iterations: int = 400, dt: float = 0.05) -> float:
    """How close the chain gets to ``goal`` [m] by position IK from the joints ``q0``.

    Iterates :meth:`ArmKinematics.ik_velocity` (damped least squares within the joint position
    and speed limits) toward ``goal``, stopping once within ``tolerance``; the result is the
    smallest distance seen. A goal is in reach if the result is ``<= tolerance``. With the
    default 400 steps of 50 ms every joint can travel 20 s at its speed limit, farther than
    any joint range; a goal still missed is out of the arm's reach (or behind a joint limit
    seen from ``q0``). The iteration also stops when it stalls (:data:`STALL_STEPS`), so a
    goal out of reach costs a few ms, not a whole budget, in the node's callback.

    Parameters
    ----------
    kinematics : ArmKinematics
    q0 : ndarray, shape (n,)
        Start (the measured joints, or the rest posture before a joint state).
    goal : ndarray, shape (3,)
        Hand position in the base frame [m].
    tolerance : float
        [m], > 0.
    """
    q = kinematics.clip(np.asarray(q0, dtype=float))
    best, since = math.inf, 0
    for _ in range(int(iterations)):
        error = goal - kinematics.forward(q)
        distance = math.sqrt(float(error @ error))
        since = 0 if distance < best - STALL_PROGRESS else since + 1
        best = min(best, distance)
        if best <= tolerance or since >= STALL_STEPS:
            break
        q = kinematics.ik_velocity(q, error / dt, dt).q_next
    return best


def _fmt(x: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(c):.4f}" for c in x) + "]"
