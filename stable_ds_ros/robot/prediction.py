"""Predicted hand path of the controller's field, a few Euler steps per control period."""
from __future__ import annotations

from typing import Protocol

import numpy as np


class SteppedField(Protocol):
    """What the predictor needs of a controller (``ArmController`` satisfies it)."""

    target: np.ndarray
    config: object  # with ``goal_tolerance`` [m]

    def euler_step(self, x: np.ndarray, dt: float) -> np.ndarray | None: ...


class PathPredictor:
    """Predicted hand path, computed a few steps per control period to keep the loop on time.

    Parameters
    ----------
    controller : SteppedField
        Anything with ``euler_step(x, dt)``, ``target`` and ``config.goal_tolerance``
        (an :class:`~stable_ds_ros.robot.control.ArmController`).
    horizon, dt : float
        Path length and step [s]; ``steps = round(horizon / dt)``.
    """

    def __init__(self, controller: SteppedField, horizon: float, dt: float) -> None:
        if not (horizon > 0 and dt > 0):
            raise ValueError(f"horizon and dt must be > 0, got {horizon} and {dt}")
        self.controller = controller
        self.dt = float(dt)
        self.steps = max(1, int(round(horizon / dt)))
        self._buffer = np.empty((self.steps + 1, 3))
        self._k = -1  # idle
        self.path: np.ndarray | None = None
        """Latest finished path, shape (k+1, 3), or None."""

    @property
    def idle(self) -> bool:
        """True if no rollout is in progress."""
        return self._k < 0

    def restart(self, x0: np.ndarray) -> None:
        """Start a new rollout from ``x0`` (3,)."""
        self._buffer[0] = x0
        self._k = 0

    def advance(self, n: int) -> bool:
        """Compute up to ``n`` more steps; True once the rollout is finished (then :attr:`path`)."""
        if self._k < 0:
            return True
        ctrl = self.controller
        for _ in range(n):
            x = ctrl.euler_step(self._buffer[self._k], self.dt)
            if x is None:
                return self._finish(self._k + 1)
            self._k += 1
            self._buffer[self._k] = x
            near = np.linalg.norm(x - ctrl.target) <= ctrl.config.goal_tolerance
            if self._k == self.steps or near:
                return self._finish(self._k + 1)
        return False

    def _finish(self, length: int) -> bool:
        self.path = self._buffer[:length].copy()
        self._k = -1
        return True
