"""One demonstrated movement: sampled positions, times and velocities (Sec. II-A, data set D)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


def _finite_array(name: str, value, ndim: int) -> np.ndarray:
    """Return ``value`` as a float array of ``ndim`` dimensions, or raise naming ``name``."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be numeric, got {type(value).__name__}") from exc
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise ValueError(f"{name} contains {bad} NaN or inf value(s)")
    return array


def estimate_velocities(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Second-order finite differences of ``positions`` over (possibly uneven) ``times``.

    Parameters
    ----------
    times : ndarray, shape (N,)
    positions : ndarray, shape (N, d)

    Returns
    -------
    ndarray, shape (N, d)
        Central differences inside, one-sided at both ends (``numpy.gradient``, edge order 1).
    """
    return np.gradient(positions, times, axis=0, edge_order=1)


@dataclass(frozen=True)
class Demonstration:
    """A demonstrated trajectory ``x(k), v(k)`` sampled at ``times``.

    Parameters
    ----------
    times : array_like, shape (N,)
        Strictly increasing sample times [s].
    positions : array_like, shape (N, d)
        Positions ``x(k)``.
    velocities : array_like, shape (N, d), optional
        Velocities ``v(k)``; estimated by finite differences when omitted.

    Raises
    ------
    ValueError
        Wrong shapes, fewer than 2 samples, NaN or inf, times not strictly increasing.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self):
        times = _finite_array("times", self.times, 1)
        positions = _finite_array("positions", self.positions, 2)
        if positions.shape[0] != times.shape[0]:
            raise ValueError(
                f"positions must have one row per time: {times.shape[0]} times, "
                f"positions of shape {positions.shape}")
        if times.shape[0] < 2:
            raise ValueError(f"a demonstration needs at least 2 samples, got {times.shape[0]}")
        if positions.shape[1] < 1:
            raise ValueError(f"positions must have at least one column, got shape "
                             f"{positions.shape}")
        steps = np.diff(times)
        if np.any(steps <= 0):
            k = int(np.argmax(steps <= 0))
            raise ValueError(
                f"times must be strictly increasing: times[{k}]={times[k]!r} >= "
                f"times[{k + 1}]={times[k + 1]!r}")
        if self.velocities is None:
            velocities = estimate_velocities(times, positions)
        else:
            velocities = _finite_array("velocities", self.velocities, 2)
            if velocities.shape != positions.shape:
                raise ValueError(
                    f"velocities must have the shape of positions {positions.shape}, "
                    f"got {velocities.shape}")
        for name, array in (("times", times), ("positions", positions), ("velocities", velocities)):
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def n_samples(self) -> int:
        return int(self.times.shape[0])

    @property
    def n_dims(self) -> int:
        return int(self.positions.shape[1])

    @property
    def length(self) -> float:
        """Arc length of the demonstrated path."""
        return float(np.sum(np.linalg.norm(np.diff(self.positions, axis=0), axis=1)))


def check_demonstrations(demos: Sequence[Demonstration]) -> list[Demonstration]:
    """Validate a non-empty list of demonstrations of one dimension; return it as a list."""
    if isinstance(demos, Demonstration):
        demos = [demos]
    demos = list(demos)
    if not demos:
        raise ValueError("demos is empty: at least one Demonstration is needed")
    for i, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise TypeError(f"demos[{i}] must be a Demonstration, got {type(demo).__name__}")
    dims = {demo.n_dims for demo in demos}
    if len(dims) > 1:
        raise ValueError(
            f"demonstrations have different dimensions: {[d.n_dims for d in demos]}")
    return demos


def mean_duration(demos: Sequence[Demonstration]) -> float:
    """Mean duration [s] of ``demos`` (last minus first sample time)."""
    return float(np.mean([d.times[-1] - d.times[0] for d in check_demonstrations(demos)]))


def stack(demos: Sequence[Demonstration]) -> tuple[np.ndarray, np.ndarray]:
    """All samples of ``demos`` as ``(X, V)``, each of shape ``(N_ds, d)``."""
    demos = check_demonstrations(demos)
    return (np.concatenate([d.positions for d in demos]),
            np.concatenate([d.velocities for d in demos]))
