"""How late a joint state arrives, from its measurement stamp, on clocks that need not agree.

A state queued in transport (a starved process, a backlog drained at once) is received now but
was measured earlier; judged by its receipt time alone it would pass for fresh. The stamp tells
when it was measured, but on the driver's clock, which may be offset from ours. So the lag
``receipt - stamp`` is compared with the least lag seen: that floor is the transport latency
plus the clock offset, and a state's *lateness* is how much its lag exceeds the floor.

Decisions (docs/robot.md, "Stale state"):
- The floor rises by :data:`FLOOR_DRIFT` per second of receipt time since it was last lowered,
  so it follows clock drift; a lower lag lowers it at once (also a driver clock stepped forward).
- A driver clock stepped back raises every lag: states then count as late, and the arm holds.
  After :data:`REANCHOR_AFTER` consecutive late states the floor is re-anchored to the newest
  lag: a lasting offset is a clock step, not a queue (a queue drains within its depth, 10).
- A state without a stamp (zero) has no lateness: its receipt time is all there is.
"""
from __future__ import annotations

import math

#: Rise of the lag floor [s per s of receipt time]: 1 ms/s follows any crystal's drift.
FLOOR_DRIFT = 1e-3
#: Consecutive late states after which the floor is re-anchored (a clock step).
REANCHOR_AFTER = 50


class StateLateness:
    """The lateness [s] of each state from its receipt time and measurement stamp."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the floor (a new source, a restart)."""
        self._floor = math.inf
        self._floor_time = -math.inf
        self._late_run = 0

    def observe(self, received: float, measured: float | None, tolerance: float) -> float:
        """Lateness [s] (>= 0) of a state received at ``received`` and stamped ``measured``
        (None or 0: not stamped), both in seconds; updates the floor. A lateness above
        ``tolerance`` [s] (the controller's ``state_timeout``) counts toward a re-anchoring."""
        lag = received - measured if measured else math.nan
        if not math.isfinite(lag):
            return 0.0
        floor = self._floor + FLOOR_DRIFT * (received - self._floor_time)
        if not lag > floor:
            self._floor, self._floor_time, self._late_run = lag, received, 0
            return 0.0
        late = lag - floor
        self._late_run = self._late_run + 1 if late > tolerance else 0
        if self._late_run >= REANCHOR_AFTER:
            self._floor, self._floor_time, self._late_run = lag, received, 0
            return 0.0
        return late
