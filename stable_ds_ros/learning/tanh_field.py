"""One ELM field (Eq. 3) in the form a rollout calls many times on a few points, and its
compiled RK4 integrator (``_rollout.c``) where it was built."""
from __future__ import annotations

import os

import numpy as np


def _load_rollout():
    """The compiled RK4 module (``_rollout.c``, built by setup.py where a C compiler is found:
    ``rk4`` for :class:`TanhField`, ``rk4_stacked`` for :class:`.tune_tasks.StackedField`),
    else None: :func:`.metrics.rollout` integrates in numpy. ``STABLE_DS_ROLLOUT=numpy``
    chooses numpy (to compare both)."""
    if os.environ.get("STABLE_DS_ROLLOUT", "").lower() == "numpy":
        return None
    try:
        from . import _rollout
    except ImportError:
        return None
    return _rollout


_compiled = _load_rollout()


def compiled_path(x0: np.ndarray, n_steps: int, call) -> np.ndarray | None:
    """The path ``(n_steps + 1, n, d)`` from ``x0`` that ``call(module, path)`` integrates
    in place with the compiled module, or None where it is not built."""
    if _compiled is None:
        return None
    path = np.empty((n_steps + 1,) + x0.shape)
    path[0] = x0
    call(_compiled, path)
    return path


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
        return compiled_path(x0, n_steps, lambda module, path: module.rk4(
            self.inner, self.shift, self.outer, self.offset, np.ascontiguousarray(dt),
            None if max_step is None else np.ascontiguousarray(max_step), path))
