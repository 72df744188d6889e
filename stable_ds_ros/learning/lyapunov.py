"""Lyapunov candidates behind one interface: L_q (Sec. II-D), L_P (Eq. 8-10), L_ELM (Eq. 13-15).

Every candidate works in the original coordinates: ``value(X)`` of shape (n,) and
``gradient(X)`` of shape (n, d), with ``value(target) == 0`` and ``gradient(target) == 0``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .elm import InputLayer, as_points


@dataclass(frozen=True)
class QuadraticCandidate:
    """``L_q(x) = (x - x*)^T (x - x*)`` (Sec. II-D), data independent."""

    target: np.ndarray
    region: np.ndarray
    info: dict = field(default_factory=dict, compare=False)
    kind = "quadratic"

    def value(self, X) -> np.ndarray:
        D = as_points(X, self.target.shape[0]) - self.target
        return np.einsum("ni,ni->n", D, D)

    def gradient(self, X) -> np.ndarray:
        return 2.0 * (as_points(X, self.target.shape[0]) - self.target)

    def sigmoid_form(self) -> tuple:
        """``(P, W, b, w)`` of ``L = 1/2 (x - x*)^T P (x - x*) + w^T f(W x + b)``: ``P = 2 I``."""
        d = self.target.shape[0]
        return 2.0 * np.eye(d), np.zeros((0, d)), np.zeros(0), np.zeros(0)

    def sublevel_box(self, level: float) -> np.ndarray:
        """Bounding box ``(2, d)`` of ``{x : L(x) <= level}`` (a ball)."""
        half = np.full(self.target.shape, np.sqrt(level))
        return np.vstack([self.target - half, self.target + half])

    def to_arrays(self) -> dict:
        return {}

    @classmethod
    def from_arrays(cls, arrays, target, region, info):
        return cls(target, region, info)


@dataclass(frozen=True)
class MatrixCandidate:
    """``L_P(x) = 1/2 (x - x*)^T P (x - x*)`` (Eq. 8), ``P`` symmetric positive definite.

    ``P`` is stored in original coordinates; its eigenvalue bounds ``[alpha, 1]`` (Eq. 9) hold in
    the unit-box coordinates where it was fitted (see :func:`fit_matrix_candidate`).
    """

    target: np.ndarray
    region: np.ndarray
    P: np.ndarray
    info: dict = field(default_factory=dict, compare=False)
    kind = "matrix"

    def value(self, X) -> np.ndarray:
        D = as_points(X, self.target.shape[0]) - self.target
        return 0.5 * np.einsum("ni,ij,nj->n", D, self.P, D)

    def gradient(self, X) -> np.ndarray:
        return (as_points(X, self.target.shape[0]) - self.target) @ self.P

    def sigmoid_form(self) -> tuple:
        """``(P, W, b, w)`` of ``L = 1/2 (x - x*)^T P (x - x*) + w^T f(W x + b)``: no neurons."""
        d = self.target.shape[0]
        P = np.asarray(self.P, dtype=float)
        return 0.5 * (P + P.T), np.zeros((0, d)), np.zeros(0), np.zeros(0)

    def sublevel_box(self, level: float) -> np.ndarray:
        """Bounding box ``(2, d)`` of the ellipsoid ``{x : L(x) <= level}``."""
        half = np.sqrt(2.0 * level * np.diag(np.linalg.inv(self.P)))
        return np.vstack([self.target - half, self.target + half])

    def to_arrays(self) -> dict:
        return {"lyapunov_P": self.P}

    @classmethod
    def from_arrays(cls, arrays, target, region, info):
        P = np.asarray(arrays["lyapunov_P"], dtype=float)
        d = target.shape[0]
        if P.shape != (d, d):
            raise ValueError(f"lyapunov_P must have shape ({d}, {d}), got {P.shape}")
        return cls(target, region, P, info)


@dataclass(frozen=True)
class ElmCandidate:
    """``L_ELM(x) = sum_j w_j f(W^inp_j x_n + b_j)`` (Sec. III-A), gradient by Eq. 15.

    Attributes
    ----------
    layer : InputLayer
        Fixed random input layer of the candidate network.
    readout : ndarray, shape (R,)
        ``W^out`` of the scalar ELM, fitted by Alg. 2 under constraints (a)-(d) of Eq. 14.
    """

    target: np.ndarray
    region: np.ndarray
    layer: InputLayer
    readout: np.ndarray
    info: dict = field(default_factory=dict, compare=False)
    kind = "elm"

    def value(self, X) -> np.ndarray:
        return self.layer.hidden(as_points(X, self.target.shape[0])) @ self.readout

    def gradient(self, X) -> np.ndarray:
        """Eq. 15: ``(grad L)_i = sum_j w_j f'(a_j) W^inp_ji`` (times the normaliser's scale)."""
        h = self.layer.hidden(as_points(X, self.target.shape[0]))
        slope = h * (1.0 - h) * self.readout
        return slope @ (self.layer.weights * self.layer.normalizer.scale[None, :])

    def sigmoid_form(self) -> tuple:
        """``(P, W, b, w)`` of ``L = 1/2 (x - x*)^T P (x - x*) + w^T f(W x + b)``: ``P = 0``,
        the input layer with its normaliser folded in (:meth:`.elm.InputLayer.folded`)."""
        d = self.target.shape[0]
        return (np.zeros((d, d)), *self.layer.folded(), np.asarray(self.readout, dtype=float))

    def gradient_fast(self, X: np.ndarray, workspace=None) -> np.ndarray:
        """Eq. 15 in float32 for scoring many candidate points in Alg. 1, transposed:
        shape (d, n). Constraint rows are built from :meth:`gradient`. ``workspace``: see
        :meth:`.elm.InputLayer.tanh_states`."""
        states = self.layer.tanh_states(X, workspace=workspace, squares=True)
        weights = self.readout[:, None] * self.layer.weights * self.layer.normalizer.scale[None, :]
        return states.slope_combine(weights.T)  # (d, R) @ f'(a)

    def to_arrays(self) -> dict:
        arrays = self.layer.to_arrays("lyapunov_")
        arrays["lyapunov_readout"] = self.readout
        return arrays

    @classmethod
    def from_arrays(cls, arrays, target, region, info):
        layer = InputLayer.from_arrays(arrays, "lyapunov_")
        readout = np.asarray(arrays["lyapunov_readout"], dtype=float)
        if readout.shape != (layer.n_hidden,) or layer.n_dims != target.shape[0]:
            raise ValueError(f"lyapunov_readout must have shape ({layer.n_hidden},) for a "
                             f"{target.shape[0]}-D target, got {readout.shape}")
        return cls(target, region, layer, readout, info)


CANDIDATES = {cls.kind: cls for cls in (QuadraticCandidate, MatrixCandidate, ElmCandidate)}
