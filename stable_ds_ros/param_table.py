"""One row of a parameter table: the form every node's options are declared in.

:data:`stable_ds_ros.learn_params.LEARNER_PARAMS` and
:data:`stable_ds_ros.robot_params.ROBOT_PARAMS` are tuples of :class:`Param`; nodes declare their
ROS parameters from them (:func:`stable_ds_ros.nodes._params.spec_from_table`) and CLIs build
their flags from them.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    """One option of a node (and, where ``one_shot``, a flag of its CLI).

    Attributes
    ----------
    name : str
        Parameter name (node), field name (LearnOptions / LearnerConfig); the CLI flag is
        ``--`` + name with ``-`` for ``_``.
    default : bool, int, float, str or list of str
        Default value; its type is the parameter's type.
    description : str
        One line for ``ros2 param describe`` and ``--help``.
    range : (low, high), optional
        Closed range of a number.
    choices : tuple of str, optional
        Admissible values of a string.
    read_only : bool
        Fixed once the node runs (topics, folders).
    one_shot : bool
        Also a flag of the one-shot CLI (False: only meaningful for the live node).
    config : bool
        A :class:`~stable_ds_ros.learning.LearnerConfig` field.
    """

    name: str
    default: object
    description: str
    range: tuple | None = None
    choices: tuple | None = None
    read_only: bool = False
    one_shot: bool = True
    config: bool = False


__all__ = ["Param"]
