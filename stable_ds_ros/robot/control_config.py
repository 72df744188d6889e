"""The knobs of the control step (:class:`.control.ArmController`), validated. No ROS."""
from __future__ import annotations

import math
from dataclasses import dataclass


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
    enable_ramp : float
        After :meth:`ArmController.enable` the DS velocity is scaled from 0 to 1 over this many
        seconds, and after a model swap, a goal move or a crossing of Omega's boundary the
        previous command blends into the new law over it [s]; 0: at once.
    max_goal_shift : float
        Farthest goal [m] from the learned target x* that :meth:`ArmController.set_goal`
        accepts; 0: the goal cannot move.
    outside_speed : float
        Hand speed [m/s] of the straight-line approach to the goal while the hand is outside
        Omega, where the learned field is an extrapolation.
    max_model_shift : float
        Farthest x* [m] of a new model from the current goal that is taken while enabled
        (:func:`.handoff.accept_model`); a farther one only while disabled.
    """

    rate: float = 100.0
    max_speed: float = 0.15
    goal_tolerance: float = 0.005
    state_timeout: float = 0.1
    max_tracking_error: float = 0.05
    hold_orientation: bool = False
    enable_ramp: float = 0.2
    max_goal_shift: float = 0.1
    outside_speed: float = 0.03
    max_model_shift: float = 0.1

    def __post_init__(self) -> None:
        for name in ("rate", "max_speed", "goal_tolerance", "state_timeout", "max_tracking_error",
                     "outside_speed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"ControllerConfig.{name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ControllerConfig.{name} must be finite and > 0, got {value}")
        for name in ("enable_ramp", "max_goal_shift", "max_model_shift"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and value >= 0):
                raise ValueError(f"ControllerConfig.{name} must be finite and >= 0, got "
                                 f"{value!r}")
        if not isinstance(self.hold_orientation, bool):
            raise TypeError(f"ControllerConfig.hold_orientation must be a bool, got "
                            f"{self.hold_orientation!r}")
