"""SEDS baseline: stable by construction, GMR regression, analytic gradients, files, input
checks."""
import numpy as np
import pytest
from scipy.optimize import approx_fprime

from stable_ds_ros.learning.demonstration import Demonstration
from stable_ds_ros.learning.gmm import fit_gmm
from stable_ds_ros.learning.modelfile import ModelFileError
from stable_ds_ros.learning.seds import SEDSModel, _Packing, fit_seds, mse_objective


def _curved_demos(n_demos=3, n=60, seed=0):
    """Three noisy arcs ending at (1, -2): a small, curved, 2-D problem."""
    rng = np.random.default_rng(seed)
    target = np.array([1.0, -2.0])
    demos = []
    for i in range(n_demos):
        s = np.linspace(0.0, 1.0, n)
        angle = np.pi * (1.0 - s) * (0.8 + 0.1 * i)
        radius = 3.0 * (1.0 - s) ** 1.2
        pos = target + np.c_[radius * np.cos(angle), radius * np.sin(angle)]
        pos += 0.01 * rng.normal(size=pos.shape) * (1.0 - s)[:, None]
        demos.append(Demonstration(np.linspace(0.0, 2.0, n), pos))
    return demos, target


@pytest.fixture(scope="module")
def fitted():
    demos, target = _curved_demos()
    return fit_seds(demos, target=target, n_components=3, seed=1, max_iter=150), demos


def test_symmetric_parts_negative_definite_after_training(fitted):
    model, _ = fitted
    A = model.system_matrices()
    eigs = np.linalg.eigvalsh(A + np.swapaxes(A, 1, 2))
    assert np.all(eigs < 0.0)
    # b_k = -A_k x*: the field vanishes at the target
    np.testing.assert_allclose(model.velocity(model.target[None]), 0.0, atol=1e-12)


def test_rollouts_from_random_starts_converge(fitted):
    model, _ = fitted
    rng = np.random.default_rng(7)
    x = model.target + rng.uniform(-6.0, 6.0, size=(40, 2))
    start = np.linalg.norm(x - model.target, axis=1)
    dt = 0.01
    for _ in range(3000):
        x = x + dt * model.velocity(x)
    assert np.all(np.linalg.norm(x - model.target, axis=1) < 1e-3 * start.max())


def test_energy_decreases_everywhere(fitted):
    model, _ = fitted
    rng = np.random.default_rng(3)
    X = model.target + rng.uniform(-50.0, 50.0, size=(2000, 2))
    ldot = np.sum(model.lyapunov_gradient(X) * model.velocity(X), axis=1)
    assert np.all(ldot < 0.0)


def test_training_reduces_error_and_reports(fitted):
    model, demos = fitted
    X = np.concatenate([d.positions for d in demos])
    V = np.concatenate([d.velocities for d in demos])
    mse = np.mean((model.velocity(X) - V) ** 2)
    assert mse == pytest.approx(model.info["mse"], rel=1e-6)
    assert mse < 0.1 * np.mean(V ** 2)
    assert 1 <= model.info["iterations"] <= 150
    assert model.info["seconds"] > 0.0


def _normal(x, mu, cov):
    diff = x - mu
    return np.exp(-0.5 * diff @ np.linalg.solve(cov, diff)) / np.sqrt(
        np.linalg.det(2 * np.pi * cov))


def test_regression_equals_gmr_formula():
    priors = np.array([0.3, 0.7])
    means = np.array([[1.0, 0.0], [-1.0, 2.0]])
    covs = np.array([[[1.0, 0.3], [0.3, 0.5]], [[0.4, -0.1], [-0.1, 2.0]]])
    A = np.array([[[-1.0, 2.0], [-2.0, -1.0]], [[-3.0, 0.5], [0.0, -0.5]]])
    target = np.array([0.5, -0.5])
    model = SEDSModel(priors, means, covs, A, target)   # scales 1: parameters in original units
    rng = np.random.default_rng(0)
    X = rng.uniform(-3.0, 3.0, size=(25, 2))
    expected = []
    for x in X:
        # the GMR formula of the T-RO paper, written out for a mixture in (x - x*) coordinates
        w = np.array([p * _normal(x - target, m, c) for p, m, c in zip(priors, means, covs)])
        h = w / w.sum()
        expected.append(sum(h[k] * (A[k] @ x - A[k] @ target) for k in range(2)))
    np.testing.assert_allclose(model.velocity(X), np.array(expected), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(model.responsibilities(X).sum(axis=1), 1.0)


def test_analytic_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    for K, d in ((2, 2), (3, 3)):
        packing = _Packing(K, d)
        theta = 0.5 * rng.normal(size=packing.size)
        Xn, Vn = rng.normal(size=(40, d)), rng.normal(size=(40, d))
        value, grad = mse_objective(theta, packing, Xn, Vn)

        def error(t, packing=packing, Xn=Xn, Vn=Vn):
            return mse_objective(t, packing, Xn, Vn)[0]

        numeric = approx_fprime(theta, error, 1e-7)
        np.testing.assert_allclose(grad, numeric, atol=1e-5 * max(1.0, np.abs(grad).max()))


def test_default_target_is_mean_end_point():
    demos, target = _curved_demos()
    model = fit_seds(demos, n_components=2, max_iter=5)
    np.testing.assert_allclose(model.target, np.mean([d.positions[-1] for d in demos], axis=0))


def test_save_load_round_trip(fitted, tmp_path):
    model, _ = fitted
    path = model.save(tmp_path / "seds.npz")
    loaded = SEDSModel.load(path)
    X = np.random.default_rng(2).uniform(-5.0, 5.0, size=(100, 2))
    # The file keeps the float64 arrays bit for bit; the same code on them: bit-identical.
    np.testing.assert_array_equal(loaded.velocity(X), model.velocity(X))
    np.testing.assert_array_equal(loaded.target, model.target)
    assert loaded.info["iterations"] == model.info["iterations"]
    with pytest.raises(ModelFileError, match="expected 'stable_ds'"):
        from stable_ds_ros.learning.modelfile import load_model_file
        load_model_file(path, kind="stable_ds")


def test_gmm_recovers_two_clusters():
    rng = np.random.default_rng(0)
    Z = np.vstack([rng.normal([0, 0], 0.1, size=(200, 2)), rng.normal([3, 1], 0.2, size=(100, 2))])
    gmm = fit_gmm(Z, 2, seed=0)
    order = np.argsort(gmm.means[:, 0])
    np.testing.assert_allclose(gmm.means[order], [[0, 0], [3, 1]], atol=0.06)
    np.testing.assert_allclose(gmm.priors[order], [2 / 3, 1 / 3], atol=1e-3)


def test_bad_input():
    demos, target = _curved_demos()
    with pytest.raises(ValueError, match="demos is empty"):
        fit_seds([])
    with pytest.raises(TypeError, match="Demonstration"):
        fit_seds([np.zeros((5, 2))])
    with pytest.raises(ValueError, match=r"target must have shape \(2,\)"):
        fit_seds(demos, target=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="target must be finite"):
        fit_seds(demos, target=[np.nan, 0.0])
    with pytest.raises(ValueError, match="n_components must be >= 1"):
        fit_seds(demos, n_components=0)
    with pytest.raises(TypeError, match="n_components must be an int"):
        fit_seds(demos, n_components=2.5)
    with pytest.raises(ValueError, match="n_components must be <= the number of samples"):
        fit_seds(demos, n_components=10_000)
    with pytest.raises(ValueError, match="max_iter must be >= 1"):
        fit_seds(demos, max_iter=0)
    still = Demonstration(np.arange(3.0), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="do not move"):
        fit_seds([still], target=[0.0, 0.0], n_components=1)
    model = fit_seds(demos, n_components=2, max_iter=3)
    with pytest.raises(ValueError, match=r"X must have shape \(n, 2\)"):
        model.velocity(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="priors must be positive"):
        SEDSModel([0.5, 0.6], np.zeros((2, 2)), np.array([np.eye(2)] * 2),
                  np.array([-np.eye(2)] * 2), np.zeros(2))
