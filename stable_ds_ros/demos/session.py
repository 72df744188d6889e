"""Continuous teaching sessions: movements between stops, the common target, demonstrations.

A demonstration is a movement that ends at rest at the common target. The target is found from
the data: it is where the movements that end in a long rest end (a robust cluster of those end
points; the target is common to all demonstrations while the starts differ). Walking back from
each arrival at the target, a movement that stops short of it and continues from there is
joined (a pause is not an end); whatever is left (return motions, aborted attempts) is dropped
and reported.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .segments import split_at_rests

#: Shortest stop [s] that separates two movements; shorter dips stay inside a movement.
MIN_STOP = 0.05
#: Movements shorter (in arc length) than this fraction of the bag's extent are twitches.
FIDGET = 0.01
#: Rest [s] after which an end point counts fully toward finding the target.
FULL_REST = 1.0
#: Clusters scoring at least this fraction of the best are tied (see :func:`find_target`).
TIE = 0.5


@dataclass
class Piece:
    """One movement between two stops of one bag (grid indices ``[a, b)``)."""

    bag: int
    a: int
    b: int
    t0: float
    t1: float
    start: np.ndarray
    end: np.ndarray
    rest_after: float
    at_rest: bool
    final: bool
    arc: float

    @property
    def samples(self) -> int:
        return self.b - self.a


@dataclass
class Target:
    """The common end point, how far from it an end still counts, and how it was found."""

    point: np.ndarray
    radius: float
    note: str


def movements(bag: int, grid: np.ndarray, x: np.ndarray, speed: np.ndarray, rate: float,
              rest_speed: float) -> list[Piece]:
    """The movements of one bag's hand path ``x`` (M, d) with ``speed`` (M,) on ``grid``."""
    ranges = split_at_rests(speed, rate, rest_speed, MIN_STOP)
    extent = float(np.linalg.norm(np.ptp(x, axis=0))) if len(x) else 0.0
    arcs = [float(np.linalg.norm(np.diff(x[a:b], axis=0), axis=1).sum()) for a, b in ranges]
    # A twitch of the resting hand (under FIDGET of the bag's extent) belongs to the rest.
    kept = [(r, arc) for r, arc in zip(ranges, arcs) if arc >= FIDGET * extent]
    pieces = []
    for i, ((a, b), arc) in enumerate(kept):
        final = i + 1 == len(kept)
        next_a = len(grid) if final else kept[i + 1][0][0]
        at_rest = b < len(grid) or speed[-1] <= rest_speed
        rest_after = (next_a - b + (0 if final else 2)) / rate
        pieces.append(Piece(bag, int(a), int(b), float(grid[a]), float(grid[b - 1]), x[a].copy(),
                            x[b - 1].copy(), float(rest_after), bool(at_rest), final, arc))
    return pieces


def _weight(piece: Piece, rest_duration: float, min_samples: int) -> float:
    """How much ``piece``'s end point counts toward the target (0: not at all)."""
    if not piece.at_rest or piece.samples < min_samples:
        return 0.0
    if piece.final:
        return 1.0
    if piece.rest_after < rest_duration:
        return 0.0
    return min(1.0, piece.rest_after / FULL_REST)


def _where(piece: Piece, bags: list[str]) -> str:
    return (f"({', '.join(f'{v:.3f}' for v in piece.end)}) in {bags[piece.bag]} at "
            f"{piece.t1:.2f} s")


def find_target(pieces: list[Piece], bags: list[str], rest_speed: float, rest_duration: float,
                min_samples: int, radius: float | None = None, target=None,
                max_pause: float = 2.5) -> Target:
    """The common target of ``pieces`` (all bags), or raise ValueError naming the end points.

    Candidates are the end points of movements followed by at least ``rest_duration`` s of rest
    (or by the end of the bag), weighted by the rest's length (full weight from
    :data:`FULL_REST`). Around each candidate, the end points within ``radius`` form a cluster
    (its centre the median, twice re-centred). Clusters within :data:`TIE` of the largest total
    weight are tied: the one whose segmentation (:func:`classify`) leaves the fewest dropped
    movements per demonstration wins (starts that cluster as tightly as the target are told
    apart this way: taken as the target, every demonstration would be dropped and its pauses cut
    it in pieces), then the tighter one (the target is common to all demonstrations, the starts
    differ), then the one with more members.
    ``radius`` defaults to 0.15 times the longest start-to-end distance of the candidates.
    """
    weights = np.array([_weight(p, rest_duration, min_samples) for p in pieces])
    chosen = [p for p, w in zip(pieces, weights) if w > 0]
    if not chosen:
        raise ValueError(f"no movement of at least {min_samples} samples ends at rest (speed "
                         f"below rest_speed={rest_speed} for rest_duration={rest_duration} s) in "
                         f"{bags}: no target to find")
    w = weights[weights > 0]
    ends = np.array([p.end for p in chosen])
    if radius is None:
        radius = 0.15 * max(float(np.linalg.norm(p.end - p.start)) for p in chosen)
    if target is not None:
        point = np.asarray(target, dtype=float)
        if point.shape != ends.shape[1:]:
            raise ValueError(f"target must have shape {ends.shape[1:]}, got {point.shape}")
        return Target(point, radius, f"target {_fmt(point)} given")
    clusters = {}
    for centre in ends:
        for _ in range(3):
            members = np.linalg.norm(ends - centre, axis=1) <= radius
            centre = np.median(ends[members], axis=0)
        members = np.linalg.norm(ends - centre, axis=1) <= radius
        key = tuple(np.flatnonzero(members))
        if key and key not in clusters:
            spread = float(np.median(np.linalg.norm(ends[members] - centre, axis=1)))
            clusters[key] = (float(w[members].sum()), len(key), spread, centre)
    best = max(c[0] for c in clusters.values())
    tied = [c for c in clusters.values() if c[0] >= TIE * best]
    by_bag = [[p for p in pieces if p.bag == b] for b in sorted({p.bag for p in pieces})]

    def unexplained(c) -> int:
        """Movements dropped minus demonstrations if the target were the centre of ``c``."""
        if len(tied) == 1:
            return 0
        trial = Target(c[3], radius, "")
        cut = [classify(bag_pieces, trial, max_pause) for bag_pieces in by_bag]
        return sum(sum(len(run) for run, _ in drops) - len(groups) for groups, drops in cut)

    keys = sorted(((unexplained(c), c[2] if c[1] > 1 else np.inf, -c[1]), i)
                  for i, c in enumerate(tied))
    score, count, spread, centre = tied[keys[0][1]]
    if count == 1 and len(keys) > 1 and keys[1][0][0] == keys[0][0][0]:
        found = "; ".join(_where(p, bags) for p in chosen)
        raise ValueError(f"no movement ends at a common target: the {len(chosen)} movements "
                         f"that end at rest end at {found} (none within {radius:.3g} of "
                         "another); give target=, or cut the demonstrations with 'start'/'stop' "
                         "markers")
    note = (f"target {_fmt(centre)}: where {count} of the {len(chosen)} movements that end at "
            f"rest end (within {radius:.3g}, median distance {spread:.2g})")
    return Target(centre, float(radius), note)


def _fmt(point) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in point) + ")"


def _near(point, target: Target) -> bool:
    return bool(np.linalg.norm(point - target.point) <= target.radius)


def _joinable(piece: Piece, target: Target, max_pause: float) -> bool:
    """``piece`` stops short of the target and the hand continues from there: a pause."""
    if _near(piece.start, target) or piece.rest_after >= max_pause:
        return False
    d_start = np.linalg.norm(piece.start - target.point)
    d_end = np.linalg.norm(piece.end - target.point)
    return bool(d_end <= d_start + 0.25 * target.radius)


def classify(pieces: list[Piece], target: Target, max_pause: float
             ) -> tuple[list[list[Piece]], list[tuple[list[Piece], str]]]:
    """Demonstrations (lists of joined pieces) and drops (pieces, reason) of one bag's pieces.

    A piece that ends at rest within ``target.radius`` of the target ends a demonstration
    (unless it also starts there: no demonstration); walking back, pieces are joined while they
    stop short of the target for less than ``max_pause`` s without moving away from it and did
    not start at it. The rest is dropped, consecutive pieces separated by less than
    ``min(max_pause, FULL_REST)`` s as one movement.
    """
    groups, drops, used = [], [], set()
    for j, piece in enumerate(pieces):
        if not (piece.at_rest and _near(piece.end, target)):
            continue
        used.add(j)
        if _near(piece.start, target):
            drops.append(([piece], f"starts and ends at the target ({piece.arc:.3g} m of arc): "
                                   "no demonstration"))
            continue
        group, i = [piece], j - 1
        while i >= 0 and i not in used and _joinable(pieces[i], target, max_pause):
            group.insert(0, pieces[i])
            used.add(i)
            i -= 1
        groups.append(group)
    run: list[Piece] = []
    for j, piece in enumerate(pieces):
        if run and (j in used or run[-1].rest_after >= min(max_pause, FULL_REST)):
            drops.append((run, _reason(run, target)))
            run = []
        if j not in used:
            run.append(piece)
    if run:
        drops.append((run, _reason(run, target)))
    drops.sort(key=lambda d: d[0][0].t0)
    return groups, drops


def _reason(run: list[Piece], target: Target) -> str:
    distance = float(np.linalg.norm(run[-1].end - target.point))
    if not run[-1].at_rest:
        return f"the bag ends during it, {distance:.3g} m from the target"
    if _near(run[0].start, target):
        return f"ends {distance:.3g} m from the target: a return motion"
    return f"ends {distance:.3g} m from the target: an aborted attempt or a move to a new start"


__all__ = ["Piece", "Target", "classify", "find_target", "movements"]
