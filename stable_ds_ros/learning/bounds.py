"""Interval enclosures through one sigmoid layer, for the ex-post certificate (:mod:`.certify`).

An enclosure is a pair ``(mid, rad)`` of arrays of one shape: the set ``[mid - rad, mid + rad]``
elementwise. Over a box ``{x : |x - c| <= rho}`` the preactivation ``a = W x + b`` of a neuron
is affine, so its interval ``[W c + b -+ |W| rho]`` is exact; every derivative ``f^(k)`` of the
Fermi function is bounded exactly on that interval from its values at the end points and at
its interior critical points; read-outs are sums of these with fixed coefficients.

Rounding: every enclosure is inflated by the a-priori float64 error bounds of
:mod:`.rounding` (``gamma(n)`` times the moduli of each sum, the evaluation error of the Fermi
derivatives, the error of the preactivation), so it holds for the exact field of the stored
parameters.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import rounding
from .logistic import expit

_A2 = float(np.log(2.0 + np.sqrt(3.0)))          # zeros of f''' (extrema of f'')
_A3 = float(np.log(5.0 + 2.0 * np.sqrt(6.0)))    # zeros of f'''' besides 0 (extrema of f''')
#: Interior critical points of f^(k), k = 0..3, where the extrema of f^(k) lie.
CRITICAL = {0: (), 1: (0.0,), 2: (-_A2, _A2), 3: (-_A3, 0.0, _A3)}


def fermi_derivatives(a: np.ndarray, order: int) -> list[np.ndarray]:
    """``[f(a), f'(a), ..., f^(order)(a)]`` of ``f = expit`` (order <= 3), each shaped like ``a``.

    With ``s = f (1 - f)``: ``f' = s``, ``f'' = s (1 - 2 f)``, ``f''' = s (1 - 6 s)``.
    """
    f = expit(a)
    out = [f]
    if order >= 1:  # in place, the same operations as written above
        s = 1.0 - f
        s *= f
        out.append(s)
    if order >= 2:
        f2 = f * -2.0
        f2 += 1.0
        f2 *= s
        out.append(f2)
    if order >= 3:
        f3 = s * -6.0
        f3 += 1.0
        f3 *= s
        out.append(f3)
    return out


_CRITICAL_VALUES = {k: tuple(float(fermi_derivatives(np.array(c), k)[k]) for c in CRITICAL[k])
                    for k in CRITICAL}


def fermi_intervals(lo: np.ndarray, hi: np.ndarray, order: int
                    ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Exact enclosures ``(mid, rad)`` of ``f^(k)`` on ``[lo, hi]`` for k = 0..order.

    ``f^(k)`` is smooth, so its extrema over an interval are at the end points or at interior
    zeros of ``f^(k+1)`` (``CRITICAL``); ``f`` itself is increasing. The radii carry the
    evaluation error of :func:`.rounding.fermi_error` (the end points are taken as exact: the
    callers widen them by the preactivation's error).
    """
    err = rounding.fermi_error()
    at_lo = fermi_derivatives(lo, order)
    at_hi = fermi_derivatives(hi, order)
    out = []
    for k in range(order + 1):
        low = np.minimum(at_lo[k], at_hi[k])
        high = np.maximum(at_lo[k], at_hi[k], out=at_hi[k])
        for c, value in zip(CRITICAL[k], _CRITICAL_VALUES[k]):
            inside = (lo <= c) & (c <= hi)
            np.minimum(low, value, out=low, where=inside)
            np.maximum(high, value, out=high, where=inside)
        mid = 0.5 * (low + high)
        high -= low
        high *= 0.5
        high += err + rounding.UNIT * np.abs(mid)
        out.append((mid, high))
    return out


#: ``max |f''|`` (``sqrt(3)/18``), ``max |f^(3)|`` (``1/8``), ``max |f^(4)|``, rounded up.
_PEAK2, _PEAK3, _PEAK4 = 0.0962251, 0.125, 0.12769


def fermi_peaks_near(s_mid: np.ndarray, wide: np.ndarray, k: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Upper bounds of ``max |f^(k)|`` and ``max |f^(k+1)|`` (k = 2 or 3) on ``[a - w, a + w]``
    from ``s_mid = f'(a)`` alone: cheaper than :func:`fermi_intervals` (no ``expit``), looser.

    With ``s = f (1 - f) <= 1/4``: ``|f''| = s |1 - 2 f| <= s``, ``|f^(3)| = s |1 - 6 s| <= s``,
    ``|f^(4)| = s |1 - 2 f| |1 - 12 s| <= 2 s``, and ``s(a + e) <= s(a) e^|e|`` (``s = 1 / (4
    cosh^2(a / 2))``), with ``e^w <= 1 + w + w^2`` for ``w <= 1``; each also at most its global
    maximum. ``s_mid`` may be the computed value: it is raised by the evaluation error of
    :func:`.rounding.fermi_error`, the product by ``gamma(4)``.
    """
    near = wide * wide
    near += wide
    near += 1.0
    np.putmask(near, wide > 1.0, np.inf)
    near *= s_mid + rounding.fermi_error()
    near *= 1.0 + rounding.gamma(4)
    if k == 2:
        return np.minimum(near, _PEAK2), np.minimum(near, _PEAK3, out=near)
    return np.minimum(near, _PEAK3), np.multiply(np.minimum(near, 0.5 * _PEAK4, out=near), 2.0,
                                                 out=near)


def icontract(spec: str, a: tuple, b: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of ``einsum(spec, x, y)`` for all ``x in a``, ``y in b`` (midpoint-radius).

    The rounding of the midpoint's sum and of the radius's is ``gamma(n + 2)`` of their
    moduli, ``n`` the length of the contraction (at most the size of ``x``)."""
    am, ar = a
    bm, br = b
    mid = np.einsum(spec, am, bm)
    aa, ba = np.abs(am), np.abs(bm)
    rad = np.einsum(spec, aa, br) + np.einsum(spec, ar, ba) + np.einsum(spec, ar, br)
    g = rounding.gamma(int(np.prod(am.shape[1:])) + 4)
    rad = rounding.up(rad + g * (np.einsum(spec, aa, ba) + rad))
    return mid, rad


def iadd(*terms: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of a sum of enclosures."""
    mid = sum(t[0] for t in terms)
    g = rounding.gamma(len(terms) + 1)
    rad = sum(t[1] for t in terms)
    rad = rounding.up(rad + g * (sum(np.abs(t[0]) for t in terms) + rad))
    return mid, rad


def folded_bias_size(layer) -> np.ndarray:
    """Moduli (R,) of what :meth:`.elm.InputLayer.folded` sums into each bias, ``|b| +
    |W scale| |offset|`` (doubled for the rounding of the folding), for the preactivation's
    error bound."""
    W, _ = layer.folded()
    return np.abs(layer.biases) + 2.0 * np.abs(W) @ np.abs(layer.normalizer.offset)


class SigmoidLayer:
    """``y = C f(W x + b)`` with derivative tensors up to a fixed order (original coordinates).

    ``coeff[k]`` has shape (R, m * d**k): ``C[m, r] W[r, i1] ... W[r, ik]``. ``bias_size``
    (R,) bounds the moduli of what was folded into the biases (by default ``|b|``): the
    preactivation's rounding is ``gamma * (|W| |x| + bias_size)`` (:meth:`preactivation_error`).
    """

    def __init__(self, weights: np.ndarray, biases: np.ndarray, out: np.ndarray, order: int,
                 bias_size: np.ndarray | None = None):
        self.W = np.asarray(weights, dtype=float)
        self.b = np.asarray(biases, dtype=float)
        self.C = np.atleast_2d(np.asarray(out, dtype=float))
        R, d = self.W.shape
        self.absW = np.abs(self.W)
        self.bias_size = np.abs(self.b) if bias_size is None else np.asarray(bias_size, float)

        m = self.C.shape[0]
        K = self.C.T  # (R, m)
        self.shapes, self.coeff, self.abs_coeff = [], [], []
        for k in range(order + 1):
            self.shapes.append((m,) + (d,) * k)
            flat = K.reshape(R, int(np.prod(K.shape[1:])))
            self.coeff.append(flat)
            self.abs_coeff.append(np.abs(flat))
            K = K[..., None] * self.W.reshape((R,) + (1,) * (K.ndim - 1) + (d,))

    def stacked_abs_coeff(self, first: int, count: int) -> np.ndarray:
        """``abs_coeff[first:first + count]`` side by side, (R, sum of widths); cached."""
        cache = self.__dict__.setdefault("_stacked", {})
        if (first, count) not in cache:
            cache[first, count] = np.hstack(self.abs_coeff[first:first + count])
        return cache[first, count]

    @property
    def gamma(self) -> float:
        """``rounding.layer_gamma`` of this layer (read at call time, like ``rounding.UNIT``)."""
        return rounding.layer_gamma(*self.W.shape)

    def preactivation_error(self, centre: np.ndarray) -> np.ndarray:
        """Bound (n, R) of ``|fl(W c + b) - a(c)|``, ``a`` the exact preactivation of the
        unfolded layer."""
        error = np.abs(centre) @ self.absW.T
        error += self.bias_size
        error *= self.gamma
        return error

    def preactivations(self, centre: np.ndarray, radius: np.ndarray):
        """``(a_mid, a_err, a_rad)``: the computed preactivation at the centres, its error and
        an upper bound of the true ``|W_r| rho`` (n, R) each."""
        a_mid = centre @ self.W.T
        a_mid += self.b
        a_rad = radius @ self.absW.T
        a_rad *= 1.0 + self.gamma
        return a_mid, self.preactivation_error(centre), a_rad

    def enclose(self, centre: np.ndarray, radius: np.ndarray, order: int) -> list[tuple]:
        """Enclosures of ``D^k y`` over the boxes, k = 0..order, shapes (n, m, d, ..., d)."""
        n = centre.shape[0]
        a_mid, a_err, a_rad = self.preactivations(centre, radius)
        wide = a_rad + a_err
        F = fermi_intervals(rounding.down(a_mid - wide), rounding.up(a_mid + wide), order)
        out = []
        for k in range(order + 1):
            fm, fr = F[k]
            mid = fm @ self.coeff[k]
            rad = (fr + self.gamma * np.abs(fm)) @ self.abs_coeff[k]
            rad = rounding.up(rad * (1.0 + self.gamma))
            out.append((mid.reshape((n,) + self.shapes[k]), rad.reshape((n,) + self.shapes[k])))
        return out


@dataclass(frozen=True, eq=False)
class SigmoidField:
    """A vector field ``v(x) = A (x - x*) + W^out f(W x + b)`` in original coordinates.

    A StableDS is the case ``A = 0``, ``W^out = speed_scale * readout`` and the normaliser folded
    into ``W, b``; a linear system is the case without neurons.

    Attributes
    ----------
    target : ndarray, shape (d,)
    A : ndarray, shape (d, d)
    weights : ndarray, shape (R, d)
    biases : ndarray, shape (R,)
    out : ndarray, shape (d, R)
    region : ndarray, shape (2, d), optional
    """

    target: np.ndarray
    A: np.ndarray
    weights: np.ndarray
    biases: np.ndarray
    out: np.ndarray
    region: np.ndarray | None = None
    bias_size: np.ndarray | None = None

    def __post_init__(self):
        d = np.asarray(self.target).shape[0]
        A, W = np.asarray(self.A), np.asarray(self.weights)
        if A.shape != (d, d):
            raise ValueError(f"SigmoidField.A must have shape ({d}, {d}), got {A.shape}")
        R = W.shape[0] if W.ndim == 2 else -1
        if (W.ndim != 2 or W.shape[1] != d or np.asarray(self.biases).shape != (R,)
                or np.asarray(self.out).shape != (d, R)):
            raise ValueError(f"SigmoidField needs weights (R, {d}), biases (R,), out ({d}, R); got "
                             f"{W.shape}, {np.asarray(self.biases).shape}, "
                             f"{np.asarray(self.out).shape}")
        object.__setattr__(self, "_layer", SigmoidLayer(W, self.biases, self.out, 2,
                                                        self.bias_size))

    @classmethod
    def linear(cls, A, target, region=None) -> SigmoidField:
        """``v(x) = A (x - x*)``."""
        target = np.asarray(target, dtype=float)
        d = target.shape[0]
        return cls(target, np.asarray(A, dtype=float), np.zeros((0, d)), np.zeros(0),
                   np.zeros((d, 0)), None if region is None else np.asarray(region, dtype=float))

    @classmethod
    def from_model(cls, model) -> SigmoidField:
        """The field of a :class:`~.stable_ds.StableDS` (``layer``, ``readout``,
        ``speed_scale``)."""
        if isinstance(model, SigmoidField):
            return model
        try:
            layer, readout, speed = model.layer, model.readout, float(model.speed_scale)
        except AttributeError as exc:
            raise TypeError("certify needs a sigmoid-network field: a StableDS (layer, readout, "
                            f"speed_scale) or a SigmoidField, got {type(model).__name__}") from exc
        W, b = layer.folded()
        d = layer.n_dims
        return cls(np.asarray(model.target, dtype=float), np.zeros((d, d)), W, b,
                   speed * np.asarray(readout, dtype=float), np.asarray(model.region, dtype=float),
                   folded_bias_size(layer))

    @property
    def n_dims(self) -> int:
        return int(np.asarray(self.target).shape[0])

    def velocity(self, X) -> np.ndarray:
        """``v(x)``, (n, d) -> (n, d)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        return (X - self.target) @ self.A.T + expit(X @ self.weights.T + self.biases) @ self.out.T

    def jacobian(self, X) -> np.ndarray:
        """``dv_k / dx_i`` at each point, shape (n, d, d)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        _, s = fermi_derivatives(X @ self.weights.T + self.biases, 1)
        return np.einsum("kr,nr,ri->nki", self.out, s, self.weights) + self.A[None]

    def enclose(self, centre: np.ndarray, radius: np.ndarray, order: int = 2) -> list[tuple]:
        """Enclosures of ``v`` (n, d), ``Dv`` (n, d, d) and ``D^2 v`` (n, d, d, d) over boxes."""
        parts = self._layer.enclose(centre, radius, order)
        lin_mid = (centre - self.target) @ self.A.T
        D = centre - self.target
        g = rounding.gamma(self.n_dims + 4)
        lin_rad = rounding.up((radius @ np.abs(self.A).T) * (1 + g)
                              + g * ((np.abs(D) + np.abs(centre) + np.abs(self.target))
                                     @ np.abs(self.A).T))
        out = [iadd(parts[0], (lin_mid, lin_rad))]
        if order >= 1:
            out.append(iadd(parts[1], (np.broadcast_to(self.A, parts[1][0].shape),
                                       np.zeros_like(parts[1][1]))))
        out.extend(parts[2:order + 1])
        return out


@dataclass(frozen=True, eq=False)
class SigmoidScalar:
    """A Lyapunov candidate ``L(x) = 1/2 (x - x*)^T P (x - x*) + w^T f(W x + b)``.

    Covers L_q (``P = 2 I``, no neurons), L_P (``P``) and L_ELM (``P = 0``) of the learning
    library, in original coordinates.

    Attributes
    ----------
    target : ndarray, shape (d,)
    P : ndarray, shape (d, d), symmetric
    weights : ndarray, shape (R, d)
    biases : ndarray, shape (R,)
    out : ndarray, shape (R,)
    """

    target: np.ndarray
    P: np.ndarray
    weights: np.ndarray
    biases: np.ndarray
    out: np.ndarray
    bias_size: np.ndarray | None = None

    def __post_init__(self):
        d = np.asarray(self.target).shape[0]
        W = np.asarray(self.weights)
        R = W.shape[0] if W.ndim == 2 else -1
        if (np.asarray(self.P).shape != (d, d) or W.ndim != 2 or W.shape[1] != d
                or np.asarray(self.biases).shape != (R,) or np.asarray(self.out).shape != (R,)):
            raise ValueError(f"SigmoidScalar needs P ({d}, {d}), weights (R, {d}), biases (R,), "
                             f"out (R,); got {np.asarray(self.P).shape}, {W.shape}, "
                             f"{np.asarray(self.biases).shape}, {np.asarray(self.out).shape}")
        P = np.asarray(self.P)
        if not np.allclose(P, P.T, rtol=1e-12, atol=1e-300):
            raise ValueError(f"SigmoidScalar.P must be symmetric, got {P.tolist()}")
        object.__setattr__(self, "_layer", SigmoidLayer(W, self.biases, self.out[None, :], 3,
                                                        self.bias_size))

    @classmethod
    def from_candidate(cls, candidate) -> SigmoidScalar:
        """From any candidate with ``target`` and ``sigmoid_form() -> (P, W, b, w)``."""
        if isinstance(candidate, SigmoidScalar):
            return candidate
        form = getattr(candidate, "sigmoid_form", None)
        if form is None:
            raise TypeError("the Lyapunov candidate must be a QuadraticCandidate, "
                            "MatrixCandidate, ElmCandidate or SigmoidScalar, got "
                            f"{type(candidate).__name__}")
        layer = getattr(candidate, "layer", None)
        return cls(np.asarray(candidate.target, dtype=float), *form(),
                   None if layer is None else folded_bias_size(layer))

    @property
    def n_dims(self) -> int:
        return int(np.asarray(self.target).shape[0])

    def value(self, X) -> np.ndarray:
        """``L(x)``, shape (n,)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        D = X - self.target
        return 0.5 * np.einsum("ni,ij,nj->n", D, self.P, D) + \
            expit(X @ self.weights.T + self.biases) @ self.out

    def gradient(self, X) -> np.ndarray:
        """``grad L(x)``, shape (n, d)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        _, s = fermi_derivatives(X @ self.weights.T + self.biases, 1)
        return (X - self.target) @ self.P + (s * self.out) @ self.weights

    def enclose(self, centre: np.ndarray, radius: np.ndarray, order: int = 3) -> list[tuple]:
        """Enclosures of ``L`` (n,), ``grad L`` (n, d), Hessian (n, d, d), third derivatives
        (n, d, d, d) over boxes, up to ``order``."""
        parts = [(m[:, 0], r[:, 0]) for m, r in self._layer.enclose(centre, radius, order)]
        D = centre - self.target
        PD = D @ self.P
        absP = np.abs(self.P)
        # D = fl(c - x*) is off by u |D| or less; the rest is gamma of the moduli.
        g = rounding.gamma(2 * self.n_dims + 8)
        # 1/2 (D + e)^T P (D + e) = 1/2 D^T P D + (P D)^T e + 1/2 e^T P e, |e| <= rho.
        q_mid = 0.5 * np.einsum("ni,ni->n", D, PD)
        q_rad = (np.einsum("ni,ni->n", np.abs(PD), radius)
                 + 0.5 * np.einsum("ni,ij,nj->n", radius, absP, radius)
                 + g * np.einsum("ni,ij,nj->n", np.abs(D) + radius, absP, np.abs(D) + radius))
        out = [iadd(parts[0], (q_mid, q_rad))]
        if order >= 1:
            out.append(iadd(parts[1], (PD, rounding.up(radius @ absP
                                                       + g * ((np.abs(D) + radius) @ absP)))))
        if order >= 2:
            out.append(iadd(parts[2], (np.broadcast_to(self.P, parts[2][0].shape),
                                       np.zeros_like(parts[2][1]))))
        out.extend(parts[3:order + 1])
        return out


def lie_derivative_enclosure(field: SigmoidField, lyap: SigmoidScalar, centre: np.ndarray,
                             radius: np.ndarray, order: int = 2) -> list[tuple]:
    """Enclosures of ``phi = grad L^T v`` (n,), ``grad phi`` (n, d), ``Hess phi`` (n, d, d).

    .. math::
        \\partial_i \\phi = \\sum_k \\partial_{ik} L\\, v_k + \\partial_k L\\, \\partial_i v_k,
        \\quad \\partial_{ij} \\phi = \\sum_k \\partial_{ijk} L\\, v_k + \\partial_{ik} L\\,
        \\partial_j v_k + \\partial_{jk} L\\, \\partial_i v_k + \\partial_k L\\,
        \\partial_{ij} v_k
    """
    V = field.enclose(centre, radius, min(order, 2))
    Ls = lyap.enclose(centre, radius, order + 1)
    g, v = Ls[1], V[0]
    out = [icontract("nk,nk->n", g, v)]
    if order >= 1:
        H, J = Ls[2], V[1]
        out.append(iadd(icontract("nki,nk->ni", H, v), icontract("nk,nki->ni", g, J)))
    if order >= 2:
        T, Hv = Ls[3], V[2]
        out.append(iadd(icontract("nkij,nk->nij", T, v), icontract("nki,nkj->nij", H, J),
                        icontract("nkj,nki->nij", H, J), icontract("nk,nkij->nij", g, Hv)))
    return out
