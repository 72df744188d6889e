"""Continuous teaching sessions: movements between stops, the common target, demonstrations.

A demonstration is a movement that ends at rest at the common target. The target is found from
the data: it is where the movements that end in a long rest end (a robust cluster of those end
points; the target is common to all demonstrations while the starts differ). Walking back from
each arrival at the target, a stop is a pause inside the demonstration (not an end) while it is
clearly shorter than the session's rests (:func:`pause_threshold`), or when the movement before
it began at a start, wherever its via point lies: pauses are told from rests by time and by the
session, not by direction. Whatever is left (return motions, aborted attempts, moves to a new
start) is dropped and reported, and so are the stops the data cannot decide.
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
#: A stop shorter than this fraction of the session's shortest rest is clearly a pause.
PAUSE_FRACTION = 0.75
#: Pause threshold [s] of a session without any rest to estimate it from.
DEFAULT_PAUSE = 2.5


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
    rest_before: float = 0.0
    first: bool = False

    @property
    def samples(self) -> int:
        return self.b - self.a


@dataclass
class Target:
    """The common end point, how far from it an end still counts, and how it was found."""

    point: np.ndarray
    radius: float
    note: str


@dataclass
class Threshold:
    """The pause threshold [s] of a session, the shortest rest it came from (None: given or a
    default) and how it was found."""

    value: float
    rest: float | None
    note: str


@dataclass
class Undecided:
    """A stop the data cannot decide: both readings and the one ``taken`` ("pause"/"rest").

    ``bag`` is the bag's index (its name in an extraction report), ``time`` [s from the bag's
    first sample] where the stop begins, ``duration`` [s] its length, ``threshold`` [s] the
    session's pause threshold.
    """

    bag: int | str
    time: float
    duration: float
    threshold: float
    pause: str
    rest: str
    taken: str

    def describe(self) -> str:
        why = ("as long as the session's rests; the movement before it began at a start"
               if self.taken == "pause" else "no clear pause, but shorter than every rest")
        taken, other = ((self.pause, self.rest) if self.taken == "pause"
                        else (self.rest, self.pause))
        return (f"undecided stop: {self.bag} {self.time:.2f} s for {self.duration:.2f} s "
                f"(pause threshold {self.threshold:.2f} s, {why}): taken as {taken}; the other "
                f"reading: {other}")


def movements(bag: int, grid: np.ndarray, x: np.ndarray, speed: np.ndarray, rate: float,
              rest_speed: float) -> list[Piece]:
    """The movements of one bag's hand path ``x`` (M, d) with ``speed`` (M,) on ``grid``."""
    ranges = split_at_rests(speed, rate, rest_speed, MIN_STOP)
    extent = float(np.linalg.norm(np.ptp(x, axis=0))) if len(x) else 0.0
    arcs = [float(np.linalg.norm(np.diff(x[a:b], axis=0), axis=1).sum()) for a, b in ranges]
    # A twitch of the resting hand (under FIDGET of the bag's extent) belongs to the rest.
    kept = [(r, arc) for r, arc in zip(ranges, arcs) if arc >= FIDGET * extent]
    pieces, before = [], kept[0][0][0] / rate if kept else 0.0
    for i, ((a, b), arc) in enumerate(kept):
        final = i + 1 == len(kept)
        next_a = len(grid) if final else kept[i + 1][0][0]
        at_rest = b < len(grid) or speed[-1] <= rest_speed
        rest_after = (next_a - b + (0 if final else 2)) / rate
        pieces.append(Piece(bag, int(a), int(b), float(grid[a]), float(grid[b - 1]), x[a].copy(),
                            x[b - 1].copy(), float(rest_after), bool(at_rest), final, arc,
                            float(before), i == 0))
        before = rest_after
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
                max_pause: float | None = None) -> Target:
    """The common target of ``pieces`` (all bags), or raise ValueError naming the end points.

    Candidates are the end points of movements followed by at least ``rest_duration`` s of rest
    (or by the end of the bag), weighted by the rest's length (full weight from
    :data:`FULL_REST`). Around each candidate, the end points within ``radius`` form a cluster
    (its centre the median, twice re-centred). Clusters within :data:`TIE` of the largest total
    weight are tied: the one whose segmentation (:func:`classify`) leaves the fewest dropped
    movements per demonstration and the fewest stops as long as the rests taken as pauses wins
    (starts that cluster as tightly as the target are told apart this way: taken as the target,
    every demonstration would be dropped or cut in pieces at its pauses, and the rests at the
    target taken as pauses), then the
    tighter one (the target is common to all demonstrations, the starts differ), then the one
    with more members.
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
        """Movements dropped minus demonstrations, plus stops as long as the rests taken as
        pauses, if the target were the centre of ``c``."""
        if len(tied) == 1:
            return 0
        trial = Target(c[3], radius, "")
        pause = pause_threshold(pieces, trial, max_pause)
        cut = [classify(bag_pieces, trial, pause) for bag_pieces in by_bag]
        long = pause.rest if pause.rest is not None else pause.value
        return sum(sum(len(run) for run, _ in drops) - len(groups)
                   + sum(u.taken == "pause" and u.duration >= long for u in undecided)
                   for groups, drops, undecided in cut)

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


def _near_all(points: np.ndarray, target: Target) -> np.ndarray:
    return np.linalg.norm(points - target.point, axis=1) <= target.radius


def pause_threshold(pieces: list[Piece], target: Target, max_pause: float | None = None
                    ) -> Threshold:
    """How long a stop may be and still be clearly a pause, estimated from the session's rests.

    The rests that separate demonstrations are known without knowing the pauses: the stops
    after a movement that ends at rest at the target, and the stops after a movement that
    starts there and ends elsewhere (a return motion brings the hand to a new start). A stop
    shorter than :data:`PAUSE_FRACTION` of the shortest of them is clearly a pause. Without a
    complete rest, the rests cut by a bag's beginning or end (lower bounds) stand in; without
    any, :data:`DEFAULT_PAUSE`. ``max_pause`` [s] overrides the estimate.
    """
    if max_pause is not None:
        return Threshold(float(max_pause), None, f"pause threshold {max_pause:.2f} s "
                                                 "(max_pause given)")
    if not pieces:
        return Threshold(DEFAULT_PAUSE, None, f"pause threshold {DEFAULT_PAUSE:.2f} s (default)")
    starts = _near_all(np.array([p.start for p in pieces]), target)
    ends = _near_all(np.array([p.end for p in pieces]), target)
    rest_at = np.array([p.at_rest for p in pieces])
    final = np.array([p.final for p in pieces])
    after = np.array([p.rest_after for p in pieces])
    first = np.array([p.first for p in pieces])
    before = np.array([p.rest_before for p in pieces])
    known = rest_at & (ends | starts) & ~(ends & starts)
    rests = after[known & ~final]
    what = "rests at the target and at the starts"
    if rests.size == 0:  # only rests cut by a bag's beginning or end: lower bounds
        rests = np.r_[after[known & final], before[first & (before > 0)]]
        what = "rests at a bag's beginning or end (cut there)"
    if rests.size == 0:
        return Threshold(DEFAULT_PAUSE, None, f"pause threshold {DEFAULT_PAUSE:.2f} s (default: "
                                              "no rest in the session to estimate it from)")
    shortest = float(rests.min())
    value = PAUSE_FRACTION * shortest
    return Threshold(value, shortest, f"pause threshold {value:.2f} s: {PAUSE_FRACTION:g} of "
                                      f"the shortest of the session's {rests.size} {what} "
                                      f"({shortest:.2f}-{float(rests.max()):.2f} s)")


def _links(pieces: list[Piece], target: Target, threshold: Threshold
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per piece: ``link`` (joined with the next into one demonstration), ``short`` (the stop
    after it is clearly a pause), ``arrive`` (ends a demonstration), ``from_target``.

    A stop that is no clear pause is one when the movement before it began at a start: if the
    stop is shorter than every rest of the session, where the hand rested (after a stop that is
    no clear pause, or at the bag's beginning); if it is as long as the rests, where the hand
    rested after it was brought there from the target (the movement before began at the
    target), or at the bag's beginning.
    """
    from_target = _near_all(np.array([p.start for p in pieces]), target)
    at_end = _near_all(np.array([p.end for p in pieces]), target)
    rest_at = np.array([p.at_rest for p in pieces])
    after = np.array([p.rest_after for p in pieces])
    arrive = rest_at & at_end
    short = after < threshold.value
    shy = after < (threshold.rest if threshold.rest is not None else -np.inf)
    # Runs: pieces separated by clearly short stops, one movement and its pauses.
    run_first = np.maximum.accumulate(np.where(np.r_[True, ~short[:-1]], np.arange(len(pieces)),
                                               0))
    rested = np.r_[pieces[0].rest_before > 0, ~short[:-1]] & ~from_target
    brought = rested & np.r_[True, from_target[run_first[:-1]]]
    link = (~from_target & ~arrive & rest_at & np.r_[~from_target[1:], False]
            & (short | shy & rested[run_first] | brought[run_first]))
    return link, short, arrive, from_target


def classify(pieces: list[Piece], target: Target, threshold: Threshold
             ) -> tuple[list[list[Piece]], list[tuple[list[Piece], str]], list[Undecided]]:
    """Demonstrations (lists of joined pieces), drops (pieces, reason) and undecided stops of
    one bag's pieces.

    A piece that ends at rest within ``target.radius`` of the target ends a demonstration
    (unless it also starts there: no demonstration). Walking back, a stop is a pause inside
    it while clearly shorter than the session's rests (``threshold.value``), or when the
    movement before it began at a start (see :func:`_links`), wherever its via point lies; a
    piece that starts at the target (a return motion) never belongs to a demonstration. The
    rule is one vector per piece; consecutive linked pieces share a chain label (cumulative
    sum), and a chain whose last piece arrives at the target is a demonstration. A stop over
    the threshold taken as a pause by the start rule, and a stop before a demonstration that
    is no clear pause but shorter than every rest, are :class:`Undecided`. The rest is
    dropped, pieces separated by clearly short stops as one movement.
    """
    if not pieces:
        return [], [], []
    link, short, arrive, from_target = _links(pieces, target, threshold)
    chain = np.r_[0, np.cumsum(~link[:-1])]
    last = np.r_[chain[1:] != chain[:-1], True]
    kept_chains = np.unique(chain[last & arrive & ~from_target])
    kept = np.isin(chain, kept_chains)
    groups, undecided = [], []
    for k in kept_chains:
        index = np.flatnonzero(chain == k)
        groups.append([pieces[i] for i in index])
        head = int(index[0])
        undecided += [_undecided(pieces, head, int(i), threshold, "pause")
                      for i in index[:-1] if not short[i]]
        if head > 0 and not from_target[head - 1] and threshold.rest is not None \
                and pieces[head - 1].rest_after < threshold.rest:
            undecided.append(_undecided(pieces, head, head - 1, threshold, "rest"))
    drops = []
    breaks = np.r_[True, ~short[:-1] | kept[:-1] | kept[1:]]
    for run in np.split(np.arange(len(pieces)), np.flatnonzero(breaks)[1:]):
        if not kept[run[0]]:
            dropped = [pieces[i] for i in run]
            drops.append((dropped, _reason(dropped, target)))
    return groups, drops, undecided


def _undecided(pieces: list[Piece], head: int, i: int, threshold: Threshold, taken: str
               ) -> Undecided:
    """The stop after ``pieces[i]`` read as ``taken`` ("pause" or "rest"); the demonstration
    it concerns begins with ``pieces[head]``."""
    stop, first = pieces[i], pieces[min(head, i)]
    rest_start = pieces[i + 1]
    pause = (f"a pause: the demonstration from {first.t0:.2f} s, "
             f"{first.t0:.2f}-{stop.t1:.2f} s its first part")
    rest = (f"a rest at a start: the demonstration from {rest_start.t0:.2f} s, "
            f"{first.t0:.2f}-{stop.t1:.2f} s a move to a new start (dropped)")
    return Undecided(stop.bag, stop.t1, stop.rest_after, threshold.value, pause, rest, taken)


def _reason(run: list[Piece], target: Target) -> str:
    distance = float(np.linalg.norm(run[-1].end - target.point))
    if not run[-1].at_rest:
        return f"the bag ends during it, {distance:.3g} m from the target"
    if _near(run[0].start, target):
        return f"ends {distance:.3g} m from the target: a return motion"
    return f"ends {distance:.3g} m from the target: an aborted attempt or a move to a new start"


__all__ = ["Piece", "Target", "Threshold", "Undecided", "classify", "find_target", "movements",
           "pause_threshold"]
