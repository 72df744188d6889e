"""Kinematics of one iCub arm chain with Pinocchio: forward map, Jacobian, differential IK.

One reduced Pinocchio model (the chosen joints; every other joint locked at a given configuration)
and one data object are built once and reused by every call, so a control step allocates little.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from stable_ds_ros.robot.urdf import icub_urdf_path

DEFAULT_ARM_JOINTS: tuple[str, ...] = (
    "r_shoulder_pitch",
    "r_shoulder_roll",
    "r_shoulder_yaw",
    "r_elbow",
    "r_wrist_prosup",
    "r_wrist_pitch",
    "r_wrist_yaw",
)
"""Right-arm chain used when ``joints`` is not given (shoulder to wrist, 7 DoF)."""

TORSO_JOINTS: tuple[str, ...] = ("torso_pitch", "torso_roll", "torso_yaw")
"""Torso joints; prepend them to ``joints`` to let the torso help the arm."""

HOME_POSITIONS: dict[str, float] = {
    "r_shoulder_pitch": -0.5,
    "r_shoulder_roll": 0.5,
    "r_shoulder_yaw": 0.0,
    "r_elbow": 0.8,
    "l_shoulder_pitch": -0.5,
    "l_shoulder_roll": 0.5,
    "l_shoulder_yaw": 0.0,
    "l_elbow": 0.8,
}
"""Arms-forward home posture [rad]; joints not listed sit at 0 (clipped into their limits)."""


@dataclass(frozen=True)
class IKResult:
    """Outcome of one differential IK step.

    Attributes
    ----------
    q_next : numpy.ndarray, shape (n,)
        Next joint positions, inside the position limits.
    qdot : numpy.ndarray, shape (n,)
        Joint velocities used, inside the velocity limits.
    manipulability : float
        :math:`w = \\sqrt{\\det(J J^T)}` of the task Jacobian at the input configuration.
    damping : float
        Squared damping :math:`\\lambda^2` used in the least-squares solve.
    near_singularity : bool
        True if ``manipulability`` is below the threshold where damping starts.
    at_joint_limit : bool
        True if a joint was held back by its position limit.
    saturated : numpy.ndarray, shape (n,), bool
        Joints whose velocity sits on its (position- or velocity-) bound.
    """

    q_next: np.ndarray
    qdot: np.ndarray
    manipulability: float
    damping: float
    near_singularity: bool
    at_joint_limit: bool
    saturated: np.ndarray


def _vector(name: str, value, size: int) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size`` or raise naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


class ArmKinematics:
    """Reduced Pinocchio model of an arm chain with damped-least-squares differential IK.

    Parameters
    ----------
    urdf_path : str or pathlib.Path, optional
        URDF file; the iCub of ``example-robot-data`` if None. Meshes are never loaded.
    joints : sequence of str, optional
        Actuated joints of the chain, in the order used for every ``q``; default
        :data:`DEFAULT_ARM_JOINTS`.
    ee_frame : str
        End-effector frame (the hand).
    base_frame : str
        Frame in which positions, velocities and Jacobians are expressed.
    locked : mapping of str to float, optional
        Positions [rad] of joints outside the chain; others use :data:`HOME_POSITIONS` or 0,
        clipped into their limits.
    velocity_limit : float or array_like, shape (n,)
        Joint speed limits [rad/s] (the iCub URDF's are placeholders).
    rest : array_like, shape (n,), optional
        Posture the null-space term pulls toward; default the home posture of the chain.
    null_space_gain : float
        Gain [1/s] of the null-space pull toward ``rest``.
    manipulability_threshold : float
        :math:`w_0`; damping is zero above it and grows as :math:`w \\to 0` below it.
    max_damping : float
        :math:`\\lambda_{max}` [m/rad]; damping reached at :math:`w = 0`.
    orientation_gain : float
        Gain [1/s] of the orientation error feedback when an orientation is held.

    Raises
    ------
    ValueError
        Unknown joint or frame names, a joint that is not a 1-DoF joint, bad limits or gains.
    FileNotFoundError
        If ``urdf_path`` does not exist.
    """

    def __init__(
        self,
        urdf_path: str | Path | None = None,
        joints: Sequence[str] | None = None,
        ee_frame: str = "r_hand",
        base_frame: str = "root_link",
        *,
        locked: Mapping[str, float] | None = None,
        velocity_limit: float | Sequence[float] = 1.0,
        rest: Sequence[float] | None = None,
        null_space_gain: float = 0.5,
        manipulability_threshold: float = 3e-4,
        max_damping: float = 0.03,
        orientation_gain: float = 2.0,
    ) -> None:
        path = Path(urdf_path) if urdf_path is not None else icub_urdf_path()
        if not path.is_file():
            raise FileNotFoundError(f"urdf_path: expected an existing URDF file, got {str(path)!r}")
        try:
            full = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise ValueError(f"urdf_path: could not parse {str(path)!r} as URDF: {exc}") from exc
        joints = tuple(DEFAULT_ARM_JOINTS if joints is None else joints)
        if not joints:
            raise ValueError("joints: expected at least one joint name, got an empty list")
        if len(set(joints)) != len(joints):
            raise ValueError(f"joints: expected distinct names, got {list(joints)}")
        names = list(full.names)
        for name in joints:
            if name not in names:
                raise ValueError(f"joints: {name!r} is not a joint of {path.name}")
            if full.joints[full.getJointId(name)].nq != 1:
                raise ValueError(f"joints: {name!r} is not a 1-DoF joint")
        for label, frame in (("ee_frame", ee_frame), ("base_frame", base_frame)):
            if not full.existFrame(frame):
                raise ValueError(f"{label}: {frame!r} is not a frame of {path.name}")

        # Full-model description, used to publish/complete joint states of the whole robot.
        self.model_joint_names: tuple[str, ...] = tuple(
            n for n in names[1:] if full.joints[full.getJointId(n)].nq == 1
        )
        q_ref = np.clip(pin.neutral(full), full.lowerPositionLimit, full.upperPositionLimit)
        for name in self.model_joint_names:
            idx = full.joints[full.getJointId(name)].idx_q
            value = HOME_POSITIONS.get(name, q_ref[idx])
            if locked is not None and name in locked:
                value = float(locked[name])
                if not np.isfinite(value):
                    raise ValueError(f"locked[{name!r}] must be finite, got {value}")
            q_ref[idx] = np.clip(value, full.lowerPositionLimit[idx], full.upperPositionLimit[idx])
        if locked is not None:
            unknown = sorted(set(locked) - set(self.model_joint_names))
            if unknown:
                raise ValueError(f"locked: unknown joints {unknown}")
        self.model_positions: dict[str, float] = {
            n: float(q_ref[full.joints[full.getJointId(n)].idx_q]) for n in self.model_joint_names
        }
        self.model_lower = np.array(
            [full.lowerPositionLimit[full.joints[full.getJointId(n)].idx_q] for n in self.model_joint_names]
        )
        self.model_upper = np.array(
            [full.upperPositionLimit[full.joints[full.getJointId(n)].idx_q] for n in self.model_joint_names]
        )

        lock_ids = [i for i in range(1, full.njoints) if names[i] not in joints]
        self.model = pin.buildReducedModel(full, lock_ids, q_ref)
        self.data = self.model.createData()
        reduced_names = list(self.model.names)
        # Reduced-model q order follows the kinematic tree; map it to the caller's order.
        self._perm = np.array([self.model.joints[reduced_names.index(n)].idx_q for n in joints])
        self.joints: tuple[str, ...] = joints
        self.n: int = len(joints)
        self.ee_frame = ee_frame
        self.base_frame = base_frame
        self.urdf_path = path
        self.lower = self.model.lowerPositionLimit[self._perm].copy()
        self.upper = self.model.upperPositionLimit[self._perm].copy()
        if np.any(self.lower > self.upper):
            raise ValueError(f"{path.name}: lower joint limits exceed upper ones for {list(joints)}")
        self._ee_id = self.model.getFrameId(ee_frame)
        self._base_id = self.model.getFrameId(base_frame)
        # A base frame fixed to the world (root_link) has a constant placement: no relative Jacobian.
        self._base_fixed = self.model.frames[self._base_id].parentJoint == 0
        pin.framesForwardKinematics(self.model, self.data, pin.neutral(self.model))
        base = self.data.oMf[self._base_id]
        self._R_b = base.rotation.copy()
        self._p_b = base.translation.copy()
        self._base_identity = self._base_fixed and np.allclose(self._R_b, np.eye(3)) and not self._p_b.any()
        self._q_model = np.zeros(self.model.nq)
        self._select_names: list[str] | None = None
        self._select_index: list[int] = []

        self.velocity_limit = velocity_limit
        self.rest = self.clip(
            np.array([HOME_POSITIONS.get(n, 0.0) for n in joints]) if rest is None else _vector("rest", rest, self.n)
        )
        self.null_space_gain = _nonneg("null_space_gain", null_space_gain)
        self.manipulability_threshold = _positive("manipulability_threshold", manipulability_threshold)
        self.max_damping = _nonneg("max_damping", max_damping)
        self.orientation_gain = _nonneg("orientation_gain", orientation_gain)

    # ------------------------------------------------------------------ parameters
    @property
    def velocity_limit(self) -> np.ndarray:
        """Joint speed limits [rad/s], shape (n,)."""
        return self._vmax

    @velocity_limit.setter
    def velocity_limit(self, value: float | Sequence[float]) -> None:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            arr = np.full(self.n, float(arr))
        if arr.shape != (self.n,):
            raise ValueError(f"velocity_limit must be a scalar or have shape ({self.n},), got {arr.shape}")
        if not (np.isfinite(arr).all() and (arr > 0).all()):
            raise ValueError(f"velocity_limit must be finite and > 0, got {arr}")
        self._vmax = arr
        self._inv_vmax = 1.0 / arr

    def home(self) -> np.ndarray:
        """Return the home posture of the chain, shape (n,), inside the limits."""
        return self.clip(np.array([HOME_POSITIONS.get(n, 0.0) for n in self.joints]))

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Return ``q`` (n,) clipped into the position limits."""
        return np.clip(q, self.lower, self.upper)

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True if every ``q`` (n,) lies in ``[lower - tol, upper + tol]``."""
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def select(self, names: Sequence[str], positions: Sequence[float]) -> np.ndarray:
        """Pick the chain's joints out of a joint-state style (names, positions) pair.

        Parameters
        ----------
        names : sequence of str, length m
            Joint names in any order; extra names are ignored.
        positions : sequence of float, length m

        Returns
        -------
        numpy.ndarray, shape (n,)
            Positions in the order of :attr:`joints` (not checked for finiteness).

        Raises
        ------
        ValueError
            If lengths differ or a chain joint is missing.
        """
        if len(names) != len(positions):
            raise ValueError(f"names and positions must have equal length, got {len(names)} and {len(positions)}")
        names = list(names)
        if names != self._select_names:
            # Joint states usually repeat one name list: build the lookup once per list.
            index = {name: i for i, name in enumerate(names)}
            missing = [j for j in self.joints if j not in index]
            if missing:
                raise ValueError(f"joint state lacks joints {missing}")
            self._select_names = names
            self._select_index = [index[j] for j in self.joints]
        return np.array([positions[i] for i in self._select_index], dtype=float)

    # ------------------------------------------------------------------ kinematics
    def _update(self, q: np.ndarray) -> np.ndarray:
        """Run kinematics at ``q`` (caller order); return the world-aligned 6xN frame Jacobian."""
        self._q_model[self._perm] = q
        if self._base_fixed:
            return pin.computeFrameJacobian(
                self.model, self.data, self._q_model, self._ee_id, pin.LOCAL_WORLD_ALIGNED
            )
        # Moving base: velocity of the hand relative to the base frame, in world axes,
        # v_rel = v_e - v_b - w_b x r,  w_rel = w_e - w_b.
        pin.computeJointJacobians(self.model, self.data, self._q_model)
        pin.updateFramePlacement(self.model, self.data, self._ee_id)
        pin.updateFramePlacement(self.model, self.data, self._base_id)
        J = pin.getFrameJacobian(self.model, self.data, self._ee_id, pin.LOCAL_WORLD_ALIGNED)
        Jb = pin.getFrameJacobian(self.model, self.data, self._base_id, pin.LOCAL_WORLD_ALIGNED)
        r = self.data.oMf[self._ee_id].translation - self.data.oMf[self._base_id].translation
        rel = J - Jb
        rel[:3] += np.cross(r, Jb[3:].T).T
        return rel

    def _base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        if self._base_fixed:
            return self._R_b, self._p_b
        base = self.data.oMf[self._base_id]
        return base.rotation, base.translation

    def _task_jacobian(self, q: np.ndarray) -> np.ndarray:
        """6xn Jacobian in base axes, columns in caller order (kinematics updated at ``q``)."""
        J = self._update(q)[:, self._perm]
        if self._base_identity:
            return J
        R_b, _ = self._base_pose()
        return np.vstack((R_b.T @ J[:3], R_b.T @ J[3:]))

    def _hand(self) -> tuple[np.ndarray, np.ndarray]:
        """Hand rotation (3,3) and position (3,) in the base frame after ``_update``."""
        hand = self.data.oMf[self._ee_id]
        if self._base_identity:
            return hand.rotation.copy(), hand.translation.copy()
        R_b, p_b = self._base_pose()
        return R_b.T @ hand.rotation, R_b.T @ (hand.translation - p_b)

    def pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hand orientation and position in the base frame.

        Parameters
        ----------
        q : array_like, shape (n,)

        Returns
        -------
        rotation : numpy.ndarray, shape (3, 3)
        position : numpy.ndarray, shape (3,)
        """
        q = _vector("q", q, self.n)
        self._q_model[self._perm] = q
        pin.forwardKinematics(self.model, self.data, self._q_model)
        pin.updateFramePlacement(self.model, self.data, self._ee_id)
        if not self._base_fixed:
            pin.updateFramePlacement(self.model, self.data, self._base_id)
        return self._hand()

    def forward(self, q: np.ndarray) -> np.ndarray:
        """Hand position in the base frame.

        Parameters
        ----------
        q : array_like, shape (n,)
            Joint positions [rad] in the order of :attr:`joints`.

        Returns
        -------
        numpy.ndarray, shape (3,)
            Position [m].
        """
        return self.pose(q)[1]

    def jacobian6(self, q: np.ndarray) -> np.ndarray:
        """Full frame Jacobian of the hand, rows ``[linear; angular]`` in base-frame axes.

        Parameters
        ----------
        q : array_like, shape (n,)

        Returns
        -------
        numpy.ndarray, shape (6, n)
            Maps joint velocities to the hand origin's linear velocity [m/s] and the hand's
            angular velocity [rad/s], both expressed in the base frame.
        """
        return self._task_jacobian(_vector("q", q, self.n))

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Position rows of :meth:`jacobian6`, shape (3, n): :math:`\\dot p = J(q)\\,\\dot q`."""
        return self.jacobian6(q)[:3].copy()

    def manipulability(self, q: np.ndarray) -> float:
        """Yoshikawa manipulability :math:`\\sqrt{\\det(J J^T)}` of the position Jacobian [m^3]."""
        J = self.jacobian6(q)[:3]
        return float(np.sqrt(max(_det3(J @ J.T), 0.0)))

    def damping(self, w: float) -> float:
        """Squared damping for manipulability ``w``.

        .. math:: \\lambda^2 = \\lambda_{max}^2 (1 - w / w_0)^2 \\text{ if } w < w_0 \\text{ else } 0

        (Nakamura & Hanafusa 1986), so tracking is exact away from singularities.
        """
        if w >= self.manipulability_threshold:
            return 0.0
        return self.max_damping**2 * (1.0 - w / self.manipulability_threshold) ** 2

    # ------------------------------------------------------------------ differential IK
    def ik_velocity(
        self,
        q: np.ndarray,
        v_task: np.ndarray,
        dt: float,
        *,
        orientation: np.ndarray | None = None,
    ) -> IKResult:
        """Joint velocities realising a hand velocity, within position and velocity limits.

        Damped least squares with a null-space pull toward :attr:`rest`,

        .. math:: \\dot q = \\dot q_0 + J^T (J J^T + \\lambda^2 I)^{-1} (v - J \\dot q_0),
                  \\quad \\dot q_0 = k_{rest} (q_{rest} - q),

        then joints that would pass a bound (speed limit, or the position limit reached within
        ``dt``) are saturated one at a time and the task is re-solved with the remaining joints
        (saturation in the null space).

        Parameters
        ----------
        q : array_like, shape (n,)
            Current joints; clipped into the limits first.
        v_task : array_like, shape (3,)
            Desired hand velocity [m/s] in the base frame.
        dt : float
            Step [s], > 0.
        orientation : array_like, shape (3, 3), optional
            Hand rotation (base frame) to hold; adds the angular rows with feedback
            :math:`\\omega = k_o \\log(R_d R^T)`.

        Returns
        -------
        IKResult
        """
        q = _vector("q", q, self.n)
        q = np.minimum(np.maximum(q, self.lower), self.upper)
        v = _vector("v_task", v_task, 3)
        if not (isinstance(dt, (int, float, np.floating)) and np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
        J6 = self._task_jacobian(q)
        Jp = J6[:3]
        Ap = Jp @ Jp.T
        w = float(np.sqrt(max(_det3(Ap), 0.0)))
        lam2 = self.damping(w)
        if orientation is None:
            J = Jp
            task = v
        else:
            R_d = np.asarray(orientation, dtype=float)
            if R_d.shape != (3, 3) or not np.isfinite(R_d).all():
                raise ValueError(f"orientation must be a finite (3, 3) rotation, got shape {R_d.shape}")
            R, _ = self._hand()
            omega = self.orientation_gain * pin.log3(R_d @ R.T)
            J = J6
            task = np.concatenate((v, omega))
        lo = np.maximum(-self._vmax, (self.lower - q) / dt)
        hi = np.minimum(self._vmax, (self.upper - q) / dt)
        qdot0 = self.null_space_gain * (self.rest - q)
        qdot = _dls(J, task, qdot0, lam2, Ap if orientation is None else None)
        saturated = np.zeros(self.n, dtype=bool)
        if (qdot > hi).any() or (qdot < lo).any():
            # Saturation in the null space: pin the worst offender to its bound, re-solve the rest
            # for what is left of the task. qdot keeps the pinned values of saturated joints.
            free = np.ones(self.n, dtype=bool)
            residual = task.copy()
            for _ in range(self.n):
                excess = np.maximum(qdot - hi, lo - qdot)
                excess *= self._inv_vmax
                excess[saturated] = 0.0
                worst = int(excess.argmax())
                if excess[worst] <= 1e-12:
                    break
                value = hi[worst] if qdot[worst] > hi[worst] else lo[worst]
                saturated[worst] = True
                free[worst] = False
                qdot[worst] = value
                residual -= J[:, worst] * value
                if not free.any():
                    break
                Jf = J[:, free]
                Jfp = Jf[:3]
                wf = float(np.sqrt(max(_det3(Jfp @ Jfp.T), 0.0)))
                qdot[free] = _dls(Jf, residual, qdot0[free], max(lam2, self.damping(wf)), None)
            qdot = np.minimum(np.maximum(qdot, lo), hi)
        q_next = np.minimum(np.maximum(q + qdot * dt, self.lower), self.upper)
        at_limit = False
        if saturated.any():
            on_hi = (hi < self._vmax) & (qdot >= hi - 1e-12)
            on_lo = (lo > -self._vmax) & (qdot <= lo + 1e-12)
            at_limit = bool(np.any(saturated & (on_hi | on_lo)))
        return IKResult(
            q_next=q_next,
            qdot=qdot,
            manipulability=w,
            damping=lam2,
            near_singularity=w < self.manipulability_threshold,
            at_joint_limit=at_limit,
            saturated=saturated,
        )

    def ik_step(
        self,
        q: np.ndarray,
        v_task: np.ndarray,
        dt: float,
        *,
        orientation: np.ndarray | None = None,
    ) -> np.ndarray:
        """One differential IK step: ``q_next`` (n,) inside the limits; see :meth:`ik_velocity`."""
        return self.ik_velocity(q, v_task, dt, orientation=orientation).q_next


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


def _nonneg(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be finite and >= 0, got {value}")
    return value


def _det3(A: np.ndarray) -> float:
    """Determinant of a symmetric 3x3 matrix (closed form; numpy's LAPACK call costs more)."""
    (a, b, c), (_, d, e), (_, _, f) = A.tolist()
    return a * (d * f - e * e) + b * (c * e - b * f) + c * (b * e - c * d)


def _dls(J: np.ndarray, task: np.ndarray, qdot0: np.ndarray, lam2: float, A: np.ndarray | None) -> np.ndarray:
    """Damped least squares :math:`\\dot q_0 + J^T (J J^T + \\lambda^2 I)^{-1} (t - J \\dot q_0)`.

    ``A`` may pass a precomputed :math:`J J^T`. A tiny damping floor keeps the solve defined when a
    saturated subset of joints loses rank exactly.
    """
    lam2 = max(lam2, 1e-12)
    r = task - J @ qdot0
    if J.shape[0] == 3:
        # Closed-form symmetric 3x3 inverse via cofactors: a few us instead of a LAPACK call.
        (a, b, c), (_, d, e), (_, _, f) = (J @ J.T if A is None else A).tolist()
        a += lam2
        d += lam2
        f += lam2
        c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
        c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
        inv_det = 1.0 / (a * c00 + b * c01 + c * c02)
        r0, r1, r2 = r.tolist()
        y = np.array(
            (
                (c00 * r0 + c01 * r1 + c02 * r2) * inv_det,
                (c01 * r0 + c11 * r1 + c12 * r2) * inv_det,
                (c02 * r0 + c12 * r1 + c22 * r2) * inv_det,
            )
        )
    else:
        A = J @ J.T
        A.flat[:: A.shape[0] + 1] += lam2
        y = np.linalg.solve(A, r)
    return qdot0 + J.T @ y
