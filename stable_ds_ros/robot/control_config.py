"""The knobs of the control step (:class:`.control.ArmController`): their rows and the
validated dataclass. No ROS.

:data:`CONFIG_PARAMS` is the one home of each knob's default, range and description: the
controller node's table (:data:`stable_ds_ros.controller_params.CONTROLLER_PARAMS`) includes the
rows, :class:`ControllerConfig` takes its defaults from them and checks its values against their
ranges (:func:`stable_ds_ros.param_table.check_values`), once, when it is built.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from ..param_table import Param, check_values, defaults

#: The ControllerConfig fields as parameter rows (``read_only``: fixed once the node runs).
CONFIG_PARAMS: tuple[Param, ...] = (
    Param("rate", 100.0, "control loop rate [Hz]", range=(1.0, 1000.0), read_only=True),
    Param("max_speed", 0.15, "hand speed clamp [m/s]", range=(0.001, 2.0)),
    Param("goal_tolerance", 0.005, "distance to target counted as CONVERGED [m]",
          range=(1e-4, 0.5)),
    Param("state_timeout", 0.1, "joint state age that halts the arm [s], on the node clock and "
          "on a steady clock", range=(0.005, 10.0)),
    Param("max_tracking_error", 0.05, "joint drift from the integrated reference that restarts "
          "it from the measurement [rad]", range=(1e-3, 3.0)),
    Param("hold_orientation", False, "hold the hand orientation of the first state",
          read_only=True),
    Param("enable_ramp", 0.2, "after enabling (and after a model swap) the command ramps in "
          "over this time [s]", range=(0.0, 10.0)),
    Param("max_goal_shift", 0.1, "farthest goal on ~/goal from the learned target x* [m]; "
          "farther goals are refused (0: the goal cannot move)", range=(0.0, 1.0)),
    Param("outside_speed", 0.03, "hand speed [m/s] of the straight-line approach to the goal "
          "while the hand is outside Omega, where the learned field is an extrapolation",
          range=(0.001, 1.0)),
    Param("max_model_shift", 0.1, "farthest x* of a new model (announced or set) from the "
          "current goal taken while enabled [m]; a farther model is taken only while disabled "
          "(the arm moves there after ~/enable)", range=(0.0, 1.0)),
)

_DEFAULTS = defaults(CONFIG_PARAMS)


@dataclass(frozen=True)
class ControllerConfig:
    """Knobs of the control step; defaults and ranges are those of :data:`CONFIG_PARAMS`.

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

    Raises
    ------
    TypeError, ValueError
        A value of the wrong type or outside its row's range, naming the field, the range and
        the value (:func:`stable_ds_ros.param_table.check_value`).
    """

    rate: float = _DEFAULTS["rate"]
    max_speed: float = _DEFAULTS["max_speed"]
    goal_tolerance: float = _DEFAULTS["goal_tolerance"]
    state_timeout: float = _DEFAULTS["state_timeout"]
    max_tracking_error: float = _DEFAULTS["max_tracking_error"]
    hold_orientation: bool = _DEFAULTS["hold_orientation"]
    enable_ramp: float = _DEFAULTS["enable_ramp"]
    max_goal_shift: float = _DEFAULTS["max_goal_shift"]
    outside_speed: float = _DEFAULTS["outside_speed"]
    max_model_shift: float = _DEFAULTS["max_model_shift"]

    def __post_init__(self) -> None:
        check_values(CONFIG_PARAMS, {f.name: getattr(self, f.name) for f in fields(self)},
                     prefix="ControllerConfig.")


__all__ = ["CONFIG_PARAMS", "ControllerConfig"]
