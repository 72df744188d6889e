"""How closely the hand follows the learned field: the field's own rollout, the distance to it."""
from __future__ import annotations

import math

import numpy as np

from ..learning.metrics import rollout


def field_rollout(model, x0, times: np.ndarray, max_speed: float | None = None,
                  dt: float = 0.002) -> np.ndarray:
    """The learned field's path from ``x0`` (3,) at ``times`` (m,) [s, from 0]: RK4 of
    ``x' = v(x)``, ``v`` clamped to ``max_speed`` [m/s] as the controller clamps it (None: not)."""
    def velocity(x):
        v = model.velocity(x)
        if max_speed is None:
            return v
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        return v * np.minimum(1.0, max_speed / np.maximum(speed, 1e-12))

    times = np.asarray(times, dtype=float)
    n = int(math.ceil(max(float(times.max(initial=0.0)), dt) / dt))
    path = rollout(velocity, np.asarray(x0, dtype=float), dt, n)[:, 0, :]
    grid = np.arange(n + 1) * dt
    return np.stack([np.interp(times, grid, path[:, k]) for k in range(path.shape[1])], axis=1)


def tracking_error(model, times: np.ndarray, path: np.ndarray, t_end: float,
                   max_speed: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distance between the hand and the field's rollout from where the push left it.

    Parameters
    ----------
    times, path : arrays (m,), (m, 3)
        Hand samples [s, m] (times from the push's onset).
    t_end : float
        End of the push [s]; the rollout starts at the hand position interpolated there.

    Returns
    -------
    (times, errors, rollout)
        The sample times from ``t_end`` on, the distances [m] there and the rollout (k, 3).
    """
    times, path = np.asarray(times, dtype=float), np.asarray(path, dtype=float)
    x_end = np.array([np.interp(t_end, times, path[:, k]) for k in range(3)])
    keep = times >= t_end
    later = np.concatenate(([t_end], times[keep]))
    hand = np.vstack((x_end, path[keep]))
    ideal = field_rollout(model, x_end, later - t_end, max_speed)
    return later, np.linalg.norm(hand - ideal, axis=1), ideal


__all__ = ["field_rollout", "tracking_error"]
