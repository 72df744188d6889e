"""``/diagnostics`` for any node, following ``diagnostic_updater``'s conventions.

``diagnostic_updater`` is not on the registries here; this is a small helper of ours that
behaves like its ``Updater`` with one task. Two lines in a node's ``__init__``::

    from .diagnostics import Diagnostics
    self.diagnostics = Diagnostics(self, self._diagnose)  # _diagnose() -> Report

* one ``diagnostic_msgs/DiagnosticStatus`` per node, named after the node's fully qualified name
  (``/r1/stable_ds_controller``), ``hardware_id`` as given (default: empty);
* ``level`` OK, WARN, ERROR or STALE, a one-line ``message`` and key-value pairs a monitor can
  plot (numbers as decimal strings);
* published as a ``DiagnosticArray`` on the absolute ``/diagnostics`` (namespaces do not move
  it: an aggregator listens there), every ``period`` seconds (default 0.5 s, so >= 1 Hz), from
  a *steady-clock* timer: it keeps publishing when ``/clock`` stops under ``use_sim_time``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

# Levels as ints, defined without ROS beside the controller's states (``DiagnosticStatus``
# holds them as one byte each: b"\\x00" ... b"\\x03").
from ..robot.states import ERROR, LEVEL_NAMES, OK, STALE, WARN

TOPIC = "/diagnostics"


@dataclass(frozen=True)
class Report:
    """What a node's diagnostic task returns.

    Attributes
    ----------
    level : int
        0 OK, 1 WARN, 2 ERROR, 3 STALE (the values of ``DiagnosticStatus``).
    message : str
        One line: why the level is what it is.
    values : mapping
        Key-value pairs; values are turned into strings (floats with 6 significant digits).
    """

    level: int
    message: str
    values: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.level, bool) or not isinstance(self.level, int) \
                or self.level not in LEVEL_NAMES:
            raise ValueError(f"Report.level must be one of {sorted(LEVEL_NAMES)} (OK, WARN, ERROR,"
                             f" STALE), got {self.level!r}")


def format_value(value: object) -> str:
    """A value as the string a ``KeyValue`` holds (``nan``/``inf`` spelled as Python does)."""
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else str(value)
    return str(value)


def status_message(name: str, report: Report, hardware_id: str = "") -> DiagnosticStatus:
    """The ``DiagnosticStatus`` of ``report`` under ``name``."""
    return DiagnosticStatus(
        level=bytes([report.level]), name=name, message=str(report.message),
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=format_value(v)) for k, v in report.values.items()])


class Diagnostics:
    """Publish ``task()`` (a :class:`Report`) for ``node`` on ``/diagnostics`` every ``period`` s.

    Parameters
    ----------
    node : rclpy.node.Node
    task : callable () -> Report
        Called from the timer; if it raises, an ERROR status names the exception (the node
        keeps running).
    period : float
        Publishing period [s] on the steady clock (default 0.5).
    hardware_id : str
    """

    def __init__(self, node, task: Callable[[], Report], period: float = 0.5,
                 hardware_id: str = "") -> None:
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise ValueError(f"Diagnostics period must be a finite number > 0 [s], got {period!r}")
        if not callable(task):
            raise TypeError(f"Diagnostics task must be callable, got {type(task).__name__}")
        self.node = node
        self.task = task
        self.hardware_id = hardware_id
        self.name = node.get_fully_qualified_name()
        self.publisher = node.create_publisher(DiagnosticArray, TOPIC, 10)
        self.timer = node.create_timer(float(period), self.update,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    def update(self) -> DiagnosticStatus:
        """Run the task and publish its status now (also what the timer does); return it."""
        try:
            report = self.task()
            if not isinstance(report, Report):
                raise TypeError(f"diagnostic task returned {type(report).__name__}, not Report")
        except Exception as exc:  # diagnostics must never stop the node
            report = Report(ERROR, f"diagnostic task failed: {type(exc).__name__}: {exc}")
        status = status_message(self.name, report, self.hardware_id)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(array)
        return status


__all__ = ["Diagnostics", "ERROR", "LEVEL_NAMES", "OK", "Report", "STALE", "TOPIC", "WARN",
           "format_value", "status_message"]
