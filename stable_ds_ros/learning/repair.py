"""Repair of a refused certificate: its points become constraints of Alg. 1 (and Alg. 2)."""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from .certify import Certificate, certify
from .demonstration import Demonstration
from .lyapunov_fit import fit_elm_candidate, prepare_data
from .qp import ConstraintError
from .readout import stable_readout
from .stable_ds import StableDS, learn
from .threads import one_blas_thread


def _budgeted(config, max_seconds):
    if max_seconds is None:
        return config
    if not (isinstance(max_seconds, (int, float)) and max_seconds > 0):
        raise ValueError(f"max_seconds must be > 0, got {max_seconds!r}")
    return replace(config, max_seconds=float(min(config.max_seconds, max_seconds)))


@one_blas_thread
def refit_with_points(model: StableDS, demos: Sequence[Demonstration], points: np.ndarray,
                      seed: int = 0, positive: np.ndarray | None = None,
                      max_seconds: float | None = None) -> StableDS:
    """Alg. 1 again on ``model``'s layer, with ``points`` as extra constraints; with
    ``positive``, Alg. 2 first refits the candidate on its layer with those points.

    Every point ``u`` of ``points`` (k, d), and every point an earlier repair of ``model``
    added, demands ``(grad L / |grad L|)^T v(u) / s <= -gamma r`` from the start, as a sampled
    point of Alg. 1 would; then the sampling loop of :func:`.readout.stable_readout` runs with
    fresh draws in the fit's sampling box S. Every point of ``positive`` (and of earlier
    repairs) demands constraints (b) ``L(u) >= gamma r^2`` and (d) of Eq. 14 in Alg. 2
    (:func:`.lyapunov_fit.fit_elm_candidate` on the candidate's own input layer): a candidate
    with ``L <= 0`` somewhere is refitted, then the read-out against the new candidate.
    Each sampling loop runs within ``min(config.max_seconds, max_seconds)``.

    Returns
    -------
    StableDS
        Same layer, target, region and config; new read-out (and candidate); its report counts
        the repair's iterations, constraints and points.

    Raises
    ------
    ConstraintError
        A sampling loop ran out of its budget or its QP failed.
    """
    t0 = time.perf_counter()
    config, layer, candidate, report = model.config, model.layer, model.candidate, model.report
    if candidate is None:
        raise ValueError("the model has no Lyapunov candidate (an unconstrained fit_elm model) "
                         "to repair against")
    config = _budgeted(config, max_seconds)
    d = model.n_dims
    _, X, V, _, _, _ = prepare_data(demos, model.target, config, model.region)
    speed = float(np.max(np.linalg.norm(V, axis=1)))
    points = np.vstack([report.repair_points.reshape(-1, d),
                        np.asarray(points, dtype=float).reshape(-1, d)])
    pos = np.vstack([report.repair_positive.reshape(-1, d),
                     np.zeros((0, d)) if positive is None
                     else np.asarray(positive, dtype=float).reshape(-1, d)])
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7, points.shape[0],
                                                        pos.shape[0]]))
    changes = {}
    if positive is not None and len(positive):
        if candidate.kind != "elm":
            raise ValueError(f"only an L_ELM candidate can be refitted for L <= 0, got "
                             f"{candidate.kind!r} (L_q and L_P are positive definite)")
        candidate = fit_elm_candidate(X, V, model.target, model.region, config, rng,
                                      layer=candidate.layer, points=pos)
        changes.update(lyapunov=dict(candidate.info),
                       seconds_lyapunov=float(candidate.info.get("seconds", 0.0)))
    result, n_constraints, _ = stable_readout(layer, X, V, speed, candidate, config, rng,
                                              points=points,
                                              name="stable read-out (Alg. 1, repair)")
    new = report.with_changes(iterations=result.iterations, draws=result.draws,
                              constraint_samples=n_constraints,
                              satisfaction=result.fractions[0],
                              seconds_repair=report.seconds_repair + time.perf_counter() - t0,
                              repair_points=points, repair_positive=pos, **changes)
    return StableDS(layer, result.readout.reshape(d, layer.n_hidden), speed, model.target,
                    model.region, candidate, model.config, new)


def _repair_points(cert: Certificate) -> tuple[np.ndarray, np.ndarray]:
    """What a round adds: L-dot counterexamples (else the undecided L-dot boxes' centres) and
    points with L <= 0 (else the undecided L > 0 boxes' centres)."""
    dec = cert.counterexamples if len(cert.counterexamples) else cert.undecided
    pos = cert.nonpositive if len(cert.nonpositive) else cert.undecided_positive
    d = np.asarray(cert.region).shape[1]
    return np.asarray(dec, float).reshape(-1, d), np.asarray(pos, float).reshape(-1, d)


def certify_and_repair(demos: Sequence[Demonstration], candidate: str = "elm", config=None,
                       seed: int = 0, max_rounds: int = 5, target=None, region=None,
                       max_seconds: float = 60.0, model: StableDS | None = None
                       ) -> tuple[StableDS, Certificate]:
    """Learn (``learn``), certify, and while refused add the certificate's points as constraints.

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
        Budget of each certificate and of each sampling loop of a refit (the learner's budget).
    model : StableDS, optional
        Start from this model instead of learning one.

    Returns
    -------
    model : StableDS
        The last model; its ``report`` holds the certificate and the number of refits.
    certificate : Certificate
        Of the returned model. A round adds the L-dot counterexamples to Alg. 1 (or, if there
        are none, the centres of the undecided boxes) and the points with L <= 0 to Alg. 2
        (:func:`refit_with_points`). Refits stop when proven, when a certificate has no point
        to add, when a refit fails or runs out of its budget, or after ``max_rounds``.
    """
    if isinstance(max_rounds, bool) or not isinstance(max_rounds, int) or max_rounds < 0:
        raise ValueError(f"max_rounds must be an int >= 0, got {max_rounds!r}")
    if model is None:
        model = learn(demos, target=target, candidate=candidate, config=config, seed=seed,
                      region=region)
    cert = certify(model, max_seconds=max_seconds)
    rounds = 0
    while not cert.proven and rounds < max_rounds:
        points, positive = _repair_points(cert)
        if model.candidate is not None and model.candidate.kind != "elm":
            positive = positive[:0]
        if not (len(points) or len(positive)):
            break
        try:
            refit = refit_with_points(model, demos, points, seed=seed + rounds + 1,
                                      positive=positive, max_seconds=max_seconds)
        except ConstraintError as exc:
            cert = replace(cert, reason=f"{cert.reason}; repair round {rounds + 1} failed: "
                                        f"{exc}").sealed()
            break
        rounds += 1
        model = refit
        cert = certify(model, max_seconds=max_seconds)
    model = model.with_report(model.report.with_changes(repair_rounds=rounds, certificate=cert))
    return model, cert
