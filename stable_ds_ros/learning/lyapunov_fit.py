"""Fitting the Lyapunov candidates: L_P by SQP (Eq. 9-10) and L_ELM by Alg. 2 (Eq. 13-15)."""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from .config import LearnerConfig
from .demonstration import Demonstration, check_demonstrations, stack
from .elm import InputLayer, Workspace, random_input_layer
from .lyapunov import CANDIDATES, ElmCandidate, MatrixCandidate, QuadraticCandidate
from .metrics import violation
from .qp import SampledConstraintQP
from .region import check_region, default_region, enlarge, unit_distance
from .sampling import Candidates, Scored, draw_candidates, sampling_loop
from .threads import one_blas_thread

#: ``progress(stage, iteration, n_constraints, satisfaction)``, stage "lyapunov" or "ds".
Progress = Callable[[str, int, int, float], None]


def _symmetric(params: np.ndarray, d: int) -> np.ndarray:
    P = np.zeros((d, d))
    P[np.triu_indices(d)] = params
    return P + np.triu(P, 1).T


def fit_matrix_candidate(X: np.ndarray, V: np.ndarray, target: np.ndarray, region: np.ndarray,
                         alpha: float, rng: np.random.Generator, restarts: int = 4
                         ) -> MatrixCandidate:
    """L_P with ``P = argmin M(L_P)`` over symmetric P with eigenvalues in [alpha, 1] (Eq. 9-10).

    Solved by successive quadratic programming with quasi-Newton updates (scipy SLSQP), as in the
    paper, from the identity and ``restarts`` random feasible starts; the best is kept.

    Decision: P is searched in the unit-box coordinates of Omega, where the eigenvalue bounds
    mean the same for data in millimetres or metres, and M is the measure of
    :func:`.metrics.violation` (Eq. 12 in those coordinates), the one every candidate is
    judged by. The returned ``P`` acts on original coordinates (``S P_unit S``, ``S`` the box
    scaling).
    """
    from scipy.optimize import minimize  # only L_P needs it (0.2-0.7 s to import)

    d = X.shape[1]
    scale = 2.0 / (region[1] - region[0])
    iu = np.triu_indices(d)

    def measure(P_unit):
        P = scale[:, None] * P_unit * scale[None, :]
        return violation(lambda Y: (Y - target) @ P, X, V, region)

    constraints = [{"type": "ineq", "fun": lambda p: np.linalg.eigvalsh(_symmetric(p, d)) - alpha},
                   {"type": "ineq", "fun": lambda p: 1.0 - np.linalg.eigvalsh(_symmetric(p, d))}]
    starts = [np.eye(d)]
    for _ in range(restarts):
        Q, _ = np.linalg.qr(rng.normal(size=(d, d)))
        starts.append(Q @ np.diag(rng.uniform(alpha, 1.0, d)) @ Q.T)
    best_P, best_M = np.eye(d), measure(np.eye(d))
    for start in starts:
        result = minimize(lambda p: measure(_symmetric(p, d)), start[iu], method="SLSQP",
                          constraints=constraints, options={"maxiter": 100, "ftol": 1e-10})
        P = _symmetric(result.x, d)
        eig = np.linalg.eigvalsh(P)
        if eig.min() < alpha - 1e-9 or eig.max() > 1 + 1e-9:
            continue
        M = measure(P)
        if M < best_M:
            best_P, best_M = P, M
    P_orig = scale[:, None] * best_P * scale[None, :]
    return MatrixCandidate(target, region, P_orig,
                           info={"violation": best_M, "P_unit": best_P.tolist()})


def fit_elm_candidate(X: np.ndarray, V: np.ndarray, target: np.ndarray, region: np.ndarray,
                      config: LearnerConfig, rng: np.random.Generator,
                      progress: Progress | None = None, layer: InputLayer | None = None,
                      points: np.ndarray | None = None) -> ElmCandidate:
    """L_ELM by Alg. 2: fit ``-grad L ~ v`` (Eq. 13) under constraints (a)-(d) of Eq. 14.

    ``layer`` reuses an input layer instead of drawing one; every point of ``points`` (k, d)
    enters the QP as constraints (b) and (d) before the loop starts, as sampled points would
    (the repair of a certificate's points with L <= 0, :mod:`.repair`).

    Decisions where the paper is ambiguous or misprinted:

    * Eq. 13 is solved in the unit-box coordinates of Omega with velocities scaled to a largest
      speed of 1 (gradients by Eq. 15 with respect to those coordinates), averaged over the
      data with ``lyapunov_ridge`` on ``||W^out||^2`` as printed.
    * (a) ``L(x*) = 0`` and (c) ``grad L(x*) = 0`` are equalities; (b) ``L(u) > 0`` and (d)
      ``grad L(u)^T (u - x*) > 0`` (L-dot < 0 along ``x' = -(x - x*)``) are sampled, made strict
      as ``>= gamma r^2`` with ``r`` the unit-box distance to x*.
    * Alg. 2 as printed adds ``argmax L`` and ``argmin L-dot``; those are the best samples, not
      the worst, and the loop condition reads inverted. We add the most violating samples
      (``argmin L`` and ``argmax L-dot``) while fewer than ``p`` of the candidates satisfy (b)
      resp. (d), and stop when both fractions exceed ``p`` on a fresh draw.
    * (d) is scored first and (b) only on iterations where (d) already meets ``p`` on the
      draw (see :func:`.sampling.sampling_loop`): L rising along a ray makes it positive
      there, so (b) points added while (d) is still violated are mostly redundant.
    """
    t0 = time.perf_counter()
    if layer is None:
        layer = random_input_layer(region, config.lyapunov_n_hidden,
                                   config.lyapunov_input_range, config.lyapunov_input_range, rng)
    scale = layer.normalizer.scale
    Vs = V * scale
    Vs = Vs / max(np.max(np.linalg.norm(Vs, axis=1)), 1e-300)
    # Eq. 15 in unit-box coordinates: the rows F[(k, i), j] = f'(a_j(x_k)) W^inp_ji, so
    # F^T F = (S^T S) * (W W^T) elementwise with S[k, j] = f'(a_j(x_k)): a product of
    # (n, R) instead of (n d, R) matrices
    h = layer.hidden(X)
    S = h * (1.0 - h)
    n = X.shape[0]
    gram = (S.T @ S) * (layer.weights @ layer.weights.T) / n
    linear = np.einsum("kj,kj->j", S, -Vs @ layer.weights.T) / n
    h_star, dh_star = layer.hidden_gradient(target[None, :])
    equalities = np.vstack([h_star, dh_star[0] / scale[:, None]])  # (a) and (c)
    qp = SampledConstraintQP(gram, linear, config.lyapunov_ridge, equalities,
                             eps=config.osqp_eps, name="L_ELM (Alg. 2)",
                             solver=config.qp_solver)
    features = _CandidateFeatures(layer, target)
    families = [_Radial(features, config.lyapunov_margin),
                _Positive(features, config.lyapunov_margin)]
    if points is not None and len(points):
        points = np.asarray(points, dtype=float).reshape(-1, target.shape[0])
        margin = config.lyapunov_margin * unit_distance(points, target, region) ** 2
        for family in families:
            qp.add(*family.rows(points, margin))
    box = enlarge(region, config.sampling_margin)
    result = sampling_loop(
        qp, families,
        lambda: draw_candidates(box, region, target, config.n_candidates, config.exclude_radius,
                                rng),
        config.satisfaction, config.max_iterations, config.points_per_iteration,
        None if progress is None else (lambda k, n, f: progress("lyapunov", k, n, f)),
        max_seconds=config.max_seconds)
    w, k, fractions = result.readout, result.iterations, result.fractions
    info = {"iterations": k, "draws": result.draws, "constraint_samples": qp.n_constraints,
            "exact_solves": qp.n_exact,
            "satisfaction_radial": fractions[0], "satisfaction_positive": fractions[1],
            "seconds": time.perf_counter() - t0}
    return ElmCandidate(target, region, layer, w, info)


class _CandidateFeatures:
    """Float32 features of one candidate draw, shared by (b) and (d) of Eq. 14: the
    :class:`.elm.TanhStates` with squares and the offsets ``(u_n - x*_n)^T``, shape (d, n)."""

    def __init__(self, layer: InputLayer, target: np.ndarray):
        self.layer = layer
        self.target_unit = layer.normalizer(target[None, :])[0]
        self._key, self._value = None, None
        self._workspace = Workspace()

    def of(self, cand: Candidates):
        if self._key is not cand:
            offset = (self.layer.normalizer(cand.points) - self.target_unit).T
            self._key, self._value = cand, (
                self.layer.tanh_states(cand.points, self._workspace, squares=True),
                offset.astype(np.float32))
        return self._value

    def radial_rows(self, points: np.ndarray) -> np.ndarray:
        """Rows ``f'(a_j(u)) W^inp_j (u_n - x*_n)`` (Eq. 15 in unit-box coordinates)."""
        h = self.layer.hidden(points)
        offset = self.layer.normalizer(points) - self.target_unit
        return h * (1.0 - h) * (offset @ self.layer.weights.T)


class _Positive:
    """(b) of Eq. 14, ``L(u) > 0``, as the sampled family ``-L(u) < 0``."""

    def __init__(self, features: _CandidateFeatures, gamma: float):
        self.features, self.gamma = features, gamma

    def prepare(self, cand: Candidates) -> Scored:
        return Scored(cand.points, self.gamma * cand.radius ** 2, self.features.of(cand))

    def value(self, features, w):
        states, _ = features
        return -states.combine(w[None, :])[0]

    def rows(self, points, margin):
        return self.features.layer.hidden(points), margin, np.full(points.shape[0], np.inf)

    def exact(self, points, w):
        return -(self.rows(points, np.zeros(points.shape[0]))[0] @ w)


class _Radial(_Positive):
    """(d) of Eq. 14, L-dot < 0 along ``x' = -(x - x*)``: ``-grad L(u)^T (u - x*) < 0``."""

    def value(self, features, w):
        # grad_n L(u)_i = sum_j w_j f'(a_j) W^inp_ji (Eq. 15), dotted with u_n - x*_n
        states, offset = features
        grad = states.slope_combine((w[:, None] * self.features.layer.weights).T)
        grad *= offset
        return -grad.sum(axis=0)

    def rows(self, points, margin):
        return self.features.radial_rows(points), margin, np.full(points.shape[0], np.inf)


@one_blas_thread
def fit_lyapunov(demos: Sequence[Demonstration], target=None, kind: str = "elm",
                 config: LearnerConfig | None = None, seed: int = 0, region=None,
                 progress: Progress | None = None):
    """Fit a Lyapunov candidate of ``kind`` "quadratic" (L_q), "matrix" (L_P) or "elm" (L_ELM).

    Parameters
    ----------
    demos : sequence of Demonstration
    target : array_like, shape (d,), optional
        x*; the mean end point of the demonstrations when omitted.
    kind : str
        A key of ``lyapunov.CANDIDATES``.
    config : LearnerConfig, optional
    seed : int
        Seeds the random input layer and the candidate draws.
    region : array_like, shape (2, d), optional
        Omega as ``[lower; upper]``; by default the data's box enlarged by
        ``config.region_margin``.
    progress : callable, optional
        Called as ``progress(stage, iteration, n_constraints, satisfaction)``.

    Returns
    -------
    QuadraticCandidate, MatrixCandidate or ElmCandidate
        With ``value(X)``, ``gradient(X)``, ``target``, ``region`` and ``info``.
    """
    _, X, V, target, region, config = prepare_data(demos, target, config, region)
    return fit_candidate(X, V, target, region, kind, config, seed, progress)


def fit_candidate(X: np.ndarray, V: np.ndarray, target: np.ndarray, region: np.ndarray,
                  kind: str, config: LearnerConfig, seed: int = 0,
                  progress: Progress | None = None):
    """:func:`fit_lyapunov` on data already checked and stacked by :func:`prepare_data`."""
    if kind not in CANDIDATES:
        raise ValueError(f"kind must be one of {sorted(CANDIDATES)}, got {kind!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
    t0 = time.perf_counter()
    if kind == "quadratic":
        cand = QuadraticCandidate(target, region, info={})
    elif kind == "matrix":
        cand = fit_matrix_candidate(X, V, target, region, config.alpha, rng)
    else:
        cand = fit_elm_candidate(X, V, target, region, config, rng, progress)
    cand.info.setdefault("seconds", time.perf_counter() - t0)
    return cand


def prepare_data(demos: Sequence[Demonstration], target, config: LearnerConfig | None, region):
    """Validated ``(demos, X, V, target, region, config)`` shared by both stages.

    Raises ValueError/TypeError naming the problem: no or mixed-dimension demonstrations, a
    config of the wrong type, a bad target or region, a target outside Omega.
    """
    config = LearnerConfig() if config is None else config
    if not isinstance(config, LearnerConfig):
        raise TypeError(f"config must be a LearnerConfig, got {type(config).__name__}")
    demos = check_demonstrations(demos)
    X, V = stack(demos)
    target = resolve_target(demos, target)
    region = check_region(default_region(X, config.region_margin) if region is None else region,
                          X.shape[1], target)
    return demos, X, V, target, region, config


def resolve_target(demos: Sequence[Demonstration], target=None) -> np.ndarray:
    """x* as given, or the mean end point of the demonstrations; validated as (d,) finite."""
    d = demos[0].n_dims
    if target is None:
        return np.mean([demo.positions[-1] for demo in demos], axis=0)
    target = np.asarray(target, dtype=float)
    if target.shape != (d,):
        raise ValueError(f"target must have shape ({d},) like the demonstrations, "
                         f"got {target.shape}")
    if not np.all(np.isfinite(target)):
        raise ValueError("target contains NaN or inf")
    return target
