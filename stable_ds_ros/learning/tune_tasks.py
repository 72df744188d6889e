"""One fit of a tune as a task: :func:`validate_fold`, a pure function of its arguments, and
:func:`run_tasks`, which runs a list of them in the caller or on a ``dask.distributed`` cluster
with the same results (:mod:`.tune` decides which fits to run and what to make of them)."""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from .config import LearnerConfig
from .demonstration import Demonstration
from .metrics import convergence, e_traj, reproduce
from .qp import ConstraintError
from .stable_ds import learn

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


def run_tasks(data: TuneData, tasks: list[tuple[dict, int, int | None]], client, shared,
               progress: TuneProgress | None, stage: str) -> list[FoldResult]:
    """Results of ``validate_fold`` for every task, in task order, serially or on ``client``
    (where ``shared`` is ``data``, scattered once for all stages under a key of its own)."""
    def report(i, result):
        if progress is not None:
            overrides, seed, fold = tasks[i]
            status = f"E_traj {result.e_traj:.4g}" + ("" if result.ok else " FAILED")
            which = "all demonstrations" if fold is None else f"fold {fold}"
            progress(f"tune: {stage} {i + 1}/{len(tasks)} {dict(overrides)} seed {seed} "
                     f"{which}: {status}")

    if client is None:
        results = []
        for i, (overrides, seed, fold) in enumerate(tasks):
            results.append(validate_fold(data, overrides, seed, fold))
            report(i, results[-1])
        return results
    from distributed import as_completed  # optional dependency: pip install "dask[distributed]"

    # Equal tasks (a grid entry given twice) are submitted once: they would share one key,
    # and as_completed does not promise to yield a key's future twice.
    unique: dict[tuple, list[int]] = {}
    for i, (overrides, seed, fold) in enumerate(tasks):
        unique.setdefault((repr(sorted(dict(overrides).items())), seed, fold), []).append(i)
    futures = {}
    for positions in unique.values():
        overrides, seed, fold = tasks[positions[0]]
        future = client.submit(validate_fold, shared, overrides, seed, fold, pure=True)
        futures[future.key] = (future, positions)  # distinct tasks, distinct keys
    results: list[FoldResult | None] = [None] * len(tasks)
    for future in as_completed([f for f, _ in futures.values()]):
        for i in futures[future.key][1]:
            results[i] = future.result()
            report(i, results[i])
    return results  # type: ignore[return-value]
