"""The compiled float32 read-outs of candidate scoring (learning/_activations.c) against numpy's
passes and the float64 Fermi function (Eq. 3)."""
import os
import platform
from pathlib import Path

import numpy as np
import pytest

from stable_ds_ros.learning import LearnerConfig, elm, learn
from stable_ds_ros.learning.elm import TANH_FROM_EXP_ERROR, random_input_layer, tanh_from_exp
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.metrics import e_traj
from stable_ds_ros.learning.region import sample_region

REGION = np.array([[-2.0, -1.0, 0.0], [3.0, 1.0, 0.5]])


def cpu_flags() -> set[str]:
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    line = next((row for row in text.splitlines() if row.startswith("flags")), "")
    return set(line.split(":", 1)[-1].split())


def dense_arguments() -> np.ndarray:
    # every 7th float32 of the binades where exp(z) is near 1 (the bound's worst case) and of
    # [16, 32) (saturation), both signs, random ones over the whole range, the clamp's edges
    parts = []
    for low in (2.0 ** -3, 2.0 ** -2, 0.5, 1.0, 16.0):
        a, b = (np.array([low, 2 * low], dtype=np.float32).view(np.uint32)).tolist()
        parts.append(np.arange(a, b, 7, dtype=np.uint32).view(np.float32))
    parts.append(np.random.default_rng(3).uniform(-120, 120, 2_000_000).astype(np.float32))
    z = np.concatenate(parts + [-p for p in parts[:-1]]
                       + [np.array([0.0, -0.0, 86.9, 87.0, 87.1, -87.1, 1e4, -1e4, np.inf,
                                    -np.inf], np.float32)])
    return np.concatenate([z, np.zeros(-z.size % 8, np.float32)])


def test_the_kernel_is_built_and_chosen_where_the_cpu_runs_it():
    # setup.py builds it optionally: a failed build would leave the numpy passes, silently
    runs = platform.machine() == "x86_64" and {"avx2", "fma"} <= cpu_flags()
    forced = os.environ.get("STABLE_DS_ACTIVATIONS", "").lower() == "numpy"
    assert elm.activation_backend() == ("compiled" if runs and not forced else "numpy")


needs_kernel = pytest.mark.skipif(elm._kernel is None, reason="no compiled kernel on this CPU")


@needs_kernel
def test_kernel_tanh_stays_within_the_bound_and_saturates_without_nan():
    z = dense_arguments()
    t = np.empty_like(z)
    elm._kernel.tanh_values(z, t)
    assert np.all(np.isfinite(t))
    err = np.abs(t - np.tanh(-0.5 * z.astype(np.float64)))
    nan, out = np.array([np.nan, 1.0, -np.nan, 0, 0, 0, 0, 0], np.float32), np.empty(8, np.float32)
    elm._kernel.tanh_values(nan, out)
    assert np.isnan(out[[0, 2]]).all() and np.isfinite(out[[1, 3]]).all()  # NaN stays NaN
    assert err.max() <= TANH_FROM_EXP_ERROR
    assert err.max() > 0  # an approximation: the bound is not vacuous
    assert t[z == np.inf][0] == -1.0 and t[z == -np.inf][0] == 1.0
    # the numpy passes compute the same formula with numpy's exp: same bound, close values
    assert np.abs(t - tanh_from_exp(z.copy())).max() <= 2 * TANH_FROM_EXP_ERROR


@needs_kernel
@pytest.mark.parametrize("m", [1, 2, 3, 5])
def test_fused_and_stored_read_outs_match_numpy_and_float64(m, monkeypatch):
    layer = random_input_layer(REGION, 60, 8.0, 8.0, np.random.default_rng(m))
    X = sample_region(REGION, 2 * elm.BLOCK + 333, np.random.default_rng(10 + m))  # padded
    C = np.random.default_rng(20 + m).uniform(-1, 1, (m, layer.n_hidden))
    h = layer.hidden(X)
    states = layer.tanh_states(X, squares=True)
    assert isinstance(states, elm.KernelStates)
    fused = (states.combine(C), states.slope_combine(C))  # the first call: fused
    stored = (states.combine(C), states.slope_combine(C))  # then from stored states
    assert states._stored is not None
    monkeypatch.setattr(elm, "_kernel", None)
    plain = layer.tanh_states(X, squares=True)
    assert isinstance(plain, elm.TanhStates)
    numpy_passes = (plain.combine(C), plain.slope_combine(C))
    for got in (fused, stored, numpy_passes):
        assert got[0].shape == got[1].shape == (m, X.shape[0])
        assert got[0].dtype == np.float32
        np.testing.assert_allclose(got[0], C @ h.T, atol=1e-5)
        np.testing.assert_allclose(got[1], C @ (h * (1 - h)).T, atol=1e-5)


@needs_kernel
def test_kernel_refuses_wrong_types_and_shapes():
    k = elm._kernel
    Wz = np.ones((4, 3), np.float32)
    X = np.ones((2, 3, 16), np.float32)
    out = np.empty((1, 32), np.float32)
    C = np.ones((1, 4), np.float32)
    k.combine(Wz, X, C, False, out)
    np.testing.assert_allclose(out, 4 * np.tanh(-1.5), rtol=1e-6)
    with pytest.raises(ValueError, match="float32"):
        k.combine(Wz.astype(np.float64), X, C, False, out)
    with pytest.raises(ValueError, match="shapes"):
        k.combine(Wz, X, np.ones((1, 5), np.float32), False, out)
    with pytest.raises(ValueError, match="shapes"):
        k.combine(Wz, np.ones((2, 3, 12), np.float32), C, False, np.empty((1, 24), np.float32))
    with pytest.raises(ValueError, match="shapes"):
        k.combine(Wz, X, np.ones((9, 4), np.float32), False, np.empty((9, 32), np.float32))
    with pytest.raises(ValueError, match="contiguous"):
        k.combine(Wz, X, C, False, np.empty((1, 64), np.float32)[:, ::2])  # right shape
    with pytest.raises(ValueError):
        k.combine(Wz, X, C, False, np.empty((1, 32), np.float32)[:, ::-1])  # negative stride
    read_only = np.empty((1, 32), np.float32)
    read_only.flags.writeable = False
    with pytest.raises(ValueError):
        k.combine(Wz, X, C, False, read_only)
    with pytest.raises(ValueError, match="shapes"):
        k.tanh_blocks(Wz, X, np.empty((2, 4, 16), np.float32), np.empty((2, 3, 16), np.float32))


@needs_kernel
@pytest.mark.parametrize("d, m", [(8, 9), (15, 3), (16, 2)])
def test_wide_layers_and_many_sums_read_out_alike(d, m, monkeypatch):
    # beyond the kernel's 8 sums per pass (several passes) and its 16 preactivation terms
    # (the numpy passes)
    region = np.array([-np.ones(d), np.ones(d)])
    layer = random_input_layer(region, 24, 4.0, 4.0, np.random.default_rng(d))
    X = sample_region(region, 1500, np.random.default_rng(d + 1))
    C = np.random.default_rng(d + 2).uniform(-1, 1, (m, layer.n_hidden))
    states = layer.tanh_states(X, squares=True)
    assert isinstance(states, elm.KernelStates if d + 1 <= elm.KERNEL_TERMS else elm.TanhStates)
    h = layer.hidden(X)
    np.testing.assert_allclose(states.combine(C), C @ h.T, atol=1e-5)
    np.testing.assert_allclose(states.slope_combine(C), C @ (h * (1 - h)).T, atol=1e-5)


@needs_kernel
def test_fits_with_either_backend_are_alike(monkeypatch):
    # the float32 scores only rank candidates; every decision near zero is judged in float64:
    # both backends reach a stable fit of the same quality
    demos = load_lasa("Angle", n_demos=3, subsample=10)
    config = LearnerConfig(n_candidates=20_000)
    compiled = learn(demos, candidate="elm", config=config, seed=2)
    monkeypatch.setattr(elm, "_kernel", None)
    plain = learn(demos, candidate="elm", config=config, seed=2)
    a, b = e_traj(compiled.velocity, demos), e_traj(plain.velocity, demos)
    assert abs(a - b) <= 0.1 * max(a, b)
