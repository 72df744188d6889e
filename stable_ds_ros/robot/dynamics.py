"""A rigid-body simulated arm without ROS: Pinocchio forward dynamics under a joint-level PD loop.

:class:`DynamicArm` has the interface of :class:`~stable_ds_ros.robot.sim.SimulatedArm` (joint
targets and velocities in; positions, velocities and efforts out; ``push`` and ``offset``) and
adds an external wrench at the hand. The chain's joints are integrated with the articulated-body
algorithm (``pinocchio.aba``) of the URDF reduced to the chain (every other joint locked), at
1 kHz with semi-implicit Euler; the joints outside the chain keep the lag model of the base class.

Per sub-step of length :math:`h`, with :math:`e = q_t - q`, :math:`\\dot e = \\dot q_t - \\dot q`:

.. math::
    \\tau_m &= \\mathrm{clip}(K e + D \\dot e + g(q), \\pm\\tau_{max}) \\\\
    \\tau &= \\tau_m - b \\dot q - f_c \\tanh(\\dot q / v_f) + J^T F \\\\
    (M(q) + A + h B)\\,\\ddot q &= \\tau - C(q, \\dot q)\\dot q - g(q), \\quad
    B = D + h K + b + f_c / v_f \\,\\mathrm{sech}^2(\\dot q / v_f) \\\\
    \\dot q' &= \\dot q + h \\ddot q, \\quad q' = q + h \\dot q'

The :math:`h B` term makes the joint-local spring, dampers and friction implicit (linearised
backward Euler): :math:`K e' + D \\dot e'` evaluated at the *new* state equals the explicit
:math:`\\tau_m` minus :math:`h (D + h K) \\ddot q`. It is a diagonal term, so it rides on
Pinocchio's armature at no cost, and any gain the user sets stays stable at 1 kHz. A joint whose
motor torque saturates applies exactly :math:`\\pm\\tau_{max}` and drops its PD part from
:math:`B`. Joint limits are an inelastic clamp: a joint that would pass a limit stops on it
(position clipped, outward velocity zeroed).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin

from .chain import frame_id, reduced_model
from .inertial import arm_defaults
from .kinematics import ArmKinematics
from .sim import SimulatedArm

PHYSICS_DT = 0.001
"""Integration step [s] (1 kHz, the rate of the iCub's joint-level loops)."""

MAX_FORCE = 200.0
"""Largest external force [N] :meth:`DynamicArm.apply_wrench` takes (a hard shove)."""

MAX_TORQUE = 20.0
"""Largest external torque [N m] :meth:`DynamicArm.apply_wrench` takes."""

MAX_WRENCH_DURATION = 10.0  #: Longest wrench application [s].

# Per-joint defaults: armature A [kg m^2], stiffness K [N m/rad], damping D [N m s/rad],
# viscous friction b [N m s/rad], Coulomb friction f_c [N m]. Reasons in docs/dynamics.md: A is an
# assumed reflected rotor inertia (order 2e-6 kg m^2 through 100:1 for shoulder and elbow, 2e-7
# for the wrist), K puts every joint near a 40 rad/s (6 Hz) position bandwidth, D damps it
# near critically, b and f_c are a few percent of the gravity torques.
_ARM = {"shoulder_pitch": (0.02, 100.0, 5.0, 0.3, 0.3),
        "shoulder_roll": (0.02, 100.0, 5.0, 0.3, 0.3),
        "shoulder_yaw": (0.02, 60.0, 2.5, 0.2, 0.2),
        "elbow": (0.02, 60.0, 2.5, 0.2, 0.2),
        "wrist_prosup": (0.002, 5.0, 0.2, 0.01, 0.02),
        "wrist_pitch": (0.002, 5.0, 0.2, 0.01, 0.02),
        "wrist_yaw": (0.002, 5.0, 0.2, 0.01, 0.02)}
JOINT_DEFAULTS: dict[str, tuple[float, float, float, float, float]] = {
    **{f"{side}_{name}": values for side in ("r", "l") for name, values in _ARM.items()},
    **{f"torso_{name}": (0.05, 300.0, 15.0, 0.5, 0.5) for name in ("pitch", "roll", "yaw")},
}
"""(armature, joint_stiffness, joint_damping, viscous_damping, coulomb_friction) per joint."""

_FIELDS = ("armature", "joint_stiffness", "joint_damping", "viscous_damping", "coulomb_friction")


def _per_joint(name: str, value, joints: Sequence[str], field: int | None,
               fallback: dict | None = None) -> np.ndarray:
    """``value`` (scalar, (n,); None: ``fallback[name]`` or JOINT_DEFAULTS) as finite >= 0."""
    n = len(joints)
    if value is None and fallback is not None and name in fallback:
        value = fallback[name]
    if value is None:
        missing = [j for j in joints if j not in JOINT_DEFAULTS]
        if field is None or missing:
            raise ValueError(f"{name}: no default for joints {missing}; "
                             f"pass a scalar or a ({n},) array")
        return np.array([JOINT_DEFAULTS[j][field] for j in joints])
    if isinstance(value, bool):
        raise TypeError(f"{name} must be a number or a sequence of numbers, got {value!r}")
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}")
    if not (np.isfinite(arr).all() and (arr >= 0).all()):
        raise ValueError(f"{name} must be finite and >= 0, got {arr.tolist()}")
    return arr


def _vector3(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


class DynamicArm(SimulatedArm):
    """The chain of a :class:`SimulatedArm` driven by rigid-body dynamics and a joint PD loop.

    Parameters
    ----------
    kinematics : ArmKinematics
        Chain, end-effector (``ee_frame``, where wrenches act) and base frame (must be fixed to
        the world); its URDF and locked configuration give the dynamic model.
    initial : mapping of str to float, optional
        Start positions [rad], as for :class:`SimulatedArm`.
    joint_stiffness, joint_damping : float or array_like (n,), optional
        PD gains :math:`K` [N m/rad] and :math:`D` [N m s/rad] on the commanded position and
        velocity; default :data:`JOINT_DEFAULTS`, or for a chain not in it (any arm but the
        iCub) :func:`.inertial.arm_defaults` (also armature, friction and torque limits).
    bandwidth : float
        :math:`\\omega` [rad/s] of :func:`.inertial.inertial_defaults`.
    gravity_compensation : bool
        Add the model's gravity torque :math:`g(q)` to the motor torque.
    viscous_damping, coulomb_friction : float or array_like (n,), optional
        Passive joint friction :math:`b` [N m s/rad] and :math:`f_c` [N m] (the URDF's uniform
        ``damping=1 friction=0`` are placeholders and not used).
    friction_velocity : float
        :math:`v_f` [rad/s] of the ``tanh`` smoothing of Coulomb friction.
    armature : float or array_like (n,), optional
        Reflected rotor inertia :math:`A` [kg m^2] added to the mass matrix.
    torque_limit : float or array_like (n,), optional
        :math:`\\tau_{max}` [N m]; default the URDF's effort limits.
    gravity : bool
        False: simulate without gravity.
    time_constant, max_velocity : float
        Lag model of the joints outside the chain (see :class:`SimulatedArm`).

    Raises
    ------
    ValueError
        Bad names, shapes, negative or non-finite parameters, or a moving base frame.
    """

    def __init__(self, kinematics: ArmKinematics, initial: Mapping[str, float] | None = None, *,
                 joint_stiffness=None, joint_damping=None, gravity_compensation: bool = True,
                 viscous_damping=None, coulomb_friction=None, friction_velocity: float = 0.01,
                 armature=None, torque_limit=None, gravity: bool = True,
                 time_constant: float = 0.05, max_velocity: float = 3.0,
                 bandwidth: float = 40.0) -> None:
        super().__init__(kinematics, time_constant=time_constant, initial=initial,
                         max_velocity=max_velocity)
        for label, flag in (("gravity_compensation", gravity_compensation), ("gravity", gravity)):
            if not isinstance(flag, (bool, np.bool_)):
                raise TypeError(f"{label} must be a bool, got {flag!r}")
        self.model, self._perm = self._reduced_model(kinematics)
        self._inv = np.argsort(self._perm)  # caller order -> the model's (tree) order
        self.data = self.model.createData()
        if not gravity:
            self.model.gravity.linear = np.zeros(3)
        self._armature_view = self.model.armature  # a view: writing it changes what aba uses
        self._lower_model = self.model.lowerPositionLimit.copy()
        self._upper_model = self.model.upperPositionLimit.copy()
        self._params: dict[str, np.ndarray] = {}
        self._fallback = None
        if any(j not in JOINT_DEFAULTS for j in kinematics.joints):
            self._fallback = arm_defaults(self.model, self._state()[0], self._perm, bandwidth)
        self.configure(joint_stiffness=joint_stiffness, joint_damping=joint_damping,
                       viscous_damping=viscous_damping, coulomb_friction=coulomb_friction,
                       armature=armature, torque_limit=torque_limit,
                       friction_velocity=friction_velocity, defaults=True)
        self.gravity_compensation = bool(gravity_compensation)
        self.target_velocities = np.zeros(len(self.names))
        self.efforts = np.zeros(len(self.names))
        self._ee = frame_id(self.model, kinematics.ee_frame)
        base = frame_id(self.model, kinematics.base_frame)
        if self.model.frames[base].parentJoint != 0:
            raise ValueError(f"base_frame {kinematics.base_frame!r} moves with the chain; "
                             f"DynamicArm needs a base fixed to the world")
        pin.framesForwardKinematics(self.model, self.data, pin.neutral(self.model))
        self._R_base = self.data.oMf[base].rotation.copy()
        self._wrench = np.zeros(6)
        self._wrench_steps = 0
        self._time_debt = 0.0  # simulated time owed by the rounding of step(dt) [s]

    def configure(self, *, defaults: bool = False, friction_velocity: float | None = None,
                  **params) -> None:
        """Set joint parameters (``joint_stiffness``, ``joint_damping``, ``viscous_damping``,
        ``coulomb_friction``, ``armature``, ``torque_limit``: scalar or (n,), chain order) and
        ``friction_velocity``; others keep their values. All are checked before any is set.

        Raises
        ------
        ValueError, TypeError
            An unknown name, a bad shape, a negative or non-finite value.
        """
        unknown = sorted(set(params) - set(_FIELDS) - {"torque_limit"})
        if unknown:
            raise TypeError(f"configure: unknown parameters {unknown}")
        joints = self.kinematics.joints
        new = {}
        for name, value in params.items():
            if value is None and not defaults:
                continue
            if name == "torque_limit":
                if value is None and self._fallback is None:
                    value = self.model.effortLimit[self._perm]
                arr = _per_joint(name, value, joints, None, self._fallback)
                if not (arr > 0).all():
                    raise ValueError(f"torque_limit must be > 0, got {arr.tolist()}")
            else:
                arr = _per_joint(name, value, joints, _FIELDS.index(name), self._fallback)
            new[name] = arr[self._inv]
        if friction_velocity is not None and not (
                isinstance(friction_velocity, (int, float)) and math.isfinite(friction_velocity)
                and friction_velocity > 0):
            raise ValueError(f"friction_velocity must be finite and > 0, got {friction_velocity!r}")
        self._params.update(new)
        if friction_velocity is not None:
            self.friction_velocity = float(friction_velocity)
        p, h = self._params, PHYSICS_DT
        self._K, self._D, self._b, self._fc = (p[f] for f in (
            "joint_stiffness", "joint_damping", "viscous_damping", "coulomb_friction"))
        self._limit = p["torque_limit"]
        self._inv_vf = 1.0 / self.friction_velocity
        self._pd = h * (self._D + h * self._K)
        self._passive = p["armature"] + h * self._b + self._pd
        self._fc_slope = h * self._fc * self._inv_vf

    def _chain_order(self, name: str) -> np.ndarray:
        return self._params[name][self._perm]

    joint_stiffness = property(lambda self: self._chain_order("joint_stiffness"),
                               doc="K [N m/rad], shape (n,), chain order (set with configure).")
    joint_damping = property(lambda self: self._chain_order("joint_damping"),
                             doc="D [N m s/rad], shape (n,), chain order.")
    viscous_damping = property(lambda self: self._chain_order("viscous_damping"),
                               doc="b [N m s/rad], shape (n,), chain order.")
    coulomb_friction = property(lambda self: self._chain_order("coulomb_friction"),
                                doc="f_c [N m], shape (n,), chain order.")
    armature = property(lambda self: self._chain_order("armature"),
                        doc="A [kg m^2], shape (n,), chain order.")
    torque_limit = property(lambda self: self._chain_order("torque_limit"),
                            doc="tau_max [N m], shape (n,), chain order.")

    @staticmethod
    def _reduced_model(kinematics: ArmKinematics) -> tuple[pin.Model, np.ndarray]:
        """URDF model with the chain free and every other joint at the kinematics' positions."""
        full = kinematics.full_model
        q_ref = pin.neutral(full)
        for name, value in kinematics.model_positions.items():
            q_ref[full.joints[full.getJointId(name)].idx_q] = value
        keep = set(kinematics.joints)
        lock = [i for i in range(1, full.njoints) if full.names[i] not in keep]
        model = reduced_model(full, lock, q_ref)
        names = list(model.names)
        perm = np.array([model.joints[names.index(j)].idx_q for j in kinematics.joints])
        return model, perm

    # ------------------------------------------------------------------ commands
    def command(self, names: Sequence[str], positions: Sequence[float],
                velocities: Sequence[float] | None = None) -> int:
        """Set position targets [rad] and, optionally, velocity targets [rad/s].

        Non-finite positions are dropped (their joints keep the old target); a joint given a
        position without a finite velocity gets velocity target 0.

        Returns
        -------
        int
            Number of position targets taken.

        Raises
        ------
        ValueError
            Unknown joint names or unequal lengths.
        """
        if velocities is not None and len(velocities) != len(names):
            raise ValueError(f"names and velocities must have equal length, got {len(names)} "
                             f"and {len(velocities)}")
        taken = super().command(names, positions)
        idx = self._indices(names)
        ok = np.isfinite(np.asarray(positions, dtype=float))
        vel = np.zeros(len(names)) if velocities is None else np.asarray(velocities, dtype=float)
        self.target_velocities[idx[ok]] = np.where(np.isfinite(vel[ok]), vel[ok], 0.0)
        return taken

    def apply_wrench(self, force: Sequence[float], torque: Sequence[float] | None = None,
                     duration: float = 0.2) -> int:
        """Apply a force [N] and torque [N m] at the hand, base-frame axes, for ``duration`` [s].

        It enters as :math:`J^T F` with the ``LOCAL_WORLD_ALIGNED`` frame Jacobian of the hand,
        from the next sub-step on, and replaces any wrench still active.

        Returns
        -------
        int
            Number of 1 kHz sub-steps it will act for.

        Raises
        ------
        ValueError
            Non-finite or wrongly shaped ``force``/``torque``, magnitudes above
            :data:`MAX_FORCE` / :data:`MAX_TORQUE`, ``duration`` not in (0, 10] s.
        """
        f = _vector3("force", force)
        t = np.zeros(3) if torque is None else _vector3("torque", torque)
        if float(np.linalg.norm(f)) > MAX_FORCE:
            raise ValueError(f"force must be at most {MAX_FORCE} N, got {np.linalg.norm(f):.1f} N")
        if float(np.linalg.norm(t)) > MAX_TORQUE:
            raise ValueError(f"torque must be at most {MAX_TORQUE} N m, got "
                             f"{np.linalg.norm(t):.1f} N m")
        if isinstance(duration, bool) or not (math.isfinite(duration)
                                               and 0 < duration <= MAX_WRENCH_DURATION):
            raise ValueError(f"duration must be in (0, {MAX_WRENCH_DURATION}] s, got {duration!r}")
        self._wrench = np.concatenate((self._R_base @ f, self._R_base @ t))
        self._wrench_steps = max(1, int(round(duration / PHYSICS_DT)))
        return self._wrench_steps

    @property
    def wrench_active(self) -> bool:
        """True while an external wrench still acts."""
        return self._wrench_steps > 0

    def push(self, displacement: Sequence[float], iterations: int = 100,
             max_step: float = 0.01) -> np.ndarray:
        """Displace the hand kinematically, as :meth:`SimulatedArm.push`; the chain stops."""
        moved = super().push(displacement, iterations, max_step)
        self.velocities[self._chain] = 0.0
        self.target_velocities[self._chain] = 0.0
        return moved

    def offset(self, names: Sequence[str], offsets: Sequence[float]) -> None:
        """Add joint offsets [rad], as :meth:`SimulatedArm.offset`; those joints stop."""
        super().offset(names, offsets)
        idx = self._indices(names)
        self.velocities[idx] = 0.0
        self.target_velocities[idx] = 0.0

    # ------------------------------------------------------------------ state
    def kinetic_energy(self) -> float:
        """:math:`\\tfrac12 \\dot q^T (M(q) + A) \\dot q` [J] of the chain."""
        q, v = self._state()
        # Links only (Pinocchio's own armature term is not the full 1/2 A v^2); every sub-step
        # rewrites the armature before it integrates.
        self._armature_view[:] = 0.0
        links = pin.computeKineticEnergy(self.model, self.data, q, v)
        return float(links + 0.5 * float(self._params["armature"] @ (v * v)))

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        chain = self._chain[self._inv]
        return self.positions[chain].copy(), self.velocities[chain].copy()

    # ------------------------------------------------------------------ integration
    def step(self, dt: float) -> None:
        """Advance ``dt`` [s] in ``round(dt / 0.001)`` sub-steps of 1 ms.

        The rounding remainder is carried to the next call, so periods that are not whole
        milliseconds (a jittering timer) add up to the right simulated time. Joints outside the
        chain follow the lag model; the chain follows the dynamics.
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        q, v = self._state()
        chain = self._chain[self._inv]
        qt = self.targets[chain]
        vt = self.target_velocities[chain]
        super().step(dt)  # the other joints; the chain's values are overwritten below
        effort = self.efforts[chain]
        steps = int(round((dt + self._time_debt) / PHYSICS_DT))
        self._time_debt += dt - steps * PHYSICS_DT
        for _ in range(steps):
            self._substep(q, v, qt, vt, effort)
        self.positions[chain] = q
        self.velocities[chain] = v
        self.efforts[chain] = effort

    def _substep(self, q: np.ndarray, v: np.ndarray, qt: np.ndarray, vt: np.ndarray,
                 effort: np.ndarray) -> None:
        """One semi-implicit Euler step of 1 ms; updates ``q``, ``v`` and ``effort`` in place."""
        model, data, limit = self.model, self.data, self._limit
        tau_m = self._K * (qt - q)
        tau_m += self._D * (vt - v)
        if self.gravity_compensation:
            tau_m += pin.computeGeneralizedGravity(model, data, q)
        th = np.tanh(v * self._inv_vf)
        tau = tau_m - self._b * v
        tau -= self._fc * th
        if self._wrench_steps > 0:
            J = pin.computeFrameJacobian(model, data, q, self._ee, pin.LOCAL_WORLD_ALIGNED)
            tau += J.T @ self._wrench
            self._wrench_steps -= 1
        # Implicit joint-local terms ride on the armature: h (b + f_c'(v)) and h (D + h K).
        np.multiply(self._fc_slope, 1.0 - th * th, out=self._armature_view)
        self._armature_view += self._passive
        a = pin.aba(model, data, q, v, tau)
        # Motor torque at the new state: the explicit one minus the implicit correction.
        applied = tau_m - self._pd * a
        if (np.abs(applied) > limit).any():
            a, applied = self._saturate(q, v, tau, tau_m, a, applied)
        v += PHYSICS_DT * a
        q += PHYSICS_DT * v
        effort[:] = applied
        if (q < self._lower_model).any() or (q > self._upper_model).any():
            # Inelastic stop on the limit: clip the position, drop the outward velocity.
            below, above = q < self._lower_model, q > self._upper_model
            np.clip(q, self._lower_model, self._upper_model, out=q)
            v[below] = np.maximum(v[below], 0.0)
            v[above] = np.minimum(v[above], 0.0)

    def _saturate(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, tau_m: np.ndarray,
                  a: np.ndarray, applied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Re-solve a sub-step with the motors that exceed their limit held at it.

        A saturated motor applies exactly :math:`\\pm\\tau_{max}` and loses its implicit PD term;
        motors are added one round at a time until no free one exceeds its limit.
        """
        limit = self._limit
        passive = self._armature_view - self._pd  # the armature without the PD part
        free = np.ones(q.size, dtype=bool)
        motor = tau_m.copy()
        tau = tau.copy()
        for _ in range(q.size):
            over = free & (np.abs(applied) > limit)
            if not over.any():
                break
            clipped = np.clip(applied, -limit, limit)
            tau += np.where(over, clipped - motor, 0.0)
            motor = np.where(over, clipped, motor)
            free &= ~over
            self._armature_view[:] = passive + np.where(free, self._pd, 0.0)
            a = pin.aba(self.model, self.data, q, v, tau)
            applied = np.where(free, tau_m - self._pd * a, motor)
        return a, applied
