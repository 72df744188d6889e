"""What one run of the experiment is asked to do: :class:`ExperimentOptions`, checked once."""
from __future__ import annotations

from dataclasses import dataclass

from ..learning.lyapunov import CANDIDATES
from .lanes import ROBOTS


@dataclass(frozen=True)
class ExperimentOptions:
    """The settings of :func:`~stable_ds_ros.experiment.job.run_experiment` (the flags of
    ``stable-ds-demo`` take their defaults from here).

    Raises
    ------
    ValueError
        A count below its least value, a force range that is not ``0 < low <= high``, an
        unknown robot or candidate.
    """

    out: str = "report"
    robot: str = "icub"
    bag: str | None = None
    pushes: int = 75
    force_range: tuple[float, float] = (10.0, 60.0)
    push_duration: float = 0.2
    goals: int = 5
    max_goal_shift: float = 0.1
    starts: int = 0
    lanes: int = 3
    seed: int = 0
    candidates: tuple[str, ...] = tuple(CANDIDATES)
    arm_candidate: str = "elm"
    tolerance: float = 0.005
    timeout: float = 15.0
    certify_seconds: float = 60.0
    n_candidates: int | None = None
    domain_id: int | None = None

    def __post_init__(self):
        for name, least in (("pushes", 1), ("lanes", 1), ("goals", 0), ("starts", 0)):
            value = getattr(self, name)
            if value < least:
                raise ValueError(f"{name} must be >= {least}, got {value}")
        lo, hi = self.force_range
        if not 0 < lo <= hi:
            raise ValueError(f"force_range must be 0 < low <= high, got {lo} {hi}")
        if self.robot not in ROBOTS:
            raise ValueError(f"robot must be one of {list(ROBOTS)}, got {self.robot!r}")
        unknown = [c for c in (*self.candidates, self.arm_candidate) if c not in CANDIDATES]
        if unknown:
            raise ValueError(f"candidates must be among {list(CANDIDATES)}, got {unknown}")
        object.__setattr__(self, "force_range", tuple(float(f) for f in self.force_range))
        object.__setattr__(self, "candidates", tuple(self.candidates))


__all__ = ["ExperimentOptions"]
