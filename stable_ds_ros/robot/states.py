"""The controller's states: status names, their stable codes and diagnostic levels. No ROS."""
from __future__ import annotations

from enum import IntEnum

WAITING_FOR_STATE = "WAITING_FOR_STATE"
MOVING = "MOVING"
CONVERGED = "CONVERGED"
JOINT_LIMIT = "JOINT_LIMIT"
SINGULARITY = "SINGULARITY"
HALT_STALE_STATE = "HALT_STALE_STATE"
INVALID_STATE = "INVALID_STATE"
MODEL_ERROR = "MODEL_ERROR"
DISABLED = "DISABLED"
STATES = (WAITING_FOR_STATE, MOVING, CONVERGED, JOINT_LIMIT, SINGULARITY, HALT_STALE_STATE,
          INVALID_STATE, MODEL_ERROR, DISABLED)
"""Every status the step reports."""

# Diagnostic levels, the values of diagnostic_msgs/DiagnosticStatus (kept here without ROS).
OK, WARN, ERROR, STALE = 0, 1, 2, 3


class State(IntEnum):
    """Every state of the controller node, with the stable ``code`` of its status.

    The values never change; a new state gets the next free number. ``~/status`` carries the
    code as ``code``, ``/diagnostics`` the name as ``state`` (docs/robot.md lists them).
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
        return _LEVELS[self]


_LEVELS = {
    State.CONVERGED: OK, State.MOVING: OK, State.DISABLED: OK,
    State.NO_MODEL: WARN, State.LOADING: WARN, State.WAITING_FOR_STATE: WARN,
    State.JOINT_LIMIT: WARN,
    State.SINGULARITY: WARN, State.INVALID_STATE: WARN,
    State.HALT_STALE_STATE: STALE, State.MODEL_ERROR: ERROR, State.INTERNAL_ERROR: ERROR,
}
