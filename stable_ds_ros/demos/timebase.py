"""A time base for samples whose header stamps jitter, come in bursts, repeat or run backwards.

A joint-state stream is sampled on a steady clock, but stamps taken at publish time carry the
publisher's scheduling noise (tens of milliseconds), arrive in bursts (several messages with
nearly one stamp), repeat, or even run backwards. Sorting by such stamps scrambles the samples
and differentiating across them turns stamp noise into velocity spikes. The samples' own order
(the order in the bag) is right; only their times are noisy. So when the stamps are clean
(strictly increasing, steps within half a period of the median) they are used as they are;
otherwise the time of sample ``k`` is a robust (Huber) continuous piecewise-linear fit of stamp
against sample index, split at recording gaps, and made strictly increasing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Knot spacing [s] of the piecewise-linear fit.
KNOT_SPACING = 2.0
#: A step of the stamps larger than this many seconds (and than 10 jitter scales) is a gap.
MIN_GAP = 0.5


@dataclass
class TimeBase:
    """What :func:`time_base` did, for the report.

    Attributes
    ----------
    fitted : bool
        True when the times come from the fit, False when the stamps were used as they are.
    period : float
        Sample period [s] (robust estimate).
    jitter : float
        Robust scale [s] of the stamps' deviation from a steady clock.
    backwards, repeated : int
        Stamps smaller than / equal to the one before.
    gaps : int
        Recording gaps at which the fit was split.
    max_correction : float
        Largest ``|time - stamp|`` [s].
    """

    fitted: bool
    period: float
    jitter: float
    backwards: int
    repeated: int
    gaps: int = 0
    max_correction: float = 0.0

    def describe(self) -> str:
        """One sentence on the stamps and on what was done with them."""
        facts = (f"{1.0 / self.period:.1f} Hz, stamp jitter {self.jitter * 1e3:.1f} ms, "
                 f"{self.backwards} backwards, {self.repeated} repeated")
        if not self.fitted:
            return f"time base: header stamps used as they are ({facts})"
        return (f"time base: a robust piecewise-linear fit of stamp vs sample index (knots every "
                f"{KNOT_SPACING:g} s, {self.gaps} gaps; {facts}; largest correction "
                f"{self.max_correction * 1e3:.1f} ms)")


def _period(stamps: np.ndarray) -> float:
    """Median of ``(s[k+m] - s[k]) / m`` over a lag ``m`` long enough to average the jitter out.

    The lag is half the stream (at most 4000 samples), so bursts and jitter of tens of
    milliseconds change the estimate by well under a percent.
    """
    n = stamps.size
    lag = max(1, min(n // 2, 4000))
    slopes = (stamps[lag:] - stamps[:-lag]) / lag
    slopes = slopes[slopes > 0]
    if slopes.size == 0:
        raise ValueError(f"header stamps do not advance over {n} samples: no time base")
    return float(np.median(slopes))


def _hat_basis(index: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Design matrix (N, K) of the continuous piecewise-linear functions on ``knots``."""
    basis = np.zeros((index.size, knots.size))
    if knots.size == 1:
        basis[:, 0] = 1.0
        return basis
    cell = np.clip(np.searchsorted(knots, index, side="right") - 1, 0, knots.size - 2)
    u = (index - knots[cell]) / (knots[cell + 1] - knots[cell])
    rows = np.arange(index.size)
    basis[rows, cell] = 1.0 - u
    basis[rows, cell + 1] = u
    return basis


def _huber_fit(index: np.ndarray, stamps: np.ndarray, spacing: int, scale: float) -> np.ndarray:
    """Huber-robust continuous piecewise-linear fit of ``stamps`` on ``index`` (IRLS)."""
    n_knots = max(2, int(np.ceil((index[-1] - index[0]) / spacing)) + 1)
    knots = np.linspace(index[0], index[-1], n_knots) if index[-1] > index[0] else index[:1]
    basis = _hat_basis(index.astype(float), knots.astype(float))
    # Centre the stamps on a straight line so the fit works on small numbers.
    slope = (stamps[-1] - stamps[0]) / max(index[-1] - index[0], 1)
    line = stamps[0] + slope * (index - index[0])
    y = stamps - line
    weights = np.ones_like(y)
    delta = 1.345 * max(scale, 1e-9)
    coef = np.zeros(knots.size)
    for _ in range(20):
        sw = np.sqrt(weights)
        coef_new = np.linalg.lstsq(basis * sw[:, None], y * sw, rcond=None)[0]
        residual = np.abs(y - basis @ coef_new)
        weights = np.where(residual <= delta, 1.0, delta / np.maximum(residual, 1e-15))
        if np.allclose(coef_new, coef, atol=1e-7 * max(scale, 1e-9)):
            coef = coef_new
            break
        coef = coef_new
    return line + basis @ coef


def time_base(stamps: np.ndarray) -> tuple[np.ndarray, TimeBase]:
    """Strictly increasing sample times [s] from header ``stamps`` [s] in sample order.

    Parameters
    ----------
    stamps : ndarray, shape (N,)
        Header stamps in the order the samples were recorded (not sorted).

    Returns
    -------
    times : ndarray, shape (N,)
        The stamps themselves when clean, else the robust fit (see the module docstring).
    info : TimeBase
    """
    stamps = np.asarray(stamps, dtype=float)
    if stamps.ndim != 1 or stamps.size < 2:
        raise ValueError(f"need at least 2 stamps for a time base, got {stamps.size}")
    steps = np.diff(stamps)
    period = _period(stamps)
    backwards = int(np.count_nonzero(steps < 0))
    repeated = int(np.count_nonzero(steps == 0))
    jitter = float(1.4826 * np.median(np.abs(steps - period)) / np.sqrt(2.0))
    if np.all(steps > 0) and np.max(np.abs(steps - period)) <= 0.5 * period:
        return stamps.copy(), TimeBase(False, period, jitter, backwards, repeated)
    gap = max(MIN_GAP, 10.0 * jitter + 10.0 * period)
    cuts = np.r_[0, np.flatnonzero(steps > gap) + 1, stamps.size]
    times = np.empty_like(stamps)
    spacing = max(2, int(round(KNOT_SPACING / period)))
    for a, b in zip(cuts[:-1], cuts[1:]):
        index = np.arange(a, b)
        times[a:b] = (_huber_fit(index, stamps[a:b], spacing, max(jitter, 0.05 * period))
                      if b - a > 2 else stamps[a:b])
    # Strictly increasing: every step at least half a period.
    floor = 0.5 * period * np.arange(stamps.size)
    times = np.maximum.accumulate(times - floor) + floor
    info = TimeBase(True, period, jitter, backwards, repeated, gaps=len(cuts) - 2,
                    max_correction=float(np.max(np.abs(times - stamps))))
    return times, info


__all__ = ["TimeBase", "time_base"]
