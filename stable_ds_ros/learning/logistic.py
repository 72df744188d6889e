"""The logistic function in numpy, exact to a few ulps (scipy's ``expit`` without scipy).

``scipy.special`` took 0.2-0.8 s to import, a quarter of ``stable-ds-learn``'s start, for this
one function. Used by the ELM (:func:`.elm.fermi`) and the certificate's enclosures
(:mod:`.bounds`), whose error allowance (:func:`.rounding.fermi_error`, 64 u) covers it.
"""
from __future__ import annotations

import numpy as np


def expit(a) -> np.ndarray:
    """``f(a) = 1 / (1 + exp(-a))`` (the Fermi function of Eq. 3), float64.

    With ``e = exp(-|a|)`` in (0, 1]: ``f = 1 / (1 + e)`` for ``a >= 0`` and ``e / (1 + e)``
    for ``a < 0``, so nothing overflows. Each of ``exp``, ``+``, ``/`` and ``*`` rounds once
    (numpy's ``exp`` is within 4 ulps), the sum ``1 + e`` is in [1, 2] and the result in
    [0, 1]: the error is below 8 units of roundoff, absolute (``test/test_logistic.py``
    measures it against an extended-precision reference).
    """
    a = np.asarray(a, dtype=float)
    e = np.exp(-np.abs(a))
    r = 1.0 / (1.0 + e)
    return np.where(a < 0, e * r, r)
