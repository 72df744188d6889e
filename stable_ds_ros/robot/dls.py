"""Damped least squares for differential IK: damping, the solve, saturation in the null space.

Plain numpy on Jacobians (no model): :class:`~stable_ds_ros.robot.kinematics.ArmKinematics`
computes the Jacobian and calls these.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Velocity excess [fraction of the speed limit] below which a joint counts as inside its bounds.
_EXCESS_TOL = 1e-12


@dataclass(frozen=True)
class IKResult:
    """Outcome of one differential IK step.

    Attributes
    ----------
    q_next : numpy.ndarray, shape (n,)
        Next joint positions, inside the position limits.
    qdot : numpy.ndarray, shape (n,)
        Joint velocities used, inside the velocity limits.
    manipulability : float
        :math:`w = \\sqrt{\\det(J J^T)}` of the task Jacobian at the input configuration.
    damping : float
        Squared damping :math:`\\lambda^2` used in the least-squares solve.
    near_singularity : bool
        True if ``manipulability`` is below the threshold where damping starts.
    at_joint_limit : bool
        True if a joint was held back by its position limit.
    saturated : numpy.ndarray, shape (n,), bool
        Joints whose velocity sits on its (position- or velocity-) bound.
    """

    q_next: np.ndarray
    qdot: np.ndarray
    manipulability: float
    damping: float
    near_singularity: bool
    at_joint_limit: bool
    saturated: np.ndarray


def det3(A: np.ndarray) -> float:
    """Determinant of a symmetric 3x3 matrix (closed form; numpy's LAPACK call costs more)."""
    (a, b, c), (_, d, e), (_, _, f) = A.tolist()
    return a * (d * f - e * e) + b * (c * e - b * f) + c * (b * e - c * d)


def manipulability(Jp: np.ndarray, A: np.ndarray | None = None) -> float:
    """Yoshikawa manipulability :math:`\\sqrt{\\det(J_p J_p^T)}` of a (3, n) position Jacobian.

    ``A`` may pass a precomputed :math:`J_p J_p^T`.
    """
    return float(np.sqrt(max(det3(Jp @ Jp.T if A is None else A), 0.0)))


def squared_damping(w: float, threshold: float, max_damping: float) -> float:
    """Squared damping for manipulability ``w``.

    .. math:: \\lambda^2 = \\lambda_{max}^2 (1 - w / w_0)^2 \\text{ if } w < w_0 \\text{ else } 0

    (Nakamura & Hanafusa 1986), so tracking is exact away from singularities.
    """
    if w >= threshold:
        return 0.0
    return max_damping**2 * (1.0 - w / threshold) ** 2


def dls(J: np.ndarray, task: np.ndarray, qdot0: np.ndarray, lam2: float,
        A: np.ndarray | None = None) -> np.ndarray:
    """Damped least squares :math:`\\dot q_0 + J^T (J J^T + \\lambda^2 I)^{-1} (t - J \\dot q_0)`.

    ``A`` may pass a precomputed :math:`J J^T`. A tiny damping floor keeps the solve defined when a
    saturated subset of joints loses rank exactly.
    """
    lam2 = max(lam2, 1e-12)
    r = task - J @ qdot0
    if J.shape[0] == 3:
        return qdot0 + J.T @ _solve3(J @ J.T if A is None else A, lam2, r)
    A = J @ J.T
    A.flat[:: A.shape[0] + 1] += lam2
    return qdot0 + J.T @ np.linalg.solve(A, r)


def _solve3(A: np.ndarray, lam2: float, r: np.ndarray) -> np.ndarray:
    """:math:`(A + \\lambda^2 I)^{-1} r` for a symmetric 3x3 ``A`` by cofactors (no LAPACK)."""
    (a, b, c), (_, d, e), (_, _, f) = A.tolist()
    a += lam2
    d += lam2
    f += lam2
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    inv_det = 1.0 / (a * c00 + b * c01 + c * c02)
    r0, r1, r2 = r.tolist()
    return np.array((
        (c00 * r0 + c01 * r1 + c02 * r2) * inv_det,
        (c01 * r0 + c11 * r1 + c12 * r2) * inv_det,
        (c02 * r0 + c12 * r1 + c22 * r2) * inv_det,
    ))


def saturate_in_null_space(J: np.ndarray, task: np.ndarray, qdot: np.ndarray,
                           qdot0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                           inv_vmax: np.ndarray, lam2: float, threshold: float,
                           max_damping: float) -> tuple[np.ndarray, np.ndarray]:
    """Bring a DLS solution inside ``[lo, hi]`` by saturation in the null space.

    The joint with the largest excess (relative to its speed limit) is pinned to its
    bound and the task is re-solved with the remaining joints for what is left of it, until no
    joint exceeds a bound.

    Parameters
    ----------
    J : numpy.ndarray, shape (m, n)
        Task Jacobian (position rows first).
    task : numpy.ndarray, shape (m,)
    qdot, qdot0 : numpy.ndarray, shape (n,)
        The unconstrained DLS solution and the null-space velocity it was built around.
    lo, hi : numpy.ndarray, shape (n,)
        Velocity bounds.
    inv_vmax : numpy.ndarray, shape (n,)
        Reciprocal speed limits that scale the excess.
    lam2, threshold, max_damping : float
        Damping of the full solve; each re-solve uses at least it, more if the remaining joints
        are closer to a singularity (:func:`squared_damping`).

    Returns
    -------
    qdot : numpy.ndarray, shape (n,)
        Inside ``[lo, hi]``.
    saturated : numpy.ndarray, shape (n,), bool
        Joints pinned to a bound.
    """
    n = len(qdot)
    qdot = qdot.copy()
    saturated = np.zeros(n, dtype=bool)
    if not ((qdot > hi).any() or (qdot < lo).any()):
        return qdot, saturated
    free = np.ones(n, dtype=bool)
    residual = task.copy()
    for _ in range(n):
        excess = np.maximum(qdot - hi, lo - qdot)
        excess *= inv_vmax
        excess[saturated] = 0.0
        worst = int(excess.argmax())
        if excess[worst] <= _EXCESS_TOL:
            break
        value = hi[worst] if qdot[worst] > hi[worst] else lo[worst]
        saturated[worst] = True
        free[worst] = False
        qdot[worst] = value
        residual -= J[:, worst] * value
        if not free.any():
            break
        Jf = J[:, free]
        damping = max(lam2, squared_damping(manipulability(Jf[:3]), threshold, max_damping))
        qdot[free] = dls(Jf, residual, qdot0[free], damping)
    return np.minimum(np.maximum(qdot, lo), hi), saturated


def held_by_position_limit(qdot: np.ndarray, saturated: np.ndarray, lo: np.ndarray,
                           hi: np.ndarray, vmax: np.ndarray) -> bool:
    """True if a saturated joint sits on a bound that is its position limit, not its speed limit."""
    if not saturated.any():
        return False
    on_hi = (hi < vmax) & (qdot >= hi - _EXCESS_TOL)
    on_lo = (lo > -vmax) & (qdot <= lo + _EXCESS_TOL)
    return bool(np.any(saturated & (on_hi | on_lo)))


def check_vector(name: str, value, size: int) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size`` or raise naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def check_positive(name: str, value: float) -> float:
    """``value`` as a finite float > 0, or raise ValueError naming ``name``."""
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


def check_nonneg(name: str, value: float) -> float:
    """``value`` as a finite float >= 0, or raise ValueError naming ``name``."""
    value = float(value)
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be finite and >= 0, got {value}")
    return value
