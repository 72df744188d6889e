"""What the experiment's lanes are started with: the robot and its chain, the isolated DDS
environment, the start posture from the teaching bag, and the parameter file of a controller +
simulated arm pair."""
from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from ..bags import BagReader
from ..demos.samples import MARKER_TOPIC
from ..nodes.domain import isolate
from ..robot.description import RobotDescription
from ..robot.kinematics import DEFAULT_ARM_JOINTS, TORSO_JOINTS

#: Robots of ``stable-ds-demo --robot``: the iCub (bundled bag) and those of ``config/NAME.yaml``.
ROBOTS = ("icub", "panda", "ur5")

#: The torso helps the arm: without it the iCub's right hand sits on a joint limit
#: (r_shoulder_roll = 0) at the demonstrations' end and some starts cannot be recovered.
CHAIN = (*TORSO_JOINTS, *DEFAULT_ARM_JOINTS)


def isolated_environment(domain_id: int | None = None) -> dict:
    """A copy of ``os.environ`` on a DDS domain of this process's own (claimed when
    ``domain_id`` is None, :func:`~stable_ds_ros.nodes.domain.isolate`), on this machine only."""
    env = isolate(dict(os.environ), domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def posture_from_bag(bag, joints: Sequence[str] = CHAIN, topic: str = "/joint_states",
                     marker_topic: str = MARKER_TOPIC) -> np.ndarray:
    """Joint positions (n,) of ``joints`` at the first ``stop`` marker: where the tutor ended.

    Raises
    ------
    ValueError
        No ``stop`` marker after a joint state in the bag.
    """
    reader = BagReader(bag)
    last = None
    for name, msg, _ in reader.messages([topic, marker_topic]):
        if name == topic:
            last = msg
        elif msg.data.strip().lower() == "stop" and last is not None:
            index = {n: i for i, n in enumerate(last.name)}
            missing = [j for j in joints if j not in index]
            if missing:
                raise ValueError(f"{bag}: {topic} lacks joints {missing}")
            return np.array([last.position[index[j]] for j in joints], dtype=float)
    raise ValueError(f"{bag}: no 'stop' marker on {marker_topic} after a message on {topic}")


def robot_description(name: str) -> RobotDescription:
    """The robot ``name`` of :data:`ROBOTS`: the bundled iCub, or ``config/NAME.yaml``'s
    controller block (in the source tree, else in the installed share folder)."""
    if name not in ROBOTS:
        raise ValueError(f"robot must be one of {list(ROBOTS)}, got {name!r}")
    if name == "icub":
        return RobotDescription()
    relative = Path("config") / f"{name}.yaml"
    candidates = [Path(__file__).resolve().parents[2] / relative,
                  Path(sys.prefix) / "share" / "stable_ds_ros" / relative]
    path = next((c for c in candidates if c.is_file()), None)
    if path is None:
        raise FileNotFoundError(f"{relative} found in none of {[str(c) for c in candidates]}")
    values = yaml.safe_load(path.read_text())["/**/stable_ds_controller"]["ros__parameters"]
    return RobotDescription.from_values(values)


def _floats(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def _names(values) -> str:
    return "[" + ", ".join(values) + "]"


def _value(key: str, value) -> str:
    return f"    {key}: '{value}'" if isinstance(value, str) else f"    {key}: {value!r}"


def lane_params(namespace: str, model_path: str | Path | None, joints: Sequence[str],
                posture: Sequence[float], controller: dict | None = None,
                sim_arm: dict | None = None, robot: RobotDescription | None = None) -> str:
    """Parameter YAML of one lane's controller and simulated arm (topics relative to the lane);
    ``controller`` and ``sim_arm``: extra parameters of each; ``robot``: the URDF and frames of
    both (default the iCub)."""
    robot = robot or RobotDescription()
    rows = {"urdf_path": robot.urdf_path, "ee_frame": robot.ee_frame,
            "base_frame": robot.base_frame}
    controller = {**{k: v for k, v in rows.items() if v}, **(controller or {})}
    sim_arm = {**{k: v for k, v in rows.items() if v}, **(sim_arm or {})}
    lines = [f"{namespace}/stable_ds_controller:", "  ros__parameters:",
             f"    model_path: '{model_path or ''}'",
             f"    joints: {_names(joints)}",
             f"    rest_positions: {_floats(posture)}",
             "    forward_command_topic: ''"]
    lines += [_value(key, value) for key, value in controller.items()]
    lines += [f"{namespace}/stable_ds_sim_arm:", "  ros__parameters:",
              f"    joints: {_names(joints)}",
              f"    initial_joints: {_names(joints)}",
              f"    initial_positions: {_floats(posture)}"]
    lines += [_value(key, value) for key, value in sim_arm.items()]
    return "\n".join(lines) + "\n"
