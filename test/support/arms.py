"""The arms of example-robot-data the any-arm tests use, and their teaching sessions.

``ARMS[name]`` holds the URDF, the hand and base frames of each arm ("" for the iCub: the
defaults). :func:`teach` writes a teaching bag of an arm (every joint of its URDF, in an order
shuffled per message) and :func:`learn` learns a model from it as ``stable-ds-learn`` does.
"""
from pathlib import Path

import numpy as np

from stable_ds_ros.robot.urdf import icub_urdf_path

ROBOTS = icub_urdf_path().parents[2]

ARMS = {
    "panda": {"urdf_path": str(ROBOTS / "panda_description/urdf/panda.urdf"),
              "ee_frame": "panda_hand_tcp", "base_frame": "panda_link0"},
    "ur5": {"urdf_path": str(ROBOTS / "ur_description/urdf/ur5_robot.urdf"),
            "ee_frame": "tool0", "base_frame": "base_link"},
    "icub": {"urdf_path": "", "ee_frame": "", "base_frame": ""},
}
#: A chain with continuous joints (the Kinova Jaco's joints 1, 4 and 6).
KINOVA = {"urdf_path": str(ROBOTS / "kinova_description/robots/kinova.urdf"),
          "ee_frame": "j2s6s200_end_effector", "base_frame": "base"}


def description(name, **changes):
    """The :class:`RobotDescription` of arm ``name`` (``changes`` replace fields)."""
    from stable_ds_ros.robot.description import RobotDescription

    fields = dict(KINOVA if name == "kinova" else ARMS[name])
    fields.update(changes)
    return RobotDescription(**fields)


def teach(name, folder: Path, seed: int = 0):
    """A teaching bag of arm ``name`` in ``folder``: ``(bag, hand at the end posture, kin)``."""
    from stable_ds_ros.demos.arm_teaching import write_arm_teaching_bag

    kin = description(name).kinematics(null_space_gain=0.2, velocity_limit=2.0)
    bag, end = write_arm_teaching_bag(Path(folder) / f"{name}_bag", kin, seed)
    return bag, kin.forward(end), kin


def learn(name, bag: Path, out: Path):
    """Learn arm ``name``'s bag with the learner's defaults and its robot; the model path."""
    from stable_ds_ros.learn_job import LearnOptions, learn_model, load_demonstrations, save_model

    options = LearnOptions(robot=description(name))
    demos, figures = load_demonstrations(bag, options)
    result = learn_model(demos, options, figures=figures, evaluate=False)
    return save_model(result, out)


def forward(name, joint_names, positions) -> np.ndarray:
    """Hand position of arm ``name`` from a joint state (names in any order)."""
    kin = description(name).kinematics()
    return kin.forward(kin.select(joint_names, positions))
