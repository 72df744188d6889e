"""The control step without ROS: joint state in, DS velocity and joint targets out.

The loop mirrors MoveIt Servo (velocity in, joint commands out, command timeout, status) for a
learned stable field: the hand position from forward kinematics is fed to ``model.velocity``,
the velocity is clamped and mapped to joint targets by :meth:`ArmKinematics.ik_velocity`.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from .control_config import ControllerConfig
from .goal import (
    OUTSIDE,
    RESTORE_DISTANCE,
    Guarantee,
    approach_velocity,
    check_goal_shift,
    reach_error,
)
from .kinematics import ArmKinematics
from .lateness import StateLateness
from .states import State


def ramp_gain(elapsed: float, duration: float) -> float:
    """Smoothstep from 0 to 1 over ``duration`` [s] (1 at once if ``duration`` is 0)."""
    if duration <= 0.0 or elapsed >= duration:
        return 1.0
    s = max(0.0, elapsed / duration)
    return s * s * (3.0 - 2.0 * s)


class VelocityModel(Protocol):
    """What the controller needs of a learned model (``StableDS`` satisfies it)."""

    target: np.ndarray

    def velocity(self, X: np.ndarray) -> np.ndarray: ...

    def lyapunov(self, X: np.ndarray) -> np.ndarray: ...


@dataclass
class ControlOutput:
    """What one step produces.

    Attributes
    ----------
    status : State
        The step's state (its ``name`` is the status topic's ``state``).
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
    region : str
        Where the hand is, one of :data:`.goal.REGIONS` ("" before a state).
    """

    status: State
    command: bool
    position: np.ndarray | None
    velocity: np.ndarray
    q_target: np.ndarray | None
    qdot: np.ndarray
    distance: float = math.nan
    manipulability: float = math.nan
    message: str = ""
    region: str = ""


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
    enabled : bool, optional
        False: :meth:`step` commands nothing (DISABLED) until :meth:`enable`.

    Notes
    -----
    Joint targets are integrated from a reference that starts at the measured joints and follows
    the commands, so a position-controlled arm with some lag still moves at the commanded speed;
    the DS is always evaluated at the *measured* hand position, which closes the loop.
    Enabling restarts the reference at the measurement and ramps the velocity in, so the first
    target equals the measured joints; a model swap, a goal move (:meth:`set_goal`) or a
    crossing of Omega's boundary while enabled blends the last command into the new law over
    ``config.enable_ramp``, so the velocity does not jump either.

    Outside Omega (:class:`.goal.Guarantee`) the field is an extrapolation: the hand goes
    straight to the goal at ``config.outside_speed`` until it enters Omega.
    """

    def __init__(self, kinematics: ArmKinematics, model: VelocityModel,
                 config: ControllerConfig | None = None, enabled: bool = True) -> None:
        if not isinstance(kinematics, ArmKinematics):
            raise TypeError(f"kinematics must be an ArmKinematics, got {type(kinematics).__name__}")
        self.kinematics = kinematics
        self.config = ControllerConfig() if config is None else config
        self.enabled = bool(enabled)
        self._ramp_start: float | None = None  # first commanding step after enable()
        self._blend = None  # (last command, switch time) while it blends into the new law
        self._v_law = np.zeros(3)  # the law's last velocity, before the enable ramp
        self._outside: bool | None = None  # whether the last step was outside Omega
        self.model = None
        self.set_model(model)
        self.n = kinematics.n
        self._zero_v = np.zeros(3)
        self._zero_qdot = np.zeros(self.n)
        self.reset()

    # ------------------------------------------------------------------ setup
    def set_model(self, model: VelocityModel, now: float | None = None) -> None:
        """Swap the model (checked first; on error the old one stays); the goal becomes the new
        model's own target x*.

        With ``now`` [s] while enabled, the last command blends into the new field from ``now``.
        """
        self._activate(check_model(model), now)
        self.learned = self.model

    def set_goal(self, goal, now: float | None = None) -> np.ndarray:
        """Move the attractor to ``goal`` (3,) [m, base frame]: the learned model translated by
        ``goal - x*`` (``model.translated``) drives the arm from now on; return the goal.

        Refused (ValueError, the current goal kept): NaN/inf, farther than
        ``config.max_goal_shift`` from the learned x*, out of the arm's reach (position IK from
        the measured joints, or the rest posture before a state, misses it by more than
        ``config.goal_tolerance``; :func:`.goal.reach_error`), or a model without
        ``translated``. The learned x* itself (within :data:`.goal.RESTORE_DISTANCE`) restores
        the learned model. With ``now`` while enabled the command blends as in
        :meth:`set_model`.
        """
        learned = self.learned
        target = np.asarray(learned.target, dtype=float)
        goal = check_goal_shift(goal, target, self.config.max_goal_shift)
        if np.linalg.norm(goal - target) <= RESTORE_DISTANCE:
            self._activate(learned, now)
            return target.copy()
        translate = getattr(learned, "translated", None)
        if not callable(translate):
            raise ValueError(f"the model ({type(learned).__name__}) cannot be moved: it has no "
                             "translated(goal)")
        start = self.q_meas if self.q_meas is not None else self.kinematics.rest
        tol = self.config.goal_tolerance
        error = reach_error(self.kinematics, start, goal, tol)
        if error > tol:
            origin = "measured joints" if self.q_meas is not None else "rest posture"
            raise ValueError(f"goal {goal.tolist()} is outside the arm's reach: position IK "
                             f"from the {origin} gets within {error:.4g} m of it "
                             f"(goal_tolerance {tol:g} m)")
        self._activate(check_model(translate(goal)), now)
        return goal.copy()

    def _activate(self, model: VelocityModel, now: float | None) -> None:
        if self.model is not None and self.enabled and now is not None:
            self._start_blend(now)
        self.model = model
        self.target = np.asarray(model.target, dtype=float).copy()
        self.guarantee = Guarantee.of(model)

    def _start_blend(self, now: float) -> None:
        if np.isfinite(self._v_law).all():
            self._blend = (self._v_law.copy(), float(now))

    def enable(self) -> None:
        """Arm from the next measured state: the reference restarts there and the command ramps
        in over ``config.enable_ramp`` from the first step that commands."""
        self.enabled = True
        self.q_ref = None
        self._ramp_start = None
        self._blend, self._v_law, self._outside = None, np.zeros(3), None

    def disable(self) -> np.ndarray | None:
        """Stop commanding; return the measured joints (where to hold the arm), None if unknown."""
        self.enabled = False
        self.q_ref = None
        self._blend, self._v_law, self._outside = None, np.zeros(3), None
        # A measurement a hair past a stop (encoder noise) must not become a target.
        return None if self.q_meas is None else self.kinematics.clip(self.q_meas)

    def reset(self) -> None:
        """Forget the state: no command until the next fresh joint state."""
        self.q_meas: np.ndarray | None = None
        self.state_time = -math.inf
        self.state_wall_time = -math.inf
        self.state_age = math.inf
        self.lateness = StateLateness()
        self.q_ref: np.ndarray | None = None
        self.orientation: np.ndarray | None = None
        self.invalid_states = 0
        self.last_invalid = ""
        self._invalid_since_step = False

    # ------------------------------------------------------------------ input
    def update_state(self, names: Sequence[str], positions: Sequence[float], stamp: float,
                     wall: float | None = None, measured: float | None = None) -> bool:
        """Take a joint state received at time ``stamp`` [s].

        Parameters
        ----------
        names, positions : sequences of equal length
            Any joint order; joints outside the chain are ignored.
        stamp : float
            Receipt time on the same clock as :meth:`step`'s ``now``.
        wall : float, optional
            Receipt time on a steady clock (the ``wall`` of :meth:`step`): under simulated time
            a stopped clock then still ages the state.
        measured : float, optional
            The state's own stamp (when it was measured, on the driver's clock; None or 0 if
            it has none). A state that arrives late is as old as its lateness beyond the least
            transport lag seen (:class:`~.lateness.StateLateness`): a queued state never
            passes for fresh.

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
            bad = [j for j, x in zip(self.kinematics.joints, q) if not math.isfinite(x)]
            return self._reject(f"non-finite joint positions for {bad}")
        # A continuous joint reported in (-pi, pi] is taken the whole turns near the reference.
        self.q_meas = self.kinematics.unwrap(q, self.q_ref if self.q_ref is not None
                                             else self.q_meas)
        late = self.lateness.observe(float(stamp), measured, self.config.state_timeout)
        self.state_time = float(stamp) - late
        if wall is not None:
            self.state_wall_time = float(wall) - late
        return True

    def _reject(self, why: str) -> bool:
        self.invalid_states += 1
        self.last_invalid = why
        self._invalid_since_step = True
        return False

    # ------------------------------------------------------------------ step
    def step(self, now: float, wall: float | None = None,
             clock_stopped: float | None = None) -> ControlOutput:
        """One control period at time ``now`` [s]; see :class:`ControlOutput`.

        The state's age is ``now`` minus its stamp and, given ``wall`` (a steady clock), at
        least ``wall`` minus its steady receipt time. Disabled: status DISABLED, no command.
        ``clock_stopped`` (seconds the caller's clock has not advanced, on a steady clock)
        halts like a stale state: with ``now`` frozen, neither the state's age nor a ramp
        means anything, even while fresh joint states keep arriving on another clock.
        """
        invalid, self._invalid_since_step = self._invalid_since_step, False
        if self.q_meas is None:
            status = State.INVALID_STATE if invalid else State.WAITING_FOR_STATE
            status = State.DISABLED if not self.enabled else status
            return ControlOutput(status, False, None, self._zero_v, None, self._zero_qdot,
                                 message=self.last_invalid if invalid else "no joint state yet")
        kin = self.kinematics
        age = now - self.state_time
        if wall is not None:
            age = max(age, wall - self.state_wall_time)
        self.state_age = age
        if not self.enabled:
            x = kin.forward(self.q_meas)
            return ControlOutput(State.DISABLED, False, x, self._zero_v, None, self._zero_qdot,
                                 float(np.linalg.norm(x - self.target)),
                                 message="disabled: no commands until ~/enable",
                                 region=self.guarantee.classify(self.model, x))
        if clock_stopped is not None or age > self.config.state_timeout:
            self._invalid_since_step = invalid  # reported by the next step that moves
        if clock_stopped is not None:
            return self._hold(State.HALT_STALE_STATE, None, f"the node clock has not advanced for "
                              f"{clock_stopped:.3f} s (timeout {self.config.state_timeout} s)")
        if age > self.config.state_timeout:
            # MoveIt Servo's command timeout, inverted: no fresh state, no motion.
            return self._hold(State.HALT_STALE_STATE, None, f"joint state is {age:.3f} s old "
                              f"(timeout {self.config.state_timeout} s)")
        q = self.q_meas
        if self.q_ref is None or np.max(np.abs(self.q_ref - q)) > self.config.max_tracking_error:
            self.q_ref = kin.clip(q)
        R, x = kin.pose(q)
        if self.config.hold_orientation and self.orientation is None:
            self.orientation = R
        delta = x - self.target
        distance = math.sqrt(float(delta @ delta))
        status = State.MOVING
        v, message, region = self._law(x)
        outside = region == OUTSIDE
        if self._outside is not None and outside != self._outside:
            self._start_blend(now)  # the law switches at Omega's boundary: no jump either
        self._outside = outside
        if self._blend is not None and np.isfinite(v).all():
            v_old, since = self._blend
            s = ramp_gain(now - since, self.config.enable_ramp)
            if s >= 1.0:
                self._blend = None
            else:
                v = s * v + (1.0 - s) * v_old
        if not np.isfinite(v).all():
            return self._hold(State.MODEL_ERROR, x, message
                              or f"model velocity is not finite at {x.tolist()}", distance,
                              region)
        v = self._clamp(v)
        self._v_law = v
        if self._ramp_start is None:
            self._ramp_start = now
        gain = ramp_gain(now - self._ramp_start, self.config.enable_ramp)
        res = kin.ik_velocity(self.q_ref, v, 1.0 / self.config.rate, orientation=self.orientation)
        if gain < 1.0:  # the whole step, task and null space, ramps in from rest
            v = gain * v
            res = replace(res, q_next=self.q_ref + gain * (res.q_next - self.q_ref),
                          qdot=gain * res.qdot)
        self.q_ref = res.q_next
        if status == State.MOVING:
            if invalid:
                status, message = State.INVALID_STATE, self.last_invalid
            elif distance <= self.config.goal_tolerance:
                status = State.CONVERGED
            elif res.at_joint_limit:
                status, message = State.JOINT_LIMIT, State.JOINT_LIMIT.meaning
            elif res.near_singularity:
                status = State.SINGULARITY
                message = f"manipulability {res.manipulability:.2e} below threshold"
        return ControlOutput(status, True, x, v, res.q_next, res.qdot, distance,
                             res.manipulability, message, region)

    def _hold(self, status: State, x, message: str, distance: float = math.nan,
              region: str = "") -> ControlOutput:
        """Hold the last target (where the arm was heading; the clipped measurement before the
        first one) with zero velocity. The next commanding step ramps in from rest and any law
        switch blends in from rest, so leaving the hold does not jump either."""
        hold = self.q_ref if self.q_ref is not None else self.kinematics.clip(self.q_meas)
        self.q_ref = hold
        self._v_law = np.zeros(3)
        self._ramp_start = None
        self._blend = None
        return ControlOutput(status, True, x, self._zero_v, hold.copy(), self._zero_qdot,
                             distance, message=message, region=region)

    def _law(self, x: np.ndarray) -> tuple[np.ndarray, str, str]:
        """The velocity at ``x`` (3,) before clamping, why, and the region of ``x``.

        In Omega the model's field (nan and the reason if the model fails there); outside it
        the straight line to the goal at ``config.outside_speed``.
        """
        region = self.guarantee.classify(self.model, x)
        if region == OUTSIDE:
            return (approach_velocity(x, self.target, self.config.outside_speed),
                    f"outside Omega: straight to the goal at {self.config.outside_speed:g} m/s",
                    region)
        try:
            return np.asarray(self.model.velocity(x[None, :]), dtype=float).reshape(3), "", region
        except Exception as exc:  # a failing model must stop the arm, not the loop
            return (np.full(3, math.nan), f"model velocity failed: {type(exc).__name__}: {exc}",
                    region)

    def _clamp(self, v: np.ndarray) -> np.ndarray:
        speed = math.sqrt(float(v @ v))
        return v * (self.config.max_speed / speed) if speed > self.config.max_speed else v

    # ------------------------------------------------------------------ extras
    def lyapunov(self, x: np.ndarray) -> float:
        """Candidate value :math:`L(x)` at a hand position, nan if the model has none."""
        try:
            return float(self.model.lyapunov(np.asarray(x, dtype=float)[None, :])[0])
        except (AttributeError, ValueError, TypeError):
            return math.nan

    def euler_step(self, x: np.ndarray, dt: float) -> np.ndarray | None:
        """One Euler step of the speed-clamped law (the field in Omega, the straight approach
        outside) from ``x`` (3,); None if the model fails there."""
        v, _, _ = self._law(x)
        if not np.isfinite(v).all():
            return None
        return x + dt * self._clamp(v)
