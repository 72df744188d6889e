"""Interval enclosures through one sigmoid layer, for the ex-post certificate (:mod:`.certify`).

An enclosure is a pair ``(mid, rad)`` of arrays of one shape: the set ``[mid - rad, mid + rad]``
elementwise. Over a box ``{x : |x - c| <= rho}`` the preactivation ``a = W x + b`` of a neuron
is affine, so its interval ``[W c + b -+ |W| rho]`` is exact; every derivative ``f^(k)`` of the
Fermi function is bounded exactly on that interval from its values at the end points and at
its interior critical points; read-outs are sums of these with fixed coefficients.

Decision: rounding is not controlled by directed rounding; instead every radius is inflated by
``INFLATE`` times the magnitude of the sum it encloses, far above the float64 error of sums of
a few hundred terms (``R * 2**-53 ~ 1e-14`` for R = 100).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import expit

#: Relative inflation of every enclosure for float64 rounding (see module docstring).
INFLATE = 1e-12

_A2 = float(np.log(2.0 + np.sqrt(3.0)))          # zeros of f''' (extrema of f'')
_A3 = float(np.log(5.0 + 2.0 * np.sqrt(6.0)))    # zeros of f'''' besides 0 (extrema of f''')
#: Interior critical points of f^(k), k = 0..3, where the extrema of f^(k) lie.
CRITICAL = {0: (), 1: (0.0,), 2: (-_A2, _A2), 3: (-_A3, 0.0, _A3)}


def fermi_derivatives(a: np.ndarray, order: int) -> list[np.ndarray]:
    """``[f(a), f'(a), ..., f^(order)(a)]`` of ``f = expit`` (order <= 3), each shaped like ``a``.

    With ``s = f (1 - f)``: ``f' = s``, ``f'' = s (1 - 2 f)``, ``f''' = s (1 - 6 s)``.
    """
    f = expit(a)
    s = f * (1.0 - f)
    out = [f, s, s * (1.0 - 2.0 * f), s * (1.0 - 6.0 * s)]
    return out[:order + 1]


_CRITICAL_VALUES = {k: tuple(float(fermi_derivatives(np.array(c), k)[k]) for c in CRITICAL[k])
                    for k in CRITICAL}


def fermi_intervals(lo: np.ndarray, hi: np.ndarray, order: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Exact enclosures ``(mid, rad)`` of ``f^(k)`` on ``[lo, hi]`` for k = 0..order.

    ``f^(k)`` is smooth, so its extrema over an interval are at the end points or at interior
    zeros of ``f^(k+1)`` (``CRITICAL``); ``f`` itself is increasing.
    """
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
        high += INFLATE * np.abs(mid) + 1e-300
        out.append((mid, high))
    return out


def fermi_points(a: np.ndarray, order: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Enclosures of ``f^(k)(a)`` at points (zero width but for the rounding inflation)."""
    return [(v, INFLATE * np.abs(v) + 1e-300) for v in fermi_derivatives(a, order)]


def icontract(spec: str, a: tuple, b: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of ``einsum(spec, x, y)`` for all ``x in a``, ``y in b`` (midpoint-radius)."""
    am, ar = a
    bm, br = b
    mid = np.einsum(spec, am, bm)
    aa, ba = np.abs(am), np.abs(bm)
    rad = (np.einsum(spec, aa, br) + np.einsum(spec, ar, ba) + np.einsum(spec, ar, br)
           + INFLATE * np.einsum(spec, aa, ba))
    return mid, rad


def iadd(*terms: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of a sum of enclosures."""
    mid = sum(t[0] for t in terms)
    rad = sum(t[1] for t in terms) + INFLATE * np.abs(mid)
    return mid, rad


class _Layer:
    """``y = C f(W x + b)`` with derivative tensors up to a fixed order (original coordinates).

    ``coeff[k]`` has shape (R, m * d**k): ``C[m, r] W[r, i1] ... W[r, ik]``.
    """

    def __init__(self, weights: np.ndarray, biases: np.ndarray, out: np.ndarray, order: int):
        self.W = np.asarray(weights, dtype=float)
        self.b = np.asarray(biases, dtype=float)
        self.C = np.atleast_2d(np.asarray(out, dtype=float))
        R, d = self.W.shape
        m = self.C.shape[0]
        K = self.C.T  # (R, m)
        self.shapes, self.coeff, self.abs_coeff = [], [], []
        for k in range(order + 1):
            self.shapes.append((m,) + (d,) * k)
            flat = K.reshape(R, int(np.prod(K.shape[1:])))
            self.coeff.append(flat)
            self.abs_coeff.append(np.abs(flat))
            K = K[..., None] * self.W.reshape((R,) + (1,) * (K.ndim - 1) + (d,))

    def enclose(self, centre: np.ndarray, radius: np.ndarray, order: int) -> list[tuple]:
        """Enclosures of ``D^k y`` over the boxes, k = 0..order, shapes (n, m, d, ..., d)."""
        n = centre.shape[0]
        a_mid = centre @ self.W.T + self.b
        a_rad = radius @ np.abs(self.W).T + INFLATE * (np.abs(centre) @ np.abs(self.W).T
                                                       + np.abs(self.b))
        if np.any(radius):
            F = fermi_intervals(a_mid - a_rad, a_mid + a_rad, order)
        else:
            F = fermi_points(a_mid, order)
        out = []
        for k in range(order + 1):
            fm, fr = F[k]
            mid = fm @ self.coeff[k]
            fr += INFLATE * np.abs(fm)
            rad = fr @ self.abs_coeff[k]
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
        object.__setattr__(self, "_layer", _Layer(W, self.biases, self.out, 2))

    @classmethod
    def linear(cls, A, target, region=None) -> "SigmoidField":
        """``v(x) = A (x - x*)``."""
        target = np.asarray(target, dtype=float)
        d = target.shape[0]
        return cls(target, np.asarray(A, dtype=float), np.zeros((0, d)), np.zeros(0),
                   np.zeros((d, 0)), None if region is None else np.asarray(region, dtype=float))

    @classmethod
    def from_model(cls, model) -> "SigmoidField":
        """The field of a :class:`~.stable_ds.StableDS` (``layer``, ``readout``, ``speed_scale``)."""
        if isinstance(model, SigmoidField):
            return model
        try:
            layer, readout, speed = model.layer, model.readout, float(model.speed_scale)
        except AttributeError as exc:
            raise TypeError("certify needs a sigmoid-network field: a StableDS (layer, readout, "
                            f"speed_scale) or a SigmoidField, got {type(model).__name__}") from exc
        W = layer.weights * layer.normalizer.scale[None, :]
        b = layer.biases - W @ layer.normalizer.offset
        d = layer.n_dims
        return cls(np.asarray(model.target, dtype=float), np.zeros((d, d)), W, b,
                   speed * np.asarray(readout, dtype=float), np.asarray(model.region, dtype=float))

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
        lin_rad = radius @ np.abs(self.A).T + INFLATE * (np.abs(centre - self.target)
                                                        @ np.abs(self.A).T)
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
        object.__setattr__(self, "_layer", _Layer(W, self.biases, self.out[None, :], 3))

    @classmethod
    def from_candidate(cls, candidate) -> "SigmoidScalar":
        """From a QuadraticCandidate, MatrixCandidate or ElmCandidate (by ``kind``)."""
        if isinstance(candidate, SigmoidScalar):
            return candidate
        kind = getattr(candidate, "kind", None)
        target = np.asarray(getattr(candidate, "target", None), dtype=float)
        d = target.shape[0] if target.ndim == 1 else 0
        empty = (np.zeros((0, d)), np.zeros(0), np.zeros(0))
        if kind == "quadratic":
            return cls(target, 2.0 * np.eye(d), *empty)
        if kind == "matrix":
            P = np.asarray(candidate.P, dtype=float)
            return cls(target, 0.5 * (P + P.T), *empty)
        if kind == "elm":
            layer = candidate.layer
            W = layer.weights * layer.normalizer.scale[None, :]
            b = layer.biases - W @ layer.normalizer.offset
            return cls(target, np.zeros((d, d)), W, b, np.asarray(candidate.readout, dtype=float))
        raise TypeError("the Lyapunov candidate must be a QuadraticCandidate, MatrixCandidate, "
                        f"ElmCandidate or SigmoidScalar, got {type(candidate).__name__}")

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
        # 1/2 (D + e)^T P (D + e) = 1/2 D^T P D + (P D)^T e + 1/2 e^T P e, |e| <= rho.
        q_mid = 0.5 * np.einsum("ni,ni->n", D, PD)
        q_rad = (np.einsum("ni,ni->n", np.abs(PD), radius)
                 + 0.5 * np.einsum("ni,ij,nj->n", radius, absP, radius)
                 + INFLATE * np.einsum("ni,ij,nj->n", np.abs(D), absP, np.abs(D)))
        out = [iadd(parts[0], (q_mid, q_rad))]
        if order >= 1:
            out.append(iadd(parts[1], (PD, radius @ absP + INFLATE * (np.abs(D) @ absP))))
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


def _quad_max(M: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Upper bound of ``e^T M e`` over ``|e_i| <= rho_i`` for each (d, d) ``M`` of (n, d, d)."""
    S = 0.5 * (M + np.swapaxes(M, 1, 2))
    diag = np.maximum(np.einsum("nii->ni", S), 0.0)
    off = np.abs(S) * (1.0 - np.eye(radius.shape[1]))[None]
    return np.einsum("ni,ni->n", diag, radius ** 2) + np.einsum("ni,nij,nj->n", radius, off,
                                                                  radius)


def _add_affine(c0, C1, spread, D, right, slope):
    """Add the affine part of a field or gradient to its Taylor model about a box centre.

    With ``D`` the centre minus x*, the part is ``D @ right`` at the centre (``right`` is
    ``A^T`` for ``v = ... + A (x - x*)``, ``P`` for ``grad L = ... + P (x - x*)``) with Jacobian
    ``slope``; ``spread`` (a bound on the model's size) grows by ``|D| @ |right|``.
    """
    return c0 + D @ right, C1 + slope[None], spread + np.abs(D) @ np.abs(right)


def _taylor1(layer: _Layer, centre: np.ndarray, radius: np.ndarray, shift: int):
    """First-order Taylor model of ``y^(shift) = D^shift (C f(W x + b))`` over boxes.

    Returns the value and Jacobian at the centre, exact up to rounding, shapes
    (n, m, d^shift) and (n, m, d^shift, d), the remainder bound (n, m, d^shift) of
    ``|y(c + e) - y(c) - J e| <= 1/2 sum_r |C_r W_r^shift| max|f^(shift+2)| (|W_r| rho)^2``,
    and the magnitude of the summed terms (for the rounding inflation).
    """
    n = centre.shape[0]
    a_mid = centre @ layer.W.T + layer.b
    a_rad = radius @ np.abs(layer.W).T
    values = fermi_derivatives(a_mid, shift + 1)
    order = shift + 2
    lo, hi = a_mid - a_rad, a_mid + a_rad
    peak = fermi_intervals(lo, hi, order)[order]
    peak = np.abs(peak[0]) + peak[1]
    m = layer.shapes[shift]
    value = (values[shift] @ layer.coeff[shift]).reshape((n,) + m)
    jac = (values[shift + 1] @ layer.coeff[shift + 1]).reshape((n,) + m + (layer.W.shape[1],))
    rem = ((0.5 * peak * a_rad ** 2) @ layer.abs_coeff[shift]).reshape((n,) + m)
    size = (np.abs(values[shift]) @ layer.abs_coeff[shift]).reshape((n,) + m)
    return value, jac, rem, size


def affine_lie_upper(field: SigmoidField, lyap: SigmoidScalar, centre: np.ndarray,
                     radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Value at the centre and upper bound over the box of ``phi = grad L^T v``, shape (n,).

    First-order Taylor models (affine part exact, quadratic remainder bounded per neuron) of
    ``v = v0 + V1 e + ev`` and ``grad L = g0 + G1 e + eg``; then

    .. math::
        \\phi \\le g_0^T v_0 + |V_1^T g_0 + G_1^T v_0|^T \\rho + \\max_e e^T G_1^T V_1 e
        + \\sum_k (|g_{0k}| + |G_{1k}| \\rho) \\bar e_{v,k}
        + (|v_{0k}| + |V_{1k}| \\rho) \\bar e_{g,k} + \\bar e_{g,k} \\bar e_{v,k}

    The affine parts keep the cancellations between neurons that interval sums lose, so the
    bound tightens quadratically with the box at a small constant.
    """
    v0, V1, ev, sv = _taylor1(field._layer, centre, radius, 0)
    D = centre - field.target
    v0, V1, sv = _add_affine(v0, V1, sv, D, field.A.T, field.A)
    g0, G1, eg, sg = _taylor1(lyap._layer, centre, radius, 1)
    g0, G1, eg, sg = g0[:, 0], G1[:, 0], eg[:, 0], sg[:, 0]
    g0, G1, sg = _add_affine(g0, G1, sg, D, lyap.P, lyap.P)
    value = np.einsum("nk,nk->n", g0, v0)
    grad = np.einsum("nk,nki->ni", g0, V1) + np.einsum("nk,nki->ni", v0, G1)
    spread_g = np.einsum("nki,ni->nk", np.abs(G1), radius)
    spread_v = np.einsum("nki,ni->nk", np.abs(V1), radius)
    upper = (value + np.einsum("ni,ni->n", np.abs(grad), radius)
             + _quad_max(np.einsum("nki,nkj->nij", G1, V1), radius)
             + np.einsum("nk,nk->n", np.abs(g0) + spread_g, ev)
             + np.einsum("nk,nk->n", np.abs(v0) + spread_v, eg)
             + np.einsum("nk,nk->n", eg, ev))
    rounding = INFLATE * np.einsum("nk,nk->n", np.abs(g0) + sg + spread_g + eg,
                                   np.abs(v0) + sv + spread_v + ev)
    return value, upper + rounding


def affine_lyapunov_lower(lyap: SigmoidScalar, centre: np.ndarray,
                          radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Value at the centre and lower bound over the box of L, shape (n,): second-order Taylor
    expansion at the centre with the third-order remainder bounded per neuron,
    ``|R3| <= 1/6 sum_r |w_r| max|f'''| (|W_r| rho)^3``."""
    layer = lyap._layer
    n = centre.shape[0]
    a_mid = centre @ layer.W.T + layer.b
    a_rad = radius @ np.abs(layer.W).T
    f, s, s2 = fermi_derivatives(a_mid, 2)
    peak = fermi_intervals(a_mid - a_rad, a_mid + a_rad, 3)[3]
    peak = np.abs(peak[0]) + peak[1]
    D = centre - lyap.target
    DP = D @ lyap.P
    value = f @ layer.coeff[0][:, 0] + 0.5 * np.einsum("ni,ni->n", D, DP)
    grad = (s @ layer.coeff[1]).reshape(n, -1) + DP
    d = centre.shape[1]
    hess = (s2 @ layer.coeff[2]).reshape(n, d, d) + lyap.P[None]
    rem = (peak * a_rad ** 3) @ layer.abs_coeff[0][:, 0] / 6.0
    lower = (value - np.einsum("ni,ni->n", np.abs(grad), radius)
             - 0.5 * _quad_max(-hess, radius) - rem)
    rounding = INFLATE * (np.abs(f) @ layer.abs_coeff[0][:, 0]
                          + 0.5 * np.einsum("ni,ij,nj->n", np.abs(D), np.abs(lyap.P), np.abs(D))
                          + np.einsum("ni,ni->n", np.abs(grad), radius))
    return value, lower - rounding


#: ``max |f''''|`` of the Fermi function (0.127684 at a = +-0.8426), rounded up.
FOURTH_DERIVATIVE_MAX = 0.12769


def _taylor2(layer: _Layer, centre: np.ndarray, radius: np.ndarray, shift: int):
    """Second-order Taylor model of ``D^shift (C f(W x + b))`` over boxes (shift 0 or 1).

    Returns value (n, m), Jacobian (n, m, d), Hessian (n, m, d, d) at the centre, the
    first-order remainder bound (``1/2 sum |coef| max|f^(shift+2)| (|W_r| rho)^2``), the
    second-order one (``1/6 sum |coef| max|f^(shift+3)| (|W_r| rho)^3``), both (n, m), and the
    magnitude of the summed terms; ``m`` flattens the output and the ``shift`` indices.
    """
    n, d = centre.shape[0], layer.W.shape[1]
    a_mid = centre @ layer.W.T + layer.b
    a_rad = radius @ np.abs(layer.W).T
    values = fermi_derivatives(a_mid, shift + 2)
    peaks = fermi_intervals(a_mid - a_rad, a_mid + a_rad, min(shift + 3, 3))
    peak2 = np.abs(peaks[shift + 2][0]) + peaks[shift + 2][1]
    if shift + 3 <= 3:
        peak3 = np.abs(peaks[shift + 3][0]) + peaks[shift + 3][1]
    else:
        peak3 = FOURTH_DERIVATIVE_MAX
    m = int(np.prod(layer.shapes[shift]))
    value = (values[shift] @ layer.coeff[shift]).reshape(n, m)
    jac = (values[shift + 1] @ layer.coeff[shift + 1]).reshape(n, m, d)
    hess = (values[shift + 2] @ layer.coeff[shift + 2]).reshape(n, m, d, d)
    absc = layer.abs_coeff[shift]
    rem1 = ((0.5 * peak2 * a_rad ** 2) @ absc).reshape(n, m)
    rem2 = ((peak3 * a_rad ** 3 / 6.0) @ absc).reshape(n, m)
    size = (np.abs(values[shift]) @ absc).reshape(n, m)
    return value, jac, hess, rem1, rem2, size


def taylor_lie_upper(field: SigmoidField, lyap: SigmoidScalar, centre: np.ndarray,
                     radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Value at the centre and upper bound over the box of ``phi = grad L^T v``, shape (n,).

    Taylor models at the box centre whose polynomial parts are exact (they keep the
    cancellations between neurons that interval sums lose) and whose remainders are bounded
    per neuron: ``v = v0 + V1 e + 1/2 V2[e, e] + r_v`` and ``grad L = g0 + G1 e + 1/2 G2[e, e]
    + r_g`` (second order, remainders ~ rho^3), and the first-order models
    ``v = v0 + V1 e + r'_v`` (remainder ~ rho^2). The product ``g^T v`` is expanded and every
    term bounded over ``|e_i| <= rho_i``; the smaller of the first- and second-order bounds is
    returned (the first wins on large boxes, the second on small ones).
    """
    v0, V1, V2, ev1, ev2, sv = _taylor2(field._layer, centre, radius, 0)
    D = centre - field.target
    v0, V1, sv = _add_affine(v0, V1, sv, D, field.A.T, field.A)
    g0, G1, G2, eg1, eg2, sg = _taylor2(lyap._layer, centre, radius, 1)
    g0, G1, sg = _add_affine(g0, G1, sg, D, lyap.P, lyap.P)
    value = np.einsum("nk,nk->n", g0, v0)
    grad = np.einsum("nk,nki->ni", g0, V1) + np.einsum("nk,nki->ni", v0, G1)
    linear = np.einsum("ni,ni->n", np.abs(grad), radius)
    spread_g = np.einsum("nki,ni->nk", np.abs(G1), radius)
    spread_v = np.einsum("nki,ni->nk", np.abs(V1), radius)
    quad_g = 0.5 * np.einsum("nkij,ni,nj->nk", np.abs(G2), radius, radius)
    quad_v = 0.5 * np.einsum("nkij,ni,nj->nk", np.abs(V2), radius, radius)
    cross = np.einsum("nki,nkj->nij", G1, V1)
    first = (value + linear + _quad_max(cross, radius)
             + np.einsum("nk,nk->n", np.abs(g0) + spread_g, ev1)
             + np.einsum("nk,nk->n", np.abs(v0) + spread_v, eg1)
             + np.einsum("nk,nk->n", eg1, ev1))
    # Second order: the quadratic form collects G1^T V1 + 1/2 g0.V2 + 1/2 v0.G2.
    quad = cross + 0.5 * (np.einsum("nk,nkij->nij", g0, V2) + np.einsum("nk,nkij->nij", v0, G2))
    cubic = np.einsum("nk,nk->n", spread_g, quad_v) + np.einsum("nk,nk->n", spread_v, quad_g)
    quartic = np.einsum("nk,nk->n", quad_g, quad_v)
    g_abs = np.abs(g0) + spread_g + quad_g
    v_abs = np.abs(v0) + spread_v + quad_v
    second = (value + linear + _quad_max(quad, radius) + cubic + quartic
              + np.einsum("nk,nk->n", g_abs, ev2) + np.einsum("nk,nk->n", v_abs, eg2)
              + np.einsum("nk,nk->n", eg2, ev2))
    rounding = INFLATE * np.einsum("nk,nk->n", g_abs + sg + eg1, v_abs + sv + ev1)
    return value, np.minimum(first, second) + rounding


def local_lie_model(field: SigmoidField, lyap: SigmoidScalar, scale: np.ndarray,
                    radius: float) -> dict:
    """Local model of ``phi`` on the ball ``|y| <= radius``, ``y = (x - x*) * scale``.

    For every ``t = |y| <= radius``:
    ``phi <= phi0 + slope t + y^T Q y + K t^3`` with ``Q`` the quadratic part of the
    Taylor model at x* in y coordinates (its largest eigenvalue bounds ``y^T Q y``) and ``K``
    the cubic, quartic and remainder terms of :func:`taylor_lie_upper` on the box of half
    width ``radius`` divided by ``radius^3`` (each scales at least as ``t^3`` on smaller
    boxes). Returns ``phi0`` (upper bound), ``slope``, ``Q`` (d, d) and ``K``.
    """
    x = np.asarray(field.target, dtype=float)[None, :]
    half = (radius / scale)[None, :]
    v0, V1, V2, _, ev2, sv = _taylor2(field._layer, x, half, 0)
    g0, G1, G2, _, eg2, sg = _taylor2(lyap._layer, x, half, 1)
    V1 = V1 + field.A[None]
    G1 = G1 + lyap.P[None]
    value = float(np.einsum("nk,nk->n", g0, v0)[0])
    grad = (np.einsum("nk,nki->ni", g0, V1) + np.einsum("nk,nki->ni", v0, G1))[0] / scale
    quad = (np.einsum("nki,nkj->nij", G1, V1)
            + 0.5 * (np.einsum("nk,nkij->nij", g0, V2) + np.einsum("nk,nkij->nij", v0, G2)))[0]
    quad = quad / np.outer(scale, scale)
    spread_g = np.einsum("nki,ni->nk", np.abs(G1), half)
    spread_v = np.einsum("nki,ni->nk", np.abs(V1), half)
    quad_g = 0.5 * np.einsum("nkij,ni,nj->nk", np.abs(G2), half, half)
    quad_v = 0.5 * np.einsum("nkij,ni,nj->nk", np.abs(V2), half, half)
    g_abs = np.abs(g0) + spread_g + quad_g
    v_abs = np.abs(v0) + spread_v + quad_v
    cubic = (np.einsum("nk,nk->n", spread_g, quad_v) + np.einsum("nk,nk->n", spread_v, quad_g)
             + np.einsum("nk,nk->n", quad_g, quad_v)
             + np.einsum("nk,nk->n", g_abs, ev2) + np.einsum("nk,nk->n", v_abs, eg2)
             + np.einsum("nk,nk->n", eg2, ev2))[0]
    rounding = INFLATE * float(np.einsum("nk,nk->n", g_abs + sg, v_abs + sv)[0])
    grad_rounding = INFLATE * (np.einsum("k,ki->i", (np.abs(g0) + sg)[0], np.abs(V1[0]))
                               + np.einsum("k,ki->i", (np.abs(v0) + sv)[0], np.abs(G1[0])))
    slope = float(np.linalg.norm(np.abs(grad) + grad_rounding / scale))
    # g0 and v0 carry errors of at most INFLATE * sg and INFLATE * sv; both nearly vanish at x*.
    point_rounding = float(np.einsum("nk,nk->n", np.abs(g0) + INFLATE * sg,
                                     np.abs(v0) + INFLATE * sv)[0]
                           - np.einsum("nk,nk->n", np.abs(g0), np.abs(v0))[0])
    return {"phi0": abs(value) + point_rounding, "slope": slope, "Q": 0.5 * (quad + quad.T),
            "K": float(cubic) / radius ** 3 + rounding / radius ** 2}


def local_lyapunov_model(lyap: SigmoidScalar, scale: np.ndarray, radius: float) -> dict:
    """Local model of L on ``|y| <= radius``: ``L >= L0 - slope t + 1/2 y^T H y - K t^3``."""
    x = np.asarray(lyap.target, dtype=float)[None, :]
    half = (radius / scale)[None, :]
    layer = lyap._layer
    a_mid = x @ layer.W.T + layer.b
    a_rad = half @ np.abs(layer.W).T
    f, s, s2 = fermi_derivatives(a_mid, 2)
    peak = fermi_intervals(a_mid - a_rad, a_mid + a_rad, 3)[3]
    peak = np.abs(peak[0]) + peak[1]
    d = x.shape[1]
    value = float((f @ layer.coeff[0][:, 0])[0])
    grad = (s @ layer.coeff[1]).reshape(d) / scale
    hess = ((s2 @ layer.coeff[2]).reshape(d, d) + lyap.P) / np.outer(scale, scale)
    rem = float(((peak * a_rad ** 3) @ layer.abs_coeff[0][:, 0])[0]) / 6.0
    size = float((np.abs(f) @ layer.abs_coeff[0][:, 0])[0])
    return {"L0": value - INFLATE * size - 1e-300,
            "slope": float(np.linalg.norm(grad)) + INFLATE * float(
                (np.abs(s) @ layer.abs_coeff[1]).sum()),
            "H": 0.5 * (hess + hess.T), "K": rem / radius ** 3}
