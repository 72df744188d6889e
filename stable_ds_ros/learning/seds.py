"""SEDS: Stable Estimator of Dynamical Systems (Khansari-Zadeh & Billard, IEEE T-RO 2011).

The paper's baseline (Sec. IV, "SEDS [13]"). A Gaussian mixture over ``(x, x')`` whose
regression (GMR) is

.. math::

    \\hat{v}(x) = \\sum_k h_k(x) (A_k x + b_k), \\quad
    h_k(x) = \\frac{\\pi_k \\mathcal{N}(x; \\mu_k, \\Sigma_k)}
                  {\\sum_j \\pi_j \\mathcal{N}(x; \\mu_j, \\Sigma_j)},

with the SEDS conditions ``b_k = -A_k x*`` and ``A_k + A_k^T`` negative definite, which make
``x*`` globally asymptotically stable with the quadratic energy function
``L_q(x) = (x - x*)^T (x - x*)`` (T-RO 2011, Theorem 1).

Training (the paper's setting: K = 5, the *mse* objective, at most 500 iterations, initialised
by EM) minimises the mean squared velocity error over the data with L-BFGS-B and analytic
gradients. The constraints hold by construction of the parametrisation, in coordinates
normalised by one position scale ``s_x`` and one velocity scale ``s_v``
(``x~ = (x - x*) / s_x``, ``v~ = v / s_v``):

* ``A_k = -(L_k L_k^T + eps I) + S_k`` with ``L_k`` lower triangular and ``S_k`` skew, so
  ``A_k + A_k^T = -2 (L_k L_k^T + eps I)``; in original units the matrices are
  ``(s_v / s_x) A_k``, a positive multiple, so the condition carries over;
* ``Sigma_k = C_k C_k^T`` with ``C_k`` lower triangular and ``log`` diagonal (bounded);
* priors by a softmax of free logits.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from .demonstration import Demonstration, check_demonstrations, stack
from .gmm import fit_gmm
from .modelfile import jsonable, load_model_file, save_model_file

KIND = "seds"
#: Margin ``eps`` of ``A_k + A_k^T <= -2 eps I`` (normalised units).
MIN_CONTRACTION = 1e-2
#: Bounds of the log-diagonal of the covariance Cholesky factors (normalised units).
LOG_STD_BOUNDS = (np.log(1e-3), np.log(1e2))


# --------------------------------------------------------------------------- regression
def _responsibilities(Xn: np.ndarray, priors: np.ndarray, means: np.ndarray,
                      chol: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GMR weights ``h (N, K)`` and whitened offsets ``z (K, d, N)`` with ``C_k z = x - mu_k``."""
    diff = Xn[None, :, :] - means[:, None, :]                              # (K, N, d)
    z = np.linalg.solve(chol, np.swapaxes(diff, 1, 2))                    # (K, d, N)
    log_det = np.sum(np.log(np.abs(np.diagonal(chol, axis1=1, axis2=2))), axis=1)
    log_p = (np.log(priors)[:, None] - 0.5 * np.sum(z * z, axis=1) - log_det[:, None]).T
    log_p -= np.max(log_p, axis=1, keepdims=True)
    h = np.exp(log_p)
    h /= np.sum(h, axis=1, keepdims=True)
    return h, z


def _regress(Xn: np.ndarray, priors, means, chol, matrices) -> np.ndarray:
    """``sum_k h_k(x) A_k x`` in normalised coordinates; ``Xn (N, d)`` -> ``(N, d)``."""
    h, _ = _responsibilities(Xn, priors, means, chol)
    Y = np.einsum("kij,nj->nki", matrices, Xn)                           # (N, K, d)
    return np.einsum("nk,nki->ni", h, Y)


@dataclass(frozen=True)
class SEDSModel:
    """A trained SEDS model (learned state is frozen here).

    All mixture parameters live in normalised coordinates ``x~ = (x - x*) / scale_x``,
    ``v~ = v / scale_v``; :meth:`velocity` takes and returns original units.

    Parameters
    ----------
    priors : ndarray, shape (K,)
        Mixture priors ``pi_k`` (positive, summing to one).
    means : ndarray, shape (K, d)
        Means ``mu_k`` of the position part.
    covariances : ndarray, shape (K, d, d)
        Covariances ``Sigma_k`` of the position part.
    matrices : ndarray, shape (K, d, d)
        ``A_k`` (normalised units), each with ``A_k + A_k^T`` negative definite.
    target : ndarray, shape (d,)
        Attractor ``x*`` (original units).
    scale_x, scale_v : float
        Position and velocity scales of the normalisation.
    info : dict
        Training figures: ``iterations``, ``seconds``, ``mse`` (original units),
        ``mse_normalised``, ``em_iterations``, ``message``.
    """

    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    matrices: np.ndarray
    target: np.ndarray
    scale_x: float = 1.0
    scale_v: float = 1.0
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        priors = np.asarray(self.priors, dtype=float)
        means = np.asarray(self.means, dtype=float)
        covs = np.asarray(self.covariances, dtype=float)
        mats = np.asarray(self.matrices, dtype=float)
        target = np.asarray(self.target, dtype=float)
        if priors.ndim != 1 or priors.size < 1:
            raise ValueError(f"priors must have shape (K,), got {priors.shape}")
        K = priors.size
        if means.ndim != 2 or means.shape[0] != K:
            raise ValueError(f"means must have shape ({K}, d), got {means.shape}")
        d = means.shape[1]
        for name, array in (("covariances", covs), ("matrices", mats)):
            if array.shape != (K, d, d):
                raise ValueError(f"{name} must have shape ({K}, {d}, {d}), got {array.shape}")
        if target.shape != (d,):
            raise ValueError(f"target must have shape ({d},), got {target.shape}")
        if np.any(priors <= 0) or not np.isclose(priors.sum(), 1.0):
            raise ValueError(f"priors must be positive and sum to 1, got {priors}")
        for name, value in (("scale_x", self.scale_x), ("scale_v", self.scale_v)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        try:
            chol = np.linalg.cholesky(covs)
        except np.linalg.LinAlgError as exc:
            raise ValueError("covariances must be symmetric positive definite") from exc
        for name, array in (("priors", priors), ("means", means), ("covariances", covs),
                            ("matrices", mats), ("target", target), ("_chol", chol)):
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        object.__setattr__(self, "scale_x", float(self.scale_x))
        object.__setattr__(self, "scale_v", float(self.scale_v))

    # -- shape -------------------------------------------------------------------------
    @property
    def n_components(self) -> int:
        return int(self.priors.size)

    @property
    def n_dims(self) -> int:
        return int(self.means.shape[1])

    def _check_points(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_dims:
            raise ValueError(f"X must have shape (n, {self.n_dims}), got {X.shape}")
        return X

    # -- regression --------------------------------------------------------------------
    def responsibilities(self, X) -> np.ndarray:
        """GMR weights ``h_k(x)``; ``X (n, d)`` -> ``(n, K)``, rows summing to one."""
        Xn = (self._check_points(X) - self.target) / self.scale_x
        return _responsibilities(Xn, self.priors, self.means, self._chol)[0]

    def velocity(self, X) -> np.ndarray:
        """Velocity ``sum_k h_k(x) (A_k x + b_k)``; ``X (n, d)`` -> ``(n, d)``, original units."""
        Xn = (self._check_points(X) - self.target) / self.scale_x
        return self.scale_v * _regress(Xn, self.priors, self.means, self._chol, self.matrices)

    def system_matrices(self) -> np.ndarray:
        """``A_k`` in original units, ``(K, d, d)``; ``b_k = -A_k x*``."""
        return self.matrices * (self.scale_v / self.scale_x)

    # -- the quadratic energy function of the stability proof --------------------------
    def lyapunov(self, X) -> np.ndarray:
        """``L_q(x) = (x - x*)^T (x - x*)``; ``X (n, d)`` -> ``(n,)``."""
        E = self._check_points(X) - self.target
        return np.sum(E * E, axis=1)

    def lyapunov_gradient(self, X) -> np.ndarray:
        """``grad L_q(x) = 2 (x - x*)``; ``X (n, d)`` -> ``(n, d)``."""
        return 2.0 * (self._check_points(X) - self.target)

    # -- files -------------------------------------------------------------------------
    def save(self, path):
        """Write the model to ``path`` (``.npz``, kind ``"seds"``); return the path."""
        arrays = dict(priors=self.priors, means=self.means, covariances=self.covariances,
                      matrices=self.matrices, target=self.target)
        meta = dict(scale_x=self.scale_x, scale_v=self.scale_v, info=jsonable(self.info))
        return save_model_file(path, KIND, arrays, meta)

    @classmethod
    def load(cls, path) -> SEDSModel:
        """Read a model written by :meth:`save`."""
        arrays, meta = load_model_file(path, kind=KIND)
        return cls(arrays["priors"], arrays["means"], arrays["covariances"],
                   arrays["matrices"], arrays["target"], meta["scale_x"], meta["scale_v"],
                   dict(meta.get("info", {})))



# --------------------------------------------------------------------------- parametrisation
class _Packing:
    """Map between the flat L-BFGS-B vector and the constrained SEDS parameters (K, d)."""

    def __init__(self, K: int, d: int):
        self.K, self.d = K, d
        self.tril = np.tril_indices(d)
        self.triu1 = np.triu_indices(d, 1)
        self.diag_in_tril = np.flatnonzero(self.tril[0] == self.tril[1])
        nt, ns = len(self.tril[0]), len(self.triu1[0])
        sizes = [K, K * d, K * nt, K * nt, K * ns]
        self.splits = np.cumsum(sizes)[:-1]
        self.size = int(sum(sizes))
        self.nt, self.ns = nt, ns

    def unpack(self, theta: np.ndarray):
        K, d = self.K, self.d
        logits, mu, c, lower, s = np.split(theta, self.splits)
        priors = np.exp(logits - logits.max())
        priors /= priors.sum()
        means = mu.reshape(K, d)
        c = c.reshape(K, self.nt).copy()
        c[:, self.diag_in_tril] = np.exp(c[:, self.diag_in_tril])
        chol = np.zeros((K, d, d))
        chol[:, self.tril[0], self.tril[1]] = c
        L = np.zeros((K, d, d))
        L[:, self.tril[0], self.tril[1]] = lower.reshape(K, self.nt)
        S = np.zeros((K, d, d))
        S[:, self.triu1[0], self.triu1[1]] = s.reshape(K, self.ns)
        S = S - np.swapaxes(S, 1, 2)
        A = -(L @ np.swapaxes(L, 1, 2) + MIN_CONTRACTION * np.eye(d)) + S
        return priors, means, chol, L, A

    def pack(self, priors, means, chol, L, S) -> np.ndarray:
        c = chol[:, self.tril[0], self.tril[1]].copy()
        c[:, self.diag_in_tril] = np.log(c[:, self.diag_in_tril])
        return np.concatenate([np.log(priors), means.ravel(), c.ravel(),
                               L[:, self.tril[0], self.tril[1]].ravel(),
                               S[:, self.triu1[0], self.triu1[1]].ravel()])

    def bounds(self):
        lo = np.full(self.size, -np.inf)
        hi = np.full(self.size, np.inf)
        start = self.splits[1]
        for k in range(self.K):
            idx = start + k * self.nt + self.diag_in_tril
            lo[idx], hi[idx] = LOG_STD_BOUNDS
        return [(None if np.isinf(a) else a, None if np.isinf(b) else b) for a, b in zip(lo, hi)]


def mse_objective(theta: np.ndarray, packing: _Packing, Xn: np.ndarray,
                  Vn: np.ndarray) -> tuple[float, np.ndarray]:
    """SEDS *mse* objective and its analytic gradient.

    .. math::

        J = \\frac{1}{2N} \\sum_n \\| \\hat{v}(x_n) - v_n \\|^2

    Parameters
    ----------
    theta : ndarray, shape (P,)
        Flat parameters (see :class:`_Packing`).
    packing : _Packing
    Xn, Vn : ndarray, shape (N, d)
        Normalised positions (target at the origin) and velocities.

    Returns
    -------
    (float, ndarray of shape (P,))
    """
    priors, means, chol, L, A = packing.unpack(theta)
    N, d = Xn.shape
    h, z = _responsibilities(Xn, priors, means, chol)                   # (N,K), (K,d,N)
    Y = np.einsum("kij,nj->nki", A, Xn)                                  # (N, K, d)
    F = np.einsum("nk,nki->ni", h, Y)
    R = F - Vn                                                           # (N, d)
    J = 0.5 * float(np.sum(R * R)) / N
    R /= N
    # dJ/dA_k = sum_n h_nk r_n x_n^T
    gA = np.einsum("nk,ni,nj->kij", h, R, Xn)
    # dJ/dlog p_nk = h_nk (g_nk - sum_j h_nj g_nj), g_nk = r_n . y_nk
    g = np.einsum("ni,nki->nk", R, Y)
    q = h * (g - np.sum(h * g, axis=1, keepdims=True))                   # (N, K), rows sum to 0
    g_logits = q.sum(axis=0)
    cinv_t = np.swapaxes(np.linalg.inv(chol), 1, 2)                      # C^{-T}  (K, d, d)
    qz = z * q.T[:, None, :]                                             # (K, d, N)
    g_means = np.einsum("kij,kj->ki", cinv_t, qz.sum(axis=2))
    # d log N / dC = C^{-T} z z^T - diag(1 / C_ii)
    zzq = np.einsum("kin,kjn->kij", qz, z)
    gC = cinv_t @ zzq - q.sum(axis=0)[:, None, None] * np.eye(d) / np.diagonal(
        chol, axis1=1, axis2=2)[:, None, :]
    gc = gC[:, packing.tril[0], packing.tril[1]]
    diag = chol[:, packing.tril[0], packing.tril[1]][:, packing.diag_in_tril]
    gc[:, packing.diag_in_tril] *= diag
    gL = -(gA + np.swapaxes(gA, 1, 2)) @ L
    gl = gL[:, packing.tril[0], packing.tril[1]]
    gs = gA[:, packing.triu1[0], packing.triu1[1]] - gA[:, packing.triu1[1], packing.triu1[0]]
    grad = np.concatenate([g_logits, g_means.ravel(), gc.ravel(), gl.ravel(), gs.ravel()])
    return J, grad


def _initial_matrices(Xn: np.ndarray, Vn: np.ndarray, h: np.ndarray):
    """Per-component weighted least squares ``v ~ A_k x``, projected onto the SEDS set.

    Returns ``(L (K,d,d), S (K,d,d))`` with ``A_k = -(L L^T + eps I) + S``.
    """
    K, d = h.shape[1], Xn.shape[1]
    L = np.zeros((K, d, d))
    S = np.zeros((K, d, d))
    for k in range(K):
        w = h[:, k]
        xx = (Xn * w[:, None]).T @ Xn + 1e-6 * np.eye(d)
        vx = (Vn * w[:, None]).T @ Xn
        A = np.linalg.solve(xx, vx.T).T                                   # vx xx^{-1}
        sym = -0.5 * (A + A.T)
        vals, vecs = np.linalg.eigh(sym)
        vals = np.maximum(vals - MIN_CONTRACTION, 0.05)
        L[k] = np.linalg.cholesky((vecs * vals) @ vecs.T)
        S[k] = 0.5 * (A - A.T)
    return L, S


# --------------------------------------------------------------------------- fitting
def _check_int(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if value < low:
        raise ValueError(f"{name} must be >= {low}, got {value}")
    return int(value)


def fit_seds(demos: Sequence[Demonstration], target=None, n_components: int = 5,
             seed: int = 0, max_iter: int = 500) -> SEDSModel:
    """Fit SEDS (*mse* objective) to demonstrations.

    Parameters
    ----------
    demos : sequence of Demonstration
        Training data ``D``; every sample ``(x(k), v(k))`` enters the objective.
    target : array_like, shape (d,), optional
        Attractor ``x*``; the mean end point of the demonstrations when omitted.
    n_components : int
        Number of Gaussians K (paper: 5).
    seed : int
        Seed of the EM initialisation (k-means++ draw).
    max_iter : int
        Maximum number of L-BFGS-B iterations (paper: 500).

    Returns
    -------
    SEDSModel

    Raises
    ------
    ValueError, TypeError
        Bad demonstrations, target of the wrong shape or not finite, ``n_components`` not an
        int in ``[1, N_ds]``, ``max_iter`` < 1, or demonstrations that all sit at the target.
    """
    demos = check_demonstrations(demos)
    n_components = _check_int("n_components", n_components, 1)
    max_iter = _check_int("max_iter", max_iter, 1)
    seed = _check_int("seed", seed, 0)
    X, V = stack(demos)
    N, d = X.shape
    if n_components > N:
        raise ValueError(f"n_components must be <= the number of samples ({N}), "
                         f"got {n_components}")
    if target is None:
        target = np.mean([demo.positions[-1] for demo in demos], axis=0)
    else:
        target = np.asarray(target, dtype=float)
        if target.shape != (d,):
            raise ValueError(f"target must have shape ({d},), got {target.shape}")
        if not np.all(np.isfinite(target)):
            raise ValueError(f"target must be finite, got {target}")
    start = time.perf_counter()
    E = X - target
    scale_x = float(np.sqrt(np.mean(np.sum(E * E, axis=1))))
    scale_v = float(np.sqrt(np.mean(np.sum(V * V, axis=1))))
    if scale_x <= 0 or scale_v <= 0:
        raise ValueError("the demonstrations do not move (all positions at the target or "
                         "all velocities zero)")
    Xn, Vn = E / scale_x, V / scale_v

    gmm = fit_gmm(np.hstack([Xn, Vn]), n_components, seed=seed, reg_covar=1e-4)
    means = gmm.means[:, :d]
    covs = gmm.covariances[:, :d, :d]
    chol = np.linalg.cholesky(covs)
    chol_diag = np.diagonal(chol, axis1=1, axis2=2)
    lo, hi = np.exp(LOG_STD_BOUNDS[0]), np.exp(LOG_STD_BOUNDS[1])
    for k in range(n_components):
        chol[k][np.diag_indices(d)] = np.clip(chol_diag[k], lo * 1.01, hi / 1.01)
    h, _ = _responsibilities(Xn, gmm.priors, means, chol)
    L, S = _initial_matrices(Xn, Vn, h)
    packing = _Packing(n_components, d)
    theta0 = packing.pack(gmm.priors, means, chol, L, S)
    result = minimize(mse_objective, theta0, args=(packing, Xn, Vn), jac=True,
                      method="L-BFGS-B", bounds=packing.bounds(),
                      options=dict(maxiter=max_iter, ftol=1e-12, gtol=1e-9))
    priors, means, chol, _, A = packing.unpack(result.x)
    seconds = time.perf_counter() - start
    mse_n = 2.0 * float(result.fun)
    info = dict(iterations=int(result.nit), seconds=float(seconds),
                mse=mse_n * scale_v ** 2 / d, mse_normalised=mse_n / d,
                em_iterations=int(gmm.n_iter), n_samples=int(N),
                message=str(result.message))
    return SEDSModel(priors, means, chol @ np.swapaxes(chol, 1, 2), A, target,
                     scale_x, scale_v, info)
