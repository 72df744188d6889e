"""Floating-point error bounds of the certificate's enclosures (:mod:`.bounds`, :mod:`.taylor`).

The certificate is about the exact (real-arithmetic) field and candidate of the stored float64
parameters; its bounds are computed in float64. Decision: no directed rounding (numpy has
none); instead an a-priori error analysis, applied as inflation:

* **Sums and products** (Higham, *Accuracy and Stability of Numerical Algorithms*, Sec. 3.1):
  an expression of ``+, -, *`` whose longest chain from an input to the result has ``n``
  operations is computed with an error of at most ``gamma(n) * |e|``, ``gamma(n) =
  n u / (1 - n u)``, ``u = 2**-53``, where ``|e|`` is the same expression on the moduli of its
  inputs (every subtraction an addition). This holds in any summation order, hence for BLAS
  and einsum. ``abs``, ``max`` and ``min`` add no error.
* **The Fermi function and its derivatives** ``f^(k)``, k <= 3, at a computed preactivation
  ``a^ = fl(W x + b)`` with ``|a^ - a| <= delta``: ``|f^(k)^(a^) - f^(k)(a)| <=
  FERMI_SLOPE * delta + FERMI_ERROR``, since ``max |f^(k+1)| <= 1/4`` and ``expit`` is
  accurate to a few ulps (``f' = f (1 - f)``, ``f'' = f' (1 - 2 f)``, ``f''' = f' (1 - 6 f')``
  add a few absolute ulps each: all values are at most 1); ``FERMI_ERROR = 64 u`` is an
  allowance of several times that.
* **Folding** the normaliser into the input layer (``W scale``, ``b - W scale offset``) and
  the speed scale into the read-out adds a few relative roundings per coefficient; they are
  in the ``gamma`` of every layer (:func:`layer_gamma`).

Final bounds are moved one ulp outward (:func:`up`, :func:`down`) after the inflation.
``UNIT`` is read at call time, so a test can set it to 0 to see what a naive (unrounded)
bound would claim.
"""
from __future__ import annotations

import numpy as np

#: Unit roundoff of float64 (round to nearest).
UNIT = 2.0 ** -53

#: Bound on ``max |f^(k+1)|`` of the Fermi function for k <= 3 (1/4, 0.0962, 1/8, 0.1277).
FERMI_SLOPE = 0.25


def gamma(n: int) -> float:
    """``n u / (1 - n u)``: relative error bound of an ``n``-operation chain (Higham)."""
    nu = n * UNIT
    return nu / (1.0 - nu)


def fermi_error() -> float:
    """Absolute evaluation error allowance of ``f^(k)`` at a float argument (k <= 3)."""
    return 64.0 * UNIT + 1e-300


def layer_gamma(n_hidden: int, n_dims: int) -> float:
    """``gamma`` of one sigmoid layer's sums: ``n_hidden`` terms, each a product of up to
    ``2 + 3`` factors (read-out, speed scale, up to three input weights), the folding of the
    normaliser and the preactivation's ``n_dims + 1`` terms; generously rounded up."""
    return gamma(int(n_hidden) + 4 * int(n_dims) + 16)


def combine_gamma(n_dims: int) -> float:
    """``gamma`` of combining the Taylor coefficients of two models into a bound (products
    over ``d`` components, quadratic forms over ``d**2`` entries, and the final sum)."""
    return gamma(8 * int(n_dims) ** 2 + 64)


def up(x):
    """``x`` moved one ulp towards +inf (after its error bound has been added)."""
    return np.nextafter(x, np.inf)


def down(x):
    """``x`` moved one ulp towards -inf."""
    return np.nextafter(x, -np.inf)


def box_slack(region: np.ndarray) -> np.ndarray:
    """Per-dimension enlargement of every box of a branch and bound over ``region`` so that
    the boxes, as bounded, cover the real region despite the rounding of the initial grid and
    of each bisection's new centres: at most a few ulps of ``|x| + extent`` per bisection level,
    and a search never goes deeper than 256 levels (``tiny_half`` of :mod:`.certify`)."""
    region = np.asarray(region, dtype=float)
    return 256.0 * UNIT * (np.abs(region).max(axis=0) + (region[1] - region[0])) + 1e-300
