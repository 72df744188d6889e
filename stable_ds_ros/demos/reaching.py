"""Synthetic reaching demonstrations around a hand target in the iCub's right-arm workspace,
and the quadratic-candidate model fitted to them: the stand-in field of the controller
benchmarks (``benchmarks/controller_step.py``, ``benchmarks/loop_jitter.py``)."""
from __future__ import annotations

import numpy as np

from ..learning.config import LearnerConfig
from ..learning.demonstration import Demonstration
from ..learning.stable_ds import StableDS, learn

#: A posture well inside the joint limits; the demonstrations end at its hand position.
TARGET_POSTURE = (-0.5, 1.25, 0.24, 1.32, 0.0, 0.0, 0.0)


def reaching_demos(target: np.ndarray) -> list[Demonstration]:
    """Four minimum-jerk reaches of 2 s from the corners of a 4 cm tetrahedron around
    ``target`` to ``target``, bent sideways 1 cm."""
    t = np.linspace(0.0, 2.0, 51)
    s = 10 * (t / 2) ** 3 - 15 * (t / 2) ** 4 + 6 * (t / 2) ** 5
    demos = []
    for corner in np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * 0.04:
        bend = np.cross(corner, [0.0, 0.0, 1.0])
        bend *= 0.01 / np.linalg.norm(bend)
        path = target + corner - corner * s[:, None] + np.sin(np.pi * s)[:, None] * bend
        demos.append(Demonstration(t, path))
    return demos


def reaching_model(target: np.ndarray, n_hidden: int) -> StableDS:
    """:func:`reaching_demos` fitted with ``learn`` (candidate L_q, ``n_hidden`` neurons,
    5000 constraint candidates, seed 1)."""
    config = LearnerConfig(n_hidden=n_hidden, n_candidates=5000)
    return learn(reaching_demos(target), candidate="quadratic", config=config, seed=1)
