"""Hyperparameters chosen from the demonstrations: leave-one-demonstration-out validation.

:func:`tune` works in three stages. **Validation** chooses the configuration: every entry of
the grid is fitted with ``seeds`` draws (seeds derived from the caller's) on all
demonstrations but one, the left-out demonstration is reproduced from its start, and each
draw is also fitted on all demonstrations; the entry scores its failed fits (no reach, or no
feasible fit) and the geometric mean of the held-out and the all-demonstration trajectory
errors (E_traj, Eq. 17), each averaged over its draws. **Draws**: the ``keep`` best entries
get ``draws`` draws each fitted on all demonstrations, and the one that reaches x* from every
start and reproduces the demonstrations best is chosen (its model comes with its result).
**Certificate**: it is certified (with repair); a refused one gives way to the next draw.
A task fits every entry of a stage with one seed on one training set
(:func:`.tune_tasks.validate_group`, a pure function of its arguments: Lyapunov candidates
shared where only the read-out differs, all models judged in one batch; the draw stage's
tasks as one batch per process, :func:`.tune_tasks.validate_draws`), so the same tasks run
in the caller, on a pool of worker processes (the default) or on a ``dask.distributed``
cluster with the same results. Every entry is validated in full (no successive halving): the
ranking of all entries is part of the result.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
from threadpoolctl import threadpool_limits

from .config import LearnerConfig
from .demonstration import Demonstration
from .lyapunov import CANDIDATES
from .lyapunov_fit import prepare_data
from .qp import ConstraintError
from .repair import certify_and_repair
from .stable_ds import StableDS
from .tune_tasks import (
    FoldResult,
    TuneData,
    TuneProgress,
    candidate_config,
    default_workers,
    processes,
    run_groups,
)

#: The default grid: overrides of :class:`LearnerConfig` (``{}`` = the base config itself).
#: Chosen by measurement on LASA (``benchmarks/tune_lasa.py``, docs/learning.md "Tuning").
DEFAULT_GRID: tuple[Mapping, ...] = tuple(MappingProxyType(entry) for entry in (
    {},
    {"lyapunov_input_range": 6.0},
    {"ridge": 1e-6},
    {"weight_range": 2.0, "bias_range": 2.0},
    {"weight_range": 5.0, "bias_range": 5.0},
))

#: Draws per grid entry in the validation stage: the caller's seed and ``DEFAULT_SEEDS - 1``
#: seeds derived from it.
DEFAULT_SEEDS = 2

#: Grid entries carried from the validation to the draw stage.
DEFAULT_KEEP = 3

#: Draws per kept entry fitted on all demonstrations (the validation's seeds first).
DEFAULT_DRAWS = 8

#: Folds when ``folds`` is None: every demonstration is left out once, up to this many.
MAX_FOLDS = 3

#: Draws refitted and certified, best first, until one is proven; then the best is returned.
MAX_CERTIFY_TRIES = 4


@dataclass(frozen=True)
class EntryScore:
    """Validation of one grid entry: its draws fitted without each fold, and on all.

    Attributes
    ----------
    overrides : mapping
        Fields of :class:`LearnerConfig` that differ from the base config.
    seeds : tuple of int
        The draws validated.
    folds : tuple of FoldResult
        Held-out results, seed-major (``seeds[0]`` on every fold, then ``seeds[1]``, ...), in
        the fold order of ``TuneResult.model.report.tuning["folds"]``.
    fits : tuple of FoldResult
        Each validated draw fitted on all demonstrations and judged on all of them.
    """

    overrides: Mapping
    seeds: tuple[int, ...]
    folds: tuple[FoldResult, ...]
    fits: tuple[FoldResult, ...]

    @property
    def failures(self) -> int:
        """Fits (held-out and on all) that raised ConstraintError or whose reproduction
        missed x*."""
        return sum(not f.ok for f in (*self.folds, *self.fits))

    @property
    def e_traj(self) -> float:
        """Mean held-out E_traj over the fits that did not fail (inf if all failed)."""
        return _mean_ok(self.folds)

    @property
    def fit_e_traj(self) -> float:
        """Mean E_traj of the fits on all demonstrations that did not fail."""
        return _mean_ok(self.fits)

    @property
    def score(self) -> float:
        """Geometric mean of :attr:`e_traj` and :attr:`fit_e_traj`: how the configuration
        carries to a start it was not fitted to, and how it reproduces the data it will be
        fitted to. Geometric, so that each counts by its ratio between entries: held-out
        errors are larger (a left-out start can lie outside the others, PShape: 0.02-0.03
        against 0.006-0.012 on all) and would decide an arithmetic mean alone."""
        return math.sqrt(self.e_traj * self.fit_e_traj)

    @property
    def key(self) -> tuple[int, float]:
        """Ranking: fewer failed fits first, then the lower :attr:`score`."""
        return (self.failures, self.score)


def _mean_ok(results: Sequence[FoldResult]) -> float:
    values = [f.e_traj for f in results if f.ok]
    return float(np.mean(values)) if values else math.inf


@dataclass(frozen=True)
class CandidateScore:
    """One draw of a kept entry, fitted on all demonstrations and judged on all of them.

    Attributes
    ----------
    overrides : mapping
    seed : int
    fit : FoldResult
    validation : EntryScore
        The validation of its grid entry.
    """

    overrides: Mapping
    seed: int
    fit: FoldResult
    validation: EntryScore

    @property
    def key(self) -> tuple[bool, float]:
        """Ranking: a fit that reaches x* from every start first, then the lower E_traj."""
        return (not self.fit.ok, self.fit.e_traj)


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` chose.

    Attributes
    ----------
    model : StableDS
        The chosen draw's fit on all demonstrations; ``model.report.tuning`` says how.
    config : LearnerConfig
        Its configuration (``model.config``).
    scores : tuple of CandidateScore
        Every draw of the draw stage, in the order tried (kept entry major, seed minor).
    seconds : float
        Wall-clock seconds of the whole call.
    entries : tuple of EntryScore
        The validation of every grid entry, in grid order.
    """

    model: StableDS
    config: LearnerConfig
    scores: tuple[CandidateScore, ...] = field(repr=False)
    seconds: float = 0.0
    entries: tuple[EntryScore, ...] = field(default=(), repr=False)

    @property
    def chosen(self) -> CandidateScore:
        """The score of the draw that was refitted (``model.report.tuning``)."""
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


def _count(name: str, value, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
    return int(value)


def _within(name: str, value, high: float, what: str) -> float:
    """``value`` as a float in (0, ``high``]; else ValueError naming ``what`` it must be."""
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and 0 < value <= high):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def tune(demos: Sequence[Demonstration], target=None, candidate: str = "elm", grid=None,
         folds=None, client=None, seed: int = 0, *, config: LearnerConfig | None = None,
         seeds: int = DEFAULT_SEEDS, keep: int = DEFAULT_KEEP, draws: int = DEFAULT_DRAWS,
         region=None, certify_seconds: float | None = 60.0, repair_rounds: int = 3,
         progress: TuneProgress | None = None, workers: int | None = None,
         reach_horizon: float = TuneData.horizon) -> TuneResult:
    """Choose the configuration by leave-one-demonstration-out validation, then the draw.

    1. **Validation** (the configuration). Every grid entry is fitted with ``seeds`` draws
       (:func:`derived_seeds` of ``seed``) once per fold without that fold's demonstration,
       whose reproduction from its start is scored by E_traj and by whether the flow reaches
       x*, and once on all demonstrations, scored on all of them. Entries rank by failed
       fits, then by the geometric mean of the held-out E_traj and the E_traj on all, each
       averaged over the entry's draws (:attr:`EntryScore.key`): averaging over draws judges the
       configuration, not one lucky draw.
    2. **Draws** (the random input layers and candidate samples). The ``keep`` best entries
       are fitted on all demonstrations with ``draws - seeds`` more seeds each; of all their
       fits on all demonstrations (the validated draws' included), the one that reaches x*
       from every start with the lowest E_traj (:attr:`CandidateScore.key`) is chosen, its
       model the one scored (not fitted again). Picking the best of many draws of validated
       configurations is what makes the result depend little on ``seed``.
    3. **Certificate.** Unless ``certify_seconds`` is None, the chosen draw is certified
       (:func:`~.repair.certify_and_repair`, at most ``repair_rounds`` repairs); if it is not
       proven, the next draw is certified, up to :data:`MAX_CERTIFY_TRIES`
       draws. The first proven one is returned (with its certificate in ``report``); if none
       is, the best draw is, with its refused certificate, for the caller to judge.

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
        Run each task there; results equal the serial run's.
    seed : int
        Seeds the derived draws; the same inputs and seed give the same result.
    config : LearnerConfig, optional
        Base configuration the grid entries override (defaults).
    seeds : int
        Draws per grid entry in the validation.
    keep : int
        Grid entries carried to the draw stage (at most the grid's size).
    draws : int
        Draws per kept entry fitted on all demonstrations (at least ``seeds``).
    region : array_like, shape (2, d), optional
        Omega; by default the box of all demonstrations. Every fit uses the same target and
        Omega as the final model, so a seed draws the same input layers in all of them.
    certify_seconds : float or None
        Budget of each certificate (and sampling loop of a repair); None: no certificate.
    repair_rounds : int
        Repairs of a refuted draw before the next draw is tried.
    progress : callable, optional
        ``progress(line)`` per finished fit and per stage.
    workers : int, optional
        Worker processes for the tasks when ``client`` is None: 1 runs them in the caller;
        default :func:`.tune_tasks.default_workers` (the usable cores). Results equal the
        serial run's (one BLAS thread per fit everywhere).
    reach_horizon : float
        A fit reaches x* when the flow from every start ends within 1 % of Omega's diagonal
        of it after this many (longest) demonstration durations. The default, 50, also
        catches slow spirals and drifts; the flows of good fits arrive within a few
        durations, so a shorter horizon judges most fits alike for less (the time of a
        judgement grows with it: the integrator's steps are bounded by the field's
        stiffness near x*).

    Returns
    -------
    TuneResult

    Raises
    ------
    ValueError, TypeError
        Bad demonstrations, grid, folds, seed or counts. ConstraintError if every draw
        failed its fit on all demonstrations.
    """
    t0 = time.perf_counter()
    if candidate not in CANDIDATES:
        raise ValueError(f"candidate must be one of {sorted(CANDIDATES)}, got {candidate!r}")
    demos, _, _, target, region, base = prepare_data(demos, target, config, region)
    entries = _check_grid(grid)
    for entry in entries:
        candidate_config(base, entry)  # bad fields raise here, before any fit
    seeds, keep = _count("seeds", seeds), _count("keep", keep)
    draws = _count("draws", draws)
    workers = processes(default_workers() if workers is None else _count("workers", workers))
    if draws < seeds:
        raise ValueError(f"draws ({draws}) must be >= seeds ({seeds}): the validated draws "
                         "are among those fitted on all demonstrations")
    keep = min(keep, len(entries))
    if certify_seconds is not None:
        _within("certify_seconds", certify_seconds, np.inf, "> 0 or None")
    repair_rounds = _count("repair_rounds", repair_rounds, low=0)
    seed_list = derived_seeds(seed, draws)
    fold_list = fold_indices(len(demos), folds)
    reach_horizon = _within("reach_horizon", reach_horizon, 1e4, "in (0, 1e4] durations")
    data = TuneData(tuple(demos), target, region, candidate, base, reach_horizon)
    say = progress or (lambda line: None)
    on = f" on {workers} processes" if client is None and workers > 1 else \
        ("" if client is None else " on dask")

    # One task per (seed, fold): every entry fitted on the same training set, candidates
    # shared where only the read-out differs, judged in one batch (tune_tasks).
    k = len(fold_list) + 1
    tasks = [(entries, s, f) for s in seed_list[:seeds] for f in [*fold_list, None]]
    say(f"tune: validation: {len(entries)} configs x {seeds} seeds x ({len(fold_list)} folds "
        f"+ all) = {len(entries) * len(tasks)} fits in {len(tasks)} tasks{on}")
    # hash=False: a key of its own, so that a release of an earlier call's copy of the same
    # data (a tune on the same demonstrations) cannot take it away mid-run.
    shared = None if client is None else client.scatter(data, broadcast=True, hash=False)
    cpu: dict[str, list[float]] = {"validation": [], "draws": []}
    groups = run_groups(data, tasks, client, shared, workers, progress, "validation",
                        cpu["validation"])
    validated = tuple(EntryScore(MappingProxyType(dict(entry)), tuple(seed_list[:seeds]),
                                 tuple(groups[j * k + f][i] for j in range(seeds)
                                       for f in range(k - 1)),
                                 tuple(groups[j * k + k - 1][i] for j in range(seeds)))
                      for i, entry in enumerate(entries))
    kept = sorted(range(len(entries)), key=lambda i: (validated[i].key, i))[:keep]
    say(f"tune: validation done at {time.perf_counter() - t0:.1f} s "
        f"({sum(cpu['validation']):.1f} CPU s in {len(cpu['validation'])} tasks); ranks "
        + "; ".join(
        f"{dict(validated[i].overrides)}: held-out E_traj {validated[i].e_traj:.4g}, on all "
        f"{validated[i].fit_e_traj:.4g}, {validated[i].failures} failed" for i in kept)
        + f" (best {keep} of {len(entries)})")

    more = draws - seeds
    tasks = [([entries[i] for i in kept], s, None) for s in seed_list[seeds:]]
    say(f"tune: draws: {keep} configs x {more} more seeds on all {len(demos)} "
        f"demonstrations = {keep * more} fits in {len(tasks)} tasks{on}")
    groups = run_groups(data, tasks, client, shared, workers, progress, "draw", cpu["draws"])
    scores = tuple(CandidateScore(validated[i].overrides, s,
                                  validated[i].fits[n] if n < seeds
                                  else groups[n - seeds][j], validated[i])
                   for j, i in enumerate(kept) for n, s in enumerate(seed_list))
    say(f"tune: draws done at {time.perf_counter() - t0:.1f} s ({sum(cpu['draws']):.1f} CPU s "
        f"in {len(cpu['draws'])} tasks)")
    certify_cpu = time.process_time()
    # A fit on all demonstrations that raised raises again when refitted (the same pure
    # computation): only the others are candidates. Their models come with their results.
    order = [i for i in sorted(range(len(scores)), key=lambda i: (scores[i].key, i))
             if scores[i].fit.model is not None]
    if not order:
        raise ConstraintError(f"tune: every draw failed its fit on all demonstrations; first: "
                              f"{scores[0].fit.error}")
    tried: list[tuple[int, StableDS]] = []  # (rank, model) of the draws certified
    for rank, i in enumerate(order):
        best = scores[i]
        fitted = best.fit.model
        say(f"tune: best draw {rank + 1}: {dict(best.overrides)} seed {best.seed} (E_traj "
            f"{best.fit.e_traj:.4g} on all, held-out {best.validation.e_traj:.4g})")
        if certify_seconds is not None:
            try:
                with threadpool_limits(limits=1):
                    fitted, cert = certify_and_repair(demos, candidate, fitted.config,
                                                      best.seed, max_rounds=repair_rounds,
                                                      target=target, region=region,
                                                      max_seconds=float(certify_seconds),
                                                      model=fitted)
            except ConstraintError:  # a repair's refit failed: the next draw
                continue
            say(f"tune: certificate {cert.status} ({cert.certified_fraction:.4%} of "
                f"Omega, {fitted.report.repair_rounds} repair rounds) at "
                f"{time.perf_counter() - t0:.1f} s")
        tried.append((rank, fitted))
        if certify_seconds is None or cert.proven or len(tried) == MAX_CERTIFY_TRIES:
            break
    if not tried:
        raise ConstraintError("tune: the certificate's repair failed on every draw")
    rank, model = tried[-1]
    certificate = model.report.certificate
    if certificate is not None and not certificate.proven:  # none proven: the best draw
        rank, model = tried[0]
        certificate = model.report.certificate
    best = scores[order[rank]]
    cpu_seconds = {stage: sum(values) for stage, values in cpu.items()}
    cpu_seconds["certificate"] = time.process_time() - certify_cpu
    chosen = candidate_config(base, best.overrides)
    seconds = time.perf_counter() - t0
    n_fits = len(entries) * seeds * k + keep * more
    tuning = {"overrides": dict(best.overrides), "seed": best.seed, "rank": rank,
              "validation_e_traj": best.validation.e_traj, "fit_e_traj": best.fit.e_traj,
              "failed_fits": best.validation.failures + (not best.fit.ok),
              "certificate": None if certificate is None else str(certificate.status),
              "grid": [dict(e) for e in entries], "kept": [dict(entries[i]) for i in kept],
              "seeds": seed_list[:seeds], "draws": seed_list, "folds": fold_list,
              "fits": n_fits, "workers": 0 if client is not None else workers,
              "reach_horizon": data.horizon, "seconds": seconds, "cpu_seconds": cpu_seconds}
    model = model.with_report(model.report.with_changes(tuning=tuning))
    say(f"tune: done in {seconds:.1f} s ({n_fits} fits): {dict(best.overrides)} seed "
        f"{best.seed}")
    return TuneResult(model, chosen, scores, seconds, validated)
