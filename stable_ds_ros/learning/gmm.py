"""Gaussian mixture models: vectorised EM with k-means++ seeding (the SEDS initialisation).

Plain numpy; used by :mod:`stable_ds_ros.learning.seds` to initialise the mixture over
``(x, x')`` before the constrained optimisation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class GaussianMixture:
    """A fitted mixture: ``priors (K,)``, ``means (K, D)``, ``covariances (K, D, D)``.

    ``log_likelihood`` is the mean log-likelihood per sample at the end of EM and
    ``n_iter`` the number of EM iterations run.
    """

    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    log_likelihood: float
    n_iter: int


def gaussian_log_densities(Z: np.ndarray, means: np.ndarray,
                           covariances: np.ndarray) -> np.ndarray:
    """``log N(z_n; mu_k, Sigma_k)`` for every sample and component.

    Parameters
    ----------
    Z : ndarray, shape (N, D)
    means : ndarray, shape (K, D)
    covariances : ndarray, shape (K, D, D)
        Symmetric positive definite.

    Returns
    -------
    ndarray, shape (N, K)
    """
    chol = np.linalg.cholesky(covariances)                       # (K, D, D)
    diff = Z[None, :, :] - means[:, None, :]                     # (K, N, D)
    # Triangular solve C z = diff for all components at once.
    z = np.linalg.solve(chol, np.swapaxes(diff, 1, 2))          # (K, D, N)
    maha = np.sum(z * z, axis=1)                                 # (K, N)
    log_det = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)  # (K,)
    D = Z.shape[1]
    return (-0.5 * (maha + log_det[:, None] + D * _LOG_2PI)).T


def _log_normalise(log_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise log-sum-exp of ``log_p (N, K)``; return ``(log_resp, log_sum (N,))``."""
    top = np.max(log_p, axis=1, keepdims=True)
    log_sum = top[:, 0] + np.log(np.sum(np.exp(log_p - top), axis=1))
    return log_p - log_sum[:, None], log_sum


def _kmeans_pp(Z: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding: ``k`` rows of ``Z`` chosen with probability ~ squared distance."""
    centres = [Z[rng.integers(len(Z))]]
    dist = np.sum((Z - centres[0]) ** 2, axis=1)
    for _ in range(1, k):
        total = dist.sum()
        if total <= 0.0:
            index = rng.integers(len(Z))
        else:
            index = rng.choice(len(Z), p=dist / total)
        centres.append(Z[index])
        dist = np.minimum(dist, np.sum((Z - Z[index]) ** 2, axis=1))
    return np.array(centres)


def fit_gmm(Z: np.ndarray, n_components: int, seed: int = 0, max_iter: int = 200,
            tol: float = 1e-6, reg_covar: float = 1e-6) -> GaussianMixture:
    """Maximum-likelihood mixture of ``n_components`` full-covariance Gaussians by EM.

    Seeding: k-means++ centres, ten Lloyd iterations, then EM until the mean
    log-likelihood improves by less than ``tol``.

    Parameters
    ----------
    Z : ndarray, shape (N, D)
        Samples (best roughly unit scale; ``reg_covar`` is absolute).
    n_components : int
        Number of components K, ``1 <= K <= N``.
    seed : int
        Seed of the k-means++ draw.
    max_iter : int
        Maximum number of EM iterations.
    tol : float
        Stopping threshold on the change of the mean log-likelihood.
    reg_covar : float
        Added to the diagonal of every covariance.

    Returns
    -------
    GaussianMixture
    """
    Z = np.asarray(Z, dtype=float)
    if Z.ndim != 2:
        raise ValueError(f"Z must have shape (N, D), got {Z.shape}")
    N, D = Z.shape
    if not isinstance(n_components, (int, np.integer)) or not 1 <= n_components <= N:
        raise ValueError(f"n_components must be an int in [1, {N}], got {n_components!r}")
    rng = np.random.default_rng(seed)
    centres = _kmeans_pp(Z, n_components, rng)
    for _ in range(10):
        labels = np.argmin(np.sum((Z[:, None, :] - centres[None]) ** 2, axis=2), axis=1)
        for k in range(n_components):
            if np.any(labels == k):
                centres[k] = Z[labels == k].mean(axis=0)
    resp = np.zeros((N, n_components))
    resp[np.arange(N), labels] = 1.0
    eye = np.eye(D)
    previous = -np.inf
    log_lik = -np.inf
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 -- the count is returned after the loop
        # M step
        nk = resp.sum(axis=0) + 10.0 * np.finfo(float).eps           # (K,)
        priors = nk / nk.sum()
        means = (resp.T @ Z) / nk[:, None]                            # (K, D)
        diff = Z[None, :, :] - means[:, None, :]                      # (K, N, D)
        covs = np.einsum("nk,kni,knj->kij", resp, diff, diff) / nk[:, None, None]
        covs = covs + reg_covar * eye
        # E step
        log_p = gaussian_log_densities(Z, means, covs) + np.log(priors)[None, :]
        log_resp, log_sum = _log_normalise(log_p)
        resp = np.exp(log_resp)
        log_lik = float(np.mean(log_sum))
        if abs(log_lik - previous) < tol:
            break
        previous = log_lik
    return GaussianMixture(priors, means, covs, log_lik, n_iter)
