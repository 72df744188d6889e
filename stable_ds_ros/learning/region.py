"""The region Omega (a box) where constraints are sampled, and uniform sampling in it."""
from __future__ import annotations

import numpy as np


def default_region(X: np.ndarray, margin: float) -> np.ndarray:
    """Bounding box of the data, enlarged on every side by ``margin`` of its extent.

    The target must lie inside it (:func:`check_region` raises otherwise): a target away from
    every demonstration is a mistake (wrong frame, wrong topic), not something to learn towards.

    A dimension in which the data do not move (a planar demonstration in 3D) gets the extent
    ``0.1 * largest extent``, so Omega never collapses.

    Returns
    -------
    ndarray, shape (2, d)
        ``[lower; upper]``.
    """
    lower, upper = X.min(axis=0), X.max(axis=0)
    extent = upper - lower
    if not np.any(extent > 0):
        raise ValueError("the demonstrations do not move: all positions equal the target")
    extent = np.where(extent > 0, extent, 0.1 * extent.max())
    center = 0.5 * (lower + upper)
    half = 0.5 * extent * (1.0 + 2.0 * margin)
    return np.vstack([center - half, center + half])


def check_region(region, n_dims: int, target: np.ndarray | None = None) -> np.ndarray:
    """Validate a box ``(2, d)`` with lower < upper; the target, if given, must lie inside."""
    region = np.asarray(region, dtype=float)
    if region.shape != (2, n_dims):
        raise ValueError(f"region must have shape (2, {n_dims}) as [lower; upper], "
                         f"got {region.shape}")
    if not np.all(np.isfinite(region)):
        raise ValueError("region contains NaN or inf")
    if np.any(region[1] <= region[0]):
        raise ValueError(f"region lower corner must be below the upper one, got {region.tolist()}")
    if target is not None and (np.any(target < region[0]) or np.any(target > region[1])):
        raise ValueError(f"target {target.tolist()} lies outside the region Omega "
                         f"{region.tolist()}")
    return region


def sample_region(region: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points uniform in the box, shape (n, d)."""
    return rng.uniform(region[0], region[1], size=(n, region.shape[1]))


def unit_distance(U: np.ndarray, target: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Distance to ``target`` in the unit-box coordinates of ``region`` ([-1, 1]^d), shape (n,)."""
    D = (U - target) * (2.0 / (region[1] - region[0]))
    return np.sqrt(np.einsum("ni,ni->n", D, D))  # a quarter faster than np.linalg.norm


def enlarge(region: np.ndarray, margin: float) -> np.ndarray:
    """The box enlarged on every side by ``margin`` times its extent."""
    extent = region[1] - region[0]
    return np.vstack([region[0] - margin * extent, region[1] + margin * extent])


def sampling_box(candidate, region: np.ndarray, margin: float) -> np.ndarray:
    """The box S where Alg. 1 samples constraints for ``candidate`` on Omega = ``region``.

    Omega enlarged by ``margin``, and, for candidates whose sublevel sets are known in closed
    form (L_q, L_P), also the bounding box of the sublevel set through Omega's highest corner:
    a trajectory from any start in Omega stays in that set while L decreases, so every point
    it can reach is among the sampled region. (For L_ELM, whose sublevel sets have no closed
    form, the enlarged box alone is used; the certificate bounds its reach.)
    """
    box = enlarge(region, margin)
    sublevel = getattr(candidate, "sublevel_box", None)
    if sublevel is None:
        return box
    d = region.shape[1]
    corners = np.array([[region[(k >> i) & 1, i] for i in range(d)] for k in range(2 ** d)])
    reach = sublevel(float(np.max(candidate.value(corners))))
    return np.vstack([np.minimum(box[0], reach[0]), np.maximum(box[1], reach[1])])
