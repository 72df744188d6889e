"""The numpy Savitzky-Golay filter against scipy's, and the demonstrations it gives."""
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import savgol_filter

from stable_ds_ros.demos import extract_demonstrations, filtering
from stable_ds_ros.demos.filtering import savgol

ICUB = Path(__file__).resolve().parents[2] / "bags" / "icub_kinesthetic"


@pytest.mark.parametrize("length, order, deriv, m", [
    (11, 3, 0, 200), (11, 3, 1, 200), (5, 3, 1, 5), (7, 2, 2, 40), (3, 1, 0, 3),
    (13, 4, 1, 600), (21, 5, 3, 50), (1, 0, 0, 4)])
def test_savgol_equals_scipy_interp_mode(length, order, deriv, m):
    rng = np.random.default_rng(length * 100 + m)
    x = rng.normal(size=(m, 3)).cumsum(axis=0)
    delta = 0.01
    ours = savgol(x, length, order, deriv=deriv, delta=delta)
    theirs = savgol_filter(x, length, order, deriv=deriv, delta=delta, axis=0, mode="interp")
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-11 * np.abs(theirs).max())


def test_savgol_keeps_polynomials_of_its_order():
    t = np.linspace(-1.0, 2.0, 90)
    cubic = np.column_stack([t ** 3 - t, 2 * t ** 2 + 1])
    slope = np.column_stack([3 * t ** 2 - 1, 4 * t])
    step = t[1] - t[0]
    np.testing.assert_allclose(savgol(cubic, 9, 3), cubic, atol=1e-12)
    np.testing.assert_allclose(savgol(cubic, 9, 3, deriv=1, delta=step), slope, atol=1e-10)


@pytest.mark.parametrize("length, order, m", [(4, 2, 10), (5, 5, 10), (11, 3, 9)])
def test_savgol_refuses_a_bad_window(length, order, m):
    with pytest.raises(ValueError, match="length must be odd"):
        savgol(np.zeros((m, 2)), length, order)


def test_bundled_bag_gives_the_demonstrations_of_scipys_filter(monkeypatch):
    ours = extract_demonstrations(ICUB)

    def scipy_savgol(values, length, order, deriv=0, delta=1.0):
        return savgol_filter(values, length, order, deriv=deriv, delta=delta, axis=0,
                             mode="interp")

    monkeypatch.setattr(filtering, "savgol", scipy_savgol)
    theirs = extract_demonstrations(ICUB)
    assert [d.n_samples for d in ours] == [d.n_samples for d in theirs]
    for a, b in zip(ours, theirs):
        np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.velocities, b.velocities, rtol=0, atol=1e-10)


def test_learned_field_equals_the_one_from_scipys_filter_and_expit(monkeypatch):
    """The numpy filter and logistic function change the learned model by rounding only."""
    from scipy.special import expit as scipy_expit

    from stable_ds_ros.learning import LearnerConfig, bounds, elm, learn
    from stable_ds_ros.learning.metrics import e_traj, e_velo

    config = LearnerConfig(n_hidden=40, n_candidates=5000)

    def fit():
        demos = extract_demonstrations(ICUB)
        return demos, learn(demos, candidate="elm", config=config, seed=0)

    demos, ours = fit()
    monkeypatch.setattr(filtering, "savgol", lambda values, length, order, deriv=0, delta=1.0:
                        savgol_filter(values, length, order, deriv=deriv, delta=delta, axis=0,
                                      mode="interp"))
    monkeypatch.setattr(elm, "expit", scipy_expit)
    monkeypatch.setattr(bounds, "expit", scipy_expit)
    _, theirs = fit()
    X = np.vstack([d.positions for d in demos])
    for f in ("velocity", "lyapunov", "lyapunov_gradient"):
        a, b = getattr(ours, f)(X), getattr(theirs, f)(X)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-8 * np.abs(b).max(), err_msg=f)
    assert e_velo(ours.velocity, demos) == pytest.approx(e_velo(theirs.velocity, demos), rel=1e-6)
    assert e_traj(ours.velocity, demos) == pytest.approx(e_traj(theirs.velocity, demos), rel=1e-6)
