"""The robot parameter table: which URDF, which chain, which frames; shared by every node.

The learner (:data:`stable_ds_ros.learn_params.LEARNER_PARAMS` includes these rows, so
``stable-ds-learn`` has ``--robot-description``, ``--urdf-path``, ``--joints``, ``--ee-frame``
and ``--base-frame``), the controller and the simulated arm declare the same rows. With none of
the three sources given the robot is the bundled iCub's right arm. The values become a
:class:`stable_ds_ros.robot.description.RobotDescription`
(:meth:`~stable_ds_ros.robot.description.RobotDescription.from_values`).
"""
from __future__ import annotations

from .param_table import Param

#: QoS of ``robot_description_topic``: what robot_state_publisher offers (see the nodes).
ROBOT_DESCRIPTION_QOS = "reliable, transient local, depth 1"

ROBOT_PARAMS: tuple[Param, ...] = (
    Param("robot_description", "", "URDF XML of the robot, as robot_state_publisher's "
          "robot_description (one-shot: the XML or a file holding it); empty: "
          "robot_description_topic, urdf_path or the bundled iCub", read_only=True),
    Param("robot_description_topic", "", "std_msgs/String topic carrying the URDF ("
          f"{ROBOT_DESCRIPTION_QOS}, as robot_state_publisher publishes it; relative: in the "
          "node's namespace), e.g. robot_description; the node waits for it and says so in its "
          "diagnostics; empty: off", read_only=True, one_shot=False),
    Param("urdf_path", "", "URDF file of the robot; empty (and no robot_description): the iCub "
          "of example-robot-data", read_only=True),
    Param("joints", [""], "joints of the kinematic chain, in command order; [''] : the iCub's "
          "right arm, or the joints between base_frame and ee_frame", read_only=True),
    Param("ee_frame", "", "end-effector (hand) frame; empty: the iCub's r_hand (another robot "
          "must name it)", read_only=True),
    Param("base_frame", "", "frame of the task space (models, commands, markers); empty: the "
          "iCub's root_link, or the URDF's root link", read_only=True),
)

#: Names of the rows of :data:`ROBOT_PARAMS`.
ROBOT_PARAM_NAMES: tuple[str, ...] = tuple(p.name for p in ROBOT_PARAMS)

__all__ = ["ROBOT_DESCRIPTION_QOS", "ROBOT_PARAMS", "ROBOT_PARAM_NAMES"]
