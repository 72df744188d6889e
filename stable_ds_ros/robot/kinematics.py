"""Kinematics of one arm chain with Pinocchio: the model, its frames, differential IK.

Any serial chain of a URDF (file or XML text); the bundled iCub's right arm by default.
One reduced Pinocchio model (the chosen joints; every other joint locked at a given configuration)
and one data object are built once and reused by every call, so a control step allocates little.
The least-squares solve itself lives in :mod:`stable_ds_ros.robot.dls`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from .chain import (
    DEFAULT_ARM_JOINTS,
    HOME_POSITIONS,
    HOME_POSTURE,
    TORSO_JOINTS,
    chain_between,
    check_chain,
    frame_id,
    load_urdf,
    locked_configuration,
    one_dof_joints,
    reduced_model,
    unwrap_turns,
)
from .dls import (
    IKResult,
    dls,
    held_by_position_limit,
    manipulability,
    saturate_in_null_space,
    squared_damping,
)
from .dls import check_nonneg as _nonneg
from .dls import check_positive as _positive
from .dls import check_vector as _vector
from .urdf import icub_urdf_path

__all__ = ["DEFAULT_ARM_JOINTS", "HOME_POSITIONS", "HOME_POSTURE", "TORSO_JOINTS",
           "ArmKinematics", "IKResult"]


class ArmKinematics:
    """Reduced Pinocchio model of an arm chain with damped-least-squares differential IK.

    Parameters
    ----------
    urdf_path : str or pathlib.Path, optional
        URDF file (meshes never loaded); the iCub of ``example-robot-data`` if no URDF is given.
    joints : sequence of str, optional
        Actuated joints of the chain (revolute, continuous or prismatic), in the order used for
        every ``q``; default :data:`DEFAULT_ARM_JOINTS` on the iCub, else the joints between
        ``base_frame`` and ``ee_frame``.
    ee_frame : str
        End-effector frame (the hand).
    base_frame : str
        Frame in which positions, velocities and Jacobians are expressed.
    locked : mapping of str to float, optional
        Positions [rad] of joints outside the chain; others use :data:`HOME_POSITIONS` or 0,
        clipped into their limits.
    velocity_limit : float or array_like, shape (n,)
        Joint speed limits [rad/s] (see :func:`.description.velocity_limits` for the URDF's).
    rest : array_like, shape (n,), optional
        Posture the null-space term pulls toward; default :meth:`home`.
    null_space_gain : float
        Gain [1/s] of the null-space pull toward ``rest``.
    manipulability_threshold : float
        :math:`w_0`; damping is zero above it and grows as :math:`w \\to 0` below it.
    max_damping : float
        :math:`\\lambda_{max}` [m/rad]; damping reached at :math:`w = 0`.
    orientation_gain : float
        Gain [1/s] of the orientation error feedback when an orientation is held.
    urdf_xml : str, optional
        URDF text (a ``robot_description``) instead of ``urdf_path``.

    Raises
    ------
    ValueError
        Unknown joint or frame names, a joint that is not 1-DoF, a bad URDF, limits or gains.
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
        urdf_xml: str | None = None,
    ) -> None:
        if urdf_xml is not None and urdf_path is not None:
            raise ValueError("give one of urdf_path and urdf_xml (robot_description), not both")
        path = None if urdf_xml is not None else Path(urdf_path or icub_urdf_path())
        full, continuous, self.urdf_xml = load_urdf(path, urdf_xml)
        self.is_icub = full.name == "iCub"  # its home posture is a table of its own
        path = path or Path(f"robot_description ({full.name})")
        if joints is None or not [j for j in joints if j]:
            joints = DEFAULT_ARM_JOINTS if self.is_icub else chain_between(full, base_frame,
                                                                           ee_frame)
        joints = check_chain(full, path, joints, ee_frame, base_frame)
        q_ref = locked_configuration(full, locked)
        self._describe_full_model(full, q_ref)
        self._build_chain(full, joints, q_ref, path)
        self.unbounded = np.array([j in continuous for j in joints])  # continuous joints
        self.lower[self.unbounded] = -np.inf
        self.upper[self.unbounded] = np.inf
        self._locate_frames(ee_frame, base_frame)
        self.velocity_limit = velocity_limit
        self.manipulability_threshold = _positive("manipulability_threshold",
                                                  manipulability_threshold)
        self.rest = self.clip(self.home() if rest is None else _vector("rest", rest, self.n))
        self.null_space_gain = _nonneg("null_space_gain", null_space_gain)
        self.max_damping = _nonneg("max_damping", max_damping)
        self.orientation_gain = _nonneg("orientation_gain", orientation_gain)

    def _describe_full_model(self, full: pin.Model, q_ref: np.ndarray) -> None:
        """Names, positions and limits of the whole robot's 1-DoF joints at ``q_ref``."""
        self.full_model = full
        index = one_dof_joints(full)
        self.model_joint_names: tuple[str, ...] = tuple(index)
        self.model_positions: dict[str, float] = {n: float(q_ref[i]) for n, i in index.items()}
        self.model_lower = np.array([full.lowerPositionLimit[i] for i in index.values()])
        self.model_upper = np.array([full.upperPositionLimit[i] for i in index.values()])

    def _build_chain(self, full: pin.Model, joints: tuple[str, ...], q_ref: np.ndarray,
                     path: Path) -> None:
        """The reduced model of ``joints`` (others locked at ``q_ref``), its data and limits."""
        names = list(full.names)
        lock_ids = [i for i in range(1, full.njoints) if names[i] not in joints]
        self.model = reduced_model(full, lock_ids, q_ref)
        self.data = self.model.createData()
        reduced_names = list(self.model.names)
        # Reduced-model q order follows the kinematic tree; map it to the caller's order.
        self._perm = np.array([self.model.joints[reduced_names.index(n)].idx_q for n in joints])
        self.joints: tuple[str, ...] = joints
        self.n: int = len(joints)
        self.urdf_path = path
        self.lower = self.model.lowerPositionLimit[self._perm].copy()
        self.upper = self.model.upperPositionLimit[self._perm].copy()
        if np.any(self.lower > self.upper):
            raise ValueError(f"{path.name}: lower joint limits exceed upper ones for "
                             f"{list(joints)}")
        self._q_model = np.zeros(self.model.nq)
        self._select_names: list[str] | None = None
        self._select_index: list[int] = []

    def _locate_frames(self, ee_frame: str, base_frame: str) -> None:
        """Frame ids of hand and base; the base placement when it is fixed to the world."""
        self.ee_frame = ee_frame
        self.base_frame = base_frame
        self._ee_id = frame_id(self.model, ee_frame)
        self._base_id = frame_id(self.model, base_frame)
        self._base_fixed = self.model.frames[self._base_id].parentJoint == 0  # constant placement
        pin.framesForwardKinematics(self.model, self.data, pin.neutral(self.model))
        base = self.data.oMf[self._base_id]
        self._R_b = base.rotation.copy()
        self._p_b = base.translation.copy()
        self._base_identity = (self._base_fixed and np.allclose(self._R_b, np.eye(3))
                               and not self._p_b.any())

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
            raise ValueError(f"velocity_limit must be a scalar or have shape ({self.n},), got "
                             f"{arr.shape}")
        if not (np.isfinite(arr).all() and (arr > 0).all()):
            raise ValueError(f"velocity_limit must be finite and > 0, got {arr}")
        self._vmax, self._inv_vmax = arr, 1.0 / arr

    def home(self) -> np.ndarray:
        """Return the home posture of the chain, shape (n,), inside the limits.

        The iCub: :data:`HOME_POSITIONS` (else 0). Another chain: mid-range (0 without limits),
        each joint 0.5 rad further (clipped) if the hand is singular there (a stretched arm).
        """
        if self.is_icub:
            return self.clip(np.array([HOME_POSITIONS.get(n, 0.0) for n in self.joints]))
        lo, hi = (np.where(self.unbounded, 0.0, b) for b in (self.lower, self.upper))
        mid = 0.5 * (lo + hi)
        if self.manipulability(mid) < self.manipulability_threshold:
            mid = self.clip(mid + 0.5)
        return mid

    @property
    def urdf_velocity_limits(self) -> np.ndarray:
        """Speed limits the URDF states [rad/s, m/s], (n,); NaN for none (0, or >= 100)."""
        v = self.model.velocityLimit[self._perm].astype(float)
        return np.where((v > 0) & (v < 100.0), v, np.nan)

    def unwrap(self, q: np.ndarray, reference: np.ndarray | None) -> np.ndarray:
        """``q`` (n,) with unbounded joints moved by whole turns to within pi of ``reference``."""
        return q if reference is None else unwrap_turns(q, reference, self.unbounded)

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Return ``q`` (n,) clipped into the position limits."""
        return np.clip(q, self.lower, self.upper)

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True if every ``q`` (n,) lies in ``[lower - tol, upper + tol]``."""
        q = np.asarray(q, dtype=float)
        return bool(np.all((q >= self.lower - tol) & (q <= self.upper + tol)))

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
            raise ValueError(f"names and positions must have equal length, got {len(names)} and "
                             f"{len(positions)}")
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
        # Moving base: hand relative to base, world axes: v_e - v_b - w_b x r, w_e - w_b.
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
        return manipulability(self.jacobian6(q)[:3])

    def damping(self, w: float) -> float:
        """Squared damping :math:`\\lambda^2` for manipulability ``w``.

        See :func:`stable_ds_ros.robot.dls.squared_damping`.
        """
        return squared_damping(w, self.manipulability_threshold, self.max_damping)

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
        (saturation in the null space, :func:`.dls.saturate_in_null_space`).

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
        w = manipulability(Jp, Ap)
        lam2 = self.damping(w)
        J, task = self._task(J6, v, orientation)
        lo = np.maximum(-self._vmax, (self.lower - q) / dt)
        hi = np.minimum(self._vmax, (self.upper - q) / dt)
        qdot0 = self.null_space_gain * (self.rest - q)
        qdot = dls(J, task, qdot0, lam2, Ap if orientation is None else None)
        qdot, saturated = saturate_in_null_space(
            J, task, qdot, qdot0, lo, hi, self._inv_vmax, lam2, self.manipulability_threshold,
            self.max_damping)
        return IKResult(
            q_next=np.minimum(np.maximum(q + qdot * dt, self.lower), self.upper),
            qdot=qdot,
            manipulability=w,
            damping=lam2,
            near_singularity=w < self.manipulability_threshold,
            at_joint_limit=held_by_position_limit(qdot, saturated, lo, hi, self._vmax),
            saturated=saturated,
        )

    def _task(self, J6: np.ndarray, v: np.ndarray, orientation: np.ndarray | None
              ) -> tuple[np.ndarray, np.ndarray]:
        """Task Jacobian and velocity: position rows, plus the orientation hold if asked."""
        if orientation is None:
            return J6[:3], v
        R_d = np.asarray(orientation, dtype=float)
        if R_d.shape != (3, 3) or not np.isfinite(R_d).all():
            raise ValueError(f"orientation must be a finite (3, 3) rotation, got shape "
                             f"{R_d.shape}")
        R, _ = self._hand()
        omega = self.orientation_gain * pin.log3(R_d @ R.T)
        return J6, np.concatenate((v, omega))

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
