"""One row of a parameter table: the form every node's options are declared in, and what comes
from the rows (defaults, the check of a value, the flags of a CLI).

Every node has one table, a tuple of :class:`Param`: the learner
:data:`stable_ds_ros.learn_params.LEARNER_PARAMS`, the controller
:data:`stable_ds_ros.controller_params.CONTROLLER_PARAMS`, the simulated arm
:data:`stable_ds_ros.sim_arm_params.SIM_ARM_PARAMS`, the recorder and the bag player
:data:`stable_ds_ros.bags.options.RECORD_PARAMS` and
:data:`~stable_ds_ros.bags.options.PLAY_PARAMS`; the robot's rows
:data:`stable_ds_ros.robot_params.ROBOT_PARAMS` are shared by the nodes that need the arm.
Nodes declare their ROS parameters from a table
(:func:`stable_ds_ros.nodes._params.spec_from_table`), CLIs build their flags from it
(:func:`add_arguments`) and the option dataclasses check their values with its ranges
(:func:`check_values`). This module imports nothing of the package: every layer may use it.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    """One option of a node (and, where ``one_shot``, a flag of its CLI).

    Attributes
    ----------
    name : str
        Parameter name (node), field name (the options dataclass); the CLI flag is
        ``--`` + name with ``-`` for ``_`` unless ``flags`` says otherwise.
    default : bool, int, float, str or list
        Default value; its type is the parameter's type.
    description : str
        One line for ``ros2 param describe`` and ``--help``.
    range : (low, high), optional
        Closed range of a number (of each element of a list of numbers); ``high`` may be inf.
    choices : tuple of str, optional
        Admissible values of a string.
    read_only : bool
        Fixed once the node runs (topics, folders).
    one_shot : bool
        Also a flag of the CLI (False: only meaningful for the live node).
    config : bool
        A field of the node's configuration dataclass (the learner's LearnerConfig).
    flags : tuple of str
        The CLI's spelling when it is not ``--name`` (e.g. ``("--all", "-a")``); a word without
        a leading ``-`` is a positional argument.
    metavar : str, optional
        The value's name in ``--help``.
    const : object, optional
        The value of the flag given without one (``--clock`` alone: 100 Hz).
    dynamic_typing : bool
        The ROS parameter may change type (a number or a list of numbers).
    """

    name: str
    default: object
    description: str
    range: tuple | None = None
    choices: tuple | None = None
    read_only: bool = False
    one_shot: bool = True
    config: bool = False
    flags: tuple = ()
    metavar: str | None = None
    const: object = None
    dynamic_typing: bool = False


def defaults(rows: Iterable[Param]) -> dict:
    """``{name: default}`` of ``rows`` (lists copied): what a node's shipped YAML holds."""
    return {p.name: list(p.default) if isinstance(p.default, list) else p.default for p in rows}


def range_text(span: tuple) -> str:
    """A closed range as the error messages write it: ``in [low, high]``, or ``>= low``."""
    low, high = span
    return f">= {low!r}" if high == math.inf else f"in [{low!r}, {high!r}]"


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_value(param: Param, value, label: str | None = None) -> None:
    """Raise TypeError (wrong type) or ValueError (outside the range or the choices, not
    finite) naming ``label`` (default the parameter's name), what it must be and ``value``."""
    label = param.name if label is None else label
    default = param.default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise TypeError(f"{label} must be a bool, got {value!r}")
        return
    if _is_number(default):
        whole = isinstance(default, int)
        if not _is_number(value) or (whole and not isinstance(value, int)):
            raise TypeError(f"{label} must be {'an integer' if whole else 'a number'}, got "
                            f"{value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{label} must be finite, got {value!r}")
        if param.range is not None and not param.range[0] <= value <= param.range[1]:
            raise ValueError(f"{label} must be {range_text(param.range)}, got {value!r}")
        return
    if isinstance(default, str):
        if not isinstance(value, str):
            raise TypeError(f"{label} must be a string, got {value!r}")
        if param.choices is not None and value not in param.choices:
            raise ValueError(f"{label} must be one of {', '.join(param.choices)}, got {value!r}")


def check_values(rows: Iterable[Param], values: Mapping, prefix: str = "",
                 labels: Mapping[str, str] | None = None) -> None:
    """:func:`check_value` for every row whose name is in ``values``; a message names the
    parameter as ``prefix + name`` (or as ``labels[name]``, e.g. a CLI flag)."""
    labels = labels or {}
    for param in rows:
        if param.name in values:
            check_value(param, values[param.name], labels.get(param.name, prefix + param.name))


def flag_of(param: Param) -> str:
    """The CLI flag of a row: its first ``flags`` entry, else ``--`` + name with dashes."""
    return param.flags[0] if param.flags else "--" + param.name.replace("_", "-")


def add_arguments(parser, rows: Iterable[Param], *, overlay: bool = False) -> None:
    """Add one argparse argument per ``one_shot`` row of ``rows`` to ``parser``.

    Help is the row's description with its default. A bool is a switch, a list takes one or
    more values, anything else one value of the default's type (``const``: the value may be
    left out). ``overlay=False``: arguments default to the rows' defaults, and choices and
    ranges are left to the options' own check (one error line). ``overlay=True`` (the learner's
    one-shot CLI, whose flags overlay a parameter file): every argument defaults to None, a
    bool has ``--no-`` too, and choices are argparse's.
    """
    for param in rows:
        if not param.one_shot:
            continue
        flags = param.flags or (flag_of(param),)
        positional = not flags[0].startswith("-")
        where = {} if positional else {"dest": param.name}
        shown = repr(param.default) if param.default == "" else param.default
        help_text = param.description if positional else f"{param.description} (default {shown})"
        if isinstance(param.default, bool):
            if overlay:
                group = parser.add_mutually_exclusive_group()
                group.add_argument(*flags, **where, action="store_true", default=None,
                                   help=help_text)
                group.add_argument("--no-" + flags[0][2:], dest=param.name,
                                   action="store_false")
            else:
                parser.add_argument(*flags, **where, action="store_true",
                                    default=param.default, help=help_text)
            continue
        default = None if overlay else defaults([param])[param.name]
        metavar = param.metavar or param.name.upper()
        if isinstance(param.default, list):  # e.g. --joints J1 J2 ...
            metavar = param.metavar or (param.name[:-1] if param.name.endswith("s")
                                        else param.name).upper()
            parser.add_argument(*flags, **where, nargs="+", metavar=metavar, help=help_text,
                                **({} if positional else {"default": default}))
            continue
        choices = param.choices if overlay else None
        extra = {} if param.const is None else {"nargs": "?", "const": param.const}
        parser.add_argument(*flags, **where, type=type(param.default), default=default,
                            choices=choices, metavar=None if choices else metavar,
                            help=help_text, **extra)


__all__ = ["Param", "add_arguments", "check_value", "check_values", "defaults", "flag_of",
           "range_text"]
