"""How small the violation M (Eq. 12) can be on a data set, for any Lyapunov candidate.

Where demonstrations cross or start at nearly the same place in different directions, no
candidate can have ``grad L^T v < 0`` at all of them and still grow along every ray from x*
(constraint (d) of Eq. 14). :func:`violation_lower_bound` turns that into a number: a lower
bound on :func:`.metrics.violation` for every candidate that meets (d) at the data and whose
gradient directions within each small cell of the data lie within ``turn`` degrees of one
direction.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import minimum_filter1d

#: Offsets (in cells) of the four square grids the bound takes its maximum over.
GRID_SHIFTS = ((0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (0.5, 0.5))


def _cell_index(X: np.ndarray, target: np.ndarray, cell: float, shift) -> np.ndarray:
    """Index of the cell of side ``cell`` (grid offset ``shift``) of every sample, (N,)."""
    keys = np.floor((X - target) / cell + np.asarray(shift)).astype(np.int64)
    return np.unique(keys, axis=0, return_inverse=True)[1].ravel()


@dataclass
class ViolationBound:
    """Result of :func:`violation_lower_bound`.

    Attributes
    ----------
    value : float
        The bound on M.
    cells : list of (ndarray, float)
        The cells that carry it (positive share only): indices of their samples into ``X``,
        and each cell's share of the bound. The bound holds for every candidate that meets
        the assumption on these cells; no other cell matters.
    """

    value: float
    cells: list = field(default_factory=list)


def violation_lower_bound(X, V, target, region, cell: float, turn: float = 0.0,
                          n_directions: int = 3600) -> ViolationBound:
    """Lower bound on M (:func:`.metrics.violation`) for the candidates of an assumption.

    The assumption, on a square cell of side ``cell``: at each of its samples away from x*
    the candidate meets ``grad L(x)^T (x - x*) > 0`` ((d) of Eq. 14, which every valid
    candidate meets), and its gradient directions at the samples lie within ``turn``
    degrees of one common direction (angles in the unit-box coordinates of Omega, where M is
    measured). For such a cell the least possible share of M is

        min over a direction t of  sum_j  min over |u - t| <= turn, u^T r_j > 0  of
        max(0, u^T v_j),

    ``r_j`` and ``v_j`` the sample's offset from x* and its velocity as M scales them; a
    sample at x* itself adds nothing (the gradient vanishes at the minimum of L). Cells are
    disjoint, so M is at least the sum of these shares over the cells where a candidate meets
    the assumption. Each of four grid offsets (0 or half a cell in each axis) gives such a
    sum; the largest is returned, with the cells that carry it. A cell where (d) alone admits
    no common direction (one around x*, where the gradient turns all the way round) carries
    nothing. This is a relaxation: cells are solved one by one, at the samples only, with no
    continuity between cells, no (b) and no particular function class, so a bound of 0 does
    not mean that a candidate with M = 0 exists.

    The minimum is taken over ``n_directions`` angles. To stay a bound it allows the turn one
    more grid step, accepts directions up to half a step outside the feasible arc of (d), and
    subtracts what a half-step shift can change (the sum of ``|v_j|`` times half a step) from
    each cell's minimum.

    Parameters
    ----------
    X, V : array_like, shape (N, 2)
        Data positions and velocities (the samples M is computed over).
    target : array_like, shape (2,)
    region : array_like, shape (2, 2)
        Omega as ``[lower; upper]``, as passed to :func:`.metrics.violation`.
    cell : float
        Side of the cells, in the units of ``X``.
    turn : float
        Degrees, in [0, 180].
    n_directions : int
        Angular grid of the minimisation (at least 36).

    Raises
    ------
    ValueError
        Shapes other than 2-D data, non-finite values, ``cell <= 0``, ``turn`` outside
        [0, 180] or too few directions.
    """
    X, V = np.asarray(X, dtype=float), np.asarray(V, dtype=float)
    target, region = np.asarray(target, dtype=float), np.asarray(region, dtype=float)
    if X.ndim != 2 or X.shape[1] != 2 or V.shape != X.shape:
        raise ValueError(f"X and V must both have shape (N, 2), got {X.shape} and {V.shape}")
    if target.shape != (2,) or region.shape != (2, 2):
        raise ValueError(f"target must have shape (2,) and region (2, 2), got {target.shape} "
                         f"and {region.shape}")
    for name, array in (("X", X), ("V", V), ("target", target), ("region", region)):
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{name} contains NaN or inf")
    if not cell > 0:
        raise ValueError(f"cell must be > 0, got {cell}")
    if not 0.0 <= turn <= 180.0:
        raise ValueError(f"turn must be in [0, 180] degrees, got {turn}")
    if n_directions < 36:
        raise ValueError(f"n_directions must be >= 36, got {n_directions}")
    scale = 2.0 / (region[1] - region[0])
    offsets = (X - target) * scale
    speeds = V * scale
    top = float(np.max(np.linalg.norm(speeds, axis=1)))
    if top == 0.0:
        return ViolationBound(0.0)
    speeds = speeds / top
    cost = _direction_costs(offsets, speeds, turn, n_directions)
    slack = 0.5 * (2.0 * np.pi / n_directions) * np.linalg.norm(speeds, axis=1)
    best = ViolationBound(0.0)
    for shift in GRID_SHIFTS:
        cells = _cell_index(X, target, cell, shift)
        order = np.argsort(cells, kind="stable")
        starts = np.flatnonzero(np.r_[True, np.diff(cells[order]) != 0])
        per_cell = np.add.reduceat(cost[order], starts, axis=0).min(axis=1)
        per_cell -= np.add.reduceat(slack[order], starts)
        per_cell[~np.isfinite(per_cell)] = 0.0  # (d) alone leaves no common direction
        per_cell = np.maximum(per_cell, 0.0) / X.shape[0]
        if per_cell.sum() > best.value:
            members = np.split(order, starts[1:])
            best = ViolationBound(float(per_cell.sum()),
                                  [(members[c], float(per_cell[c]))
                                   for c in np.flatnonzero(per_cell > 0)])
    return best


def gradient_turn(gradient, X, target, region, cell: float, near: float = 0.0) -> float:
    """The ``turn`` a candidate needs for the assumption of :func:`violation_lower_bound`:
    the largest half-spread (degrees, unit-box coordinates) of its gradient directions at the
    samples of one cell, over the cells of the bound's four grids whose samples all lie more
    than ``near`` (units of ``X``) from x*."""
    X, target, region = (np.asarray(a, dtype=float) for a in (X, target, region))
    G = np.asarray(gradient(X), dtype=float) * (region[1] - region[0]) / 2.0
    angle = np.degrees(np.arctan2(G[:, 1], G[:, 0]))
    distance = np.linalg.norm(X - target, axis=1)
    worst = 0.0
    for shift in GRID_SHIFTS:
        cells = _cell_index(X, target, cell, shift)
        for c in np.unique(cells):
            members = cells == c
            if members.sum() < 2 or distance[members].min() <= near:
                continue
            a = angle[members]
            spread = (a[:, None] - a[None, :] + 180.0) % 360.0 - 180.0
            worst = max(worst, 0.5 * float(np.abs(spread).max()))
    return worst


def _direction_costs(offsets: np.ndarray, speeds: np.ndarray, turn: float,
                     n_directions: int) -> np.ndarray:
    """``(N, K)``: per sample and grid direction t, the least ``max(0, u^T v)`` over the
    directions u within ``turn`` (plus one grid step) of t that meet (d) up to half a step."""
    step = 2.0 * np.pi / n_directions
    angles = np.arange(n_directions) * step
    U = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    cost = np.maximum(speeds @ U.T, 0.0)
    radius = np.linalg.norm(offsets, axis=1, keepdims=True)
    unit = np.divide(offsets, radius, out=np.zeros_like(offsets), where=radius > 0)
    infeasible = (unit @ U.T <= -np.sin(0.5 * step)) & (radius > 0)
    cost[infeasible] = np.inf
    cost[radius[:, 0] == 0] = 0.0  # at x* grad L = 0: such a sample never counts in M
    width = int(np.ceil(np.radians(turn) / step)) + 1 if turn > 0 else 0
    if width:
        cost = minimum_filter1d(cost, size=2 * width + 1, axis=1, mode="wrap")
    return cost
