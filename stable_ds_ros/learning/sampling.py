"""The sampling loop of Alg. 1 and Alg. 2: draw candidates, count, add the worst, re-solve."""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .qp import ConstraintError, SampledConstraintQP
from .region import sample_region, unit_distance


@dataclass
class Candidates:
    """One draw of N_C candidate points ``U``, outside the ball around x*.

    Attributes
    ----------
    points : ndarray, shape (n, d)
    radius : ndarray, shape (n,)
        Unit-box distance of each point to x*.
    """

    points: np.ndarray
    radius: np.ndarray


def draw_candidates(box: np.ndarray, region: np.ndarray, target: np.ndarray, n: int,
                    exclude_radius: float, rng: np.random.Generator) -> Candidates:
    """Draw ``n`` uniform points of the sampling box S and drop those within ``exclude_radius``
    of x*, the distance measured in the unit-box coordinates of Omega (``region``)."""
    U = sample_region(box, n, rng)
    r = unit_distance(U, target, region)
    keep = r > exclude_radius
    return Candidates(U[keep], r[keep])


def most_violating(score: np.ndarray, count: int) -> np.ndarray:
    """Indices of the worst (largest) ``score`` of each of ``count`` slices, where positive.

    With ``count == 1`` this is the ``argmax`` of Alg. 1 and Alg. 2; with more, each slice of
    the (random, hence unordered) candidate set contributes its own worst point, so the points
    added in one iteration are spread over the violating region instead of clustering.
    """
    slices = np.array_split(np.arange(score.shape[0]), count)
    picks = [s[np.argmax(score[s])] for s in slices if s.size]
    return np.array([i for i in picks if score[i] > 0], dtype=int)


@dataclass
class Scored:
    """What a constraint family keeps of one draw: its points, margins and float32 features.

    The features may live in buffers the family reuses: they are valid until its next
    ``prepare`` (the sampling loop drops a draw's caches before it prepares the next)."""

    points: np.ndarray
    margin: np.ndarray
    features: object


class ConstraintFamily(Protocol):
    """One sampled constraint of the form ``value(u) < 0`` (e.g. L-dot(u) < 0)."""

    def prepare(self, cand: Candidates) -> Scored:
        """Per-draw precomputation: the points it judges (usually the candidates), the
        strictness margin ``m(u) > 0`` of each (added rows demand ``value(u) <= -m(u)``), and
        float32 features."""

    def value(self, features, w: np.ndarray) -> np.ndarray:
        """``value(u)`` for every point, shape (n,); satisfied where negative."""

    def rows(self, points: np.ndarray, margin: np.ndarray):
        """Exact (float64) rows ``(A, lower, upper)`` of the QP for the chosen points."""

    def exact(self, points: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``value(u)`` at ``points`` in float64."""


@dataclass
class LoopResult:
    readout: np.ndarray
    iterations: int
    draws: int
    fractions: list[float]


EXACT_RECHECK = 256


def _checked(family, cache: Scored, w: np.ndarray) -> np.ndarray:
    """``family.value`` from the float32 features, with the points that it finds violated or
    within their margin judged again in float64 (``family.exact``) when there are at most
    ``EXACT_RECHECK`` of them.

    Near x* a constraint value is a small difference of large float32 terms. A point whose
    row is already in the QP (so the exact solution meets it with its margin) could still
    score as violated, or as the point nearest to violation, and be added again and again
    while the real violator waits: the loop would never meet p.
    """
    v = family.value(cache.features, w)
    near = np.flatnonzero(v + cache.margin >= 0)
    if 0 < near.size <= EXACT_RECHECK:
        v = np.array(v, dtype=float)
        v[near] = family.exact(cache.points[near], w)
    return v


def sampling_loop(qp: SampledConstraintQP, families: Sequence[ConstraintFamily],
                  draw: Callable[[], Candidates], satisfaction: float, max_iterations: int,
                  points_per_iteration: int,
                  progress: Callable[[int, int, float], None] | None = None,
                  max_seconds: float = float("inf")) -> LoopResult:
    """Alg. 1 / Alg. 2: add the most violating candidates until a fresh draw satisfies ``p``.

    Each iteration evaluates the families on the current N_C candidates in their order; where
    fewer than ``satisfaction`` of them satisfy one, its most violating candidates are added
    as constraints and the QP is solved again. A family is only evaluated once every family
    before it meets ``satisfaction`` on the current draw (Alg. 2 passes (d) first: where L
    grows along a whole ray from x*, (b) holds on it, so most (b) violations vanish with the
    (d) points, and scoring (b) meanwhile would cost an N_C product per iteration); ``progress``
    gets the least satisfaction of the families scored in that iteration. The stopping test
    of the paper (``nu / N_C > p``) needs every family and is only accepted on a freshly
    drawn set. A set that has become satisfied by the added constraints is
    replaced by a new draw; until then it is scored again with its cached features, a matrix
    product instead of N_C new hidden-layer evaluations. Only a fresh draw can end the loop,
    so the stopping rule is the paper's.

    Raises
    ------
    ConstraintError
        From the QP (infeasible or solver failure, with the iteration and constraint count), or
        when ``max_iterations`` are used up without reaching ``satisfaction``.
    """
    deadline = time.monotonic() + max_seconds
    w = qp.solve(iteration=0)
    caches, fresh, draws, totals = None, False, 0, []
    fractions: list[float] = []
    for k in range(1, max_iterations + 1):
        if caches is None:
            cand = draw()
            caches = [family.prepare(cand) for family in families]
            totals = [cache.points.shape[0] for cache in caches]
            fresh, draws = True, draws + 1
        values, fractions = [], []
        for family, cache, total in zip(families, caches, totals):
            if fractions and fractions[-1] <= satisfaction:
                break  # later families wait until this one is met on the draw
            values.append(_checked(family, cache, w))
            fractions.append(1.0 - float(np.count_nonzero(values[-1] >= 0)) / max(total, 1))
        if progress is not None:
            progress(k, qp.n_constraints, min(fractions))
        if len(fractions) == len(families) and min(fractions) > satisfaction:
            if fresh:
                return LoopResult(w, k, draws, fractions)
            caches = None
            continue
        fresh = False
        for family, cache, v, fraction in zip(families, caches, values, fractions):
            if fraction > satisfaction:
                continue
            idx = most_violating(v + cache.margin, points_per_iteration)
            if idx.size:
                qp.add(*family.rows(cache.points[idx], cache.margin[idx]))
        w = qp.solve(iteration=k)
        if time.monotonic() > deadline:
            raise ConstraintError(
                f"{qp.name}: time budget of {max_seconds:g} s used up at iteration {k} with "
                f"{qp.n_constraints} sampled constraints (satisfaction {min(fractions):.5f})")
    raise ConstraintError(
        f"{qp.name}: satisfaction {min(fractions) if fractions else 0:.5f} <= p={satisfaction} "
        f"after {max_iterations} iterations with {qp.n_constraints} sampled constraints")
