"""Measures of the paper: violation M (Eq. 12), E_velo (Eq. 16), E_traj (Eq. 17), rollouts,
and the judgement of a fitted model from random starts (:func:`evaluate`)."""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .demonstration import Demonstration, check_demonstrations, mean_duration, stack

VectorField = Callable[[np.ndarray], np.ndarray]


def violation(gradient: Callable[[np.ndarray], np.ndarray], X: np.ndarray, V: np.ndarray,
              region: np.ndarray) -> float:
    """M(L) of Eq. 12: mean ramp of ``grad L(x)^T v`` over the data.

    Decision: Eq. 12 as printed depends on the units of the data and on the scale of L (L and
    2L are the same candidate). We evaluate it in the unit-box coordinates of Omega
    (``region``), with the velocities scaled so that the fastest sample has speed 1 and the
    gradient of L taken as a unit direction. M is then 0 when no sample is violated, at most
    1, comparable between candidates and data sets, and, as in Eq. 12, a violation at a slow
    sample weighs less than one at a fast sample.
    """
    scale = 2.0 / (region[1] - region[0])
    G = np.asarray(gradient(X), dtype=float) / scale
    Vn = V * scale
    Vn = Vn / max(float(np.max(np.linalg.norm(Vn, axis=1))), 1e-300)
    norm = np.linalg.norm(G, axis=1)
    G = np.divide(G, norm[:, None], out=np.zeros_like(G), where=norm[:, None] > 0)
    return float(np.mean(np.maximum(np.einsum("ni,ni->n", G, Vn), 0.0)))


def violation_fraction(gradient: Callable[[np.ndarray], np.ndarray], X: np.ndarray,
                       V: np.ndarray) -> float:
    """Fraction of data samples with ``grad L(x)^T v > 0`` (Eq. 11)."""
    return float(np.mean(np.einsum("ni,ni->n", np.asarray(gradient(X)), V) > 0))


def e_velo(velocity: VectorField, demos: Sequence[Demonstration], r: float = 0.6,
           q: float = 0.4, eps: float = 1e-6) -> float:
    """E_velo of Eq. 16 (direction and magnitude error, r = 0.6, q = 0.4, eps = 1e-6).

    Decision: samples whose demonstrated velocity is exactly zero (LASA's end points) are left
    out: there the magnitude term divides by eps alone and one sample would dominate the mean.
    Velocities are taken in the data's own units, as in the paper.
    """
    X, V = stack(demos)
    speed = np.linalg.norm(V, axis=1)
    keep = speed > 0
    X, V, speed = X[keep], V[keep], speed[keep]
    Vh = np.asarray(velocity(X), dtype=float)
    cos_term = 1.0 - np.einsum("ni,ni->n", V, Vh) / (speed * np.linalg.norm(Vh, axis=1) + eps)
    mag_term = np.einsum("ni,ni->n", V - Vh, V - Vh) / (speed * speed + eps)
    return float(np.mean(np.sqrt(r * cos_term ** 2 + q * mag_term)))


def rollout(velocity: VectorField, x0, dt, n_steps: int, max_step=None) -> np.ndarray:
    """Integrate ``x' = v(x)`` from every start with classical Runge-Kutta (RK4).

    Parameters
    ----------
    velocity : callable
        ``(n, d) -> (n, d)``.
    x0 : array_like, shape (n, d) or (d,)
    dt : float or array_like, shape (n,)
        Step, one for all starts or one per start (the starts are integrated together, each
        with its own step, in one call of ``velocity`` per stage).
    n_steps : int
    max_step : float or array_like, shape (n,), optional
        Largest displacement of one step. Where ``|v| dt`` would exceed it, that start takes a
        shorter step (``dt * max_step / (|v| dt)``). The system is autonomous, so this only
        re-times the path; it keeps RK4 stable where a learned field is fast (far from the
        data a ridge read-out with eps_RR = 1e-8 can be hundreds of times faster than the
        demonstrations).

    A field with an ``rk4(x0, dt, n_steps, max_step)`` method (:class:`.tanh_field.TanhField`
    from ``StableDS.velocity_function``, :class:`.tune_tasks.StackedField`) is integrated by
    it, compiled where it is built (it returns None elsewhere): the same steps, without the
    GIL, equal to this loop to rounding.

    Returns
    -------
    ndarray, shape (n_steps + 1, n, d)
    """
    x = np.atleast_2d(np.asarray(x0, dtype=float))
    n = x.shape[0]
    dt = _per_start(dt, n, "dt")
    if not np.all(dt > 0) or n_steps < 0:
        raise ValueError(f"rollout needs dt > 0 and n_steps >= 0, got dt={dt.ravel()}, "
                         f"n_steps={n_steps}")
    if max_step is not None:
        max_step = _per_start(max_step, n, "max_step")
        if not np.all(max_step > 0):
            raise ValueError(f"max_step must be > 0, got {max_step.ravel()}")
    own = getattr(velocity, "rk4", None)  # a field that integrates itself, compiled
    if own is not None:
        path = own(x, dt[:, 0], n_steps, None if max_step is None else max_step[:, 0])
        if path is not None:
            return path
    path = np.empty((n_steps + 1,) + x.shape)
    path[0] = x
    h = dt
    for k in range(n_steps):
        k1 = velocity(x)
        if max_step is not None:
            speed = np.linalg.norm(k1, axis=1, keepdims=True)
            h = np.minimum(dt, max_step / np.maximum(speed, 1e-300))
        k2 = velocity(x + 0.5 * h * k1)
        k3 = velocity(x + 0.5 * h * k2)
        k4 = velocity(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        path[k + 1] = x
    return path


def _per_start(value, n: int, name: str) -> np.ndarray:
    """``value`` (a float or one per start) as a column ``(n, 1)``."""
    column = np.asarray(value, dtype=float).reshape(-1, 1)
    if column.shape[0] == 1:
        return np.full((n, 1), float(column[0, 0]))
    if column.shape[0] != n:
        raise ValueError(f"{name} must be a float or one per start ({n}), got {column.shape[0]}")
    return column


# Dormand-Prince 5(4) (Dormand & Prince 1980; Hairer, Norsett & Wanner, Solving ODE I, II.5).
_DP_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
_DP_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0])
_DP_E = _DP_B - np.array([5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200,
                          187 / 2100, 1 / 40])


def _combine(coefficients, ks: np.ndarray) -> np.ndarray:
    """``sum_j c_j ks[j]`` over the nonzero ``coefficients``, summed in their order (one
    buffer, no temporaries per term)."""
    out = None
    for c, k in zip(coefficients, ks):
        if not c:
            continue
        if out is None:
            out = c * k
        else:
            out += c * k
    return out


def integrate(velocity: VectorField, x0, times, rtol: float = 1e-6, atol: float = 1e-6,
              escape: np.ndarray | None = None, max_steps: int = 100_000,
              indexed: bool = False) -> np.ndarray:
    """States at ``times`` of ``x' = v(x)`` from every start, each with its own step size.

    Dormand-Prince 5(4) with error control per start (RMS norm of the local error against
    ``atol + rtol |x|``), so a start in a slow region takes long steps and one in a fast or
    stiff region short ones, without a fixed step that is unstable for one and wasteful for
    the other. A start whose state becomes non-finite, or leaves the box ``escape`` (2, d),
    is stopped and reported as inf from then on.

    Parameters
    ----------
    velocity : callable ``(n, d) -> (n, d)``
    x0 : array_like, shape (n, d)
    times : array_like, increasing, > 0
    rtol, atol : float
    escape : ndarray, shape (2, d), optional
    max_steps : int
        Accepted or rejected steps per start; a start that needs more, or whose step falls
        below 1e-12 of the horizon (a non-finite field ahead), is reported as inf.
    indexed : bool
        Call ``velocity(x, rows)`` with the indices of the starts the rows of ``x`` belong
        to (one field per start, e.g. several models integrated together).

    With ``indexed``, a field with a ``dopri(x0, times, rtol, atol, escape, max_steps, out)``
    method (:class:`.tune_tasks.StackedField`) integrates itself into ``out`` when it returns True
    (compiled: the same steps, start by start, without the GIL; equal to this loop to
    rounding).

    Returns
    -------
    ndarray, shape (len(times), n, d)
    """
    x = np.array(np.atleast_2d(np.asarray(x0, dtype=float)))
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or times.size == 0 or times[0] <= 0 or np.any(np.diff(times) <= 0):
        raise ValueError(f"times must be increasing and positive, got {times}")
    n, d = x.shape
    out = np.full((times.size, n, d), np.inf)
    own = getattr(velocity, "dopri", None) if indexed else None  # it integrates itself
    if own is not None and own(x, times, rtol, atol, escape, max_steps, out):
        return out
    t = np.zeros(n)
    field = velocity if indexed else (lambda y, rows: velocity(y))
    k1 = np.asarray(field(x, np.arange(n)), dtype=float)
    speed = np.linalg.norm(k1, axis=1)
    scale = atol + rtol * np.linalg.norm(x, axis=1)
    h = np.minimum(times[-1], 0.01 * scale / np.maximum(speed, 1e-300) + 1e-3 * times[-1])
    slot = np.zeros(n, dtype=int)  # next output time of each start
    alive = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(k1), axis=1)
    steps = np.zeros(n, dtype=int)
    while True:
        idx = np.flatnonzero(alive & (slot < times.size))
        if idx.size == 0:
            break
        xi, hi, ti = x[idx], h[idx], t[idx]
        hi = np.minimum(hi, times[slot[idx]] - ti)
        hc = hi[:, None]
        ks = np.empty((len(_DP_A),) + xi.shape)
        ks[0] = k1[idx]
        for s, row in enumerate(_DP_A[1:], start=1):
            ks[s] = field(xi + hc * _combine(row, ks), idx)
        new = xi + hc * _combine(_DP_B, ks)
        err = hc * _combine(_DP_E, ks)
        tol = atol + rtol * np.maximum(np.abs(xi), np.abs(new))
        ratio = np.sqrt(np.mean((err / tol) ** 2, axis=1))
        ratio = np.where(np.isfinite(ratio), ratio, np.inf)
        ok = ratio <= 1.0
        acc = idx[ok]
        x[acc], t[acc], k1[acc] = new[ok], ti[ok] + hi[ok], ks[-1][ok]
        factor = np.clip(0.9 * np.maximum(ratio, 1e-10) ** -0.2, 0.2, 5.0)
        h[idx] = np.where(ok, hi * factor, hi * np.minimum(factor, 0.5))
        steps[idx] += 1
        bad = ~np.all(np.isfinite(x[acc]), axis=1) | ~np.all(np.isfinite(k1[acc]), axis=1)
        if escape is not None:
            bad |= np.any((x[acc] < escape[0]) | (x[acc] > escape[1]), axis=1)
        alive[acc[bad]] = False
        alive[idx[(steps[idx] >= max_steps) | (h[idx] < 1e-12 * times[-1])]] = False
        # Steps end at the next output time at the latest, so a step reaches at most one.
        done = acc[~bad]
        done = done[t[done] >= times[slot[done]] * (1 - 1e-12)]
        out[slot[done], done] = x[done]
        slot[done] += 1
    return out


def resample_path(path: np.ndarray, n: int) -> np.ndarray:
    """``n`` points equally spaced in arc length along the polyline ``path`` (m, d)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] == 0:
        return np.repeat(path[:1], n, axis=0)
    grid = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(grid, s, path[:, i]) for i in range(path.shape[1])])


def reproduce(velocity: VectorField, demos: Sequence[Demonstration],
              horizon: float = 3.0) -> list[np.ndarray]:
    """Reproductions from each demonstration's start, over ``horizon`` times its duration.

    The step is the demonstration's mean sampling interval, no step longer than five times the
    demonstration's longest one; every reproduction is returned as its RK4 path ``(m, d)``.
    All starts are integrated in one batch (:func:`rollout` with a step per start), each path
    cut to its own number of steps.
    """
    demos = check_demonstrations(demos)
    dt = np.array([float(np.mean(np.diff(demo.times))) for demo in demos])
    steps = [int(np.ceil(horizon * (demo.times[-1] - demo.times[0]) / h))
             for demo, h in zip(demos, dt)]
    max_step = [5.0 * float(np.max(np.linalg.norm(np.diff(demo.positions, axis=0), axis=1)))
                for demo in demos]
    starts = np.array([demo.positions[0] for demo in demos])
    path = rollout(velocity, starts, dt, max(steps), max_step)
    return [path[: m + 1, i, :] for i, m in enumerate(steps)]


def e_traj(velocity: VectorField, demos: Sequence[Demonstration], horizon: float = 3.0,
           reproductions: Sequence[np.ndarray] | None = None) -> float:
    """E_traj of Eq. 17: mean distance of the reproduction to its demonstration, over T.

    Decisions (the paper leaves them open):

    * the reproduction starts at the demonstration's first sample and runs ``horizon`` times
      the demonstration's duration (RK4, the demonstration's mean step);
    * "equidistantly sampled" means equally spaced in arc length, with as many points N^i as
      the demonstration has samples, so a slow or fast reproduction is judged by its path;
    * T is the mean arc length of the demonstrations, which makes E_traj dimensionless.
    """
    demos = check_demonstrations(demos)
    if reproductions is None:
        reproductions = reproduce(velocity, demos, horizon)
    total, n_total = 0.0, 0
    for demo, path in zip(demos, reproductions):
        if not np.all(np.isfinite(path)):
            path = path[: int(np.argmax(~np.all(np.isfinite(path), axis=1)))]
            if path.shape[0] < 2:
                return float("inf")
        xr = resample_path(path, demo.n_samples)
        dist = nearest_distance(demo.positions, xr)  # exact nearest sample of the demo
        total += float(dist.sum())
        n_total += demo.n_samples
    T = float(np.mean([demo.length for demo in demos]))
    return total / (T * n_total)


#: Up to this many (query, sample) pairs :func:`nearest_distance` compares all pairs in numpy;
#: beyond, a k-d tree (whose scipy.spatial import, with scipy.special and scipy.sparse, costs
#: 0.15-0.7 s: more than all pairs of the bundled session's three demonstrations).
BRUTE_FORCE_PAIRS = 500_000


def nearest_distance(points: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Euclidean distance from each of ``queries`` (m, d) to its nearest of ``points`` (n, d).

    Exact either way: all pairs (``sqrt(sum((q - p)^2))``) in blocks of queries while
    ``n m <= BRUTE_FORCE_PAIRS``, else scipy's ``cKDTree`` (faster on large sets, slower to import).
    """
    points, queries = np.asarray(points, dtype=float), np.asarray(queries, dtype=float)
    n, m = points.shape[0], queries.shape[0]
    if n * m > BRUTE_FORCE_PAIRS:
        from scipy.spatial import cKDTree

        return cKDTree(points).query(queries)[0]
    out = np.empty(m)
    rows = max(1, 32_768 // max(n, 1))  # a (rows, n) block of squared distances stays in cache
    for start in range(0, m, rows):
        q = queries[start:start + rows]
        # one coordinate at a time, summed in coordinate order (as the k-d tree does), not a
        # (rows, n, d) array summed over its short last axis
        total = np.subtract.outer(q[:, 0], points[:, 0])
        total *= total
        for k in range(1, points.shape[1]):
            step = np.subtract.outer(q[:, k], points[:, k])
            step *= step
            total += step
        out[start:start + rows] = total.min(axis=1)
    return np.sqrt(out, out=out)


def flow(velocity: VectorField, starts: np.ndarray, times, region: np.ndarray,
         indexed: bool = False) -> np.ndarray:
    """States ``(len(times), n, d)`` of ``x' = v(x)`` from ``starts``, as the convergence tests
    judge them: :func:`integrate` with rtol 1e-6 and atol 1e-6 of Omega's (``region``) extent,
    inf from where a path diverged or left Omega by more than ten times its extent.

    Adaptive per start because a fixed RK4 step is unstable where a learned field is fast far
    from the data, and wasteful where it is slow. ``indexed``: see :func:`integrate`.
    """
    region = np.asarray(region, dtype=float)
    extent = float(np.max(region[1] - region[0]))
    escape = np.vstack([region[0] - 10 * extent, region[1] + 10 * extent])
    return integrate(velocity, starts, times, rtol=1e-6, atol=1e-6 * extent, escape=escape,
                     indexed=indexed)


def convergence(velocity: VectorField, starts: np.ndarray, target: np.ndarray, horizon: float,
                region: np.ndarray, indexed: bool = False) -> np.ndarray:
    """Distance to ``target`` after ``horizon`` seconds from each start (:func:`flow`), inf
    where the path diverged or left Omega. ``indexed``: see :func:`integrate`."""
    dist = np.linalg.norm(flow(velocity, starts, [horizon], region, indexed)[-1] - target,
                          axis=1)
    return np.where(np.isfinite(dist), dist, np.inf)


# -- judging a fitted model: the measures of the LASA table -----------------------------

def random_starts(region: np.ndarray, n: int, shape: str, seed: int) -> np.ndarray:
    """``n`` starts uniform in Omega, drawn from (shape, seed) only, so all methods share them."""
    key = [int(seed), sum(ord(c) for c in shape), len(shape)]
    rng = np.random.default_rng(np.random.SeedSequence(key))
    return rng.uniform(region[0], region[1], size=(n, region.shape[1]))


def rollout_states(velocity: VectorField, starts: np.ndarray, region: np.ndarray,
                   duration: float, early_horizon: float, start_horizon: float) -> np.ndarray:
    """States ``(2, n, d)`` of the random-start rollouts after ``early_horizon`` and
    ``start_horizon`` times ``duration`` (:func:`flow`)."""
    times = [early_horizon * duration, start_horizon * duration]
    return flow(velocity, starts, times, region)


def evaluate(model, demos: Sequence[Demonstration], target: np.ndarray, region: np.ndarray,
             starts: np.ndarray, tolerance: float = 0.01, traj_horizon: float = 3.0,
             early_horizon: float = 10.0, start_horizon: float = 50.0,
             has_candidate: bool = True) -> dict:
    """The measures of one fitted model (``velocity``, ``lyapunov_gradient``) on ``demos``.

    Parameters
    ----------
    model
        Anything with ``velocity(X)`` and, if ``has_candidate``, ``lyapunov_gradient(X)``
        (SEDS is judged with its quadratic energy function L_q).
    demos : sequence of Demonstration
    target : ndarray, shape (d,)
    region : ndarray, shape (2, d)
        Omega.
    starts : ndarray, shape (n, d)
        Random starts (:func:`random_starts`).
    tolerance : float
        A rollout reaches the target when its final distance is at most this fraction of the
        diagonal of Omega.
    traj_horizon : float
        Reproductions for E_traj run this many demonstration durations.
    early_horizon, start_horizon : float
        Random-start rollouts are judged after these many mean demonstration durations.
    has_candidate : bool

    Returns
    -------
    dict
        ``violation`` (M, :func:`violation`), ``violation_fraction`` (share of samples with
        grad L^T v > 0, Eq. 11-12 with a step), ``e_velo`` (Eq. 16), ``e_traj`` (Eq. 17),
        ``reached`` (share of starts ending within the tolerance of x*), ``reached_early``
        (the same after ``early_horizon``), ``left_region`` (share of starts whose rollout ends
        outside Omega or not finite), ``final_distance_median``, ``final_distance_max`` and
        ``tolerance`` (absolute). M is None without a candidate.
    """
    X, V = stack(demos)
    out = {}
    with np.errstate(all="ignore"):
        if has_candidate:
            out["violation"] = violation(model.lyapunov_gradient, X, V, region)
            out["violation_fraction"] = violation_fraction(model.lyapunov_gradient, X, V)
        else:
            out["violation"] = out["violation_fraction"] = None
        out["e_velo"] = e_velo(model.velocity, demos)
        out["e_traj"] = e_traj(model.velocity, demos, horizon=traj_horizon)
        duration = mean_duration(demos)
        tol = tolerance * float(np.linalg.norm(region[1] - region[0]))
        states = rollout_states(model.velocity, starts, region, duration, early_horizon,
                                start_horizon)
        dist = np.linalg.norm(states - target, axis=2)
        dist = np.where(np.isfinite(dist), dist, np.inf)
        early, dist = dist[0], dist[1]
        outside = np.any((states[1] < region[0]) | (states[1] > region[1])
                         | ~np.isfinite(states[1]), axis=1)
    out["reached"] = float(np.mean(dist <= tol))
    out["left_region"] = float(np.mean(outside))
    out["reached_early"] = float(np.mean(early <= tol))
    out["final_distance_median"] = float(np.median(dist))
    out["final_distance_max"] = float(np.max(dist))
    out["tolerance"] = tol
    return out
