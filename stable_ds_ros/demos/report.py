"""What an extraction read, repaired, decided and produced: :class:`ExtractionReport` and its
rows (one per demonstration returned, per movement dropped, per bag's speed trace)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .samples import StreamReport
from .session import Undecided


@dataclass
class DemoInfo:
    """One demonstration returned: its bag, start [s from the bag's first sample], duration [s],
    samples, arc length [task-space units], the number of pauses joined inside it and each
    pause's ``(time [s from the bag's first sample], duration [s])``."""

    bag: str
    start: float
    duration: float
    samples: int
    arc_length: float
    pauses: int = 0
    pause_times: list = field(default_factory=list)


@dataclass
class Drop:
    """One movement not returned: its bag, time window [s from the bag's first sample], why."""

    bag: str
    start: float
    stop: float
    reason: str


@dataclass
class Trace:
    """Hand speed of one bag on its uniform grid, for the segmentation figure."""

    bag: str
    times: np.ndarray
    speed: np.ndarray
    positions: np.ndarray


@dataclass
class ExtractionReport:
    """What :func:`extract_demonstrations` read, repaired, decided and produced.

    Attributes
    ----------
    streams : list of StreamReport
        Per bag: message count, NaN samples dropped, out-of-order and repeated stamps, messages
        recorded twice, markers, and the time base built.
    samples : list of int
        Samples of each demonstration returned.
    too_short : int
        Movements dropped for having fewer than ``min_samples`` samples.
    end_spread : float
        Largest distance between two end points before alignment (task-space units).
    target : ndarray, shape (d,)
        The common end point.
    demonstrations : list of DemoInfo
        One per demonstration returned, in order.
    dropped : list of Drop
        One per movement not returned (return motions, aborted attempts, too short ones).
    joined_pauses : int
        Pauses (stops short of the target) joined into the demonstrations.
    undecided : list of Undecided
        Stops the data cannot decide (as long as the session's rests, or no clear pause and
        shorter than every rest): both readings and the one taken.
    notes : list of str
        How the target was found and how each bag's time base was made.
    traces : list of Trace
        Per bag without markers, the hand speed used to cut it.
    """

    streams: list[StreamReport] = field(default_factory=list)
    samples: list[int] = field(default_factory=list)
    too_short: int = 0
    end_spread: float = 0.0
    target: np.ndarray | None = None
    demonstrations: list[DemoInfo] = field(default_factory=list)
    dropped: list[Drop] = field(default_factory=list)
    joined_pauses: int = 0
    undecided: list[Undecided] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    traces: list[Trace] = field(default_factory=list, repr=False)

    def summary(self) -> str:
        """One line per bag and one for the result."""
        lines = [f"{s.bag} {s.topic}: {s.n_messages} messages, {s.nan_dropped} NaN dropped, "
                 f"{s.out_of_order} out of order, {s.repeated} repeated stamps, "
                 f"{s.duplicates_dropped} recorded twice, {s.log_time_fallbacks} without "
                 "header stamp" for s in self.streams]
        lines.append(f"{len(self.samples)} demonstrations of {self.samples} samples, "
                     f"{len(self.dropped)} movements dropped ({self.too_short} too short), "
                     f"{self.joined_pauses} pauses joined, end spread {self.end_spread:.4g} "
                     "before alignment")
        return "\n".join(lines)
