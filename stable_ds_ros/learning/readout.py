"""Alg. 1: the read-out QP of Eq. 7 and its sampling loop, shared by the fit and the repair."""
from __future__ import annotations

import hashlib
from collections.abc import Callable

import numpy as np

from .config import LearnerConfig
from .elm import InputLayer, Workspace
from .qp import SampledConstraintQP
from .region import sampling_box, unit_distance
from .sampling import Candidates, LoopResult, Scored, draw_candidates, sampling_loop


class DirectionMemo:
    """Unit gradients of one Lyapunov candidate at the point sets already scored, for read-out
    fits that share the candidate (:func:`.stable_ds.learn_many`).

    Fits with the same seed draw the same candidate points until their loops part (the draw
    does not depend on the read-out's input ranges or ridge): measured on LASA Angle, 72-76 %
    of the points the five default grid entries score are repeats. A set is known by a
    digest of its points' bytes; at most ``max_bytes`` of gradients are kept, the oldest
    dropped first. A remembered array is the one computed (read-only), so a fit with the memo
    computes the floats it computes without it.
    """

    def __init__(self, max_bytes: int = 64 << 20):
        self.max_bytes, self.bytes, self.hits = int(max_bytes), 0, 0
        self._store: dict[tuple, np.ndarray] = {}

    def get(self, points: np.ndarray, compute: Callable[[], np.ndarray]) -> np.ndarray:
        """The remembered result for ``points``, else ``compute()`` (then remembered)."""
        key = (points.shape, hashlib.blake2b(np.ascontiguousarray(points).tobytes(),
                                             digest_size=16).digest())
        G = self._store.get(key)
        if G is not None:
            self.hits += 1
            return G
        G = compute()
        G.flags.writeable = False
        self._store[key] = G
        self.bytes += G.nbytes
        while self.bytes > self.max_bytes and len(self._store) > 1:
            self.bytes -= self._store.pop(next(iter(self._store))).nbytes
        return G


class DecreaseConstraint:
    """Eq. 6 as a sampled family: ``(grad L / |grad L|)^T W^out h(u) < 0`` (speed scale left
    out). ``memo``: a :class:`DirectionMemo` of ``candidate`` shared with other fits."""

    def __init__(self, layer: InputLayer, candidate, gamma: float,
                 memo: DirectionMemo | None = None):
        self.layer, self.candidate, self.gamma, self.memo = layer, candidate, gamma, memo
        # The candidate's hidden states are scratch (gradient_fast returns a new array), so
        # the vector field's hidden states may take the same buffer afterwards.
        self._workspace = Workspace()

    @staticmethod
    def _unit(G):
        return G / np.maximum(np.linalg.norm(G, axis=1, keepdims=True), np.finfo(G.dtype).tiny)

    def _direction(self, points):
        return self._unit(self.candidate.gradient(points))

    def _unit_fast(self, points: np.ndarray) -> np.ndarray:
        fast = getattr(self.candidate, "gradient_fast", None)
        if fast is not None:
            G = fast(points, workspace=self._workspace)  # (d, n) float32
        else:
            G = self._direction(points).T.astype(np.float32)
        G /= np.maximum(np.linalg.norm(G, axis=0), np.finfo(np.float32).tiny)
        return G

    def prepare(self, cand: Candidates) -> Scored:
        G = self._unit_fast(cand.points) if self.memo is None \
            else self.memo.get(cand.points, lambda: self._unit_fast(cand.points))
        features = (G, self.layer.tanh_states(cand.points, workspace=self._workspace))
        return Scored(cand.points, self.gamma * cand.radius, features)

    def value(self, features, w):
        G, H = features
        total = H.combine(w.reshape(G.shape[0], -1))  # v(u) = W^out h(u), (d, n)
        total *= G
        return total.sum(axis=0)

    def rows(self, points, margin):
        G, H = self._direction(points), self.layer.hidden(points)
        rows = (G[:, :, None] * H[:, None, :]).reshape(points.shape[0], -1)
        return rows, np.full(points.shape[0], -np.inf), -margin

    def exact(self, points, w):
        return self.rows(points, np.zeros(points.shape[0]))[0] @ w


def stable_readout(layer: InputLayer, X: np.ndarray, V: np.ndarray, speed: float, candidate,
                   config: LearnerConfig, rng: np.random.Generator,
                   points: np.ndarray | None = None,
                   progress: Callable[[int, int, float], None] | None = None,
                   name: str = "stable read-out (Alg. 1)", memo: DirectionMemo | None = None
                   ) -> tuple[LoopResult, int, int]:
    """Alg. 1: the read-out of Eq. 7, ridge regression s.t. ``v(x*) = 0`` and sampled L-dot < 0.

    Starting from the ridge solution with the equalities ``v(x*) = 0``, each iteration draws
    ``n_candidates`` points uniformly in the sampling box S of ``candidate``
    (:func:`.region.sampling_box`; outside the ball of ``exclude_radius`` around x*), counts
    those with ``L-dot(u) = grad L(u)^T v(u) < 0`` (Eq. 6), stops when more than
    ``satisfaction`` of them do, and otherwise adds the most violating point as the constraint
    ``(grad L(u) / |grad L(u)|)^T v(u) / s <= -gamma r`` (``s`` the speed scale, ``r`` the
    unit-box distance to x*) and solves the QP again, warm-started. ``points_per_iteration > 1``
    adds the worst point of each of that many slices of the candidates (see ``LearnerConfig``).
    The loop stops with ConstraintError after ``config.max_seconds``.

    Parameters
    ----------
    layer : InputLayer
    X, V : ndarray, shape (n, d)
        Positions and velocities of the demonstrations.
    speed : float
        Speed scale ``s``: the read-out is fitted to ``V / s``.
    candidate : Lyapunov candidate
        Supplies ``target``, ``region`` (Omega) and ``gradient``.
    config : LearnerConfig
    rng : numpy Generator
        Draws the candidate points.
    points : ndarray, shape (k, d), optional
        Points whose constraint rows enter the QP before the loop starts, as sampled points
        would (the counterexamples of a refuted certificate).
    progress : callable, optional
        ``progress(iteration, n_constraints, satisfaction)``.
    name : str
        Names the QP in error messages.
    memo : DirectionMemo, optional
        Unit gradients of ``candidate`` shared with other fits of it (same results).

    Returns
    -------
    result : LoopResult
        ``readout`` flattened output-major (``w[i*R:(i+1)*R] = W^out[i]``).
    n_constraints, n_exact : int
        Sampled constraint rows of the final QP and exact solves it needed.
    """
    target, region = candidate.target, candidate.region
    d, n = X.shape[1], X.shape[0]
    H = layer.hidden(X)
    gram = np.kron(np.eye(d), H.T @ H / n)  # mean squared error: see ridge_readout
    linear = (H.T @ (V / speed)).T.reshape(-1) / n  # output-major
    h_star = layer.hidden(target[None, :])[0]
    qp = SampledConstraintQP(gram, linear, config.ridge, np.kron(np.eye(d), h_star),
                             eps=config.osqp_eps, name=name, solver=config.qp_solver)
    family = DecreaseConstraint(layer, candidate, config.constraint_margin, memo)
    if points is not None and points.shape[0]:
        qp.add(*family.rows(points, config.constraint_margin
                            * unit_distance(points, target, region)))
    box = sampling_box(candidate, region, config.sampling_margin)
    result = sampling_loop(
        qp, [family],
        lambda: draw_candidates(box, region, target, config.n_candidates, config.exclude_radius,
                                rng),
        config.satisfaction, config.max_iterations, config.points_per_iteration, progress,
        max_seconds=config.max_seconds)
    return result, qp.n_constraints, qp.n_exact
