"""Synthetic reaching demonstrations around a hand target in the iCub's right-arm workspace.

Shared by the controller tests (``test_closed_loop``, ``test_controller_*``) and the
``model_files`` fixture of ``conftest.py``.
"""
import numpy as np

from stable_ds_ros.learning import Demonstration
from stable_ds_ros.robot import ArmKinematics

# A posture well inside the joint limits; the demonstrations end at its hand position.
TARGET_POSTURE = [-0.5, 1.25, 0.24, 1.32, 0.0, 0.0, 0.0]
KIN = ArmKinematics()
TARGET = KIN.forward(np.array(TARGET_POSTURE))


def reaching_demos(target: np.ndarray) -> list:
    """Four minimum-jerk reaches from the corners of a tetrahedron (4 cm), bent sideways 1 cm."""
    t = np.linspace(0.0, 2.0, 51)
    s = 10 * (t / 2) ** 3 - 15 * (t / 2) ** 4 + 6 * (t / 2) ** 5
    demos = []
    for corner in np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * 0.04:
        bend = np.cross(corner, [0.0, 0.0, 1.0])
        bend *= 0.01 / np.linalg.norm(bend)
        path = target + corner - corner * s[:, None] + np.sin(np.pi * s)[:, None] * bend
        demos.append(Demonstration(t, path))
    return demos
