"""Uniform resampling and smoothed differentiation of recorded positions.

The Savitzky-Golay filter is computed here in numpy (:func:`savgol`): it is one small
least-squares problem per window length, and importing ``scipy.signal`` for it took 0.5-0.9 s,
more than half of ``stable-ds-learn``'s imports. ``test/unit/test_filtering.py`` checks it against
``scipy.signal.savgol_filter`` (``mode="interp"``).
"""
from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


def uniform_rate(times: np.ndarray) -> float:
    """The recording rate [Hz]: inverse of the median sample interval of ``times`` (N,)."""
    steps = np.diff(times)
    if steps.size == 0:
        raise ValueError("at least 2 samples are needed to tell the sampling rate")
    return float(1.0 / np.median(steps))


def resample(times: np.ndarray, positions: np.ndarray, rate: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of ``positions`` (N, d) onto a grid of ``rate`` Hz from ``times[0]``.

    Returns
    -------
    grid : ndarray, shape (M,)
    values : ndarray, shape (M, d)
    """
    if not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"rate must be a positive number of Hz, got {rate!r}")
    n = int(np.floor((times[-1] - times[0]) * rate + 1e-9)) + 1
    grid = times[0] + np.arange(n) / rate
    values = np.column_stack([np.interp(grid, times, positions[:, j])
                              for j in range(positions.shape[1])])
    return grid, values


def smooth_and_differentiate(positions: np.ndarray, rate: float, window: float = 0.11,
                             order: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Savitzky-Golay smoothing and first derivative of uniformly sampled ``positions``.

    A least-squares polynomial of degree ``order`` is fitted to every window of ``window``
    seconds (rounded to an odd number of samples, at least ``order + 2``); its value and slope
    at the window centre give the smoothed position and the velocity. Edges use the polynomial
    fitted to the first and last window (``mode="interp"``).

    Parameters
    ----------
    positions : ndarray, shape (M, d)
    rate : float
        Sampling rate [Hz].
    window : float
        Filter window [s].
    order : int
        Polynomial degree.

    Returns
    -------
    smoothed : ndarray, shape (M, d)
    velocities : ndarray, shape (M, d)
        Per second.
    """
    m = positions.shape[0]
    length = max(int(round(window * rate)) | 1, order + 2 | 1)
    if length > m:
        length = m if m % 2 else m - 1
    if length <= order:
        return positions.copy(), np.gradient(positions, 1.0 / rate, axis=0)
    return savgol(positions, length, order), savgol(positions, length, order, deriv=1,
                                                    delta=1.0 / rate)


def savgol_rows(length: int, order: int, deriv: int = 0) -> np.ndarray:
    """Weights ``(length, length)``: row ``i`` applied to a window of ``length`` samples gives
    the ``deriv``-th derivative (per sample) at the window's sample ``i`` of the least-squares
    polynomial of degree ``order`` through the window."""
    half = max((length - 1) / 2.0, 1.0)
    t = (np.arange(length, dtype=float) - (length - 1) / 2.0) / half  # in [-1, 1]: conditioned
    vander = t[:, None] ** np.arange(order + 1)               # (length, order + 1)
    coeffs = np.linalg.pinv(vander)                           # polynomial coefficients
    powers = np.arange(order + 1)
    # d^k/dt^k t^p = p!/(p-k)! t^(p-k) for p >= k, else 0
    factor = np.ones(order + 1)
    for j in range(deriv):
        factor *= np.maximum(powers - j, 0)
    rows = factor * t[:, None] ** np.maximum(powers - deriv, 0)
    return (rows @ coeffs) / half ** deriv


def savgol(values: np.ndarray, length: int, order: int, deriv: int = 0,
           delta: float = 1.0) -> np.ndarray:
    """Savitzky-Golay filter along axis 0 of ``values`` (M, d), as ``scipy.signal.savgol_filter(
    values, length, order, deriv, delta, axis=0, mode="interp")``.

    Interior samples take the centre row of :func:`savgol_rows` over the window centred on
    them; the first and last ``length // 2`` samples take the other rows over the first and
    last window (the polynomial fitted to the edge window, evaluated at the edge samples).

    Parameters
    ----------
    values : ndarray, shape (M, d)
    length : int
        Odd window length, ``order < length <= M``.
    order : int
    deriv : int
        Derivative order (0: smoothing).
    delta : float
        Sample spacing; the derivative is divided by ``delta ** deriv``.

    Returns
    -------
    ndarray, shape (M, d)
    """
    values = np.asarray(values, dtype=float)
    if values.ndim != 2:
        raise ValueError(f"values must have shape (M, d), got {values.shape}")
    m = values.shape[0]
    if length % 2 != 1 or not order < length <= m:
        raise ValueError(f"length must be odd with order < length <= M = {m}, got length "
                         f"{length}, order {order}")
    rows = savgol_rows(length, order, deriv) / delta ** deriv
    half = length // 2
    out = np.empty_like(values)
    windows = sliding_window_view(values, length, axis=0)    # (M - length + 1, d, length)
    out[half:m - half] = windows @ rows[half]
    out[:half] = rows[:half] @ values[:length]
    out[m - half:] = rows[half + 1:] @ values[m - length:]
    return out
