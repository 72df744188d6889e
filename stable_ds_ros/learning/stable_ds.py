"""The learned vector field: an ELM (Eq. 3-4) whose read-out is stabilised by Alg. 1 (Eq. 6-7)."""
from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from .certificate import MISMATCH, UNBOUND, binding_digests
from .config import LearnerConfig
from .demonstration import Demonstration
from .elm import InputLayer, Normalizer, as_points, random_input_layer, ridge_readout
from .lyapunov import CANDIDATES
from .lyapunov_fit import Progress, fit_candidate, prepare_data
from .metrics import violation
from .modelfile import ModelFileError, jsonable, load_model_file, save_model_file
from .qp import ConstraintError
from .readout import DirectionMemo, stable_readout
from .report import FitReport
from .tanh_field import TanhField
from .threads import one_blas_thread
from .witness import Witness


class StableDS:
    """``x' = v(x)``: ELM vector field with attractor ``target``, optionally with its candidate L.

    Attributes
    ----------
    layer : InputLayer
        Fixed random input layer (R hidden neurons).
    readout : ndarray, shape (d, R)
        ``W^out``; velocities are ``speed_scale * W^out h(x)``.
    speed_scale : float
        Largest demonstrated speed; the read-out is fitted to velocities divided by it.
    target : ndarray, shape (d,)
    region : ndarray, shape (2, d)
        Omega, ``[lower; upper]``.
    candidate : Lyapunov candidate or None
        None for the unconstrained ELM of :func:`fit_elm`.
    config : LearnerConfig
    report : FitReport
        What the fit measured, the certificate and the repair rounds (frozen; a certificate
        or a repair gives a new model via :meth:`with_report`).
    """

    def __init__(self, layer: InputLayer, readout: np.ndarray, speed_scale: float,
                 target: np.ndarray, region: np.ndarray, candidate, config: LearnerConfig,
                 report: FitReport | None = None):
        self.layer = layer
        self.readout = readout
        self.speed_scale = float(speed_scale)
        self.target = target
        self.region = region
        self.candidate = candidate
        self.config = config
        if report is None:
            report = FitReport(candidate=None if candidate is None else candidate.kind)
        if not isinstance(report, FitReport):
            raise TypeError(f"report must be a FitReport, got {type(report).__name__}")
        self.report = report

    @property
    def n_dims(self) -> int:
        return int(self.target.shape[0])

    def with_report(self, report: FitReport) -> StableDS:
        """The same field (arrays shared) with another report."""
        return StableDS(self.layer, self.readout, self.speed_scale, self.target, self.region,
                        self.candidate, self.config, report)

    def translated(self, goal) -> StableDS:
        """The field moved so that its attractor is ``goal``: a new model, this one untouched.

        .. math:: v_g(x) = v(x - g + x^*), \\quad L_g(x) = L(x - g + x^*),
                  \\quad \\Omega_g = \\Omega + (g - x^*)

        The shift enters the input layers' normalisation (:class:`.elm.Normalizer` offsets),
        the target and the region, so the result is an ordinary StableDS: it saves, loads and
        certifies like a fitted one. Translation changes nothing in the stability argument
        (``L_g-dot(x) = L-dot(x - g + x*)``), so the report and its certificate carry over,
        their points (Omega, counterexamples, repair points) moved with the field.

        Parameters
        ----------
        goal : array_like, shape (d,)
            The new attractor ``g``, finite.

        Returns
        -------
        StableDS
        """
        goal = np.asarray(goal, dtype=float)
        if goal.shape != (self.n_dims,):
            raise ValueError(f"goal must have shape ({self.n_dims},), got {goal.shape}")
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"goal must be finite, got {goal.tolist()}")
        shift = goal - self.target
        candidate = None if self.candidate is None else _translated_candidate(self.candidate,
                                                                              shift)
        moved = StableDS(_shifted_layer(self.layer, shift), self.readout, self.speed_scale,
                         goal.copy(), self.region + shift, candidate, self.config,
                         _translated_report(self.report, shift))
        return _rebound(moved, self)

    def velocity(self, X) -> np.ndarray:
        """``v(x)`` of Eq. 3 for ``X`` of shape (n, d) (or one point (d,)); returns (n, d)."""
        H = self.layer.hidden(as_points(X, self.n_dims))
        return (H @ self.readout.T) * self.speed_scale

    def velocity_function(self):
        """``v`` of :meth:`velocity` as a closure for many calls on a few points (the RK4 stages
        of a rollout): the normaliser and the Fermi function folded into one product, one
        ``tanh`` and one product (``f(a) = (1 + tanh(a / 2)) / 2``); equal to :meth:`velocity`
        to rounding (1e-16 relative), in half its time per call. Takes (n, d) arrays only.
        A :class:`.tanh_field.TanhField`: :func:`.metrics.rollout` integrates it compiled."""
        W, b = self.layer.folded()
        outer = 0.5 * self.speed_scale * self.readout.T
        return TanhField(0.5 * W.T, 0.5 * b, outer, outer.sum(axis=0))

    def _require_candidate(self):
        if self.candidate is None:
            raise ValueError("this model is an unconstrained ELM (fit_elm) and has no Lyapunov "
                             "candidate")
        return self.candidate

    def lyapunov(self, X) -> np.ndarray:
        """The candidate ``L(x)``, shape (n,)."""
        return self._require_candidate().value(X)

    def lyapunov_gradient(self, X) -> np.ndarray:
        """``grad L(x)``, shape (n, d)."""
        return self._require_candidate().gradient(X)

    def lyapunov_derivative(self, X) -> np.ndarray:
        """``L-dot(x) = grad L(x)^T v(x)`` of Eq. 6, shape (n,)."""
        X = as_points(X, self.n_dims)
        return np.einsum("ni,ni->n", self.lyapunov_gradient(X), self.velocity(X))

    # -- files ---------------------------------------------------------------------------
    def binding(self, candidate=None) -> tuple[dict, dict]:
        """``(arrays, meta)`` a certificate of this field with ``candidate`` (default its own)
        is bound to (:func:`.certificate.binding_digests`): every array of the field and the
        candidate, the speed scale and the candidate's kind."""
        candidate = self.candidate if candidate is None else candidate
        arrays = self.layer.to_arrays("ds_")
        arrays.update(ds_readout=self.readout, target=self.target, region=self.region)
        if candidate is not None and hasattr(candidate, "to_arrays"):
            arrays.update(candidate.to_arrays())
        meta = {"speed_scale": float(self.speed_scale),
                "candidate": getattr(candidate, "kind", None)}
        return arrays, meta

    def save(self, path, meta: Mapping | None = None) -> Path:
        """Write the model as ``.npz`` + JSON metadata (see :mod:`.modelfile`), atomically.

        ``meta`` is what a job adds about the model (e.g. its figures), stored as ``job``
        and read back by :meth:`load_meta`; the model itself is not changed. The witness of
        the report's certificate, if any, is stored as its ``witness_*`` arrays.
        """
        arrays = self.layer.to_arrays("ds_")
        arrays.update(ds_readout=self.readout, target=self.target, region=self.region)
        header = {"speed_scale": self.speed_scale, "config": self.config.to_dict(),
                  "report": self.report.to_dict(), "candidate": None,
                  "job": jsonable(dict(meta or {}))}
        if self.candidate is not None:
            arrays.update(self.candidate.to_arrays())
            header["candidate"] = {"kind": self.candidate.kind,
                                   "info": jsonable(self.candidate.info)}
        witness = getattr(self.report.certificate, "witness", None)
        if witness is not None:
            arrays.update(witness.to_arrays())
        return save_model_file(path, "stable_ds", arrays, header)

    @classmethod
    def load(cls, path) -> StableDS:
        """Read a model written by :meth:`save`; raises ModelFileError on any inconsistency.

        A certificate in the report is checked against the loaded arrays
        (:meth:`.certificate.Certificate.check_binding`): one that does not match (arrays or
        metadata edited, or the certificate itself) or records no digest (older files) is
        replaced by a copy that is not proven, status ``"mismatch"`` or ``"unbound"``, with the
        reason, and a warning is issued. The certificate gets the file's witness
        (:mod:`.witness`; files without one load with none).
        """
        arrays, meta = load_model_file(path, kind="stable_ds")
        if "report" not in meta:
            raise ModelFileError(f"model file {str(path)!r} has no 'report' in its metadata "
                                 f"(found {sorted(meta)})")
        try:
            layer = InputLayer.from_arrays(arrays, "ds_")
            readout = np.asarray(arrays["ds_readout"], dtype=float)
            target = np.asarray(arrays["target"], dtype=float)
            region = np.asarray(arrays["region"], dtype=float)
            d, R = layer.n_dims, layer.n_hidden
            if readout.shape != (d, R) or target.shape != (d,) or region.shape != (2, d):
                raise ValueError(f"ds_readout {readout.shape}, target {target.shape} and region "
                                 f"{region.shape} do not fit a {d}-D layer of {R} neurons")
            config = LearnerConfig.from_dict(meta["config"])
            candidate = None
            if meta.get("candidate") is not None:
                kind = meta["candidate"]["kind"]
                if kind not in CANDIDATES:
                    raise ValueError(f"unknown candidate kind {kind!r}")
                candidate = CANDIDATES[kind].from_arrays(arrays, target, region,
                                                         meta["candidate"].get("info", {}))
            report = FitReport.from_dict(meta["report"])
            witness = Witness.from_arrays(arrays)
            if witness is not None and report.certificate is not None:
                report = report.with_changes(certificate=replace(report.certificate,
                                                                 witness=witness))
            model = cls(layer, readout, float(meta["speed_scale"]), target, region, candidate,
                        config, report)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"model file {str(path)!r} is inconsistent: {exc}") from exc
        cert = report.certificate
        if cert is not None:
            ok, reason = cert.check_binding(*model.binding())
            if not ok:
                status = UNBOUND if not cert.digests else MISMATCH
                warnings.warn(f"model file {str(path)!r}: {reason}; its certificate is not "
                              "taken as proven", stacklevel=2)
                model = model.with_report(report.with_changes(
                    certificate=cert.unbound(reason, status)))
        return model

    @staticmethod
    def load_meta(path) -> dict:
        """What a job stored with :meth:`save` (``meta``)."""
        _, meta = load_model_file(path, kind="stable_ds")
        return dict(meta.get("job", {}))


def _shifted_layer(layer: InputLayer, shift: np.ndarray) -> InputLayer:
    """``layer`` evaluated at ``x - shift``: its normaliser's offset moved by ``shift``."""
    norm = layer.normalizer
    return replace(layer, normalizer=Normalizer(norm.offset + shift, norm.scale))


def _translated_candidate(candidate, shift: np.ndarray):
    """``L(x - shift)`` for any candidate of ``lyapunov.CANDIDATES`` (frozen dataclasses with
    ``target``, ``region`` and, for L_ELM, an input ``layer``)."""
    changes = {"target": candidate.target + shift, "region": candidate.region + shift}
    if getattr(candidate, "layer", None) is not None:
        changes["layer"] = _shifted_layer(candidate.layer, shift)
    return replace(candidate, **changes)


def _translated_report(report: FitReport, shift: np.ndarray) -> FitReport:
    """The report with every point it holds moved by ``shift`` (figures unchanged)."""
    changes = {}
    cert = report.certificate
    if cert is not None:
        witness = cert.witness
        if witness is not None:
            witness = replace(witness, region=np.asarray(witness.region, dtype=float) + shift)
        changes["certificate"] = replace(
            cert, witness=witness, region=np.asarray(cert.region, dtype=float) + shift,
            counterexamples=np.asarray(cert.counterexamples, dtype=float) + shift,
            nonpositive=np.asarray(cert.nonpositive, dtype=float) + shift,
            local=dict(cert.local))
    if report.repair_points.size:
        changes["repair_points"] = report.repair_points + shift
    return report.with_changes(**changes) if changes else report


def _rebound(moved: StableDS, original: StableDS) -> StableDS:
    """``moved`` with its carried-over certificate bound to its own arrays -- only when the
    original's certificate belongs to the original (a translation must not launder a
    certificate that was altered or belongs to another field: that one is marked unbound)."""
    cert = moved.report.certificate
    if cert is None:
        return moved
    ok, reason = original.report.certificate.check_binding(*original.binding())
    cert = (replace(cert, digests=binding_digests(*moved.binding())).sealed() if ok
            else cert.unbound(reason))
    return moved.with_report(moved.report.with_changes(certificate=cert))


def _speed(V: np.ndarray) -> float:
    speed = float(np.max(np.linalg.norm(V, axis=1)))
    if speed <= 0:
        raise ValueError("the demonstrations have zero velocity everywhere")
    return speed


@one_blas_thread
def fit_elm(demos: Sequence[Demonstration], config: LearnerConfig | None = None, seed: int = 0,
            target=None, region=None) -> StableDS:
    """The unconstrained ELM of Fig. 3: ridge read-out (Eq. 4), no stability constraint."""
    t0 = time.perf_counter()
    _, X, V, target, region, config = prepare_data(demos, target, config, region)
    speed = _speed(V)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2]))
    layer = random_input_layer(region, config.n_hidden, config.weight_range, config.bias_range, rng)
    readout = ridge_readout(layer.hidden(X), V / speed, config.ridge)
    report = FitReport(seconds_ds=time.perf_counter() - t0)
    return StableDS(layer, readout, speed, target, region, None, config, report)


@one_blas_thread
def fit_stable_ds(demos: Sequence[Demonstration], candidate, config: LearnerConfig | None = None,
                  seed: int = 0, progress: Progress | None = None) -> StableDS:
    """Alg. 1 on a fresh random layer: the read-out of Eq. 7 (:func:`.readout.stable_readout`).

    Parameters
    ----------
    demos : sequence of Demonstration
    candidate : Lyapunov candidate
        From :func:`.lyapunov_fit.fit_lyapunov`; supplies ``target`` and ``region``.
    config : LearnerConfig, optional
    seed : int
    progress : callable, optional
        ``progress("ds", iteration, n_constraints, satisfaction)``.
    """
    t0 = time.perf_counter()
    _, X, V, _, _, config = prepare_data(demos, candidate.target, config, candidate.region)
    return _fit_readout(X, V, candidate, config, seed, progress, t0)


def _fit_readout(X, V, candidate, config: LearnerConfig, seed: int, progress, t0: float,
                 memo: DirectionMemo | None = None) -> StableDS:
    speed = _speed(V)
    target, region = candidate.target, candidate.region
    d = X.shape[1]
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2]))
    layer = random_input_layer(region, config.n_hidden, config.weight_range, config.bias_range, rng)
    result, n_constraints, n_exact = stable_readout(
        layer, X, V, speed, candidate, config, rng,
        progress=None if progress is None else (lambda k, n, f: progress("ds", k, n, f)),
        memo=memo)
    report = FitReport(candidate=candidate.kind, iterations=result.iterations,
                       draws=result.draws, constraint_samples=n_constraints,
                       exact_solves=n_exact, satisfaction=result.fractions[0],
                       seconds_ds=time.perf_counter() - t0,
                       seconds_lyapunov=float(candidate.info.get("seconds", 0.0)),
                       lyapunov=dict(candidate.info))
    return StableDS(layer, result.readout.reshape(d, layer.n_hidden), speed, target, region,
                    candidate, config, report)


@one_blas_thread
def learn(demos: Sequence[Demonstration], target=None, candidate: str = "elm",
          config: LearnerConfig | None = None, seed: int = 0, region=None,
          progress: Progress | None = None) -> StableDS:
    """Both stages: fit the candidate (a kind of ``lyapunov.CANDIDATES``), then Alg. 1.

    ``target`` None means the mean end point of the demonstrations. The returned model's
    ``report`` also holds the violation M (Eq. 12) of its candidate on the data.
    One BLAS thread (:mod:`.threads`).
    """
    _, X, V, target, region, config = prepare_data(demos, target, config, region)
    cand = fit_candidate(X, V, target, region, candidate, config, seed, progress)
    model = _fit_readout(X, V, cand, config, seed, progress, time.perf_counter())
    return model.with_report(model.report.with_changes(
        violation=violation(cand.gradient, X, V, model.region)))


#: Fields only the vector field's read-out stage (Alg. 1) reads: configurations that differ
#: in nothing else share their Lyapunov candidate (Alg. 2 does not read them).
READOUT_FIELDS = frozenset({"n_hidden", "ridge", "weight_range", "bias_range",
                            "constraint_margin"})


@one_blas_thread
def learn_many(demos: Sequence[Demonstration], configs: Sequence[LearnerConfig], target=None,
               candidate: str = "elm", seed: int = 0, region=None
               ) -> list[StableDS | ConstraintError]:
    """:func:`learn` for each of ``configs`` with one ``seed``, each candidate fitted once.

    Configurations equal but for :data:`READOUT_FIELDS` share the candidate of the first of
    them: a candidate is a pure function of the data, its fields and the seed, so every model
    equals the one ``learn`` returns for its config (equal configs share the model). The
    read-out fits of one candidate share its unit gradients at the candidate points they
    have in common (:class:`.readout.DirectionMemo`).

    Returns
    -------
    list
        Per config its model, or the ConstraintError its fit raised.
    """
    if not configs:
        raise ValueError("learn_many needs at least one config, got none")
    _, X, V, target, region, _ = prepare_data(demos, target, configs[0], region)
    candidates: dict[str, object] = {}
    memos: dict[str, DirectionMemo] = {}
    models: dict[str, StableDS | ConstraintError] = {}
    out = []
    for config in configs:
        if not isinstance(config, LearnerConfig):
            raise TypeError(f"configs must hold LearnerConfig, got {type(config).__name__}")
        key = repr(config)
        if key not in models:
            shared = repr(sorted((k, v) for k, v in config.to_dict().items()
                                 if k not in READOUT_FIELDS))
            try:
                if shared not in candidates:
                    candidates[shared] = fit_candidate(X, V, target, region, candidate, config,
                                                       seed)
                    memos[shared] = DirectionMemo()
                cand = candidates[shared]
                if isinstance(cand, ConstraintError):
                    raise cand
                model = _fit_readout(X, V, cand, config, seed, None, time.perf_counter(),
                                     memos[shared])
                models[key] = model.with_report(model.report.with_changes(
                    violation=violation(cand.gradient, X, V, model.region)))
            except ConstraintError as exc:
                candidates.setdefault(shared, exc)
                models[key] = exc
        out.append(models[key])
    return out
