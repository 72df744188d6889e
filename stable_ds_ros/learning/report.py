"""The frozen report a fitted StableDS carries: what the fit measured, its certificate, repairs."""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType

import numpy as np

from .certificate import Certificate
from .modelfile import jsonable


def _frozen_points(points) -> np.ndarray:
    array = np.array(points, dtype=float)
    if array.ndim != 2:
        if array.size:
            raise ValueError(f"repair_points must have shape (k, d), got {array.shape}")
        array = np.zeros((0, 0))
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class FitReport:
    """What fitting a :class:`~.stable_ds.StableDS` measured; never changed after the fit.

    A repair or a certificate gives a new report (:meth:`with_changes`), not an edited one.

    Attributes
    ----------
    candidate : str or None
        Kind of the Lyapunov candidate (``lyapunov.CANDIDATES``); None for ``fit_elm``.
    iterations, draws : int
        Iterations and candidate draws of the last Alg. 1 loop.
    constraint_samples, exact_solves : int
        Sampled constraint rows of the final read-out QP and exact solves it needed.
    satisfaction : float
        Share of the last fresh draw meeting L-dot < 0 (NaN without a loop).
    violation : float or None
        M of Eq. 12 of the candidate on the data (:func:`.metrics.violation`), set by
        :func:`~.stable_ds.learn`.
    seconds_ds, seconds_lyapunov : float
        Seconds of Alg. 1 and of the candidate's fit.
    lyapunov : mapping
        The candidate's own fit figures (for L_ELM: Alg. 2's iterations, constraints, ...).
    certificate : Certificate or None
        The last ex-post certificate (:func:`.certify.certify`) of this model.
    repair_rounds : int
        Refits with counterexamples that led to this model (:mod:`.repair`).
    repair_points : ndarray, shape (k, d)
        All points added as L-dot constraints of Alg. 1 by those refits (counterexamples, or
        the centres of undecided boxes).
    repair_positive : ndarray, shape (k, d)
        All points with L <= 0 (or undecided L > 0) added as constraints (b) and (d) of Alg. 2
        when the candidate was refitted.
    seconds_repair : float
        Seconds of those refits.
    tuning : mapping
        Empty unless :func:`.tune.tune` chose this model's config and seed: the chosen
        overrides and seed, their held-out E_traj, the grid, seeds and folds searched.
    """

    candidate: str | None = None
    iterations: int = 0
    draws: int = 0
    constraint_samples: int = 0
    exact_solves: int = 0
    satisfaction: float = math.nan
    violation: float | None = None
    seconds_ds: float = 0.0
    seconds_lyapunov: float = 0.0
    lyapunov: Mapping = field(default_factory=dict)
    certificate: Certificate | None = None
    repair_rounds: int = 0
    repair_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    seconds_repair: float = 0.0
    repair_positive: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    tuning: Mapping = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "lyapunov", MappingProxyType(dict(self.lyapunov)))
        object.__setattr__(self, "tuning", MappingProxyType(dict(self.tuning)))
        object.__setattr__(self, "repair_points", _frozen_points(self.repair_points))
        object.__setattr__(self, "repair_positive", _frozen_points(self.repair_positive))

    def __reduce__(self):
        """Pickled as its fields, the read-only mappings as dicts (a tune's worker processes
        return their models)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(lyapunov=dict(self.lyapunov), tuning=dict(self.tuning))
        return _from_fields, (values,)

    @property
    def seconds(self) -> float:
        """Seconds of both learning stages (repairs not included)."""
        return self.seconds_ds + self.seconds_lyapunov

    def with_changes(self, **changes) -> FitReport:
        """A new report with ``changes`` applied."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-able dict (the model file's ``report``)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["lyapunov"] = dict(self.lyapunov)
        out["tuning"] = dict(self.tuning)
        out["certificate"] = None if self.certificate is None else self.certificate.to_dict()
        return jsonable(out)

    @classmethod
    def from_dict(cls, values: Mapping) -> FitReport:
        """Inverse of :meth:`to_dict`; also reads the ``info`` dict of older model files
        (its keys outside the report, such as a job's ``figures``, are ignored)."""
        if not isinstance(values, Mapping):
            raise TypeError(f"fit report must be a dict, got {type(values).__name__}")
        known = {f.name for f in fields(cls)}
        kwargs = {k: v for k, v in values.items() if k in known}
        if kwargs.get("certificate") is not None:
            kwargs["certificate"] = Certificate.from_dict(kwargs["certificate"])
        for name in ("satisfaction", "seconds_ds", "seconds_lyapunov", "seconds_repair"):
            if kwargs.get(name) is not None:
                kwargs[name] = float(kwargs[name])
        for name in ("iterations", "draws", "constraint_samples", "exact_solves",
                     "repair_rounds"):
            if name in kwargs:
                kwargs[name] = int(kwargs[name])
        return cls(**kwargs)


def _from_fields(values: dict) -> FitReport:
    return FitReport(**values)
