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


class Draw:
    """``n`` uniform points of the sampling box S outside the ball of ``exclude_radius`` around
    x* (unit-box distance in Omega, ``region``), generated slice by slice when first needed.

    :meth:`slices` yields them as ``Candidates`` in ``k`` consecutive slices; ``points`` and
    ``radius`` give the whole draw (the same points: the generator's stream is consumed in
    the same order). A draw that the sampling loop abandons after its first slices never
    generates the rest.
    """

    def __init__(self, box, region, target, n: int, exclude_radius: float,
                 rng: np.random.Generator):
        self.box, self.region, self.target = box, region, target
        self.n, self.exclude_radius, self.rng = int(n), float(exclude_radius), rng
        self._whole: Candidates | None = None

    def _generate(self, m: int) -> Candidates:
        U = sample_region(self.box, m, self.rng)
        r = unit_distance(U, self.target, self.region)
        keep = r > self.exclude_radius
        if keep.all():  # the ball around x* is small: most slices lose no point
            return Candidates(U, r)
        return Candidates(U[keep], r[keep])

    def slices(self, k: int):
        """The draw in ``k`` slices of (before the exclusion) equal size."""
        if self._whole is not None:
            for index in np.array_split(np.arange(self._whole.points.shape[0]), k):
                yield Candidates(self._whole.points[index], self._whole.radius[index])
            return
        for size in (len(part) for part in np.array_split(np.arange(self.n), k)):
            yield self._generate(size)

    def _all(self) -> Candidates:
        if self._whole is None:
            self._whole = self._generate(self.n)
        return self._whole

    @property
    def points(self) -> np.ndarray:
        return self._all().points

    @property
    def radius(self) -> np.ndarray:
        return self._all().radius


def draw_candidates(box: np.ndarray, region: np.ndarray, target: np.ndarray, n: int,
                    exclude_radius: float, rng: np.random.Generator) -> Draw:
    """Draw ``n`` uniform points of the sampling box S and drop those within ``exclude_radius``
    of x*, the distance measured in the unit-box coordinates of Omega (``region``); the
    points are generated when first used (:class:`Draw`)."""
    return Draw(box, region, target, n, exclude_radius, rng)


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
    return _rechecked(family, cache, w, family.value(cache.features, w))


def _rechecked(family, cache: Scored, w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` with the points violated or within their margin judged again in float64 (see
    :func:`_checked`)."""
    near = np.flatnonzero(v + cache.margin >= 0)
    if 0 < near.size <= EXACT_RECHECK:
        v = np.array(v, dtype=float)
        v[near] = family.exact(cache.points[near], w)
    return v


CHUNKS = 16


def _allowed(total: int, satisfaction: float) -> int:
    """Largest violator count ``c`` with ``1 - c / total > satisfaction`` (``nu / N_C > p``)."""
    c = int(np.floor(total * (1.0 - satisfaction)))
    while c >= 0 and 1.0 - c / max(total, 1) <= satisfaction:
        c -= 1
    return c


def _subset(cand: Candidates, index) -> Candidates:
    return Candidates(cand.points[index], cand.radius[index])


def _concat(parts: list[Candidates]) -> Candidates:
    return Candidates(np.vstack([c.points for c in parts]),
                      np.concatenate([c.radius for c in parts]))


def _confirm(families, cand: Candidates, w: np.ndarray, satisfaction: float, chunks: int):
    """The stopping test on a fresh draw, scored in ``chunks`` slices as they are prepared.

    Returns ``(fractions, None)`` when every family meets ``satisfaction`` on the whole draw.
    Otherwise ``(fractions, work)``: the candidates of the scanned slices that violate or are
    within their margin, to iterate on (a failed draw has at least one). A failed
    draw is scanned to its end, so that all of its violators are worked on (as when the whole
    draw was re-scored every iteration); only when it has failed and its marginal candidates
    already outnumber a slice (early in a loop, where the read-out violates much of S) is the
    rest never generated.
    """
    if isinstance(cand, Draw):
        nominal, parts = cand.n, cand.slices(max(1, min(chunks, cand.n)))
    else:
        nominal = cand.points.shape[0]
        parts = (_subset(cand, index) for index in
                 np.array_split(np.arange(nominal), max(1, min(chunks, nominal))))
    # the draw's size after the exclusion around x* is known at its end; it can only be
    # smaller than the nominal one, so more violators than the nominal size allows fail it
    allowed = _allowed(nominal, satisfaction)
    counts = [0] * len(families)
    total = n_near = 0
    near_parts: list[Candidates] = []
    for part in parts:
        total += part.points.shape[0]
        near = np.zeros(part.points.shape[0], dtype=bool)
        for i, family in enumerate(families):
            if i and counts[i - 1] > allowed:
                break
            cache = family.prepare(part)
            v = _checked(family, cache, w)
            counts[i] += int(np.count_nonzero(v >= 0))
            near |= v + cache.margin >= 0
        n_near += int(np.count_nonzero(near))
        if near.any():
            near_parts.append(_subset(part, near))
        if max(counts) > allowed and n_near > part.points.shape[0]:
            fractions = [1.0 - c / max(nominal, 1) for c in counts]
            return fractions, _concat(near_parts)
    fractions = [1.0 - c / max(total, 1) for c in counts]
    if min(fractions) > satisfaction:
        return fractions, None
    return fractions, _concat(near_parts)


#: Work sets up to this size are scored in float64 from their exact constraint rows (built
#: once per set; ``rows`` do not depend on the read-out), larger ones from float32 features
#: with the rechecks of :func:`_checked` served from the same rows, built as first needed.
EXACT_WORK = 4096


@dataclass
class _WorkScored(Scored):
    """A work set with exact rows ``A`` (valid where ``have``): the family's value is
    ``sign * (A @ w) + offset``."""

    rows: np.ndarray | None = None
    have: np.ndarray | None = None
    sign: np.ndarray | None = None
    offset: np.ndarray | None = None

    def build(self, family, index: np.ndarray) -> None:
        """Exact rows of the points ``index`` not built yet."""
        missing = index[~self.have[index]]
        if missing.size:
            A, lower, upper = family.rows(self.points[missing], np.zeros(missing.size))
            if self.rows is None:
                self.rows = np.empty((self.points.shape[0], A.shape[1]))
            self.rows[missing] = A
            # rows(points, 0) demand lower <= A w (the value is lower - A w) or A w <= upper
            # (the value is A w - upper): value <= -margin is the row with the margin
            low = np.isfinite(lower)
            self.sign[missing] = np.where(low, -1.0, 1.0)
            self.offset[missing] = np.where(low, lower, -np.asarray(upper, dtype=float))
            self.have[missing] = True

    def exact(self, family, index: np.ndarray | None, w: np.ndarray) -> np.ndarray:
        """The family's value in float64 at the set's points ``index`` (None: all)."""
        if index is None:
            return self.sign * (self.rows @ w) + self.offset
        self.build(family, index)
        return self.sign[index] * (self.rows[index] @ w) + self.offset[index]


def _work_cache(family, work: Candidates) -> Scored:
    """What the sampling loop scores a failed draw's work set from (see :data:`EXACT_WORK`)."""
    n = work.points.shape[0]
    cache = family.prepare(work)  # the margins and float32 features
    scored = _WorkScored(cache.points, cache.margin, cache.features, None,
                         np.zeros(n, dtype=bool), np.zeros(n), np.zeros(n))
    if n <= EXACT_WORK:
        scored.build(family, np.arange(n))  # every row now
    return scored


def _work_values(family, cache: _WorkScored, w: np.ndarray) -> np.ndarray:
    if cache.points.shape[0] <= EXACT_WORK:
        return cache.exact(family, None, w)
    v = family.value(cache.features, w)
    near = np.flatnonzero(v + cache.margin >= 0)
    if 0 < near.size <= EXACT_RECHECK:
        v = np.array(v, dtype=float)
        v[near] = cache.exact(family, near, w)
    return v


def sampling_loop(qp: SampledConstraintQP, families: Sequence[ConstraintFamily],
                  draw: Callable[[], Candidates], satisfaction: float, max_iterations: int,
                  points_per_iteration: int,
                  progress: Callable[[int, int, float], None] | None = None,
                  max_seconds: float = float("inf"), chunks: int = CHUNKS) -> LoopResult:
    """Alg. 1 / Alg. 2: add the most violating candidates until a fresh draw satisfies ``p``.

    The stopping test of the paper, ``nu / N_C > p`` for every family on a freshly drawn set
    of N_C candidates at the current read-out, is the only way the loop ends. The draw is
    generated, prepared and scored in ``chunks`` slices (:func:`_confirm`). When it fails, the
    loop works on a small set: its violating or marginal candidates. Each iteration evaluates
    the families on that set in their order; where fewer than ``satisfaction`` of them
    satisfy one, its most violating candidates are added as constraints and the QP is solved
    again. A family is only evaluated once every family before it meets ``satisfaction``
    (Alg. 2 passes (d) first: where L grows along a whole ray from x*, (b) holds on it, so
    most (b) violations vanish with the (d) points). Once the set is satisfied, a fresh draw
    is tested again.
    ``progress`` gets the least satisfaction of the families scored in that iteration.

    Decision: the paper scores all N_C candidates after every added constraint. Here each
    iteration scores the small set, a few thousand candidates instead of 1e5, and the whole
    draws only decide when to stop and where the violators are. Measured on the 26 LASA
    shapes (``benchmarks/fit_time.py``): a quarter of the CPU time, the same E_traj, M and
    share of fresh points with L-dot < 0. Abandoning every failed draw at its first failing
    slice was faster still but worked on fewer violators, and the models violated on 4x more
    fresh points.

    Raises
    ------
    ConstraintError
        From the QP (infeasible or solver failure, with the iteration and constraint count), or
        when ``max_iterations`` are used up without reaching ``satisfaction``.
    """
    deadline = time.monotonic() + max_seconds
    w = qp.solve(iteration=0)
    caches, draws = None, 0
    fractions: list[float] = []
    for k in range(1, max_iterations + 1):
        if caches is None:
            fractions, work = _confirm(families, draw(), w, satisfaction, chunks)
            draws += 1
            if work is None:
                if progress is not None:
                    progress(k, qp.n_constraints, min(fractions))
                return LoopResult(w, k, draws, fractions)
            caches = [_work_cache(family, work) for family in families]
        values, met = [], []
        for family, cache in zip(families, caches):
            if met and not met[-1]:
                break  # later families wait until this one is met on the set
            values.append(_work_values(family, cache, w))
            total = max(cache.points.shape[0], 1)
            met.append(1.0 - float(np.count_nonzero(values[-1] >= 0)) / total > satisfaction)
            fractions = [1.0 - float(np.count_nonzero(v >= 0)) / total for v in values]
        if progress is not None:
            progress(k, qp.n_constraints, min(fractions))
        if len(met) == len(families) and all(met):
            caches = None  # the set is satisfied: the next iteration tests a fresh draw
            continue
        for family, cache, v, ok in zip(families, caches, values, met):
            if ok:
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
