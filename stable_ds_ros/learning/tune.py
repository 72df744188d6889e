"""Hyperparameters chosen from the demonstrations: leave-one-demonstration-out validation.

:func:`tune` fits every candidate -- a :class:`LearnerConfig` of the grid with one of several
seeds derived from the caller's seed -- on all demonstrations but one, reproduces the left-out
demonstration from its start, and scores the trajectory error (E_traj, Eq. 17) and whether the
reproduction reaches x*; it also fits the candidate on all demonstrations and scores their
reproductions. The best candidate is refitted on all demonstrations. Each (candidate, fold)
fit is one call of :func:`validate_fold`, a pure function of its arguments, so the same tasks
run in the caller or on a ``dask.distributed`` cluster with the same results.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
from threadpoolctl import threadpool_limits

from .config import LearnerConfig
from .demonstration import Demonstration
from .lyapunov import CANDIDATES
from .lyapunov_fit import prepare_data
from .metrics import convergence, e_traj, reproduce
from .qp import ConstraintError
from .stable_ds import StableDS, learn

#: The default grid: overrides of :class:`LearnerConfig`, each tried with every derived seed.
#: Chosen by measurement on LASA (``benchmarks/tune_lasa.py``, docs/learning.md "Tuning").
DEFAULT_GRID: tuple[Mapping, ...] = tuple(MappingProxyType(entry) for entry in (
    {},
    {"lyapunov_input_range": 6.0},
    {"ridge": 1e-6},
    {"weight_range": 2.0, "bias_range": 2.0},
    {"weight_range": 5.0, "bias_range": 5.0},
))

#: Seeds per grid entry: the caller's seed and ``DEFAULT_SEEDS - 1`` derived from it.
DEFAULT_SEEDS = 2

#: Folds when ``folds`` is None: every demonstration is left out once, up to this many.
MAX_FOLDS = 3

#: ``progress(line)``: one human-readable line per finished task and per stage.
TuneProgress = Callable[[str], None]


@dataclass(frozen=True)
class TuneData:
    """Everything a fold fit needs (sent once to a cluster)."""

    demos: tuple[Demonstration, ...]
    target: np.ndarray
    region: np.ndarray
    candidate: str
    base: LearnerConfig
    horizon: float = 50.0
    tolerance: float = 0.01


@dataclass(frozen=True)
class FoldResult:
    """Validation of one candidate on one left-out demonstration."""

    e_traj: float
    reached: bool
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.reached and math.isfinite(self.e_traj) and not self.error


@dataclass(frozen=True)
class CandidateScore:
    """One candidate of the search: grid overrides, seed, and its validation.

    Attributes
    ----------
    overrides : mapping
        Fields of :class:`LearnerConfig` that differ from the base config.
    seed : int
    folds : tuple of FoldResult
        Held-out results, in the order of ``TuneResult.model.report.tuning["folds"]``.
    fit : FoldResult
        The fit on all demonstrations, judged on all of them.
    """

    overrides: Mapping
    seed: int
    folds: tuple[FoldResult, ...]
    fit: FoldResult

    @property
    def failures(self) -> int:
        """Fits (folds and the fit on all) that raised ConstraintError or whose reproduction
        missed x*."""
        return sum(not f.ok for f in self.folds) + (not self.fit.ok)

    @property
    def e_traj(self) -> float:
        """Mean held-out E_traj over the folds that did not fail (inf if all failed)."""
        values = [f.e_traj for f in self.folds if f.ok]
        return float(np.mean(values)) if values else math.inf

    @property
    def score(self) -> float:
        """Mean of the held-out E_traj and the E_traj of the fit on all demonstrations."""
        return 0.5 * (self.e_traj + self.fit.e_traj)

    @property
    def key(self) -> tuple[int, float]:
        """Ranking: fewer failures first, then the lower :attr:`score`."""
        return (self.failures, self.score)


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` chose.

    Attributes
    ----------
    model : StableDS
        The best candidate refitted on all demonstrations; ``model.report.tuning`` says how.
    config : LearnerConfig
        Its configuration (``model.config``).
    scores : tuple of CandidateScore
        Every candidate in the order tried (grid entry major, seed minor).
    seconds : float
        Wall-clock seconds of the whole call.
    """

    model: StableDS
    config: LearnerConfig
    scores: tuple[CandidateScore, ...] = field(repr=False)
    seconds: float = 0.0

    @property
    def chosen(self) -> CandidateScore:
        """The score of the candidate that was refitted (``model.report.tuning``)."""
        tuning = self.model.report.tuning
        return next(s for s in self.scores if s.seed == tuning["seed"]
                    and dict(s.overrides) == dict(tuning["overrides"]))


def derived_seeds(seed: int, n: int) -> list[int]:
    """``seed`` itself, then ``n - 1`` seeds drawn from ``SeedSequence([seed, 16])``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"seeds must be an int >= 1, got {n!r}")
    extra = np.random.SeedSequence([int(seed), 16]).generate_state(n - 1) if n > 1 else []
    return [int(seed)] + [int(s) for s in extra]


def fold_indices(n_demos: int, folds) -> list[int]:
    """Left-out demonstrations: all (None, at most :data:`MAX_FOLDS`, evenly spaced), ``k``
    evenly spaced ones (an int), or the given indices (a sequence)."""
    if n_demos < 2:
        raise ValueError(f"tune needs at least 2 demonstrations to leave one out, got {n_demos}")
    if folds is None or (isinstance(folds, (int, np.integer)) and not isinstance(folds, bool)):
        k = min(n_demos, MAX_FOLDS) if folds is None else int(folds)
        if not 1 <= k <= n_demos:
            raise ValueError(f"folds must be in [1, {n_demos}], got {k}")
        return sorted({int(round(i)) for i in np.linspace(0, n_demos - 1, k)})
    try:
        indices = [int(i) for i in folds]
    except (TypeError, ValueError) as exc:
        raise TypeError(f"folds must be None, an int or a sequence of ints, got {folds!r}") \
            from exc
    if not indices or len(set(indices)) != len(indices) \
            or not all(0 <= i < n_demos for i in indices):
        raise ValueError(f"folds must be distinct indices in [0, {n_demos}), got {indices}")
    return indices


def _check_grid(grid) -> list[dict]:
    grid = DEFAULT_GRID if grid is None else grid
    if isinstance(grid, Mapping) or not isinstance(grid, Sequence) or not grid:
        raise TypeError(f"grid must be a non-empty sequence of dicts of LearnerConfig fields, "
                        f"got {grid!r}")
    out = []
    for i, entry in enumerate(grid):
        if not isinstance(entry, Mapping):
            raise TypeError(f"grid[{i}] must be a dict of LearnerConfig fields, got {entry!r}")
        out.append(dict(entry))
    return out


def candidate_config(base: LearnerConfig, overrides: Mapping) -> LearnerConfig:
    """``base`` with ``overrides``; unknown fields or bad values raise naming them."""
    return LearnerConfig.from_dict({**base.to_dict(), **dict(overrides)})


def validate_fold(data: TuneData, overrides: Mapping, seed: int, fold: int | None
                  ) -> FoldResult:
    """Fit on all demonstrations but ``fold`` and judge the reproduction of ``fold``; with
    ``fold`` None, fit on all demonstrations and judge the reproductions of all.

    A pure function of its arguments (one BLAS thread, so that a cluster worker and the caller
    compute the same floats). The reproductions are scored by E_traj (Eq. 17) against their
    demonstrations; they reach x* when the flow from every start ends within ``tolerance`` of
    Omega's diagonal after ``horizon`` demonstration durations. A fit that raises
    ConstraintError is a failed fold, not an error of the search.
    """
    config = candidate_config(data.base, overrides)
    train = [d for i, d in enumerate(data.demos) if i != fold]
    judged = list(data.demos) if fold is None else [data.demos[fold]]
    with threadpool_limits(limits=1):
        try:
            model = learn(train, target=data.target, candidate=data.candidate, config=config,
                          seed=seed, region=data.region)
        except ConstraintError as exc:
            return FoldResult(math.inf, False, f"ConstraintError: {exc}")
        with np.errstate(all="ignore"):
            error = e_traj(model.velocity, judged, reproductions=reproduce(model.velocity,
                                                                           judged))
            duration = max(float(d.times[-1] - d.times[0]) for d in judged)
            dist = convergence(model.velocity, np.array([d.positions[0] for d in judged]),
                               data.target, data.horizon * duration, data.region)
    tol = data.tolerance * float(np.linalg.norm(data.region[1] - data.region[0]))
    return FoldResult(float(error), bool(np.all(dist <= tol)))


def _run_tasks(data: TuneData, tasks: list[tuple[dict, int, int]], client,
               progress: TuneProgress | None) -> list[FoldResult]:
    """Results of ``validate_fold`` for every task, in task order, serially or on ``client``."""
    def report(i, result):
        if progress is not None:
            overrides, seed, fold = tasks[i]
            status = f"E_traj {result.e_traj:.4g}" + ("" if result.ok else " FAILED")
            which = "all demonstrations" if fold is None else f"fold {fold}"
            progress(f"tune: task {i + 1}/{len(tasks)} {dict(overrides)} seed {seed} "
                     f"{which}: {status}")

    if client is None:
        results = []
        for i, (overrides, seed, fold) in enumerate(tasks):
            results.append(validate_fold(data, overrides, seed, fold))
            report(i, results[-1])
        return results
    from distributed import as_completed  # optional dependency: pip install "dask[distributed]"

    shared = client.scatter(data, broadcast=True)
    futures = [client.submit(validate_fold, shared, overrides, seed, fold, pure=True)
               for overrides, seed, fold in tasks]
    index = {future.key: i for i, future in enumerate(futures)}
    results: list[FoldResult | None] = [None] * len(tasks)
    for future in as_completed(futures):
        i = index[future.key]
        results[i] = future.result()
        report(i, results[i])
    return results  # type: ignore[return-value]


def tune(demos: Sequence[Demonstration], target=None, candidate: str = "elm", grid=None,
         folds=None, client=None, seed: int = 0, *, config: LearnerConfig | None = None,
         seeds: int = DEFAULT_SEEDS, region=None,
         progress: TuneProgress | None = None) -> TuneResult:
    """Choose the configuration and seed by leave-one-demonstration-out validation, then fit.

    Every candidate (grid entry, seed) is fitted once per fold without that fold's
    demonstration (held-out E_traj and reach from its start) and once on all demonstrations
    (E_traj on all of them, reach from every start). Candidates rank by failed fits, then by
    the mean of the held-out E_traj and the E_traj on all (:attr:`CandidateScore.score`): the
    first says how the config and seed carry to a start they were not fitted to, the second
    how the model reproduces the data it will be fitted to.

    Parameters
    ----------
    demos : sequence of Demonstration
        At least two.
    target : array_like, shape (d,), optional
        x*; the mean end point of the demonstrations when omitted.
    candidate : str
        Lyapunov candidate kind (a key of ``lyapunov.CANDIDATES``).
    grid : sequence of dict, optional
        Overrides of ``config`` to try; :data:`DEFAULT_GRID` by default.
    folds : None, int or sequence of int
        Demonstrations left out: None = each once (at most :data:`MAX_FOLDS`, evenly
        spaced), ``k`` = ``k`` evenly spaced ones, or explicit indices.
    client : dask.distributed.Client, optional
        Run each (candidate, fold) fit as a task there; results equal the serial run's.
    seed : int
        Candidates are tried with ``seed`` and ``seeds - 1`` seeds derived from it
        (:func:`derived_seeds`); the same inputs and seed give the same result.
    config : LearnerConfig, optional
        Base configuration the grid entries override (defaults).
    seeds : int
        Seeds per grid entry.
    region : array_like, shape (2, d), optional
        Omega; by default the box of all demonstrations. Every fold fit uses the same target
        and Omega as the final model, so a seed draws the same input layers in all of them.
    progress : callable, optional
        ``progress(line)`` per finished fold fit and per stage.

    Returns
    -------
    TuneResult

    Raises
    ------
    ValueError, TypeError
        Bad demonstrations, grid, folds or seed. ConstraintError if every candidate failed
        its final fit on all demonstrations.
    """
    t0 = time.perf_counter()
    if candidate not in CANDIDATES:
        raise ValueError(f"candidate must be one of {sorted(CANDIDATES)}, got {candidate!r}")
    demos, _, _, target, region, base = prepare_data(demos, target, config, region)
    entries = _check_grid(grid)
    for entry in entries:
        candidate_config(base, entry)  # bad fields raise here, before any fit
    seed_list = derived_seeds(seed, seeds)
    fold_list = fold_indices(len(demos), folds)
    data = TuneData(tuple(demos), target, region, candidate, base)
    pairs = [(entry, s) for entry in entries for s in seed_list]
    tasks = [(entry, s, f) for entry, s in pairs for f in [*fold_list, None]]
    if progress is not None:
        progress(f"tune: {len(entries)} configs x {len(seed_list)} seeds x ({len(fold_list)} "
                 f"folds + all) = {len(tasks)} fits" + ("" if client is None else " on dask"))
    results = _run_tasks(data, tasks, client, progress)
    k = len(fold_list) + 1
    scores = tuple(CandidateScore(MappingProxyType(dict(entry)), s,
                                  tuple(results[i * k:(i + 1) * k - 1]), results[(i + 1) * k - 1])
                   for i, (entry, s) in enumerate(pairs))
    order = sorted(range(len(scores)), key=lambda i: (scores[i].key, i))
    last_error = None
    for rank, i in enumerate(order):  # noqa: B007 -- the rank is reported after the loop
        best = scores[i]
        chosen = candidate_config(base, best.overrides)
        if progress is not None:
            progress(f"tune: refit {dict(best.overrides)} seed {best.seed} (held-out E_traj "
                     f"{best.e_traj:.4g}, on all {best.fit.e_traj:.4g}, {best.failures} failed "
                     f"fits) on {len(demos)} demonstrations")
        try:
            with threadpool_limits(limits=1):
                model = learn(demos, target=target, candidate=candidate, config=chosen,
                              seed=best.seed, region=region)
        except ConstraintError as exc:
            last_error = exc
            continue
        break
    else:
        raise ConstraintError(f"tune: every candidate failed its fit on all demonstrations; "
                              f"last: {last_error}")
    seconds = time.perf_counter() - t0
    tuning = {"overrides": dict(best.overrides), "seed": best.seed, "rank": rank,
              "validation_e_traj": best.e_traj, "fit_e_traj": best.fit.e_traj,
              "score": best.score, "failed_fits": best.failures,
              "grid": [dict(e) for e in entries], "seeds": seed_list, "folds": fold_list,
              "fits": len(tasks) + rank + 1, "seconds": seconds}
    model = model.with_report(model.report.with_changes(tuning=tuning))
    if progress is not None:
        progress(f"tune: done in {seconds:.1f} s: {dict(best.overrides)} seed {best.seed}")
    return TuneResult(model, chosen, scores, seconds)

