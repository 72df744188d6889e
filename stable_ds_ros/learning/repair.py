"""Repair of a refuted certificate: its counterexamples become constraints of Alg. 1."""
from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from .certify import Certificate, certify
from .demonstration import Demonstration
from .lyapunov_fit import prepare_data
from .readout import stable_readout
from .stable_ds import StableDS, learn


def refit_with_points(model: StableDS, demos: Sequence[Demonstration], points: np.ndarray,
                      seed: int = 0) -> StableDS:
    """Alg. 1 again on ``model``'s layer and candidate, with ``points`` as extra constraints.

    Every point ``u`` of ``points`` (k, d), and every point an earlier repair of ``model``
    added, demands ``(grad L / |grad L|)^T v(u) / s <= -gamma r`` from the start, as a sampled
    point of Alg. 1 would; then the sampling loop of :func:`.readout.stable_readout` runs with
    fresh draws in the fit's sampling box S, within ``config.max_seconds``.

    Returns
    -------
    StableDS
        Same layer, candidate, target, region and config; new read-out; its report counts the
        repair's iterations, constraints and points.
    """
    t0 = time.perf_counter()
    config, layer, candidate, report = model.config, model.layer, model.candidate, model.report
    if candidate is None:
        raise ValueError("the model has no Lyapunov candidate (an unconstrained fit_elm model) "
                         "to repair against")
    d = model.n_dims
    _, X, V, _, _, _ = prepare_data(demos, model.target, config, model.region)
    speed = float(np.max(np.linalg.norm(V, axis=1)))
    points = np.asarray(points, dtype=float).reshape(-1, d)
    prior = report.repair_points.reshape(-1, d)
    points = np.vstack([prior, points])
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7, points.shape[0]]))
    result, n_constraints, _ = stable_readout(layer, X, V, speed, candidate, config, rng,
                                              points=points,
                                              name="stable read-out (Alg. 1, repair)")
    new = report.with_changes(iterations=result.iterations, draws=result.draws,
                              constraint_samples=n_constraints,
                              satisfaction=result.fractions[0],
                              seconds_repair=report.seconds_repair + time.perf_counter() - t0,
                              repair_points=points)
    return StableDS(layer, result.readout.reshape(d, layer.n_hidden), speed, model.target,
                    model.region, candidate, config, new)


def certify_and_repair(demos: Sequence[Demonstration], candidate: str = "elm", config=None,
                       seed: int = 0, max_rounds: int = 5, target=None, region=None,
                       max_seconds: float = 60.0, model: StableDS | None = None
                       ) -> tuple[StableDS, Certificate]:
    """Learn (``learn``), certify, and while refuted add the counterexamples as constraints.

    Parameters
    ----------
    demos : sequence of Demonstration
    candidate : str
        A kind of ``lyapunov.CANDIDATES`` (see :func:`~.stable_ds.learn`).
    config : LearnerConfig, optional
    seed : int
    max_rounds : int
        Refits after the first fit; 0 only certifies.
    target, region : optional
        As for :func:`~.stable_ds.learn`.
    max_seconds : float
        Budget of each certificate.
    model : StableDS, optional
        Start from this model instead of learning one.

    Returns
    -------
    model : StableDS
        The last model; its ``report`` holds the certificate and the number of refits.
    certificate : Certificate
        Of the returned model. Refits stop when it is proven, when a round finds no L-dot
        counterexample to add (L <= 0 points or an undecided budget are not repaired here),
        or after ``max_rounds``.
    """
    if isinstance(max_rounds, bool) or not isinstance(max_rounds, int) or max_rounds < 0:
        raise ValueError(f"max_rounds must be an int >= 0, got {max_rounds!r}")
    if model is None:
        model = learn(demos, target=target, candidate=candidate, config=config, seed=seed,
                      region=region)
    cert = certify(model, max_seconds=max_seconds)
    rounds = 0
    while not cert.proven and len(cert.counterexamples) and rounds < max_rounds:
        rounds += 1
        model = refit_with_points(model, demos, cert.counterexamples, seed=seed + rounds)
        cert = certify(model, max_seconds=max_seconds)
    model = model.with_report(model.report.with_changes(repair_rounds=rounds, certificate=cert))
    return model, cert
