"""The simulated arm's parameter table: every parameter of ``stable_ds_sim_arm``, declared once.

One :class:`~stable_ds_ros.param_table.Param` per parameter, in the learner's form: the node
(:mod:`stable_ds_ros.nodes.sim_arm`) declares its ROS parameters from :data:`SIM_ARM_PARAMS`,
``config/sim_arm.yaml`` holds :data:`DEFAULTS` (a test checks it). The robot's rows are the shared
:data:`stable_ds_ros.robot_params.ROBOT_PARAMS`, as for the controller and the learner. The
arm's own checks are those of :class:`~stable_ds_ros.robot.dynamics.DynamicArm` and
:class:`~stable_ds_ros.robot.sim.SimulatedArm`. No node code (no rclpy).
"""
from __future__ import annotations

from .param_table import Param, defaults
from .robot.chain import DEFAULT_ARM_JOINTS, HOME_POSTURE
from .robot.dynamics import JOINT_DEFAULTS
from .robot_params import ROBOT_PARAMS

#: ``joint_stiffness`` / ``joint_damping``: index into :data:`JOINT_DEFAULTS`.
GAINS = {"joint_stiffness": 1, "joint_damping": 2}
_GAIN_UNITS = {"joint_stiffness": "K [N m/rad]", "joint_damping": "D [N m s/rad]"}


def default_gains(name: str, joints=DEFAULT_ARM_JOINTS) -> list[float]:
    """The per-joint default of gain ``name`` for ``joints`` (:data:`JOINT_DEFAULTS`)."""
    return [float(JOINT_DEFAULTS[j][GAINS[name]]) for j in joints]


def _gain(name: str) -> Param:
    return Param(name, default_gains(name), f"PD gain {_GAIN_UNITS[name]} of the joint loop "
                 f"(dynamics only): one number for every joint (-p {name}:=0.0, or a 1-element "
                 f"array), or one per joint of `joints`; the default is the per-joint table "
                 f"JOINT_DEFAULTS (docs/dynamics.md) of an iCub chain; another arm's gains come "
                 f"from its inertia (joint_bandwidth)", range=(0.0, 1.0e4), dynamic_typing=True)


SIM_ARM_PARAMS: tuple[Param, ...] = (
    Param("rate", 100.0, "simulation and /joint_states rate [Hz]", range=(1.0, 2000.0),
          read_only=True),
    Param("dynamics", True, "true: rigid-body arm (Pinocchio ABA, joint PD loop, 1 kHz "
          "sub-steps); false: first-order lag on the joint targets", read_only=True),
    _gain("joint_stiffness"),
    _gain("joint_damping"),
    Param("gravity_compensation", True, "dynamics: add the model's gravity torque g(q) to the "
          "motor torque"),
    Param("wait_for_subscriber", True, "publish the initial state without simulating until "
          "joint_states has a subscriber (so whoever listens first sees the arm from its "
          "initial state)", read_only=True),
    Param("push_duration", 0.2, "how long a ~/push_force wrench acts [s]", range=(0.001, 10.0)),
    Param("time_constant", 0.05, "lag model: first-order lag of every joint [s]; dynamics: of "
          "the joints outside the chain", range=(0.001, 10.0)),
    Param("max_velocity", 3.0, "lag model: joint speed cap of the simulated motors [rad/s]",
          range=(0.01, 100.0)),
    Param("initial_joints", list(DEFAULT_ARM_JOINTS), "joints given an initial position (this "
          "default, the iCub's arm, is ignored on another robot: its chain starts at its rest "
          "posture)", read_only=True),
    Param("initial_positions", list(HOME_POSTURE), "initial positions of initial_joints [rad]",
          read_only=True),
    Param("joint_bandwidth", 40.0, "dynamics, a chain other than the iCub's: PD gains K = M_ii "
          "w^2, D = 2 M_ii w from the joint-space mass matrix M at the initial posture and this "
          "w [rad/s]", range=(1.0, 500.0), read_only=True),
    *ROBOT_PARAMS,
)

#: ``{name: Param}`` of :data:`SIM_ARM_PARAMS`.
PARAMS: dict[str, Param] = {p.name: p for p in SIM_ARM_PARAMS}

#: ``{name: default}``: what ``config/sim_arm.yaml`` holds.
DEFAULTS: dict = defaults(SIM_ARM_PARAMS)

__all__ = ["DEFAULTS", "GAINS", "PARAMS", "SIM_ARM_PARAMS", "default_gains"]
