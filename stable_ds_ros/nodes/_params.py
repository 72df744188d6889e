"""Small helpers for declaring node parameters with descriptors (shared by the nodes)."""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor


def describe(description: str, *, read_only: bool = False, float_range: tuple[float, float] | None = None,
             int_range: tuple[int, int] | None = None) -> ParameterDescriptor:
    """Return a ParameterDescriptor with an optional closed range (``step`` 0: any value inside)."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if float_range is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(float_range[0]),
                                                        to_value=float(float_range[1]), step=0.0)]
    if int_range is not None:
        desc.integer_range = [IntegerRange(from_value=int(int_range[0]), to_value=int(int_range[1]), step=0)]
    return desc


def declare_all(node, spec: dict) -> dict:
    """Declare ``{name: (default, descriptor)}`` on ``node``; return ``{name: value}``."""
    values = {}
    for name, (default, descriptor) in spec.items():
        values[name] = node.declare_parameter(name, default, descriptor).value
    return values
