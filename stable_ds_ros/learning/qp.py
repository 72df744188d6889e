"""The one place that talks to QP solvers: ridge regression under equalities and a growing set
of sampled linear inequalities (the quadratic programs of Eq. 7 and Eq. 13-14).

The objective ``||F w - y||^2 + ridge ||w||^2`` is rewritten with the Cholesky factor
``C C^T = F^T F + ridge I`` and ``z = C^T w`` as ``||z - z0||^2`` (``z0 = C^{-1} F^T y``), so the
solver sees an identity Hessian however ill-conditioned the hidden layer is. The equalities
``E w = 0`` (whitened: ``E C^{-T} z = 0``) are eliminated exactly, ``z = N y`` with ``N`` an
orthonormal basis of their null space: whitening stretches them to norms of order 1e4 next to
unit-norm sampled rows, a spread that costs an ADMM solver thousands of iterations. What is
left is a least-distance program, ``min ||y - N^T z0||^2`` under the sampled rows
``a^T C^{-T} N`` scaled to unit norm, which grows by one row (or a few) per iteration.

Backends (``solver``; :class:`.config.LearnerConfig` ``qp_solver``):

* ``"daqp"`` (``"auto"``; a setup.py dependency): DAQP's dual active-set method, from scratch
  on the dense rows, warm-started with the rows active at the previous optimum. The fastest
  on the QP sequences of real fits (``benchmarks/qp_solvers.py``, its results in
  ``benchmarks/results/qp_solvers.md``), and exact once its primal tolerance is 1e-9.
* ``"dual"``: our incremental dual active-set method (:mod:`.active_set`), kept from solve to
  solve; pure numpy, equally exact: the reference the tests and that benchmark hold DAQP to.
* ``"osqp"``: an OSQP workspace (preallocated dense block whose unused rows are zero with
  finite bounds that never bind, ``update`` + warm start, ADMM to ``eps`` and polishing), for
  users who depend on OSQP; slower, and where polishing fails the exact solve decides.

Whichever backend is used, a result that fails its check (infeasibility claimed, no
convergence, a violated row) is decided by the exact least-distance solve of
:func:`least_distance`: it returns the optimum or proves the rows infeasible, so a
ConstraintError is never a solver artefact.
"""
from __future__ import annotations

import numpy as np

from .active_set import DualActiveSet, Infeasible, NotConverged


def _dense_csc(block: np.ndarray):
    """CSC matrix that stores every entry of ``block``, zeros included, so that later value
    updates (``Ax = block.ravel(order="F")``) keep OSQP's sparsity pattern."""
    import scipy.sparse as sp  # the OSQP backend only

    m, n = block.shape
    indices = np.tile(np.arange(m, dtype=np.int64), n)
    indptr = np.arange(0, m * n + 1, m, dtype=np.int64)
    return sp.csc_matrix((block.ravel(order="F"), indices, indptr), shape=(m, n))


PLACEHOLDER_BOUND = 1e20
SOLVERS = ("daqp", "dual", "osqp")
DAQP_INF = 1e30  # DAQP's infinity: bounds at or beyond it are absent
# DAQP's default primal tolerance (1e-6) leaves violations of 1e-6 on these rows: tighter
DAQP_PRIMAL_TOL = 1e-9
EXACT_TOL = 1e-7  # accepted violation of a unit-norm row (as in least_distance)


def _lower_solve(C: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``C^{-1} B`` for the triangular Cholesky factor ``C`` (or its transpose), by numpy's
    LU solve: once per QP, and it spares the fit the import of scipy.linalg (0.3-0.5 s)."""
    return np.linalg.solve(C, B)


class ConstraintError(RuntimeError):
    """The sampled-constraint QP has no solution, or OSQP failed on it."""


class SampledConstraintQP:
    """``min ||F w - y||^2 + ridge ||w||^2`` s.t. ``E w = 0`` and sampled rows ``l <= a^T w <= u``.

    Parameters
    ----------
    gram : ndarray, shape (n, n)
        ``F^T F`` (the ridge is added here).
    linear : ndarray, shape (n,)
        ``F^T y``.
    ridge : float
    equalities : ndarray, shape (m_eq, n)
        Rows of ``E`` (right-hand side zero).
    eps : float
        OSQP absolute and relative ADMM tolerance before polishing.
    name : str
        What the QP is for, used in error messages.
    solver : str
        ``"auto"`` or ``"daqp"`` (DAQP), ``"dual"`` (the incremental dual active-set method of
        :mod:`.active_set`) or ``"osqp"`` (OSQP with warm start and polishing).
    """

    def __init__(self, gram: np.ndarray, linear: np.ndarray, ridge: float,
                 equalities: np.ndarray, eps: float = 1e-7, name: str = "QP",
                 solver: str = "auto"):
        if solver not in SOLVERS + ("auto",):
            raise ValueError(f"solver must be 'auto' or one of {SOLVERS}, got {solver!r}")
        if solver == "auto":
            solver = "daqp"
        self.solver = solver
        n = gram.shape[0]
        kkt = gram + ridge * np.eye(n)
        self._chol = np.linalg.cholesky(kkt)  # lower C with C C^T = kkt
        z0 = _lower_solve(self._chol, linear)
        self._n_eq = int(np.atleast_2d(equalities).shape[0])
        self._null = _null_space(self._transform(np.atleast_2d(equalities)), name)
        self._y0 = self._null.T @ z0
        self._rows = np.zeros((0, self._null.shape[1]))
        self._lower = np.zeros(0)
        self._upper = np.zeros(0)
        self._capacity = 0
        self._solver = None
        self._eps = eps
        self.name = name
        self.n_exact = 0  # solves decided by the exact least-distance program
        self._y = self._y0.copy()
        self._dual = DualActiveSet(self._y0) if solver == "dual" else None
        self._identity, self._active = None, np.zeros(0, dtype=np.int32)
        self._rowmap = None

    @property
    def n_variables(self) -> int:
        """Free variables OSQP sees (read-out size minus independent equalities)."""
        return int(self._y0.shape[0])

    @property
    def n_constraints(self) -> int:
        """Sampled inequality rows so far (equalities not counted)."""
        return int(self._rows.shape[0])

    def unconstrained(self) -> np.ndarray:
        """Ridge solution without any constraint (Eq. 4 / Eq. 13)."""
        return self._weights(self._y0)

    def _weights(self, y: np.ndarray) -> np.ndarray:
        # w = C^{-T} N y: the same matrix that maps rows (see add)
        return self._map() @ y

    def _map(self) -> np.ndarray:
        """``C^{-T} N`` (n, n_free), computed once: ``a^T w = (a^T C^{-T} N) y`` for a row ``a``
        and ``w = C^{-T} N y``."""
        if self._rowmap is None:
            self._rowmap = _lower_solve(self._chol.T, self._null)
        return self._rowmap

    def _transform(self, rows: np.ndarray) -> np.ndarray:
        return _lower_solve(self._chol, rows.T).T

    def add(self, rows: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        """Add sampled rows ``lower <= rows @ w <= upper`` (shape (k, n), (k,), (k,))."""
        rows = np.atleast_2d(rows) @ self._map()
        k = rows.shape[0]
        norms = np.linalg.norm(rows, axis=1)
        if np.any(norms == 0):
            raise ConstraintError(f"{self.name}: a sampled constraint row is zero")
        self._rows = np.vstack([self._rows, rows / norms[:, None]])
        self._lower = np.r_[self._lower, np.asarray(lower, dtype=float) / norms]
        self._upper = np.r_[self._upper, np.asarray(upper, dtype=float) / norms]
        if self._dual is not None:
            low, up = np.isfinite(self._lower[-k:]), np.isfinite(self._upper[-k:])
            new = self._rows[-k:]
            self._dual.add(np.vstack([new[low], -new[up]]),
                           np.r_[self._lower[-k:][low], -self._upper[-k:][up]])

    def _matrices(self):
        n = self.n_variables
        k = self.n_constraints
        block = np.empty((self._capacity, n))
        block[:k] = self._rows
        # Unused rows are explicit zeros of the dense pattern (see _dense_csc). A nonzero
        # placeholder row, even with infinite bounds, enters OSQP's scaling and its KKT system
        # and slowed ADMM five-fold on the L_ELM problems.
        block[k:] = 0.0
        # Their bounds are finite but never binding (0 lies inside): OSQP gives a row without
        # finite bounds another step size than an inequality, so a placeholder turning into a
        # sampled row would change the KKT matrix a second time in the same update.
        lower = np.full(self._capacity, -PLACEHOLDER_BOUND)
        upper = np.full(self._capacity, PLACEHOLDER_BOUND)
        lower[:k] = self._lower
        upper[:k] = self._upper
        return block, lower, upper

    def _setup(self, capacity: int) -> None:
        self._capacity = capacity
        block, lower, upper = self._matrices()
        n = self.n_variables
        import osqp  # the OSQP backend only: osqp and scipy.sparse cost 0.1-0.4 s to import
        import scipy.sparse as sp

        self._solver = osqp.OSQP()
        self._solver.setup(P=sp.eye(n, format="csc"), q=-self._y0, A=_dense_csc(block),
                           l=lower, u=upper, eps_abs=self._eps, eps_rel=self._eps,
                           polishing=True, max_iter=4000, verbose=False, warm_starting=True)
        self._solver.warm_start(x=self._y)

    def solve(self, iteration: int | None = None) -> np.ndarray:
        """Solve with all rows so far; return ``w`` (n,).

        Raises
        ------
        ConstraintError
            Infeasible (proven by the exact solve); names the iteration and the count.
        """
        if self.n_constraints == 0:
            # Only the equalities, eliminated exactly: the ridge solution on their null space.
            self._y = self._y0.copy()
            return self._weights(self._y)
        if self.solver == "daqp":
            return self._solve_daqp(iteration)
        if self.solver == "dual":
            return self._solve_dual(iteration)
        return self._solve_osqp(iteration)

    def _solve_osqp(self, iteration: int | None) -> np.ndarray:
        if self.n_constraints > self._capacity or self._solver is None:
            self._setup(max(32, 2 * self._capacity, self.n_constraints))
        else:
            block, lower, upper = self._matrices()
            status = self._solver.update(Ax=block.ravel(order="F"), l=lower, u=upper)
            if status not in (None, 0):
                raise ConstraintError(f"{self.name}: OSQP refused the update (code {status})")
        # A loose ADMM solve is enough when polishing then finds the active set: the polished
        # point is the exact KKT solution.
        result = self._solver.solve(raise_error=False)
        status = result.info.status
        if status == "solved" and result.info.status_polish == 1:
            self._y = np.asarray(result.x, dtype=float)
            return self._weights(self._y)
        # Polishing failed, or OSQP claims infeasibility or stalled: on these nearly degenerate
        # rows its verdict is not final. The exact least-distance solve either gives the
        # optimum or proves the rows infeasible.
        y = self._exact(iteration, f"OSQP status {status!r}")
        self._solver.warm_start(x=y)
        return self._weights(y)

    def _solve_daqp(self, iteration: int | None) -> np.ndarray:
        import daqp

        k, n = self._rows.shape
        lower = np.where(np.isfinite(self._lower), self._lower, -DAQP_INF)
        upper = np.where(np.isfinite(self._upper), self._upper, DAQP_INF)
        if self._identity is None or self._identity.shape[0] != n:
            self._identity = np.eye(n)
        # warm start: the rows active at the previous optimum (new rows start inactive)
        sense = np.zeros(k, dtype=np.int32)
        sense[:self._active.shape[0]] = self._active
        for attempt in (sense, np.zeros(k, dtype=np.int32)):
            x, _, flag, info = daqp.solve(self._identity, -self._y0, self._rows, upper, lower,
                                          attempt, primal_tol=DAQP_PRIMAL_TOL)
            if flag == 1:
                y = np.asarray(x, dtype=float)
                a = self._rows @ y
                if max(np.max(self._lower - a), np.max(a - self._upper)) <= EXACT_TOL:
                    self._active = (np.asarray(info["lam"]) != 0).astype(np.int32)
                    self._y = y
                    return self._weights(y)
            if not attempt.any():
                break
        self._active = np.zeros(0, dtype=np.int32)
        return self._weights(self._exact(iteration, f"DAQP exit flag {flag}"))

    def _solve_dual(self, iteration: int | None) -> np.ndarray:
        try:
            self._y = self._dual.solve()
            return self._weights(self._y)
        except (Infeasible, NotConverged) as error:
            # Its verdict on nearly dependent rows is not final: the exact solve decides, and
            # the next solve starts the dual method afresh from y0.
            self._dual.reset()
            return self._weights(self._exact(iteration, f"dual active set: {error}"))

    def _exact(self, iteration: int | None, why: str) -> np.ndarray:
        """The exact least-distance solve, or ConstraintError naming the iteration."""
        self.n_exact += 1
        y = least_distance(self._y0, self._rows, self._lower, self._upper)
        if y is None:
            where = (f"at iteration {iteration} " if iteration is not None else "")
            raise ConstraintError(
                f"{self.name}: constraints infeasible {where}with {self.n_constraints} sampled "
                f"constraint(s) and {self._n_eq} equalities ({why}, "
                f"confirmed by the exact least-distance solve)")
        self._y = y
        return y


def least_distance(y0: np.ndarray, rows: np.ndarray, lower: np.ndarray,
                   upper: np.ndarray, tol: float = 1e-7) -> np.ndarray | None:
    """Exact ``argmin ||y - y0||`` s.t. ``lower <= rows @ y <= upper``, or None if infeasible.

    The least-distance program of Lawson & Hanson (Solving Least Squares Problems, 1974,
    ch. 23): with ``G x >= h`` the rows in one-sided form and ``x = y - y0``, the NNLS problem
    ``min ||E u - f||, u >= 0`` with ``E = [G^T; h^T]`` and ``f = e_{n+1}`` has residual
    ``r = E u - f``; the constraints are infeasible iff ``r = 0``, else ``x = -r[:n] / r[n]``.
    The result is accepted when no row is violated by more than ``tol`` (rows have unit norm).
    """
    low, up = np.isfinite(lower), np.isfinite(upper)
    G = np.vstack([rows[low], -rows[up]])
    h = np.r_[lower[low], -upper[up]] - G @ y0
    if G.shape[0] == 0 or np.all(h <= 0):
        return y0.copy()
    E = np.vstack([G.T, h[None, :]])
    f = np.zeros(E.shape[0])
    f[-1] = 1.0
    from scipy.optimize import nnls  # the rare exact fallback only

    u, _ = nnls(E, f, maxiter=50 * E.shape[1])
    r = E @ u - f
    if not r[-1] < -1e-12:
        return None
    x = -r[:-1] / r[-1]
    if np.max(h - G @ x) > tol:
        return None
    return y0 + x


def _null_space(equalities: np.ndarray, name: str) -> np.ndarray:
    """Orthonormal basis ``N`` (n, n - rank) of ``{z : equalities @ z = 0}``, by SVD.

    Raises ConstraintError when the equalities leave no freedom at all."""
    n = equalities.shape[1]
    if equalities.shape[0] == 0:
        return np.eye(n)
    _, sv, vt = np.linalg.svd(equalities)
    rank = int(np.count_nonzero(sv > sv[0] * max(equalities.shape) * np.finfo(float).eps))
    if rank >= n:
        raise ConstraintError(f"{name}: the {equalities.shape[0]} equalities leave no free "
                              f"read-out weight")
    return vt[rank:].T
