"""A simulated position-controlled robot without ROS: first-order lag toward joint targets.

Stands in for the iCub (or a ros2_control mock) in closed-loop tests: every joint of the URDF
has a position; commanded joints follow their targets with time constant ``tau``; pushes move
the hand in task space through :class:`ArmKinematics`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from .kinematics import ArmKinematics


class SimulatedArm:
    """All joints of a robot, the chain's joints driven by position targets with a lag.

    Parameters
    ----------
    kinematics : ArmKinematics
        Chain that pushes act on; its model supplies every joint name and limit.
    time_constant : float
        ``tau`` [s] of :math:`\\dot q = (q_{target} - q) / \\tau`.
    initial : mapping of str to float, optional
        Start positions [rad]; others start at the kinematics' locked/home configuration.
    max_velocity : float
        Joint speed cap [rad/s] of the simulated motors.

    Raises
    ------
    ValueError
        Unknown joint names or non-finite values.
    """

    def __init__(self, kinematics: ArmKinematics, time_constant: float = 0.05,
                 initial: Mapping[str, float] | None = None, max_velocity: float = 3.0) -> None:
        if not (math.isfinite(time_constant) and time_constant > 0):
            raise ValueError(f"time_constant must be finite and > 0, got {time_constant}")
        if not (math.isfinite(max_velocity) and max_velocity > 0):
            raise ValueError(f"max_velocity must be finite and > 0, got {max_velocity}")
        self.kinematics = kinematics
        self.time_constant = float(time_constant)
        self.max_velocity = float(max_velocity)
        self.names: tuple[str, ...] = kinematics.model_joint_names
        self._index = {n: i for i, n in enumerate(self.names)}
        self.lower = kinematics.model_lower.copy()
        self.upper = kinematics.model_upper.copy()
        self.positions = np.array([kinematics.model_positions[n] for n in self.names])
        # Start the chain at its home posture unless told otherwise.
        chain = self._indices(kinematics.joints)
        self.positions[chain] = kinematics.home()
        if initial:
            idx = self._indices(list(initial))
            values = np.array([float(initial[n]) for n in initial])
            if not np.isfinite(values).all():
                raise ValueError(f"initial positions must be finite, got {dict(initial)}")
            self.positions[idx] = values
        self.positions = np.clip(self.positions, self.lower, self.upper)
        self.targets = self.positions.copy()
        self.velocities = np.zeros(len(self.names))
        self._chain = chain

    def _indices(self, names: Sequence[str]) -> np.ndarray:
        unknown = [n for n in names if n not in self._index]
        if unknown:
            raise ValueError(f"unknown joints {unknown}; expected names from "
                             f"{self.kinematics.urdf_path.name}")
        return np.array([self._index[n] for n in names], dtype=int)

    @property
    def chain_positions(self) -> np.ndarray:
        """Positions of the kinematic chain's joints, shape (n,)."""
        return self.positions[self._chain].copy()

    def hand(self) -> np.ndarray:
        """Hand position [m] in the base frame, shape (3,)."""
        return self.kinematics.forward(self.positions[self._chain])

    def command(self, names: Sequence[str], positions: Sequence[float]) -> int:
        """Set position targets; non-finite entries are dropped, targets clipped into limits.

        Returns
        -------
        int
            Number of targets taken.

        Raises
        ------
        ValueError
            Unknown joint names or unequal lengths.
        """
        if len(names) != len(positions):
            raise ValueError(f"names and positions must have equal length, got {len(names)} and "
                             f"{len(positions)}")
        idx = self._indices(names)
        values = np.asarray(positions, dtype=float)
        ok = np.isfinite(values)
        self.targets[idx[ok]] = np.clip(values[ok], self.lower[idx[ok]], self.upper[idx[ok]])
        return int(ok.sum())

    def step(self, dt: float) -> None:
        """Advance ``dt`` [s]: exact first-order lag, speed cap, position limits."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        alpha = 1.0 - math.exp(-dt / self.time_constant)
        step = self.max_velocity * dt
        move = np.clip(alpha * (self.targets - self.positions), -step, step)
        new = np.clip(self.positions + move, self.lower, self.upper)
        self.velocities = (new - self.positions) / dt
        self.positions = new

    def push(self, displacement: Sequence[float], iterations: int = 100,
             max_step: float = 0.01) -> np.ndarray:
        """Displace the hand by ``displacement`` (3,) [m] in the base frame (as far as reachable).

        The chain's joints and their targets move together, as when a person moves a compliant
        arm: the controller then sees the hand somewhere else. The displacement is solved by
        repeated IK steps of at most ``max_step`` [m]; the closest configuration found is kept.

        Returns
        -------
        numpy.ndarray, shape (3,)
            Displacement actually achieved.
        """
        d = np.asarray(displacement, dtype=float)
        if d.shape != (3,) or not np.isfinite(d).all():
            raise ValueError(f"displacement must be a finite (3,) vector, got {d}")
        kin = self.kinematics
        q = self.positions[self._chain]
        start = kin.forward(q)
        goal = start + d
        best_q, best_err = q, float(np.linalg.norm(d))
        for _ in range(iterations):
            error = goal - kin.forward(q)
            norm = float(np.linalg.norm(error))
            if norm < best_err:
                best_q, best_err = q, norm
            if norm < 1e-5:
                break
            if norm > max_step:
                error *= max_step / norm
            # Unit "time" step: the task velocity is the displacement itself; ik_step keeps limits.
            q = kin.ik_step(q, error, 1.0)
        self.positions[self._chain] = best_q
        self.targets[self._chain] = best_q
        return kin.forward(best_q) - start

    def offset(self, names: Sequence[str], offsets: Sequence[float]) -> None:
        """Add ``offsets`` [rad] to the named joints (and their targets), within limits."""
        if len(names) != len(offsets):
            raise ValueError(f"names and offsets must have equal length, got {len(names)} and "
                             f"{len(offsets)}")
        idx = self._indices(names)
        values = np.asarray(offsets, dtype=float)
        if not np.isfinite(values).all():
            raise ValueError(f"offsets must be finite, got {values}")
        self.positions[idx] = np.clip(self.positions[idx] + values, self.lower[idx],
                                      self.upper[idx])
        self.targets[idx] = self.positions[idx]
