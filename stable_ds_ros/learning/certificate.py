"""The result of the ex-post certificate (:func:`.certify.certify`), its JSON form, and its
binding to the model it proved.

Binding: a certificate records the SHA-256 digest of every array of the field and of the
candidate it proved and of the metadata the proof depends on (speed scale, candidate kind),
:func:`binding_digests`, and a ``seal``, the SHA-256 of its own JSON form (its claims and those
digests). :meth:`Certificate.check_binding` recomputes both. Decision: these are integrity
checks against corruption and edits, not signatures (anyone can recompute a SHA-256), which is
why the controller checks a loaded model's witness (:func:`.verify.check_model_witness`; the
proof itself, :mod:`.witness`) or, for a file without one, proves it again
(:func:`.verify.verify_model`).
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

#: Statuses a loaded certificate gets when it does not belong to its model (never proven).
UNBOUND, MISMATCH = "unbound", "mismatch"


def array_digest(array) -> str:
    """SHA-256 of an array's dtype, shape and bytes (C order), hex."""
    a = np.ascontiguousarray(np.asarray(array))
    h = hashlib.sha256(f"{a.dtype.str}{list(a.shape)}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def binding_digests(arrays: Mapping, meta: Mapping) -> dict:
    """``{name: array_digest}`` for every array, and ``"__meta__"``: the SHA-256 of ``meta`` as
    sorted JSON."""
    out = {str(k): array_digest(v) for k, v in arrays.items()}
    out["__meta__"] = hashlib.sha256(json.dumps(dict(meta), sort_keys=True).encode()).hexdigest()
    return out


@dataclass
class Certificate:
    """Result of :func:`certify`.

    Attributes
    ----------
    proven : bool
        L-dot < 0 and L > 0 proven on all of Omega minus x* (up to ``residual_radius``) and
        a positive certified level exists.
    status : str
        ``"proven"``, ``"refuted"`` (confirmed counterexamples) or ``"undecided"`` (time or box
        limit reached, or a local argument failed without a counterexample).
    certified_fraction : float
        Fraction of Omega's volume where L-dot < 0 is proven (boxes plus the local ball).
    counterexamples : ndarray, shape (k, d)
        Points with L-dot >= 0, each confirmed by evaluating the model.
    nonpositive : ndarray, shape (k, d)
        Points of Omega minus x* with L <= 0, confirmed likewise.
    region : ndarray, shape (2, d)
        The box Omega that was checked.
    exclude_radius : float
        Radius (unit-box coordinates of Omega) of the ball around x* covered by the local part.
    residual_radius : float
        Radius (unit-box coordinates) of the ball around x* where the local part does not
        exclude L-dot >= 0 or L <= 0: set by the round-off of ``v(x*) = 0`` and
        ``grad L(x*) = 0``; 0 for exact systems.
    boxes : int
        Boxes bounded (both branch and bound runs).
    seconds : float
    positive_fraction : float
        Fraction of Omega's volume where L > 0 is proven.
    level : float or None
        Certified lower bound of min L on the boundary of Omega: ``{L < level}`` is the certified
        region of attraction when ``proven``.
    attraction_fraction : float or None
        Monte Carlo estimate (20000 uniform points) of the volume fraction of Omega in
        ``{L < level}``.
    local : dict
        Local part: ``mu_decrease``, ``mu_positive`` (curvature margins in unit-box
        coordinates), ``decrease_ok``, ``positive_ok``.
    reason : str
        One line saying why the certificate is not proven ("" when proven).
    undecided : ndarray, shape (k, d)
        Centres of the smallest boxes left undecided by the L-dot search (where its bound is
        nearest zero); a repair adds them as constraints when there is no counterexample.
    undecided_positive : ndarray, shape (k, d)
        The same for the search of ``L > 0``.
    digests : dict
        :func:`binding_digests` of the model and candidate that were proved (empty for a bare
        :class:`~.bounds.SigmoidField`).
    seal : str
        SHA-256 of the rest of :meth:`to_dict`; set by :meth:`sealed`.
    witness : Witness or None
        The boxes the proof ended with (:mod:`.witness`), for a checker; kept in a model file
        as arrays next to the certificate, not in its JSON (nor its seal: a checker confirms
        it against the model itself).
    """

    proven: bool
    status: str
    certified_fraction: float
    counterexamples: np.ndarray
    nonpositive: np.ndarray
    region: np.ndarray
    exclude_radius: float
    residual_radius: float
    boxes: int
    seconds: float
    positive_fraction: float
    level: float | None = None
    attraction_fraction: float | None = None
    local: dict = field(default_factory=dict)
    reason: str = ""
    undecided: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    undecided_positive: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    digests: dict = field(default_factory=dict)
    seal: str = ""
    witness: object = None

    @property
    def boxes_per_second(self) -> float:
        """Boxes bounded per second of the certificate's run."""
        return float(self.boxes) / max(float(self.seconds), 1e-9)

    def to_dict(self) -> dict:
        """JSON-able dict (a model file keeps it in its fit report)."""
        return {"proven": bool(self.proven), "status": self.status,
                "certified_fraction": float(self.certified_fraction),
                "counterexamples": np.asarray(self.counterexamples, dtype=float).tolist(),
                "nonpositive": np.asarray(self.nonpositive, dtype=float).tolist(),
                "region": np.asarray(self.region, dtype=float).tolist(),
                "exclude_radius": float(self.exclude_radius),
                "residual_radius": float(self.residual_radius), "boxes": int(self.boxes),
                "seconds": float(self.seconds),
                "positive_fraction": float(self.positive_fraction),
                "level": None if self.level is None else float(self.level),
                "attraction_fraction": (None if self.attraction_fraction is None
                                        else float(self.attraction_fraction)),
                "local": {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v))
                          for k, v in self.local.items()},
                "reason": self.reason,
                "undecided": np.asarray(self.undecided, dtype=float).tolist(),
                "undecided_positive": np.asarray(self.undecided_positive, dtype=float).tolist(),
                "digests": dict(self.digests), "seal": self.seal}

    def _seal_of(self) -> str:
        values = self.to_dict()
        values.pop("seal")
        return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()

    def sealed(self) -> Certificate:
        """A copy whose ``seal`` is the digest of its content."""
        return replace(self, seal=self._seal_of())

    def check_binding(self, arrays: Mapping, meta: Mapping) -> tuple[bool, str]:
        """Whether this certificate belongs to the model of ``arrays`` and ``meta``
        (:func:`binding_digests`) and is unchanged since it was sealed; ``(ok, reason)``."""
        if not self.digests or not self.seal:
            return False, "the certificate records no digest of its model (an older file)"
        if self._seal_of() != self.seal:
            return False, "the certificate was changed after its proof (its seal does not match)"
        now = binding_digests(arrays, meta)
        differ = sorted(k for k in set(now) | set(self.digests)
                        if now.get(k) != self.digests.get(k))
        if differ:
            return False, f"the model differs from the one proven: {', '.join(differ)}"
        return True, ""

    def unbound(self, reason: str, status: str = MISMATCH) -> Certificate:
        """A copy marked as not belonging to its model: never proven, ``reason`` first."""
        was = f"{self.status}" + (f": {self.reason}" if self.reason else "")
        return replace(self, proven=False, status=status,
                       reason=f"{reason} (the file said {was})")

    @classmethod
    def from_dict(cls, values: dict) -> Certificate:
        """Inverse of :meth:`to_dict`; missing or malformed fields raise ValueError."""
        if not isinstance(values, dict):
            raise TypeError(f"certificate must be a dict, got {type(values).__name__}")
        try:
            region = np.asarray(values["region"], dtype=float)
            d = region.shape[1]
            cex = np.asarray(values["counterexamples"], dtype=float).reshape(-1, d)
            nonpos = np.asarray(values.get("nonpositive", []), dtype=float).reshape(-1, d)
            return cls(proven=bool(values["proven"]), status=str(values["status"]),
                       certified_fraction=float(values["certified_fraction"]),
                       counterexamples=cex, nonpositive=nonpos, region=region,
                       exclude_radius=float(values["exclude_radius"]),
                       residual_radius=float(values.get("residual_radius", 0.0)),
                       boxes=int(values["boxes"]), seconds=float(values["seconds"]),
                       positive_fraction=float(values.get("positive_fraction", 0.0)),
                       level=None if values.get("level") is None else float(values["level"]),
                       attraction_fraction=(None if values.get("attraction_fraction") is None
                                            else float(values["attraction_fraction"])),
                       local=dict(values.get("local", {})), reason=str(values.get("reason", "")),
                       undecided=np.asarray(values.get("undecided", []),
                                            dtype=float).reshape(-1, d),
                       undecided_positive=np.asarray(values.get("undecided_positive", []),
                                                     dtype=float).reshape(-1, d),
                       digests={str(k): str(v) for k, v in dict(values.get("digests", {})
                                                                ).items()},
                       seal=str(values.get("seal", "")))
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise ValueError(f"malformed certificate dict: {exc!r}") from exc

    def summary(self) -> str:
        """A few lines for people (CLI, logs)."""
        lines = [f"certificate: {self.status.upper()}",
                 f"  L-dot < 0 proven on {100 * self.certified_fraction:.4f} % of Omega, "
                 f"L > 0 on {100 * self.positive_fraction:.4f} %",
                 f"  region {np.asarray(self.region).tolist()}",
                 f"  local ball radius {self.exclude_radius:g} (unit box), residual "
                 f"{self.residual_radius:.3g}",
                 f"  {self.boxes} boxes in {self.seconds:.2f} s "
                 f"({self.boxes_per_second:.0f} boxes/s)"]
        if self.level is not None:
            frac = ("" if self.attraction_fraction is None
                    else f" (~{100 * self.attraction_fraction:.1f} % of Omega)")
            lines.append(f"  certified region of attraction: L < {self.level:.6g}{frac}")
        if len(self.counterexamples):
            lines.append(f"  {len(self.counterexamples)} counterexample(s) with L-dot >= 0, "
                         f"first {np.asarray(self.counterexamples[0]).tolist()}")
        if len(self.nonpositive):
            lines.append(f"  {len(self.nonpositive)} point(s) with L <= 0, first "
                         f"{np.asarray(self.nonpositive[0]).tolist()}")
        if self.witness is not None:
            lines.append(f"  witness: {self.witness.n_boxes} boxes")
        if self.reason:
            lines.append(f"  reason: {self.reason}")
        return "\n".join(lines)
