"""One BLAS thread for the learning stages.

The fits multiply (R, d+1) @ (d+1, n) preactivations and (R,) @ (R, n) read-out slices; at these
sizes a second BLAS thread costs more in hand-over than it computes (docs/learning.md). Every
public fit runs under :func:`one_blas_thread`, so a staged fit (``fit_lyapunov`` then
``fit_stable_ds``) and ``learn`` compute the same floats.
"""
from __future__ import annotations

import functools

from threadpoolctl import ThreadpoolController

#: The BLAS libraries numpy loaded, found once: limiting them per fit then costs microseconds.
_BLAS = ThreadpoolController()


def one_blas_thread(function):
    """Run ``function`` with the BLAS libraries limited to one thread (restored afterwards)."""

    @functools.wraps(function)
    def limited(*args, **kwargs):
        with _BLAS.limit(limits=1, user_api="blas"):
            return function(*args, **kwargs)

    return limited
