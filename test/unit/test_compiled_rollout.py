"""The compiled RK4 of one ELM field (learning/_rollout.c) against metrics.rollout in numpy."""
import os
import platform

import numpy as np
import pytest

from stable_ds_ros.learning import LearnerConfig, learn, tanh_field
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.metrics import e_traj, reproduce, rollout


@pytest.fixture(scope="module")
def model():
    demos = load_lasa("Sshape", n_demos=3, subsample=10)
    return learn(demos, candidate="elm", config=LearnerConfig(n_candidates=20_000), seed=1), demos


def no_numpy_field(self, *args):
    raise AssertionError("the numpy field was called where the compiled path should run")


def numpy_rollout(monkeypatch, *args, **kwargs):
    with monkeypatch.context() as patch:
        patch.setattr(tanh_field, "_compiled", None)
        return rollout(*args, **kwargs)


def test_the_rollout_is_built_where_the_package_compiles():
    # setup.py builds it optionally: a failed build would leave the numpy loop, silently
    forced = os.environ.get("STABLE_DS_ROLLOUT", "").lower() == "numpy"
    assert (tanh_field._compiled is None) == (forced or platform.system() != "Linux")


@pytest.mark.parametrize("limited", [False, True])
def test_compiled_rk4_follows_the_numpy_steps(model, limited, monkeypatch):
    m, demos = model
    field = m.velocity_function()
    starts = np.array([d.positions[0] for d in demos] + [m.region[1]])
    dt = np.array([0.01, 0.02, 0.015, 0.05])
    # a step limit that binds on part of every path (the field is fastest far from x*)
    max_step = np.full(4, 0.5) if limited else None
    with monkeypatch.context() as patch:  # the compiled path never calls the numpy field
        patch.setattr(tanh_field.TanhField, "__call__", no_numpy_field)
        fast = rollout(field, starts, dt, 400, max_step)
    slow = numpy_rollout(monkeypatch, field, starts, dt, 400, max_step)
    assert fast.shape == slow.shape == (401, 4, 2)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12 * np.abs(slow).max())
    if limited:  # the limit shortened some steps: the path is another one
        assert not np.allclose(fast, rollout(field, starts, dt, 400))


def test_compiled_rk4_carries_nan_as_numpy_does(model, monkeypatch):
    m, _ = model
    field = m.velocity_function()
    starts = np.array([[np.nan, 0.0], [1.0, 2.0]])
    fast = rollout(field, starts, 0.01, 5, max_step=1.0)
    slow = numpy_rollout(monkeypatch, field, starts, 0.01, 5, max_step=1.0)
    for path in (fast, slow):
        assert np.isnan(path[1:, 0]).all() and np.isfinite(path[:, 1]).all()
    np.testing.assert_allclose(fast[:, 1], slow[:, 1], atol=1e-12)
    # the step rule itself carries NaN like np.minimum / np.maximum (fmin would take dt):
    # rollout() refuses a NaN limit, so the kernel is called directly
    path = np.zeros((4, 2, 2))
    path[0] = [[1.0, 2.0], [1.0, 2.0]]
    tanh_field._compiled.rk4(field.inner, field.shift, field.outer, field.offset, np.full(2, 0.01),
                    np.array([1.0, np.nan]), path)
    assert np.isfinite(path[:, 0]).all() and np.isnan(path[1:, 1]).all()


def test_compiled_rk4_of_a_field_without_neurons(monkeypatch):
    field = tanh_field.TanhField(np.zeros((2, 0)), np.zeros(0), np.zeros((0, 2)),
                                 np.array([1.0, -2.0]))
    fast = rollout(field, np.zeros((1, 2)), 0.5, 4)
    np.testing.assert_allclose(fast, numpy_rollout(monkeypatch, field, np.zeros((1, 2)), 0.5, 4))
    np.testing.assert_allclose(fast[-1, 0], [2.0, -4.0])


def test_e_traj_is_the_same_with_either_rollout(model, monkeypatch):
    m, demos = model
    field = m.velocity_function()
    fast = e_traj(field, demos, reproductions=reproduce(field, demos))
    with monkeypatch.context() as patch:
        patch.setattr(tanh_field, "_compiled", None)
        slow = e_traj(field, demos, reproductions=reproduce(field, demos))
    assert fast == pytest.approx(slow, rel=1e-9)
    assert fast == pytest.approx(e_traj(m.velocity, demos), rel=1e-6)


def test_compiled_rk4_refuses_wrong_arrays(model):
    m, _ = model
    f = m.velocity_function()
    rk4 = tanh_field._compiled.rk4
    read_only = np.zeros((3, 2, 2))
    read_only.flags.writeable = False
    with pytest.raises(ValueError):
        rk4(f.inner, f.shift, f.outer, f.offset, np.ones(2), None, read_only)
    with pytest.raises(ValueError):
        rk4(f.inner, f.shift, f.outer, f.offset, np.ones(4)[::2], None, np.zeros((3, 2, 2)))
    path = np.zeros((3, 2, 2))
    with pytest.raises(ValueError, match="shapes"):
        rk4(f.inner, f.shift, f.outer, f.offset, np.ones(3), None, path)
    with pytest.raises(ValueError, match="float64"):
        rk4(f.inner.astype(np.float32), f.shift, f.outer, f.offset, np.ones(2), None, path)
    with pytest.raises(ValueError, match="shapes"):
        rk4(f.inner, f.shift[:-1], f.outer, f.offset, np.ones(2), None, path)


@pytest.mark.parametrize("limited", [False, True])
def test_compiled_rk4_of_stacked_models_follows_the_numpy_steps(model, limited, monkeypatch):
    from stable_ds_ros.learning.tune_tasks import StackedField

    m, demos = model
    other = learn(demos, candidate="elm", seed=3,
                  config=LearnerConfig(n_candidates=20_000, n_hidden=60))  # padded to 100
    stacked = StackedField([m, other, m], np.array([0, 1, 2, 1, 0]))
    starts = np.array([d.positions[0] for d in demos] + [m.region[0], m.region[1]])
    dt = np.array([0.01, 0.02, 0.015, 0.05, 0.03])
    max_step = np.full(5, 0.5) if limited else None
    with monkeypatch.context() as patch:  # the compiled path never calls the numpy field
        patch.setattr(StackedField, "__call__", no_numpy_field)
        fast = rollout(stacked, starts, dt, 300, max_step)
    slow = numpy_rollout(monkeypatch, stacked, starts, dt, 300, max_step)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12 * np.abs(slow).max())
    # each row follows its own model, as the model alone would
    alone = numpy_rollout(monkeypatch, other.velocity, starts[1:2], dt[1], 300,
                          None if max_step is None else max_step[1])
    np.testing.assert_allclose(fast[:, 1:2], alone, rtol=0, atol=1e-12 * np.abs(alone).max())


def test_compiled_rk4_of_stacked_models_refuses_a_wrong_owner(model):
    from stable_ds_ros.learning.tune_tasks import StackedField

    m, _ = model
    stacked = StackedField([m], np.array([0, 0]))
    path = np.zeros((3, 2, 2))
    args = (stacked.offset, stacked.scale, stacked.weights, stacked.biases, stacked.readout,
            stacked.speed)
    with pytest.raises(ValueError, match="owner"):
        tanh_field._compiled.rk4_stacked(*args, np.array([0, 1]), np.ones(2), None, path)
    with pytest.raises(ValueError, match="owner"):
        tanh_field._compiled.rk4_stacked(*args, np.array([0, -1]), np.ones(2), None, path)
    with pytest.raises(ValueError, match="int64"):
        tanh_field._compiled.rk4_stacked(*args, np.array([0, 0], np.int32), np.ones(2), None,
                                         path)


def test_compiled_dopri_of_stacked_models_follows_the_numpy_steps(model, monkeypatch):
    from stable_ds_ros.learning.metrics import flow, integrate
    from stable_ds_ros.learning.tune_tasks import StackedField

    m, demos = model
    other = learn(demos, candidate="elm", seed=3,
                  config=LearnerConfig(n_candidates=20_000, n_hidden=60))
    rng = np.random.default_rng(0)
    extent = m.region[1] - m.region[0]
    # starts in and around Omega, two far outside the escape box (10 extents beyond Omega)
    starts = rng.uniform(m.region[0] - 0.5 * extent, m.region[1] + 0.5 * extent, (30, 2))
    starts[:2] = m.region[1] + 20 * extent
    stacked = StackedField([m, other], rng.integers(0, 2, 30))
    times = [5.0, 20.0, 80.0]
    with monkeypatch.context() as patch:  # the compiled path never calls the numpy field
        patch.setattr(StackedField, "__call__", no_numpy_field)
        fast = flow(stacked, starts, times, m.region, indexed=True)
    with monkeypatch.context() as patch:
        patch.setattr(tanh_field, "_compiled", None)
        slow = flow(stacked, starts, times, m.region, indexed=True)
    assert np.array_equal(np.isfinite(fast), np.isfinite(slow))
    assert np.isinf(fast[:, :2]).all() and np.isfinite(fast[:, 2:]).any()
    finite = np.isfinite(slow)
    gap = np.abs(fast[finite] - slow[finite])
    # rounding can flip an accept/reject decision near the error ratio 1: such a path
    # differs by up to the integrator's tolerance (atol = 1e-6 of the extent); the others
    # to rounding
    assert gap.max() <= 10 * 1e-6 * float(np.max(extent))
    assert np.mean(gap <= 1e-9 * np.abs(slow[finite]).max()) >= 0.8
    # the step budget ends a start the same way (inf from there on), budget by budget
    finite = []
    for budget in range(1, 41):
        short = integrate(stacked, starts[2:10], [2.0], max_steps=budget, indexed=True)
        with monkeypatch.context() as patch:
            patch.setattr(tanh_field, "_compiled", None)
            short_numpy = integrate(stacked, starts[2:10], [2.0], max_steps=budget,
                                    indexed=True)
        assert np.array_equal(np.isfinite(short), np.isfinite(short_numpy)), budget
        finite.append(int(np.isfinite(short[0, :, 0]).sum()))
    assert finite[0] == 0 and finite == sorted(finite) and len(set(finite)) >= 3  # a mix
