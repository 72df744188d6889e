"""An incremental dual active-set solver for the least-distance programs of the sampling loops.

After the Cholesky / null-space transform of :mod:`.qp` every QP of Alg. 1 and Alg. 2 reads

.. math:: \\min_y \\tfrac12 \\|y - y_0\\|^2 \\quad \\text{s.t.} \\quad G y \\ge h,

with unit-norm rows ``g_i`` that arrive one (or a few) per iteration, each violated by the
current optimum. The dual method of Goldfarb & Idnani (Math. Programming 27, 1983) starts
from any optimum of a subset of the rows (initially the unconstrained ``y0``), adds one
violated row at a time and moves along the projection of that row on the null space of the
active rows, dropping an active row whenever its multiplier would turn negative. With an
identity Hessian the projection needs only the active rows ``G_A`` and the Cholesky factor
``L`` of their Gram matrix ``G_A G_A^T``: the state of the previous solve is kept, so a new
row costs a few products with ``G_A`` (O(n |A|)) instead of a new solve.

The returned point is polished: the multipliers of the final active set are recomputed from a
fresh factorisation, ``y = y0 + G_A^T lambda``, and the KKT conditions (primal feasibility
within ``tol``, ``lambda >= 0``) are checked. Where they fail (nearly dependent rows, or a
step limit) the solver says so and the caller decides with the exact solve.
"""
from __future__ import annotations

import numpy as np

#: ``||z||^2`` below this (rows of unit norm) counts as "the row depends on the active ones".
DEPENDENT = 1e-14


def _linalg():
    """scipy.linalg, imported when this backend first runs (``solver="dual"``): the default
    DAQP backend imports this module for its exceptions only."""
    import scipy.linalg

    return scipy.linalg


class Infeasible(Exception):
    """The dual step is unbounded: no point satisfies the rows (to be confirmed by the caller)."""


class NotConverged(Exception):
    """Step limit reached or KKT check failed; the caller falls back to an exact solve."""


class DualActiveSet:
    """State of the dual active-set method for ``min ||y - y0||^2 / 2`` s.t. ``G y >= h``.

    Parameters
    ----------
    y0 : ndarray, shape (n,)
    tol : float
        Largest accepted violation ``h_i - g_i^T y`` of a row of unit norm.
    """

    def __init__(self, y0: np.ndarray, tol: float = 1e-9):
        self.y0 = np.asarray(y0, dtype=float).copy()
        self.tol = float(tol)
        n = self.y0.shape[0]
        self._G = np.zeros((16, n))
        self._h = np.zeros(16)
        self.m = 0
        self.reset()

    def reset(self) -> None:
        """Forget the active set (cold start from ``y0``); the rows are kept."""
        self.y = self.y0.copy()
        self.active: list[int] = []
        self.lam = np.zeros(0)
        self._L = np.zeros((0, 0))

    @property
    def rows(self) -> np.ndarray:
        return self._G[:self.m]

    @property
    def bounds(self) -> np.ndarray:
        return self._h[:self.m]

    def add(self, G: np.ndarray, h: np.ndarray) -> None:
        """Append rows ``G`` (k, n) with right-hand sides ``h`` (k,); rows should have unit norm."""
        k = G.shape[0]
        if self.m + k > self._G.shape[0]:
            size = max(2 * self._G.shape[0], self.m + k)
            self._G = np.vstack([self._G, np.zeros((size - self._G.shape[0], self._G.shape[1]))])
            self._h = np.r_[self._h, np.zeros(size - self._h.shape[0])]
        self._G[self.m:self.m + k] = G
        self._h[self.m:self.m + k] = h
        self.m += k

    # -- the method ------------------------------------------------------------------------
    def solve(self, max_steps: int | None = None) -> np.ndarray:
        """The optimum over all rows so far, from the previous optimum.

        Raises
        ------
        Infeasible
            The dual step for some row is unbounded (no feasible point, in exact arithmetic).
        NotConverged
            Step limit or failed KKT check.
        """
        max_steps = 10 * (self.m + self.y0.shape[0]) if max_steps is None else max_steps
        steps = 0
        while True:
            violation = self.bounds - self.rows @ self.y
            p = int(np.argmax(violation)) if self.m else -1
            if p < 0 or violation[p] <= 0.1 * self.tol:
                break
            steps = self._add_constraint(p, steps, max_steps)
        return self._polish()

    def _add_constraint(self, p: int, steps: int, max_steps: int) -> int:
        """Goldfarb-Idnani steps until row ``p`` is satisfied (and active)."""
        g = self._G[p]
        u_p = 0.0  # multiplier of p while it is being added
        while True:
            steps += 1
            if steps > max_steps:
                raise NotConverged(f"dual active set: {max_steps} steps without convergence")
            if self.active:
                GA = self._G[self.active]
                v = GA @ g
                r = _linalg().cho_solve((self._L, True), v)
                z = g - GA.T @ r
            else:
                v = r = np.zeros(0)
                z = g.copy()
            zz = float(z @ z)
            # partial (dual) step: the first active multiplier to reach zero
            t1, drop = np.inf, -1
            positive = np.flatnonzero(r > 0)
            if positive.size:
                ratios = self.lam[positive] / r[positive]
                j = int(np.argmin(ratios))
                t1, drop = float(ratios[j]), int(positive[j])
            slack = float(self._h[p] - g @ self.y)
            t2 = slack / zz if zz > DEPENDENT else np.inf
            if not np.isfinite(t1) and not np.isfinite(t2):
                raise Infeasible(f"row {p} cannot be satisfied together with the active rows")
            t = min(t1, t2)
            if np.isfinite(t2):
                self.y = self.y + t * z
            self.lam = self.lam - t * r
            u_p += t
            if t2 <= t1:
                self._append(p, v, zz, u_p)
                return steps
            self._drop(drop)

    def _append(self, p: int, v: np.ndarray, zz: float, u_p: float) -> None:
        k = len(self.active)
        L = np.zeros((k + 1, k + 1))
        L[:k, :k] = self._L
        if k:
            L[k, :k] = _linalg().solve_triangular(self._L, v, lower=True)
        L[k, k] = np.sqrt(zz)
        self._L = L
        self.active.append(p)
        self.lam = np.r_[self.lam, u_p]

    def _drop(self, j: int) -> None:
        del self.active[j]
        self.lam = np.delete(self.lam, j)
        self._refactor()

    def _refactor(self) -> None:
        if not self.active:
            self._L = np.zeros((0, 0))
            return
        GA = self._G[self.active]
        try:
            self._L = np.linalg.cholesky(GA @ GA.T)
        except np.linalg.LinAlgError as error:
            raise NotConverged("dual active set: active rows became dependent") from error

    def _polish(self) -> np.ndarray:
        """Exact KKT point of the final active set, checked; sets and returns ``y``."""
        for fresh in (False, True):
            if self.active:
                GA = self._G[self.active]
                if fresh:  # the updated factor drifted: factorise the active rows anew
                    self._refactor()
                lam = _linalg().cho_solve((self._L, True), self._h[self.active] - GA @ self.y0)
                y = self.y0 + GA.T @ lam
                negative = np.min(lam) < -1e-9 * max(1.0, float(np.max(np.abs(lam))))
            else:
                lam, y, negative = self.lam, self.y0.copy(), False
            if not negative and not (self.m and
                                     float(np.max(self.bounds - self.rows @ y)) > self.tol):
                self.lam, self.y = np.maximum(lam, 0.0), y
                return y
        raise NotConverged("dual active set: the polished point fails the KKT check")
