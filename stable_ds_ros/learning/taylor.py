"""Taylor models of ``phi = grad L^T v`` and of L over boxes and near x* (:mod:`.certify`).

The field and the candidate are the sigmoid forms of :mod:`.bounds`; every model has an exact
polynomial part (it keeps the cancellations between neurons that interval sums lose) and a
remainder bounded per neuron from the enclosures of the Fermi derivatives
(:func:`.bounds.fermi_intervals`), inflated by ``bounds.INFLATE`` for rounding.
"""
from __future__ import annotations

import numpy as np

from .bounds import (
    INFLATE,
    SigmoidField,
    SigmoidLayer,
    SigmoidScalar,
    fermi_derivatives,
    fermi_intervals,
)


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


def _taylor1(layer: SigmoidLayer, centre: np.ndarray, radius: np.ndarray, shift: int):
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


def _taylor2(layer: SigmoidLayer, centre: np.ndarray, radius: np.ndarray, shift: int):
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
