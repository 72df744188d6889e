"""The logistic function in numpy, exact to a few ulps (scipy's ``expit`` without scipy).

``scipy.special`` took 0.2-0.8 s to import, a quarter of ``stable-ds-learn``'s start, for this
one function. Used by the ELM (:func:`.elm.fermi`) and the certificate's enclosures
(:mod:`.bounds`), whose error allowance (:func:`.rounding.fermi_error`, 64 u) covers it.
"""
from __future__ import annotations

import numpy as np

#: Arguments below ``-LOWEST`` are evaluated at ``-LOWEST``: ``exp(LOWEST)`` stays finite, and
#: the value there, 3e-308, is the true one to within 3e-308 absolute.
LOWEST = 708.0


def expit(a) -> np.ndarray:
    """``f(a) = 1 / (1 + exp(-a))`` (the Fermi function of Eq. 3), float64.

    Four passes, in place: ``-a`` (clipped at ``LOWEST``), ``exp``, ``+ 1``, reciprocal. With
    ``e = exp(-a)``: ``fl(e)`` has a relative error of at most a few ulps (numpy's ``exp``),
    ``1 + e`` and the reciprocal round once each, so ``f`` has a relative error below about
    5 units of roundoff; ``f <= 1`` makes that an absolute error below 5 u, well inside the
    certificate's allowance (``test/unit/test_logistic.py`` measures it against an
    extended-precision reference). Its speed against scipy's ``expit`` and ``tanh``:
    ``benchmarks/activations.py``.
    """
    a = np.asarray(a, dtype=float)
    if a.ndim == 0:  # numpy returns scalars for 0-d arrays, and they take no out=
        return expit(a.reshape(1)).reshape(())
    e = np.negative(a)
    np.minimum(e, LOWEST, out=e)
    np.exp(e, out=e)
    e += 1.0
    return np.reciprocal(e, out=e)
