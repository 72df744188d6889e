"""The local part of the certificate's search (:mod:`.certify`): the curvature argument on the
ball around x* that the branch and bound leaves out (step 1 of :mod:`.certify`'s docstring).

The checker of a witness redoes this argument with its own code
(:func:`.witness_check.local_argument`), sharing only the Taylor models of :mod:`.taylor`.
"""
from __future__ import annotations

import numpy as np

from .bounds import SigmoidField, SigmoidScalar, lie_derivative_enclosure
from .rounding import gamma
from .taylor import local_lie_model, local_lyapunov_model


def _residual(value_upper: float, slope: float, mu: float) -> float:
    """Largest ``t >= 0`` with ``value_upper + slope t - mu/2 t^2 >= 0`` (0 if none)."""
    disc = slope ** 2 + 2.0 * mu * value_upper
    if disc < 0:
        return 0.0
    return max((slope + np.sqrt(disc)) / mu, 0.0)


def local_argument(vf: SigmoidField, lyap: SigmoidScalar, s, radius):
    """Curvature argument on the ball of ``radius`` (unit box) around x* (:mod:`.certify`, step 1).

    With ``t = |y|``: ``phi <= phi0 + slope t - (mu - K radius) t^2`` for ``t <= radius``
    (``mu = -lambda_max(Q)``), negative for ``t > residual``; likewise
    ``L >= L0 - slope t + (lambda_min(H) / 2 - K radius) t^2``.
    """
    g = gamma(16)  # the few operations of the scalar argument below
    dec = local_lie_model(vf, lyap, s, radius)
    lam = np.linalg.eigvalsh(dec["Q"]).max()
    mu_dec = -lam - dec["Q_error"] - dec["K"] * radius
    mu_dec -= g * (abs(lam) + dec["Q_error"] + dec["K"] * radius)
    res_dec = (_residual(dec["phi0"], dec["slope"], 2.0 * mu_dec) * (1 + g) if mu_dec > 0
               else np.inf)
    pos = local_lyapunov_model(lyap, s, radius)
    lam = np.linalg.eigvalsh(pos["H"]).min()
    mu_pos = 0.5 * (lam - pos["H_error"]) - pos["K"] * radius
    mu_pos -= g * (abs(lam) + pos["H_error"] + pos["K"] * radius)
    res_pos = (_residual(-pos["L0"], pos["slope"], 2.0 * mu_pos) * (1 + g) if mu_pos > 0
               else np.inf)
    return {"decrease_ok": bool(mu_dec > 0 and res_dec < radius),
            "positive_ok": bool(mu_pos > 0 and res_pos < radius),
            "mu_decrease": float(mu_dec), "mu_positive": float(mu_pos),
            "residual_decrease": float(res_dec), "residual_positive": float(res_pos)}


def local_radius(vf, lyap, s, radius, part, halvings=10):
    """Largest of ``radius, radius/2, ...`` where the ``part`` ("decrease" or "positive") of
    the local argument holds, and its outcome; the first radius if none does."""
    first = local_argument(vf, lyap, s, radius)
    local, r = first, radius
    for _ in range(halvings):
        if local[f"{part}_ok"]:
            return r, local
        r *= 0.5
        local = local_argument(vf, lyap, s, r)
    return (r, local) if local[f"{part}_ok"] else (radius, first)


def local_counterexamples(vf, lyap, target, s, radius, direct) -> list:
    """Points near x* along the worst curvature direction with L-dot >= 0 (confirmed)."""
    x = target[None, :]
    H = lie_derivative_enclosure(vf, lyap, x, np.zeros_like(x), order=2)[2][0][0]
    hm = H / np.outer(s, s)
    w, U = np.linalg.eigh(0.5 * (hm + hm.T))
    if w[-1] < 0:
        return []
    e = U[:, -1] / s
    t = radius * np.geomspace(1.0, 1e-3, 12)
    X = np.vstack([target + t[:, None] * e, target - t[:, None] * e])
    return list(X[direct(X) >= 0])
