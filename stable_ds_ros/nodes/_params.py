"""Node parameters: declaring them with descriptors, setting one on another node."""
from __future__ import annotations

from collections.abc import Iterable

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    ParameterValue,
)
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup


def describe(description: str, *, read_only: bool = False,
             float_range: tuple[float, float] | None = None,
             int_range: tuple[int, int] | None = None) -> ParameterDescriptor:
    """Return a ParameterDescriptor with an optional closed range (``step`` 0: any value inside)."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if float_range is not None:
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(float_range[0]), to_value=float(float_range[1]), step=0.0)]
    if int_range is not None:
        desc.integer_range = [IntegerRange(
            from_value=int(int_range[0]), to_value=int(int_range[1]), step=0)]
    return desc


def spec_from_table(rows: Iterable) -> dict:
    """``{name: (default, descriptor)}`` from :class:`~stable_ds_ros.param_table.Param` rows
    (e.g. :data:`stable_ds_ros.controller_params.CONTROLLER_PARAMS`).

    A range applies as a float or an integer range after the type of the default (of its
    elements, for a list); ``dynamic_typing`` rows may change type.
    """
    spec = {}
    for row in rows:
        sample = row.default[0] if isinstance(row.default, list) and row.default else row.default
        number = isinstance(sample, (int, float)) and not isinstance(sample, bool)
        real = isinstance(sample, float)
        desc = describe(row.description, read_only=row.read_only,
                        float_range=row.range if number and real else None,
                        int_range=row.range if number and not real else None)
        desc.dynamic_typing = row.dynamic_typing
        spec[row.name] = (row.default, desc)
    return spec


def declare_all(node, spec: dict) -> dict:
    """Declare ``{name: (default, descriptor)}`` on ``node``; return ``{name: value}``."""
    values = {}
    for name, (default, descriptor) in spec.items():
        values[name] = node.declare_parameter(name, default, descriptor).value
    return values


class RemoteParameter:
    """Sets a string parameter of another node through its ``set_parameters`` service.

    Parameters
    ----------
    node : rclpy.node.Node
        Owns the service client (one, re-created when the target node changes).
    name : str
        The parameter to set.
    """

    def __init__(self, node, name: str) -> None:
        self._node = node
        self.name = name
        self._group = MutuallyExclusiveCallbackGroup()
        self._client = None

    def set(self, target: str, value: str, answered) -> bool:
        """Ask ``target`` to set :attr:`name` to ``value``; False if its service is not up.

        ``answered(reason)`` is called later with ``None`` on success, else the reason of the
        refusal or failure.
        """
        service = target + "/set_parameters"
        if self._client is None or self._client.srv_name != service:
            self._client = self._node.create_client(SetParameters, service,
                                                    callback_group=self._group)
        if not self._client.service_is_ready():
            return False
        request = SetParameters.Request(parameters=[ParameterMsg(
            name=self.name, value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                 string_value=value))])
        self._client.call_async(request).add_done_callback(
            lambda future: answered(_refusal(future)))
        return True


def _refusal(future) -> str | None:
    try:
        result = future.result().results[0]
    except Exception as exc:  # any failure of the call is reported, not raised
        return f"set_parameters failed: {exc}"
    return None if result.successful else f"refused: {result.reason}"
