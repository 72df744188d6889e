"""The iCub hand target of the controller tests (``test_closed_loop``, ``test_controller_*``,
the ``model_files`` fixture of ``conftest.py``) and the package's reaching demonstrations
around it (:mod:`stable_ds_ros.demos.reaching`)."""
import numpy as np

from stable_ds_ros.demos.reaching import TARGET_POSTURE as _POSTURE
from stable_ds_ros.demos.reaching import reaching_demos
from stable_ds_ros.robot import ArmKinematics

#: A posture well inside the joint limits; the demonstrations end at its hand position.
TARGET_POSTURE = list(_POSTURE)
KIN = ArmKinematics()
TARGET = KIN.forward(np.array(TARGET_POSTURE))

__all__ = ["KIN", "TARGET", "TARGET_POSTURE", "reaching_demos"]
