"""Extreme learning machine: fixed random input layer, Fermi activation (Eq. 3), ridge read-out
(Eq. 4).

Inputs are mapped to the unit box of Omega before the random layer (``Normalizer``), so one
weight range serves data in millimetres (LASA) and metres (iCub) alike; the mapping is part of
the layer and is saved with every model.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .logistic import expit


def _load_kernel():
    """The compiled kernel of :meth:`InputLayer.tanh_states` (``_activations.c``, built by
    setup.py where a C compiler is found) if this CPU runs it (AVX2 and FMA), else None: the
    numpy passes. ``STABLE_DS_ACTIVATIONS=numpy`` chooses the numpy passes (to compare both)."""
    if os.environ.get("STABLE_DS_ACTIVATIONS", "").lower() == "numpy":
        return None
    try:
        from . import _activations
    except ImportError:
        return None
    return _activations if _activations.available() else None


_kernel = _load_kernel()


def activation_backend() -> str:
    """``"compiled"`` or ``"numpy"``: what :meth:`InputLayer.tanh_states` runs here."""
    return "numpy" if _kernel is None else "compiled"


def fermi(a: np.ndarray) -> np.ndarray:
    """Fermi activation ``f(a) = 1 / (1 + exp(-a))`` of Eq. 3 (``f' = f (1 - f)``), float64.

    Decision (``benchmarks/activations.py``, on the preactivations of a fit): the exp-based
    :func:`.logistic.expit` at every size. ``(1 + tanh(a / 2)) / 2`` was three times faster
    where numpy vectorises float64 ``tanh`` (AVX-512), and two to three times slower where it
    does not (17-25 ns per element against 8); ``exp`` is vectorised or fast on both.
    """
    return expit(a)


def as_points(X, n_dims: int, name: str = "X") -> np.ndarray:
    """``X`` as a finite float array ``(n, n_dims)``; a single point ``(n_dims,)`` is promoted."""
    array = np.asarray(X, dtype=float)
    if array.ndim == 1 and array.shape[0] == n_dims:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != n_dims:
        raise ValueError(f"{name} must have shape (n, {n_dims}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf")
    return array


@dataclass(frozen=True)
class Normalizer:
    """Affine map of the box ``[lower, upper]`` onto ``[-1, 1]^d``:
    ``x_n = (x - offset) * scale``."""

    offset: np.ndarray
    scale: np.ndarray

    @classmethod
    def from_box(cls, region: np.ndarray) -> Normalizer:
        region = np.asarray(region, dtype=float)
        half = 0.5 * (region[1] - region[0])
        if np.any(half <= 0):
            raise ValueError(f"region must have positive extent in every dimension, got {region}")
        return cls(offset=0.5 * (region[0] + region[1]), scale=1.0 / half)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return (X - self.offset) * self.scale


class Workspace:
    """Named float32 buffers that keep their memory from one candidate draw to the next."""

    def __init__(self):
        self._buffers: dict[str, np.ndarray] = {}

    def get(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A C-contiguous float32 array of ``shape`` (contents undefined), reusing the
        memory of the last request of ``name`` when it is large enough."""
        size = int(np.prod(shape))
        buffer = self._buffers.get(name)
        if buffer is None or buffer.size < size:
            buffer = self._buffers[name] = np.empty(size, dtype=np.float32)
        return buffer[:size].reshape(shape)


#: Points per block of :class:`TanhStates`: a block of R = 100 neurons (400 kB in float32)
#: stays in the L2 cache through the matrix product, the tanh and the square.
BLOCK = 1024


#: Bound of ``|tanh_from_exp(-2 y) - tanh(y)|`` for every float32 ``y`` (see there), and of
#: the compiled kernel's tanh (``_activations.c``, same formula, its own ``exp``).
TANH_FROM_EXP_ERROR = 4.0e-7


def tanh_from_exp(minus_2y: np.ndarray) -> np.ndarray:
    """``tanh(y) = 2 / (1 + exp(-2 y)) - 1`` in place on a float32 array holding ``-2 y``.

    Four passes (``exp``, ``+ 1``, ``2 / .``, ``- 1``); on the (R, 1024) float32 blocks of a
    fit about two thirds of the time of ``np.tanh`` here (AMD EPYC, AVX2: 2.19 ns per element
    with a copy pass of about 0.3 that the fit does not have, against 2.86;
    ``benchmarks/activations.py``). Saturates without NaN for every non-NaN input, infinities
    included: ``exp`` overflows to ``inf`` for ``-2 y > 88.7`` and ``2 / inf - 1 = -1``.

    Error, with ``u = 2**-24``: take the computed ``e`` of ``exp(-2 y)`` within ``r = 8 u``
    relative (4 ulp: an assumption about numpy's float32 ``exp``; the exhaustive check below
    measures the end-to-end error on the build it runs on, not this assumption). Then
    ``2 / (1 + e)`` moves by at most ``2 e r / (1 + e)^2``. The sum and the quotient round by
    ``u`` relative each, which is ``2 u / (1 + e)`` absolute each. ``- 1`` is exact where the
    quotient is in [0.5, 2] (Sterbenz: ``e <= 3``) and rounds by half an ulp of a result below
    1, at most ``u / 2``, elsewhere. The sum, ``16 u e / (1 + e)^2 + 4 u / (1 + e)`` plus
    ``u / 2`` for ``e > 3``, is largest at ``e = 0.6``: ``6.25 u`` = 3.73e-7 absolute
    (``np.tanh``: 6e-8). The error is absolute, not relative: the ``- 1`` cancels near
    ``y = 0``, which is what a read-out of ``f = (1 + t) / 2`` sees.
    :data:`TANH_FROM_EXP_ERROR` is that bound, rounded up. ``benchmarks/activations.py
    --exhaustive`` measures every float32 argument in [-100, 100] (largest error 1.93e-7);
    ``test/unit/test_learning_units.py`` checks a dense part of that range on every run.
    Only the float32 scoring of candidates uses it. Its decisions near zero are judged again
    in float64 (:func:`.sampling._checked`). The model's ``velocity``, its ``lyapunov`` and
    the certificate use the exact functions.
    """
    with np.errstate(over="ignore"):
        np.exp(minus_2y, out=minus_2y)
    minus_2y += 1.0
    np.divide(2.0, minus_2y, out=minus_2y)
    minus_2y -= 1.0
    return minus_2y


class _ReadOuts:
    """Read-outs of ``t = tanh(a / 2)``: ``f(a) = (1 + t) / 2`` and
    ``f'(a) = f (1 - f) = (1 - t^2) / 4`` (Eq. 3), so every read-out of ``f`` or ``f'`` is a
    constant plus a product with ``t`` or ``t^2`` (:meth:`_product`), and neither is ever
    formed."""

    def _product(self, C: np.ndarray, squares: bool) -> np.ndarray:
        """``C @ t`` (or ``C @ t^2``) for ``C`` (m, R) in float32: shape (m, n)."""
        raise NotImplementedError

    def combine(self, C: np.ndarray) -> np.ndarray:
        """``C @ f(a)`` for ``C`` of shape (m, R): shape (m, n), float32."""
        C = np.asarray(C, dtype=float)
        out = self._product((0.5 * C).astype(np.float32), False)
        out += (0.5 * C.sum(axis=1)).astype(np.float32)[:, None]
        return out

    def slope_combine(self, C: np.ndarray) -> np.ndarray:
        """``C @ f'(a)`` for ``C`` of shape (m, R): shape (m, n), float32."""
        C = np.asarray(C, dtype=float)
        out = self._product((-0.25 * C).astype(np.float32), True)
        out += (0.25 * C.sum(axis=1)).astype(np.float32)[:, None]
        return out


class TanhStates(_ReadOuts):
    """``t = tanh(a / 2)`` of ``n`` points in float32, for scoring many candidates (Alg. 1, 2),
    stored in column blocks of :data:`BLOCK` points, shape ``(n_blocks, R, BLOCK)``, the last
    one padded; ``squares`` (``t^2``, same shape) for :meth:`slope_combine`."""

    def __init__(self, t: np.ndarray, n: int, squares: np.ndarray | None = None):
        self.t, self.n, self.squares = t, int(n), squares

    def _product(self, C: np.ndarray, squares: bool) -> np.ndarray:
        blocks = np.matmul(C, self.squares if squares else self.t)  # (n_blocks, m, B)
        return blocks.transpose(1, 0, 2).reshape(blocks.shape[1], -1)[:, :self.n]


#: Limits of one call of the compiled kernel (``_activations.c``): terms of a preactivation
#: (input dimension + 1; a layer with more inputs is scored by the numpy passes) and sums of
#: one read-out pass (more rows of ``C`` take several passes).
KERNEL_TERMS, KERNEL_SUMS = 16, 8


class KernelStates(_ReadOuts):
    """The read-outs of :class:`TanhStates` from the compiled kernel (``_activations.c``).

    The first read-out computes the preactivations, their tanh and the sums for its ``C`` in
    one pass and stores no state: a draw's slice is read out once per family. From the second
    on (a work set, read out at every iteration of the loop) the states ``t`` and ``t^2`` are
    stored once, as :class:`TanhStates`, and read out by matrix products. Measured on LASA
    Angle: without the stored states the work sets took 95 of the fit's 176 M states.
    ``Wz``: ``-[W b]`` (R, d + 1); ``Xb``: the points with a row of ones, in blocks of
    :data:`BLOCK` (n_blocks, d + 1, BLOCK), float32.
    """

    def __init__(self, Wz: np.ndarray, Xb: np.ndarray, n: int):
        self.Wz, self.Xb, self.n = Wz, Xb, int(n)
        self._calls, self._stored = 0, None

    def _product(self, C: np.ndarray, squares: bool) -> np.ndarray:
        self._calls += 1
        if self._stored is None and self._calls > 1:
            shape = (self.Xb.shape[0], self.Wz.shape[0], self.Xb.shape[2])
            t, q = np.empty(shape, dtype=np.float32), np.empty(shape, dtype=np.float32)
            _kernel.tanh_blocks(self.Wz, self.Xb, t, q)
            self._stored = TanhStates(t, self.n, q)
        if self._stored is not None:
            return self._stored._product(C, squares)
        out = np.empty((C.shape[0], self.Xb.shape[0] * self.Xb.shape[2]), dtype=np.float32)
        C = np.ascontiguousarray(C)
        for i in range(0, C.shape[0], KERNEL_SUMS):  # the kernel keeps its sums in registers
            _kernel.combine(self.Wz, self.Xb, C[i:i + KERNEL_SUMS], squares,
                            out[i:i + KERNEL_SUMS])
        return out[:, :self.n]


@dataclass(frozen=True)
class InputLayer:
    """The fixed random part of an ELM: ``a = W^inp x_n + b`` and ``h = f(a)`` (Eq. 3).

    Attributes
    ----------
    weights : ndarray, shape (R, d)
        ``W^inp``, acting on unit-box coordinates.
    biases : ndarray, shape (R,)
    normalizer : Normalizer
    """

    weights: np.ndarray
    biases: np.ndarray
    normalizer: Normalizer

    @property
    def n_hidden(self) -> int:
        return int(self.weights.shape[0])

    @property
    def n_dims(self) -> int:
        return int(self.weights.shape[1])

    def preactivation(self, X: np.ndarray) -> np.ndarray:
        """``W^inp x_n + b`` for ``X`` of shape (n, d); returns (n, R)."""
        return self.normalizer(X) @ self.weights.T + self.biases

    def folded(self) -> tuple[np.ndarray, np.ndarray]:
        """``(W, b)`` with the normaliser folded in: ``a = W x + b`` on original coordinates."""
        W = self.weights * self.normalizer.scale[None, :]
        return W, self.biases - W @ self.normalizer.offset

    def hidden(self, X: np.ndarray) -> np.ndarray:
        """Hidden states ``h(x)`` of Eq. 3, shape (n, R)."""
        return fermi(self.preactivation(X))

    def hidden_gradient(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hidden states and their input gradients (Eq. 15).

        Returns
        -------
        h : ndarray, shape (n, R)
        dh : ndarray, shape (n, d, R)
            ``dh[k, i, j] = f'(a_j(x_k)) W^inp_ji scale_i``, the derivative of ``h_j`` with
            respect to the original coordinate ``x_i`` (chain rule through the normaliser).
        """
        h = self.hidden(X)
        slope = h * (1.0 - h)
        dh = slope[:, None, :] * (self.weights.T * self.normalizer.scale[:, None])[None, :, :]
        return h, dh

    def tanh_states(self, X: np.ndarray, workspace: Workspace | None = None,
                    squares: bool = False) -> TanhStates | KernelStates:
        """The float32 states ``t = tanh(a / 2)`` of ``X`` (n, d) for read-outs of ``f`` and
        (if ``squares``) ``f'``.

        Where the compiled kernel runs (:func:`activation_backend`): :class:`KernelStates`,
        which form each read-out in one pass without storing ``t``. Otherwise numpy's
        :class:`TanhStates`, block by block, each block in the L2 cache (measured on a slice of
        6250 points, half the time of the same passes over the whole slice), with
        :func:`tanh_from_exp` (numpy's float32 ``exp`` is about twice as fast as its ``tanh``
        on CPUs without AVX-512). Both compute ``2 / (1 + exp(-a)) - 1`` within
        :data:`TANH_FROM_EXP_ERROR` of ``tanh(a / 2)`` for the float32 ``-a``; the
        measurements that chose the kernel are in docs/learning.md.
        ``workspace``: buffers ``"t"`` and ``"t2"``, reused from call to call (a new array of
        40 MB costs as much in page faults as the tanh).
        """
        d, n, R = self.n_dims, X.shape[0], self.n_hidden
        blocks = max(1, -(-n // BLOCK))
        W, b = self.folded()
        Wb = (-np.hstack([W, b[:, None]])).astype(np.float32)  # the product is -a = -2 (a / 2)
        padded = np.zeros((blocks * BLOCK, d), dtype=np.float32)
        padded[:n] = X
        Xb = np.empty((blocks, d + 1, BLOCK), dtype=np.float32)
        Xb[:, :d] = padded.reshape(blocks, BLOCK, d).transpose(0, 2, 1)
        Xb[:, d] = 1.0
        if _kernel is not None and d + 1 <= KERNEL_TERMS:
            return KernelStates(Wb, Xb, n)
        space = Workspace() if workspace is None else workspace
        t = space.get("t", (blocks, R, BLOCK))
        q = space.get("t2", (blocks, R, BLOCK)) if squares else None
        for k in range(blocks):
            np.matmul(Wb, Xb[k], out=t[k])
            tanh_from_exp(t[k])
            if squares:
                np.multiply(t[k], t[k], out=q[k])
        return TanhStates(t, n, q)

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {f"{prefix}weights": self.weights, f"{prefix}biases": self.biases,
                f"{prefix}offset": self.normalizer.offset, f"{prefix}scale": self.normalizer.scale}

    @classmethod
    def from_arrays(cls, arrays: dict, prefix: str) -> InputLayer:
        weights = np.asarray(arrays[f"{prefix}weights"], dtype=float)
        biases = np.asarray(arrays[f"{prefix}biases"], dtype=float)
        offset = np.asarray(arrays[f"{prefix}offset"], dtype=float)
        scale = np.asarray(arrays[f"{prefix}scale"], dtype=float)
        d = weights.shape[1] if weights.ndim == 2 else -1
        if (weights.ndim != 2 or biases.shape != (weights.shape[0],) or offset.shape != (d,)
                or scale.shape != (d,)):
            raise ValueError(f"inconsistent input layer arrays '{prefix}*': weights "
                             f"{weights.shape}, biases {biases.shape}, offset {offset.shape}, "
                             f"scale {scale.shape}")
        return cls(weights, biases, Normalizer(offset, scale))


def random_input_layer(region: np.ndarray, n_hidden: int, weight_range: float,
                       bias_range: float, rng: np.random.Generator) -> InputLayer:
    """Draw ``W^inp ~ U[-weight_range, weight_range]^{R x d}`` and
    ``b ~ U[-bias_range, bias_range]^R``.

    Parameters
    ----------
    region : ndarray, shape (2, d)
        Omega as ``[lower; upper]``; inputs are mapped from it to the unit box.
    """
    region = np.asarray(region, dtype=float)
    d = region.shape[1]
    weights = rng.uniform(-weight_range, weight_range, size=(n_hidden, d))
    biases = rng.uniform(-bias_range, bias_range, size=n_hidden)
    return InputLayer(weights, biases, Normalizer.from_box(region))


def ridge_readout(H: np.ndarray, Y: np.ndarray, ridge: float) -> np.ndarray:
    """Ridge regression read-out of Eq. 4: ``argmin_W ||W H^T - Y^T||^2 / N + ridge ||W||^2``.

    Decision: the squared error is averaged over the N samples, as Eq. 13 writes it for L_ELM,
    so that eps_RR = 1e-8 regularises the same way whether a data set has 700 or 7000 samples
    (summed over 7000 LASA samples it would be 7000 times weaker, leaving the Gram matrix
    with a condition number near 1e12 and the field far from the data hundreds of times faster
    than the demonstrations).

    Parameters
    ----------
    H : ndarray, shape (N, R)
        Hidden states of the training inputs.
    Y : ndarray, shape (N, m)
        Targets.

    Returns
    -------
    ndarray, shape (m, R)
    """
    n = H.shape[0]
    gram = H.T @ H / n
    gram[np.diag_indices_from(gram)] += ridge
    return np.linalg.solve(gram, H.T @ Y / n).T
