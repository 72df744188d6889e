"""The controller's states: one enum with its stable codes, levels and meanings. No ROS.

As moveit_servo's ``StatusCode`` with its code-to-message map: :class:`State` is the code
(``~/status`` carries it as ``code``, ``/diagnostics`` the name as ``state``), :data:`MEANINGS`
what each one means and its diagnostic level (docs/robot.md lists them).
"""
from __future__ import annotations

from enum import IntEnum

# Diagnostic levels, the values of diagnostic_msgs/DiagnosticStatus (kept here without ROS).
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


class State(IntEnum):
    """Every state of the controller node, valued by the stable code of its status.

    The values never change; a new state gets the next free number (and a row in
    :data:`MEANINGS`).
    """

    CONVERGED = 0
    MOVING = 1
    DISABLED = 2
    NO_MODEL = 3
    WAITING_FOR_STATE = 4
    JOINT_LIMIT = 5
    SINGULARITY = 6
    INVALID_STATE = 7
    HALT_STALE_STATE = 8
    MODEL_ERROR = 9
    INTERNAL_ERROR = 10
    LOADING = 11

    @property
    def level(self) -> int:
        """Diagnostic level: OK, WARN, ERROR or STALE (a halt on stale input)."""
        return MEANINGS[self][0]

    @property
    def meaning(self) -> str:
        """What the state means, one line."""
        return MEANINGS[self][1]


MEANINGS = {
    State.CONVERGED: (OK, "hand within goal_tolerance of the target"),
    State.MOVING: (OK, "following the field"),
    State.DISABLED: (OK, "no command until ~/enable"),
    State.NO_MODEL: (WARN, "no model loaded yet"),
    State.WAITING_FOR_STATE: (WARN, "no joint state received yet"),
    State.JOINT_LIMIT: (WARN, "a joint is held at its position limit"),
    State.SINGULARITY: (WARN, "manipulability below threshold"),
    State.INVALID_STATE: (WARN, "a joint state with missing joints or NaN/inf was ignored"),
    State.HALT_STALE_STATE: (STALE, "joint state older than state_timeout: holding"),
    State.MODEL_ERROR: (ERROR, "the model's velocity is not finite (or it raised)"),
    State.INTERNAL_ERROR: (ERROR, "the control step raised"),
    State.LOADING: (WARN, "no model runs yet; the first one is being checked"),
}
"""State -> (diagnostic level, meaning)."""
