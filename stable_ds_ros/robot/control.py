"""The control step without ROS: joint state in, DS velocity and joint targets out.

The loop mirrors MoveIt Servo (velocity in, joint commands out, command timeout, status) for a
learned stable field: the hand position from forward kinematics is fed to ``model.velocity``,
the velocity is clamped and mapped to joint targets by :meth:`ArmKinematics.ik_velocity`.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .kinematics import ArmKinematics

WAITING_FOR_STATE = "WAITING_FOR_STATE"
MOVING = "MOVING"
CONVERGED = "CONVERGED"
JOINT_LIMIT = "JOINT_LIMIT"
SINGULARITY = "SINGULARITY"
HALT_STALE_STATE = "HALT_STALE_STATE"
INVALID_STATE = "INVALID_STATE"
MODEL_ERROR = "MODEL_ERROR"
STATES = (WAITING_FOR_STATE, MOVING, CONVERGED, JOINT_LIMIT, SINGULARITY, HALT_STALE_STATE,
          INVALID_STATE, MODEL_ERROR)
"""Every status the step reports."""


class VelocityModel(Protocol):
    """What the controller needs of a learned model (``StableDS`` satisfies it)."""

    target: np.ndarray

    def velocity(self, X: np.ndarray) -> np.ndarray: ...

    def lyapunov(self, X: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class ControllerConfig:
    """Knobs of the control step.

    Parameters
    ----------
    rate : float
        Loop rate [Hz]; the IK step is ``1 / rate``.
    max_speed : float
        Hand speed clamp [m/s] applied to the DS velocity.
    goal_tolerance : float
        Distance to the target [m] under which the status is CONVERGED.
    state_timeout : float
        A joint state older than this [s] halts the arm.
    max_tracking_error : float
        If the measured joints drift further than this [rad] from the integrated reference (a
        push, a slow arm), the reference restarts from the measurement.
    hold_orientation : bool
        Hold the hand orientation seen at the first fresh state.
    """

    rate: float = 100.0
    max_speed: float = 0.15
    goal_tolerance: float = 0.005
    state_timeout: float = 0.1
    max_tracking_error: float = 0.05
    hold_orientation: bool = False

    def __post_init__(self) -> None:
        for name in ("rate", "max_speed", "goal_tolerance", "state_timeout", "max_tracking_error"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"ControllerConfig.{name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ControllerConfig.{name} must be finite and > 0, got {value}")
        if not isinstance(self.hold_orientation, bool):
            raise TypeError(f"ControllerConfig.hold_orientation must be a bool, got "
                            f"{self.hold_orientation!r}")


@dataclass
class ControlOutput:
    """What one step produces.

    Attributes
    ----------
    status : str
        One of :data:`STATES`.
    command : bool
        False: publish no joint command (no fresh state yet).
    position : numpy.ndarray, shape (3,) or None
        Measured hand position [m] (base frame).
    velocity : numpy.ndarray, shape (3,)
        Commanded hand velocity [m/s] (zero when halted).
    q_target : numpy.ndarray, shape (n,) or None
        Joint position targets, inside the limits.
    qdot : numpy.ndarray, shape (n,)
        Joint velocity command [rad/s].
    distance : float
        Hand distance to the target [m] (nan before a state).
    manipulability : float
    message : str
        Why the status is what it is, for the log and the status topic.
    """

    status: str
    command: bool
    position: np.ndarray | None
    velocity: np.ndarray
    q_target: np.ndarray | None
    qdot: np.ndarray
    distance: float = math.nan
    manipulability: float = math.nan
    message: str = ""


def check_model(model: object, n_dims: int = 3) -> VelocityModel:
    """Return ``model`` if it is a usable ``n_dims``-D velocity model, else raise.

    Raises
    ------
    TypeError
        If ``velocity`` or ``target`` is missing.
    ValueError
        If the model's dimension is not ``n_dims`` or its velocity at the target is not finite.
    """
    if not callable(getattr(model, "velocity", None)) or getattr(model, "target", None) is None:
        raise TypeError(f"model must have velocity(X) and target, got {type(model).__name__}")
    target = np.asarray(model.target, dtype=float)
    if target.shape != (n_dims,):
        raise ValueError(f"model target must have shape ({n_dims},), got {target.shape}")
    v = np.asarray(model.velocity(target[None, :]), dtype=float)
    if v.shape != (1, n_dims) or not np.isfinite(v).all():
        raise ValueError(f"model velocity at the target must be finite with shape (1, {n_dims}), "
                         f"got {v}")
    return model


class ArmController:
    """State in, commands out: the learned DS driving an arm through :class:`ArmKinematics`.

    Parameters
    ----------
    kinematics : ArmKinematics
    model : VelocityModel
        3-D model in the kinematics' base frame, metres.
    config : ControllerConfig, optional

    Notes
    -----
    Joint targets are integrated from a reference that starts at the measured joints and follows
    the commands, so a position-controlled arm with some lag still moves at the commanded speed;
    the DS is always evaluated at the *measured* hand position, which closes the loop.
    """

    def __init__(self, kinematics: ArmKinematics, model: VelocityModel,
                 config: ControllerConfig | None = None) -> None:
        if not isinstance(kinematics, ArmKinematics):
            raise TypeError(f"kinematics must be an ArmKinematics, got {type(kinematics).__name__}")
        self.kinematics = kinematics
        self.config = ControllerConfig() if config is None else config
        self.set_model(model)
        self.n = kinematics.n
        self._zero_v = np.zeros(3)
        self._zero_qdot = np.zeros(self.n)
        self.reset()

    # ------------------------------------------------------------------ setup
    def set_model(self, model: VelocityModel) -> None:
        """Swap the model (checked first; on error the old one stays)."""
        self.model = check_model(model)
        self.target = np.asarray(model.target, dtype=float).copy()

    def reset(self) -> None:
        """Forget the state: no command until the next fresh joint state."""
        self.q_meas: np.ndarray | None = None
        self.state_time = -math.inf
        self.q_ref: np.ndarray | None = None
        self.orientation: np.ndarray | None = None
        self.invalid_states = 0
        self.last_invalid = ""
        self._invalid_since_step = False

    # ------------------------------------------------------------------ input
    def update_state(self, names: Sequence[str], positions: Sequence[float], stamp: float) -> bool:
        """Take a joint state received at time ``stamp`` [s].

        Parameters
        ----------
        names, positions : sequences of equal length
            Any joint order; joints outside the chain are ignored.
        stamp : float
            Receipt time on the same clock as :meth:`step`'s ``now``.

        Returns
        -------
        bool
            True if accepted; False if ignored (missing joints, NaN/inf) -- counted in
            :attr:`invalid_states`, reported by the next step, never propagated.
        """
        try:
            q = self.kinematics.select(names, positions)
        except (ValueError, TypeError) as exc:
            return self._reject(str(exc))
        if not np.isfinite(q).all():
            bad = [j for j, x in zip(self.kinematics.joints, q, strict=True)
                   if not math.isfinite(x)]
            return self._reject(f"non-finite joint positions for {bad}")
        self.q_meas = q
        self.state_time = float(stamp)
        return True

    def _reject(self, why: str) -> bool:
        self.invalid_states += 1
        self.last_invalid = why
        self._invalid_since_step = True
        return False

    # ------------------------------------------------------------------ step
    def step(self, now: float) -> ControlOutput:
        """One control period at time ``now`` [s]; see :class:`ControlOutput`."""
        invalid, self._invalid_since_step = self._invalid_since_step, False
        if self.q_meas is None:
            status = INVALID_STATE if invalid else WAITING_FOR_STATE
            return ControlOutput(status, False, None, self._zero_v, None, self._zero_qdot,
                                 message=self.last_invalid if invalid else "no joint state yet")
        kin = self.kinematics
        age = now - self.state_time
        if age > self.config.state_timeout:
            # MoveIt Servo's command timeout, inverted: no fresh state, no motion. Hold the last
            # target (where the arm was heading) with zero velocity.
            hold = self.q_ref if self.q_ref is not None else self.q_meas
            self.q_ref = hold
            return ControlOutput(HALT_STALE_STATE, True, None, self._zero_v, hold.copy(),
                                 self._zero_qdot,
                                 message=f"joint state is {age:.3f} s old (timeout "
                                         f"{self.config.state_timeout} s)")
        q = self.q_meas
        if self.q_ref is None or np.max(np.abs(self.q_ref - q)) > self.config.max_tracking_error:
            self.q_ref = q.copy()
        R, x = kin.pose(q)
        if self.config.hold_orientation and self.orientation is None:
            self.orientation = R
        delta = x - self.target
        distance = math.sqrt(float(delta @ delta))
        status, message = MOVING, ""
        try:
            v = np.asarray(self.model.velocity(x[None, :]), dtype=float).reshape(3)
        except Exception as exc:  # noqa: BLE001 -- a failing model must stop the arm, not the loop
            v = np.full(3, math.nan)
            message = f"model velocity failed: {type(exc).__name__}: {exc}"
        if not np.isfinite(v).all():
            v, status = self._zero_v, MODEL_ERROR
            message = message or f"model velocity is not finite at {x.tolist()}"
        else:
            speed = math.sqrt(float(v @ v))
            if speed > self.config.max_speed:
                v = v * (self.config.max_speed / speed)
        res = kin.ik_velocity(self.q_ref, v, 1.0 / self.config.rate, orientation=self.orientation)
        self.q_ref = res.q_next
        if status == MOVING:
            if invalid:
                status, message = INVALID_STATE, self.last_invalid
            elif distance <= self.config.goal_tolerance:
                status = CONVERGED
            elif res.at_joint_limit:
                status, message = JOINT_LIMIT, "a joint is held at its position limit"
            elif res.near_singularity:
                status = SINGULARITY
                message = f"manipulability {res.manipulability:.2e} below threshold"
        return ControlOutput(status, True, x, v, res.q_next, res.qdot, distance,
                             res.manipulability, message)

    # ------------------------------------------------------------------ extras
    def lyapunov(self, x: np.ndarray) -> float:
        """Candidate value :math:`L(x)` at a hand position, nan if the model has none."""
        try:
            return float(self.model.lyapunov(np.asarray(x, dtype=float)[None, :])[0])
        except (AttributeError, ValueError, TypeError):
            return math.nan

    def euler_step(self, x: np.ndarray, dt: float) -> np.ndarray | None:
        """One Euler step of the speed-clamped DS from ``x`` (3,); None if the model fails there."""
        try:
            v = np.asarray(self.model.velocity(x[None, :]), dtype=float).reshape(3)
        except Exception:  # noqa: BLE001 -- the path just ends where the model fails
            return None
        if not np.isfinite(v).all():
            return None
        speed = math.sqrt(float(v @ v))
        if speed > self.config.max_speed:
            v = v * (self.config.max_speed / speed)
        return x + dt * v

    def predict_path(self, x0: np.ndarray, horizon: float, dt: float) -> np.ndarray:
        """Euler rollout of the clamped DS from ``x0`` (3,); returns (k+1, 3), k = horizon/dt.

        Stops early once within the goal tolerance.
        """
        predictor = PathPredictor(self, horizon, dt)
        predictor.restart(x0)
        predictor.advance(predictor.steps)
        return predictor.path


class PathPredictor:
    """Predicted hand path, computed a few steps per control period to keep the loop on time.

    Parameters
    ----------
    controller : ArmController
    horizon, dt : float
        Path length and step [s]; ``steps = round(horizon / dt)``.
    """

    def __init__(self, controller: ArmController, horizon: float, dt: float) -> None:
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
            arrived = np.linalg.norm(x - ctrl.target) <= ctrl.config.goal_tolerance
            if self._k == self.steps or arrived:
                return self._finish(self._k + 1)
        return False

    def _finish(self, length: int) -> bool:
        self.path = self._buffer[:length].copy()
        self._k = -1
        return True
