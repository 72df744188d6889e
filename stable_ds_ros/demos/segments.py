"""Cutting a recording into demonstrations: at rests or at marker messages; trimming rests."""
from __future__ import annotations

import numpy as np

#: How a recording is cut into demonstrations (``split`` of the extraction and the learner).
SPLITS = ("auto", "markers", "rests", "none")
_OPEN = ("start", "begin")
_CLOSE = ("stop", "end")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` index ranges where ``mask`` (M,) is True."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[0::2], edges[1::2], strict=True))


def split_at_rests(speed: np.ndarray, rate: float, rest_speed: float, rest_duration: float
                   ) -> list[tuple[int, int]]:
    """Index ranges ``[start, stop)`` of movements separated by rests.

    A rest is a stretch of at least ``rest_duration`` seconds with ``speed`` below
    ``rest_speed``; shorter pauses stay inside a movement. Each range keeps one rest sample at
    both ends.
    """
    moving = speed > rest_speed
    min_rest = max(1, int(round(rest_duration * rate)))
    still = ~moving
    for start, stop in _runs(still):
        if stop - start < min_rest and start > 0 and stop < len(speed):
            still[start:stop] = False  # a short pause belongs to the movement around it
    return [(max(start - 1, 0), min(stop + 1, len(speed))) for start, stop in _runs(~still)]


def split_at_markers(markers: list[tuple[float, str]], log_times: np.ndarray, where: str
                     ) -> list[tuple[float, float]]:
    """Log-time windows ``(t_open, t_close)`` delimited by marker strings.

    A marker whose text starts with ``start``/``begin`` opens a demonstration and one starting
    with ``stop``/``end`` closes it (case-insensitive); any other text closes the open one and
    opens the next. A window still open at the end of the bag is an error: whether the
    demonstration ended there is not known, and nothing is dropped silently.
    """
    windows, opened = [], None
    for time, text in sorted(markers):
        word = text.strip().lower()
        if word.startswith(_CLOSE):
            if opened is not None:
                windows.append((opened, time))
            opened = None
        else:
            if opened is not None:
                windows.append((opened, time))
            opened = time
    if opened is not None:
        raise ValueError(f"{where}: the marker opening a demonstration at log time {opened:.3f} s "
                         f"is never closed by 'stop' (the bag ends at {float(log_times[-1]):.3f} "
                         "s); add the 'stop' marker or use split='rests'")
    if not windows:
        raise ValueError(f"{where}: marker messages {[m[1] for m in markers]} delimit no "
                         "demonstration (expected 'start' ... 'stop')")
    return windows


def trim_rests(speed: np.ndarray, rest_speed: float) -> tuple[int, int] | None:
    """``[start, stop)`` without the rest at both ends (one rest sample kept at each end)."""
    moving = np.flatnonzero(speed > rest_speed)
    if moving.size == 0:
        return None
    return max(int(moving[0]) - 1, 0), min(int(moving[-1]) + 2, len(speed))
