"""Taylor models of ``phi = grad L^T v`` and of L over boxes and near x* (:mod:`.certify`).

The field and the candidate are the sigmoid forms of :mod:`.bounds`; every model has an exact
polynomial part (it keeps the cancellations between neurons that interval sums lose) and a
remainder bounded per neuron from the enclosures of the Fermi derivatives
(:func:`.bounds.fermi_intervals`). Rounding (:mod:`.rounding`): the computed Taylor
coefficients differ from the exact ones by at most the error bounds of :func:`_taylor2`, which
go into the remainders; combining the coefficients into a bound costs ``combine_gamma`` of the
same combination on their moduli; the final bound is moved one ulp outward.
"""
from __future__ import annotations

import numpy as np

from . import rounding
from .bounds import (
    SigmoidField,
    SigmoidLayer,
    SigmoidScalar,
    fermi_derivatives,
    fermi_intervals,
    fermi_peaks_near,
)


def _quad_max(M: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Upper bound of ``e^T M e`` over ``|e_i| <= rho_i`` for each (d, d) ``M`` of (n, d, d)."""
    S = 0.5 * (M + np.swapaxes(M, 1, 2))
    diag = np.maximum(np.einsum("nii->ni", S), 0.0)
    off = np.abs(S) * (1.0 - np.eye(radius.shape[1]))[None]
    return np.einsum("ni,ni->n", diag, radius ** 2) + np.einsum("ni,nij,nj->n", radius, off,
                                                                  radius)


def _add_affine(c0, C1, e0, e1, D, right, slope, g):
    """Add the affine part of a field or gradient to its Taylor model about a box centre.

    With ``D`` the centre minus x*, the part is ``D @ right`` at the centre (``right`` is
    ``A^T`` for ``v = ... + A (x - x*)``, ``P`` for ``grad L = ... + P (x - x*)``) with Jacobian
    ``slope``; the error bounds ``e0``, ``e1`` grow by the rounding of ``D``, of the product and
    of the sum (``g`` times the moduli) and of the symmetrised ``slope``.
    """
    absr = np.abs(right)
    return (c0 + D @ right, C1 + slope[None],
            e0 + g * (np.abs(D) @ absr + np.abs(c0)), e1 + g * np.abs(slope)[None])


def _taylor2(layer: SigmoidLayer, centre: np.ndarray, radius: np.ndarray, shift: int,
             coarse: bool = False):
    """Second-order Taylor model of ``D^shift (C f(W x + b))`` over boxes (shift 0 or 1).

    Returns value (n, m), Jacobian (n, m, d), Hessian (n, m, d, d) at the centre as computed,
    the first-order remainder bound (``1/2 sum |coef| max|f^(shift+2)| (|W_r| rho)^2``), the
    second-order one (``1/6 sum |coef| max|f^(shift+3)| (|W_r| rho)^3``), both (n, m), and the
    error bounds of the computed value, Jacobian and Hessian against the exact ones (the
    preactivation's rounding through ``FERMI_SLOPE``, the evaluation error of ``f^(k)`` and
    ``gamma`` of the sums); ``m`` flattens the output and the ``shift`` indices. With
    ``coarse`` the peaks of ``f^(k)`` come from :func:`.bounds.fermi_peaks_near` (cheaper, looser).
    """
    n, d = centre.shape[0], layer.W.shape[1]
    a_mid, a_err, a_rad = layer.preactivations(centre, radius)
    values = fermi_derivatives(a_mid, shift + 2)
    wide = a_rad + a_err
    if coarse:
        peak2, peak3 = fermi_peaks_near(values[1], wide, shift + 2)
    else:
        peaks = fermi_intervals(rounding.down(a_mid - wide), rounding.up(a_mid + wide),
                                min(shift + 3, 3))
        peak2 = np.abs(peaks[shift + 2][0]) + peaks[shift + 2][1]
        if shift + 3 <= 3:
            peak3 = np.abs(peaks[shift + 3][0]) + peaks[shift + 3][1]
        else:
            peak3 = FOURTH_DERIVATIVE_MAX
    m = int(np.prod(layer.shapes[shift]))
    g = layer.gamma
    value = (values[shift] @ layer.coeff[shift]).reshape(n, m)
    jac = (values[shift + 1] @ layer.coeff[shift + 1]).reshape(n, m, d)
    hess = (values[shift + 2] @ layer.coeff[shift + 2]).reshape(n, m, d, d)
    absc = layer.abs_coeff[shift]
    grow = 1.0 + 2.0 * g
    r2 = a_rad * a_rad
    rem1 = ((peak2 * r2) @ absc).reshape(n, m) * (0.5 * grow)
    rem2 = ((peak3 * (r2 * a_rad)) @ absc).reshape(n, m) * (grow / 6.0)
    fe = rounding.FERMI_SLOPE * a_err + rounding.fermi_error()
    if coarse:  # |f^(k)| <= 1: one bound of the evaluation errors for the three orders
        fe += g
        widths = np.cumsum([layer.abs_coeff[shift + j].shape[1] for j in range(2)])
        errs = np.split((fe @ layer.stacked_abs_coeff(shift, 3)) * grow, widths, axis=1)
    else:
        errs = [((fe + g * np.abs(values[shift + j])) @ layer.abs_coeff[shift + j]) * grow
                for j in range(3)]
    return (value, jac, hess, rem1, rem2,
            (errs[0].reshape(n, m), errs[1].reshape(n, m, d), errs[2].reshape(n, m, d, d)))


def _field_models(field: SigmoidField, lyap: SigmoidScalar, centre, radius, coarse=False):
    """Taylor models of ``v`` and ``grad L`` about the box centres, affine parts added:
    ``(v0, V1, V2, rv1, rv2, errors of v)`` and the same for ``grad L``."""
    D = centre - field.target
    g = rounding.gamma(2 * centre.shape[1] + 8)
    v0, V1, V2, rv1, rv2, (e0, e1, e2) = _taylor2(field._layer, centre, radius, 0, coarse)
    v0, V1, e0, e1 = _add_affine(v0, V1, e0, e1, D, field.A.T, field.A, g)
    g0, G1, G2, rg1, rg2, (f0, f1, f2) = _taylor2(lyap._layer, centre, radius, 1, coarse)
    g0, G1, f0, f1 = _add_affine(g0, G1, f0, f1, D, lyap.P, lyap.P, g)
    return (v0, V1, V2, rv1, rv2, (e0, e1, e2)), (g0, G1, G2, rg1, rg2, (f0, f1, f2))


def _coefficient_error(errs, radius):
    """Bounds (n, m) of ``e0 + e1 rho`` and of ``e0 + e1 rho + 1/2 e2[rho, rho]``: what the
    errors of the computed coefficients add to a first- and a second-order remainder."""
    e0, e1, e2 = errs
    lin = e0 + np.einsum("nki,ni->nk", e1, radius)
    return lin, lin + 0.5 * np.einsum("nkij,ni,nj->nk", e2, radius, radius)


def _lie_bounds(g0, G1, G2, eg1, eg2, v0, V1, V2, ev1, ev2, radius):
    """``(value, first-order bound, second-order bound)`` of ``g^T v`` over the boxes from the
    Taylor models (remainders ``e*1``, ``e*2`` already hold the coefficient errors). Called on
    the moduli of the coefficients, it gives the moduli of the same computation (rounding)."""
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
    return value, first, second


def taylor_lie_upper(field: SigmoidField, lyap: SigmoidScalar, centre: np.ndarray,
                     radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Value at the centre and upper bound over the box of ``phi = grad L^T v``, shape (n,).

    Taylor models at the box centre whose polynomial parts are exact (they keep the
    cancellations between neurons that interval sums lose) and whose remainders are bounded
    per neuron: ``v = v0 + V1 e + 1/2 V2[e, e] + r_v`` and ``grad L = g0 + G1 e + 1/2 G2[e, e]
    + r_g`` (second order, remainders ~ rho^3), and the first-order models
    ``v = v0 + V1 e + r'_v`` (remainder ~ rho^2). The product ``g^T v`` is expanded and every
    term bounded over ``|e_i| <= rho_i``; the smaller of the first- and second-order bounds is
    returned (the first wins on large boxes, the second on small ones), each with its rounding
    (:mod:`.rounding`).
    """
    value, first, second = taylor_lie_bounds(field, lyap, centre, radius)
    return value, np.minimum(first, second)


def taylor_lie_bounds(field: SigmoidField, lyap: SigmoidScalar, centre: np.ndarray,
                      radius: np.ndarray, coarse: bool = False
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value at the centre and the first- and second-order upper bounds of ``phi`` over the
    boxes (:func:`taylor_lie_upper`, which takes the smaller), shape (n,) each, each rounded
    outward: a witness (:mod:`.witness`) names the one that proves its box. ``coarse``: the
    remainders from :func:`.bounds.fermi_peaks_near` (cheaper, looser)."""
    (v0, V1, V2, rv1, rv2, ev), (g0, G1, G2, rg1, rg2, eg) = _field_models(field, lyap, centre,
                                                                          radius, coarse)
    cv1, cv2 = _coefficient_error(ev, radius)
    cg1, cg2 = _coefficient_error(eg, radius)
    ev1, ev2, eg1, eg2 = rv1 + cv1, rv2 + cv2, rg1 + cg1, rg2 + cg2
    value, first, second = _lie_bounds(g0, G1, G2, eg1, eg2, v0, V1, V2, ev1, ev2, radius)
    _, mod1, mod2 = _lie_bounds(np.abs(g0), np.abs(G1), np.abs(G2), eg1, eg2, np.abs(v0),
                                np.abs(V1), np.abs(V2), ev1, ev2, radius)
    gc = rounding.combine_gamma(centre.shape[1])
    return value, rounding.up(first + gc * mod1), rounding.up(second + gc * mod2)


def affine_lyapunov_lower(lyap: SigmoidScalar, centre: np.ndarray, radius: np.ndarray,
                          coarse: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Value at the centre and lower bound over the box of L, shape (n,): second-order Taylor
    expansion at the centre with the third-order remainder bounded per neuron,
    ``|R3| <= 1/6 sum_r |w_r| max|f'''| (|W_r| rho)^3``, and the errors of the computed
    coefficients and of their combination (:mod:`.rounding`); ``coarse`` as in
    :func:`taylor_lie_bounds`."""
    layer = lyap._layer
    n, d = centre.shape
    a_mid, a_err, a_rad = layer.preactivations(centre, radius)
    f, s, s2 = fermi_derivatives(a_mid, 2)
    wide = a_rad + a_err
    if coarse:
        peak = fermi_peaks_near(s, wide, 3)[0]
    else:
        peak = fermi_intervals(rounding.down(a_mid - wide), rounding.up(a_mid + wide), 3)[3]
        peak = np.abs(peak[0]) + peak[1]
    g = layer.gamma
    D = centre - lyap.target
    DP = D @ lyap.P
    absP = np.abs(lyap.P)
    value = f @ layer.coeff[0][:, 0] + 0.5 * np.einsum("ni,ni->n", D, DP)
    grad = (s @ layer.coeff[1]).reshape(n, -1) + DP
    hess = (s2 @ layer.coeff[2]).reshape(n, d, d) + lyap.P[None]
    grow = 1.0 + 2.0 * g
    rem = (peak * a_rad ** 3) @ layer.abs_coeff[0][:, 0] / 6.0 * grow
    fe = rounding.FERMI_SLOPE * a_err + rounding.fermi_error()
    q = np.abs(D) + radius
    e0 = ((fe + g * np.abs(f)) @ layer.abs_coeff[0][:, 0]) * grow \
        + g * np.einsum("ni,ij,nj->n", q, absP, q)
    e1 = ((fe + g * np.abs(s)) @ layer.abs_coeff[1]).reshape(n, d) * grow + g * (q @ absP)
    e2 = ((fe + g * np.abs(s2)) @ layer.abs_coeff[2]).reshape(n, d, d) * grow + g * absP[None]
    err = (e0 + np.einsum("ni,ni->n", e1, radius)
           + 0.5 * np.einsum("nij,ni,nj->n", e2, radius, radius))
    lower = (value - np.einsum("ni,ni->n", np.abs(grad), radius)
             - 0.5 * _quad_max(-hess, radius) - rem - err)
    modulus = (np.abs(f) @ layer.abs_coeff[0][:, 0] + 0.5 * np.einsum("ni,ij,nj->n", q, absP, q)
               + np.einsum("ni,ni->n", np.abs(grad), radius)
               + 0.5 * _quad_max(np.abs(hess), radius) + rem + err)
    return value, rounding.down(lower - rounding.combine_gamma(d) * modulus)


#: ``max |f''''|`` of the Fermi function (0.127684 at a = +-0.8426), rounded up.
FOURTH_DERIVATIVE_MAX = 0.12769


def local_lie_model(field: SigmoidField, lyap: SigmoidScalar, scale: np.ndarray,
                    radius: float) -> dict:
    """Local model of ``phi`` on the ball ``|y| <= radius``, ``y = (x - x*) * scale``.

    For every ``t = |y| <= radius``:
    ``phi <= phi0 + slope t + y^T Q y + K t^3`` with ``Q`` the quadratic part of the
    Taylor model at x* in y coordinates (its largest eigenvalue plus ``Q_error``, the bound
    on the spectral norm of the rounding of ``Q``, bounds ``y^T Q y / t^2``) and ``K`` the
    cubic, quartic and remainder terms of :func:`taylor_lie_upper` on the box of half width
    ``radius`` divided by ``radius^3`` (each scales at least as ``t^3`` on smaller boxes).
    ``phi0`` and ``slope`` bound ``|phi(x*)|`` and ``|grad phi(x*)|`` with the errors of the
    computed coefficients. Returns ``phi0``, ``slope``, ``Q`` (d, d), ``Q_error`` and ``K``.
    """
    x = np.asarray(field.target, dtype=float)[None, :]
    half = (radius / scale)[None, :]
    (v0, V1, V2, _, ev2, (e0, e1, e2)), (g0, G1, G2, _, eg2, (f0, f1, f2)) = \
        _field_models(field, lyap, x, half)
    grow = 1.0 + rounding.combine_gamma(x.shape[1])
    av0, ag0 = np.abs(v0) + e0, np.abs(g0) + f0          # bounds of the exact coefficients
    aV1, aG1 = np.abs(V1) + e1, np.abs(G1) + f1
    aV2, aG2 = np.abs(V2) + e2, np.abs(G2) + f2
    phi0 = float(np.einsum("nk,nk->n", ag0, av0)[0]) * grow
    grad = (np.einsum("nk,nki->ni", ag0, aV1) + np.einsum("nk,nki->ni", av0, aG1))[0] * grow
    slope = float(np.linalg.norm(grad / scale)) * grow
    quad = (np.einsum("nki,nkj->nij", G1, V1)
            + 0.5 * (np.einsum("nk,nkij->nij", g0, V2) + np.einsum("nk,nkij->nij", v0, G2)))[0]
    # |exact Q - computed Q| entrywise: coefficient errors, then the rounding of the sums.
    dquad = (np.einsum("nki,nkj->nij", aG1, aV1) - np.einsum("nki,nkj->nij", np.abs(G1),
                                                               np.abs(V1))
             + 0.5 * (np.einsum("nk,nkij->nij", ag0, aV2) + np.einsum("nk,nkij->nij", av0, aG2)
                      - np.einsum("nk,nkij->nij", np.abs(g0), np.abs(V2))
                      - np.einsum("nk,nkij->nij", np.abs(v0), np.abs(G2))))[0]
    dquad = np.maximum(dquad, 0.0) * grow + (grow - 1.0) * (
        np.einsum("nki,nkj->nij", aG1, aV1)
        + 0.5 * (np.einsum("nk,nkij->nij", ag0, aV2) + np.einsum("nk,nkij->nij", av0, aG2)))[0]
    outer = np.outer(scale, scale)
    quad, dquad = quad / outer, dquad / outer
    Q = 0.5 * (quad + quad.T)
    # eigvalsh is backward stable: its eigenvalues are off by a few ulps of ||Q||.
    q_error = (float(np.sqrt(np.sum(dquad ** 2)))
               + rounding.gamma(8 * x.shape[1] ** 2) * float(np.sqrt(np.sum(Q ** 2))))
    spread_g = np.einsum("nki,ni->nk", aG1, half)
    spread_v = np.einsum("nki,ni->nk", aV1, half)
    quad_g = 0.5 * np.einsum("nkij,ni,nj->nk", aG2, half, half)
    quad_v = 0.5 * np.einsum("nkij,ni,nj->nk", aV2, half, half)
    g_abs = ag0 + spread_g + quad_g
    v_abs = av0 + spread_v + quad_v
    cubic = (np.einsum("nk,nk->n", spread_g, quad_v) + np.einsum("nk,nk->n", spread_v, quad_g)
             + np.einsum("nk,nk->n", quad_g, quad_v)
             + np.einsum("nk,nk->n", g_abs, ev2) + np.einsum("nk,nk->n", v_abs, eg2)
             + np.einsum("nk,nk->n", eg2, ev2))[0] * grow
    return {"phi0": phi0, "slope": slope, "Q": Q, "Q_error": q_error,
            "K": float(cubic) / radius ** 3 * grow}


def local_lyapunov_model(lyap: SigmoidScalar, scale: np.ndarray, radius: float) -> dict:
    """Local model of L on ``|y| <= radius``: ``L >= L0 - slope t + 1/2 y^T H y - K t^3``,
    with ``H_error`` bounding the spectral norm of the error of ``H`` (rounding)."""
    x = np.asarray(lyap.target, dtype=float)[None, :]
    half = (radius / scale)[None, :]
    layer = lyap._layer
    a_mid, a_err, a_rad = layer.preactivations(x, half)
    f, s, s2 = fermi_derivatives(a_mid, 2)
    wide = a_rad + a_err
    peak = fermi_intervals(rounding.down(a_mid - wide), rounding.up(a_mid + wide), 3)[3]
    peak = np.abs(peak[0]) + peak[1]
    d = x.shape[1]
    g = layer.gamma
    grow = 1.0 + 2.0 * g
    fe = rounding.FERMI_SLOPE * a_err + rounding.fermi_error()
    value = float((f @ layer.coeff[0][:, 0])[0])
    e0 = float((((fe + g * np.abs(f)) @ layer.abs_coeff[0][:, 0]) * grow)[0])
    grad = np.abs((s @ layer.coeff[1]).reshape(d))
    e1 = ((fe + g * np.abs(s)) @ layer.abs_coeff[1]).reshape(d) * grow
    outer = np.outer(scale, scale)
    hess = ((s2 @ layer.coeff[2]).reshape(d, d) + lyap.P) / outer
    e2 = (((fe + g * np.abs(s2)) @ layer.abs_coeff[2]).reshape(d, d) * grow
          + g * np.abs(lyap.P)) / outer
    H = 0.5 * (hess + hess.T)
    h_error = (float(np.sqrt(np.sum(e2 ** 2)))
               + rounding.gamma(8 * d ** 2) * float(np.sqrt(np.sum(H ** 2))))
    rem = float(((peak * a_rad ** 3) @ layer.abs_coeff[0][:, 0])[0]) / 6.0 * grow
    return {"L0": float(rounding.down(value - e0 - g * abs(value))),
            "slope": float(np.linalg.norm((grad + e1) / scale)) * grow,
            "H": H, "H_error": h_error, "K": rem / radius ** 3 * grow}
