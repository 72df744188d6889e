"""The fits of a tune as tasks: :func:`validate_group` fits every configuration of a grid with
one seed on one training set (Lyapunov candidates shared where only the read-out differs) and
judges all of them in one batch; :func:`run_groups` runs a list of such tasks in the caller,
on a pool of worker processes or on a ``dask.distributed`` cluster with the same results
(:mod:`.tune` decides which fits to run and what to make of them)."""
from __future__ import annotations

import math
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field

import numpy as np
from scipy.special import expit
from threadpoolctl import threadpool_limits

from . import tanh_field
from .config import LearnerConfig
from .demonstration import Demonstration
from .metrics import convergence, e_traj, reproduce
from .stable_ds import StableDS, learn_many
from .tanh_field import compiled_path

#: ``progress(line)``: one human-readable line per finished fit and per stage.
TuneProgress = Callable[[str], None]

#: A task: (grid entries, seed, left-out demonstration or None for a fit on all).
Task = tuple[Sequence[Mapping], int, "int | None"]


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
    """Validation of one candidate on one left-out demonstration (or on all of them).

    ``model`` is the fitted model of a fit on all demonstrations (None for a fold or a
    failed fit), so that the chosen draw need not be fitted again; it takes no part in
    comparisons.
    """

    e_traj: float
    reached: bool
    error: str = ""
    model: StableDS | None = field(default=None, compare=False, repr=False)

    @property
    def ok(self) -> bool:
        return self.reached and math.isfinite(self.e_traj) and not self.error


def candidate_config(base: LearnerConfig, overrides: Mapping) -> LearnerConfig:
    """``base`` with ``overrides``; unknown fields or bad values raise naming them."""
    return LearnerConfig.from_dict({**base.to_dict(), **dict(overrides)})


class StackedField:
    """The velocity fields (Eq. 3) of several models in one call: row ``k`` of the points is
    a state of the model ``owner[k]``.

    Each row is computed from its own model's arrays alone (a batched product per row, the
    exact Fermi function), so a row's velocity does not depend on which other rows share the
    call: a model judged in a batch is judged as it would be alone. Layers of different sizes
    are padded with neurons of zero read-out.
    """

    def __init__(self, models: Sequence[StableDS], owner: np.ndarray):
        R, d = max(m.layer.n_hidden for m in models), models[0].n_dims
        self.offset = np.array([m.layer.normalizer.offset for m in models])
        self.scale = np.array([m.layer.normalizer.scale for m in models])
        self.weights = np.zeros((len(models), d, R))
        self.biases = np.zeros((len(models), R))
        self.readout = np.zeros((len(models), R, d))
        for i, m in enumerate(models):
            r = m.layer.n_hidden
            self.weights[i, :, :r] = m.layer.weights.T
            self.biases[i, :r] = m.layer.biases
            self.readout[i, :r] = m.readout.T
        self.speed = np.array([m.speed_scale for m in models])
        self.owner = np.asarray(owner, dtype=int)
        self._all = self._arrays(self.owner)
        self._rows: tuple[np.ndarray | None, tuple] = (None, self._all)

    def _arrays(self, owner):
        return (self.offset[owner], self.scale[owner], self.weights[owner], self.biases[owner],
                self.readout[owner], self.speed[owner][:, None])

    def _for(self, rows: np.ndarray) -> tuple:
        """The arrays of ``owner[rows]``, gathered once for the stages of one step (the
        integrator passes the same index array to each of them)."""
        last, arrays = self._rows
        if last is not rows:
            arrays = self._arrays(self.owner[rows])
            self._rows = (rows, arrays)
        return arrays

    def _models(self, n: int) -> tuple:
        """The arrays ``_rollout.c`` takes for rows ``0..n``: the models and ``owner[:n]``
        (start i follows ``owner[i]``, as in ``integrate``'s calls with the starts' indices)."""
        return (self.offset, self.scale, self.weights, self.biases, self.readout, self.speed,
                np.ascontiguousarray(self.owner[:n], dtype=np.int64))

    def rk4(self, x0: np.ndarray, dt: np.ndarray, n_steps: int,
            max_step: np.ndarray | None) -> np.ndarray | None:
        """RK4 path ``(n_steps + 1, n, d)`` of all rows from ``x0`` (``metrics.rollout``'s
        steps), compiled (``_rollout.c``: the same products, ``1 / (1 + exp(-a))`` with
        libm's ``exp``, equal to this class's calls to rounding); None where the extension
        is not built."""
        limit = None if max_step is None else np.ascontiguousarray(max_step)
        return compiled_path(x0, n_steps, lambda module, path: module.rk4_stacked(
            *self._models(len(self.owner)), np.ascontiguousarray(dt), limit, path))

    def dopri(self, x0: np.ndarray, times: np.ndarray, rtol: float, atol: float,
              escape: np.ndarray | None, max_steps: int, out: np.ndarray) -> bool:
        """``metrics.integrate`` of all rows from ``x0`` into ``out`` (filled with inf),
        compiled (``_rollout.c``, start by start, the same steps); False where the extension
        is not built."""
        if tanh_field._compiled is None:
            return False
        tanh_field._compiled.dopri_stacked(
            *self._models(len(x0)), np.ascontiguousarray(x0),
            np.ascontiguousarray(times, dtype=float), float(rtol), float(atol),
            None if escape is None else np.ascontiguousarray(escape, dtype=float),
            int(max_steps), out)
        return True

    def __call__(self, X: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Velocities ``(n, d)`` of ``X`` (n, d): all rows of ``owner``, or ``owner[rows]``."""
        offset, scale, W, b, readout, speed = self._all if rows is None else self._for(rows)
        h = expit(np.matmul(((X - offset) * scale)[:, None, :], W)[:, 0] + b)
        return np.matmul(h[:, None, :], readout)[:, 0] * speed


def _judge(data: TuneData, models: Sequence[StableDS], judged: list[Demonstration]
           ) -> list[tuple[float, bool]]:
    """(E_traj of Eq. 17, reached) of every model on ``judged``, all integrated in one batch:
    the reproductions from each demonstration's start (:func:`.metrics.reproduce`) and the
    flows over ``data.horizon`` durations (:func:`.metrics.convergence`), which reach x* when
    each ends within ``data.tolerance`` of Omega's diagonal."""
    n = len(judged)
    stacked = StackedField(models, np.repeat(np.arange(len(models)), n))
    starts = np.tile(np.array([d.positions[0] for d in judged]), (len(models), 1))
    duration = max(float(d.times[-1] - d.times[0]) for d in judged)
    tol = data.tolerance * float(np.linalg.norm(data.region[1] - data.region[0]))
    with np.errstate(all="ignore"):
        paths = reproduce(stacked, judged * len(models))
        dist = convergence(stacked, starts, data.target, data.horizon * duration, data.region,
                           indexed=True)
        errors = [e_traj(stacked, judged, reproductions=paths[i * n:(i + 1) * n])
                  for i in range(len(models))]
    return [(float(errors[i]), bool(np.all(dist[i * n:(i + 1) * n] <= tol)))
            for i in range(len(models))]


def validate_group(data: TuneData, entries: Sequence[Mapping], seed: int, fold: int | None
                   ) -> tuple[FoldResult, ...]:
    """Fit every grid entry with ``seed`` on all demonstrations but ``fold`` and judge the
    reproduction of ``fold``; with ``fold`` None, fit on all demonstrations and judge the
    reproductions of all (each such result carries its model).

    A pure function of its arguments (one BLAS thread, so that a worker and the caller
    compute the same floats). Entries equal but for the read-out share their Lyapunov
    candidate (:func:`.stable_ds.learn_many`). The reproductions are scored by E_traj
    (Eq. 17) against their demonstrations; they reach x* when the flow from every start ends
    within ``tolerance`` of Omega's diagonal after ``horizon`` demonstration durations. A fit
    that raises ConstraintError is a failed fold, not an error of the search.
    """
    configs = [candidate_config(data.base, entry) for entry in entries]
    train = [d for i, d in enumerate(data.demos) if i != fold]
    judged = list(data.demos) if fold is None else [data.demos[fold]]
    with threadpool_limits(limits=1):
        fitted = learn_many(train, configs, target=data.target, candidate=data.candidate,
                            seed=seed, region=data.region)
        models = [m for m in fitted if isinstance(m, StableDS)]
        judgements = iter(_judge(data, models, judged) if models else [])
    out = []
    for model in fitted:
        if not isinstance(model, StableDS):
            out.append(FoldResult(math.inf, False, f"ConstraintError: {model}"))
            continue
        error, reached = next(judgements)
        out.append(FoldResult(error, reached, model=model if fold is None else None))
    return tuple(out)


def validate_draws(data: TuneData, entries: Sequence[Mapping], seeds: Sequence[int]
                   ) -> tuple[tuple[FoldResult, ...], ...]:
    """:func:`validate_group` of ``entries`` on all demonstrations for each of ``seeds``, every
    model judged in one batch: the same results (all judge the same starts over the same
    horizon, and a model judged in a batch is judged as alone), with one judgement's call
    overhead instead of one per seed."""
    configs = [candidate_config(data.base, entry) for entry in entries]
    with threadpool_limits(limits=1):
        fitted = [learn_many(list(data.demos), configs, target=data.target,
                             candidate=data.candidate, seed=s, region=data.region)
                  for s in seeds]
        models = [m for group in fitted for m in group if isinstance(m, StableDS)]
        judgements = iter(_judge(data, models, list(data.demos)) if models else [])
    out = []
    for group in fitted:
        results = []
        for model in group:
            if not isinstance(model, StableDS):
                results.append(FoldResult(math.inf, False, f"ConstraintError: {model}"))
                continue
            error, reached = next(judgements)
            results.append(FoldResult(error, reached, model=model))
        out.append(tuple(results))
    return tuple(out)


def timed_draws(data: TuneData, entries: Sequence[Mapping], seeds: Sequence[int]
                ) -> tuple[tuple[tuple[FoldResult, ...], ...], float]:
    """:func:`validate_draws` and the CPU seconds it took in its process."""
    start = time.process_time()
    results = validate_draws(data, entries, seeds)
    return results, time.process_time() - start


def validate_fold(data: TuneData, overrides: Mapping, seed: int, fold: int | None
                  ) -> FoldResult:
    """:func:`validate_group` of one grid entry."""
    return validate_group(data, [overrides], seed, fold)[0]


#: Worker pools by size, started on first use and kept for later tunes (a start imports the
#: package in every worker).
_POOLS: dict[int, ProcessPoolExecutor] = {}


def default_workers() -> int:
    """Worker processes of a tune by default: the cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
        else (os.cpu_count() or 1)


def processes(workers: int) -> int:
    """Processes :func:`run_groups` uses for ``workers``: 1 (the caller) in a daemonic process
    (a multiprocessing.Pool worker may not start processes of its own)."""
    return 1 if multiprocessing.current_process().daemon else max(1, int(workers))


def _pool(workers: int) -> ProcessPoolExecutor:
    pool = _POOLS.get(workers)
    if pool is None:
        # fork (no import in the workers) only from a process with one thread: a fork copies
        # no other thread, whose locks could be held.
        method = "fork" if threading.active_count() == 1 \
            and "fork" in multiprocessing.get_all_start_methods() else "spawn"
        pool = _POOLS[workers] = ProcessPoolExecutor(
            workers, mp_context=multiprocessing.get_context(method))
    return pool


def timed_group(data: TuneData, entries: Sequence[Mapping], seed: int, fold: int | None
                ) -> tuple[tuple[FoldResult, ...], float]:
    """:func:`validate_group` and the CPU seconds it took in its process."""
    start = time.process_time()
    results = validate_group(data, entries, seed, fold)
    return results, time.process_time() - start


def _gather(workers: int, futures: dict, take: Callable) -> None:
    """``take(futures[f], f.result())`` for each future of the pool of ``workers`` as it
    finishes; on an error the others are cancelled (a broken pool is dropped)."""
    try:
        for future in as_completed(futures):
            take(futures[future], future.result())
    except BaseException as exc:
        for future in futures:
            future.cancel()
        if isinstance(exc, BrokenProcessPool):  # a worker died: a fresh pool next time
            _POOLS.pop(workers, None)
        raise


def run_groups(data: TuneData, tasks: list[Task], client=None, shared=None, workers: int = 1,
               progress: TuneProgress | None = None, stage: str = "validation",
               cpu: list[float] | None = None) -> list[tuple[FoldResult, ...]]:
    """Results of :func:`validate_group` for every task, in task order: in the caller
    (``workers`` 1), on a pool of ``workers`` processes, or on ``client`` (where ``shared``
    is ``data``, scattered once for all stages under a key of its own).

    The CPU seconds of the tasks (in their processes) are appended to ``cpu``. Tasks that
    all fit the same entries on all demonstrations (the draw stage) run as one batch per
    process (:func:`validate_draws`: one judgement for all their models, the same results).

    A task is not split further (e.g. one part per Lyapunov candidate): a judgement costs
    about the same for 5 models as for 1 (the call overhead of its steps dominates), so more
    parts add CPU; tried on Angle under load, 16 parts took 36.8 CPU s in the validation
    against 36.6 for 8 tasks, no gain to show for it.
    """
    total = sum(len(entries) for entries, _, _ in tasks)
    done = [0]

    def report(i, results, parts):
        entries, seed, fold = tasks[i]
        for j in parts:
            done[0] += 1
            if progress is not None:
                result = results[j]
                status = f"E_traj {result.e_traj:.4g}" + ("" if result.ok else " FAILED")
                which = "all demonstrations" if fold is None else f"fold {fold}"
                progress(f"tune: {stage} {done[0]}/{total} {dict(entries[j])} seed {seed} "
                         f"{which}: {status}")

    cpu = [] if cpu is None else cpu
    results: list[tuple[FoldResult, ...] | None] = [None] * len(tasks)
    first = [dict(e) for e in tasks[0][0]] if tasks else []
    if client is None and len(tasks) > 1 and all(
            fold is None and [dict(e) for e in entries] == first for entries, _, fold in tasks):
        # The draw stage (the same entries on all demonstrations): one batch per process
        n = min(processes(workers), len(tasks))
        chunks = [[int(i) for i in c] for c in np.array_split(np.arange(len(tasks)), n)]

        def finish(chunk, value):
            cpu.append(value[1])
            for i, result in zip(chunk, value[0]):
                results[i] = result
                report(i, result, range(len(first)))

        if n == 1:
            finish(chunks[0], timed_draws(data, first, [tasks[i][1] for i in chunks[0]]))
        else:
            _gather(workers, {_pool(workers).submit(timed_draws, data, first,
                                                    [tasks[i][1] for i in c]): c
                              for c in chunks}, finish)
        return results  # type: ignore[return-value]
    if client is None and (processes(workers) == 1 or len(tasks) <= 1):
        for i, (entries, seed, fold) in enumerate(tasks):
            results[i], seconds = timed_group(data, entries, seed, fold)
            cpu.append(seconds)
            report(i, results[i], range(len(entries)))
        return results  # type: ignore[return-value]
    # The fits on all demonstrations first: they train on more and judge every start, so the
    # shorter fold tasks fill the end of the stage on both workers.
    parts = sorted([(i, list(range(len(tasks[i][0])))) for i in range(len(tasks))],
                   key=lambda p: (tasks[p[0]][2] is not None, p[0]))
    pieces: dict[int, dict[int, FoldResult]] = {i: {} for i in range(len(tasks))}

    def collect(n, value):
        i, part = parts[n]
        cpu.append(value[1])
        pieces[i].update(zip(part, value[0]))
        if len(pieces[i]) == len(tasks[i][0]):
            results[i] = tuple(pieces[i][j] for j in range(len(tasks[i][0])))
        report(i, pieces[i], part)

    def args(n):
        i, part = parts[n]
        return [dict(tasks[i][0][j]) for j in part], tasks[i][1], tasks[i][2]

    if client is None:
        pool = _pool(workers)
        _gather(workers, {pool.submit(timed_group, data, *args(n)): n
                          for n in range(len(parts))}, collect)
        return results  # type: ignore[return-value]
    from distributed import as_completed as dask_completed  # optional: dask[distributed]

    futures = {}
    for n in range(len(parts)):  # distinct (seed, fold): distinct keys
        future = client.submit(timed_group, shared, *args(n), pure=True)
        futures[future.key] = (future, n)
    for future in dask_completed([f for f, _ in futures.values()]):
        collect(futures[future.key][1], future.result())
    return results  # type: ignore[return-value]
