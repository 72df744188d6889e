"""One ELM field (Eq. 3) in the form a rollout calls many times on a few points, and its
compiled RK4 integrator (``_rollout.c``) where it was built."""
from __future__ import annotations

import os

import numpy as np


def _load_rk4():
    """The compiled RK4 of :class:`TanhField` (built by setup.py where a C compiler is found),
    else None: :func:`.metrics.rollout` integrates in numpy. ``STABLE_DS_ROLLOUT=numpy``
    chooses numpy (to compare both)."""
    if os.environ.get("STABLE_DS_ROLLOUT", "").lower() == "numpy":
        return None
    try:
        from ._rollout import rk4
    except ImportError:
        return None
    return rk4


_rk4 = _load_rk4()


class TanhField:
    """``v(x) = tanh(x inner + shift) outer + offset`` for ``(n, d)`` arrays: the normaliser
    and the Fermi function of Eq. 3 folded in (``f(a) = (1 + tanh(a / 2)) / 2``), as
    :meth:`.stable_ds.StableDS.velocity_function` builds it.

    :meth:`rk4` integrates it with the compiled RK4 (the GIL released, so a rollout runs
    beside the certificate on the other core), the same step rule as
    :func:`.metrics.rollout`; None where the extension is not built.
    """

    def __init__(self, inner: np.ndarray, shift: np.ndarray, outer: np.ndarray,
                 offset: np.ndarray):
        self.inner = np.ascontiguousarray(inner, dtype=float)  # (d, R)
        self.shift = np.ascontiguousarray(shift, dtype=float)  # (R,)
        self.outer = np.ascontiguousarray(outer, dtype=float)  # (R, d)
        self.offset = np.ascontiguousarray(offset, dtype=float)  # (d,)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return np.tanh(X @ self.inner + self.shift) @ self.outer + self.offset

    def rk4(self, x0: np.ndarray, dt: np.ndarray, n_steps: int,
            max_step: np.ndarray | None) -> np.ndarray | None:
        """RK4 path ``(n_steps + 1, n, d)`` from ``x0`` (n, d) with steps ``dt`` (n,) and
        ``max_step`` (n,) or None, compiled; None where the extension is not built."""
        if _rk4 is None:
            return None
        path = np.empty((n_steps + 1,) + x0.shape)
        path[0] = x0
        _rk4(self.inner, self.shift, self.outer, self.offset, np.ascontiguousarray(dt),
             None if max_step is None else np.ascontiguousarray(max_step), path)
        return path
