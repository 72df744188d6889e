"""Joint parameters of a simulated arm from its own inertia, for arms without a table of their own.

:class:`~stable_ds_ros.robot.dynamics.DynamicArm` takes the iCub's joint parameters from
:data:`~stable_ds_ros.robot.dynamics.JOINT_DEFAULTS`; any other chain gets them from its URDF's
masses and inertias here: PD gains from the joint-space mass matrix and a bandwidth, torque
limits that can hold the arm against gravity.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin


def inertial_defaults(mass_diagonal: np.ndarray, bandwidth: float) -> dict[str, np.ndarray]:
    r"""Joint parameters of a chain from the diagonal of its joint-space mass matrix.

    With :math:`m_i` the diagonal of the mass matrix at the initial posture and :math:`\omega`
    the ``bandwidth`` [rad/s]: armature :math:`A = 0.1\,m`, stiffness
    :math:`K = (m + A)\,\omega^2`, damping :math:`D = 2 (m + A)\,\omega` (critical), viscous
    friction :math:`b = 0.05\,D` and Coulomb friction :math:`f_c = 0.01\,D \cdot 1\,\mathrm{rad/s}`
    (about the proportions of the iCub's table, docs/dynamics.md).
    """
    if not (isinstance(bandwidth, (int, float)) and math.isfinite(bandwidth) and bandwidth > 0):
        raise ValueError(f"bandwidth must be a finite number > 0 [rad/s], got {bandwidth!r}")
    mass_diagonal = np.asarray(mass_diagonal, dtype=float)
    armature = 0.1 * mass_diagonal
    inertia = mass_diagonal + armature
    damping = 2.0 * inertia * bandwidth
    return {"armature": armature, "joint_stiffness": inertia * bandwidth ** 2,
            "joint_damping": damping, "viscous_damping": 0.05 * damping,
            "coulomb_friction": 0.01 * damping}


def gravity_torque_bound(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """An upper bound of each joint's gravity torque over all postures, (nv,) in model order.

    Joint :math:`j` carries the links :math:`k` of its subtree; none of their centres of mass
    can be farther from its axis than the chain's length from joint :math:`j` to that centre
    (joint origins to the next, then to the centre, measured at ``q``), so
    :math:`|g_j| \\le g \\sum_k m_k L_{jk}` for a revolute joint and :math:`g \\sum_k m_k` for a
    prismatic one.
    """
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    g = float(np.linalg.norm(model.gravity.linear))
    bound = np.zeros(model.nv)
    origin = [data.oMi[i].translation for i in range(model.njoints)]
    for j in range(1, model.njoints):
        prismatic = "P" in model.joints[j].shortname().replace("JointModel", "")[:2]
        total = 0.0
        for k in model.subtrees[j]:
            mass = model.inertias[k].mass
            com = data.oMi[k].act(model.inertias[k].lever)
            length, i = float(np.linalg.norm(com - origin[k])), k
            while i != j:
                parent = model.parents[i]
                length += float(np.linalg.norm(origin[i] - origin[parent]))
                i = parent
            total += mass * (1.0 if prismatic else length)
        bound[model.joints[j].idx_v] = g * total
    return bound


def arm_defaults(model: pin.Model, q: np.ndarray, perm: np.ndarray, bandwidth: float
                 ) -> dict[str, np.ndarray]:
    """:func:`inertial_defaults` at ``q`` (model order) plus ``torque_limit``, in chain order
    (``perm``: chain index -> model index).

    The torque limit is the URDF's effort limit, raised to twice :func:`gravity_torque_bound`
    where it could not hold the arm (an arm built with a counterbalance, as the PR2's; the
    simulation has none), 1e4 N m where the URDF states none.
    """
    mass = pin.crba(model, model.createData(), q).diagonal()[perm]
    found = inertial_defaults(mass, bandwidth)
    stated = np.asarray(model.effortLimit, dtype=float)[perm]
    stated = np.where((stated > 0) & (stated < 1e4), stated, 1e4)
    found["torque_limit"] = np.maximum(stated, 2.0 * gravity_torque_bound(model, q)[perm])
    return found


__all__ = ["arm_defaults", "gravity_torque_bound", "inertial_defaults"]
