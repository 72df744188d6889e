"""Uniform resampling and smoothed differentiation of recorded positions."""
from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter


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
    smoothed = savgol_filter(positions, length, order, axis=0, mode="interp")
    velocities = savgol_filter(positions, length, order, deriv=1, delta=1.0 / rate, axis=0,
                               mode="interp")
    return smoothed, velocities
