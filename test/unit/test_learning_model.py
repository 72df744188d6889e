"""The stable DS as users meet it: learn(), its stability on fresh points, model files, bad
input."""
import json

import numpy as np
import pytest

from stable_ds_ros.learning import (
    Demonstration,
    FitReport,
    LearnerConfig,
    ModelFileError,
    StableDS,
    fit_elm,
    fit_lyapunov,
    fit_stable_ds,
    learn,
)
from stable_ds_ros.learning.demonstration import mean_duration
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.lyapunov import CANDIDATES
from stable_ds_ros.learning.metrics import convergence
from stable_ds_ros.learning.region import sample_region, sampling_box, unit_distance

CONFIG = LearnerConfig(n_candidates=20_000)


@pytest.fixture(scope="module")
def demos():
    return load_lasa("Sharpc", n_demos=4, subsample=10)


@pytest.fixture(scope="module", params=list(CANDIDATES))
def model(request, demos):
    return learn(demos, candidate=request.param, config=CONFIG, seed=3)


def fresh_points(model, n=100_000, seed=123):
    box = sampling_box(model.candidate, model.region, model.config.sampling_margin)
    U = sample_region(box, n, np.random.default_rng(seed))
    return U[unit_distance(U, model.target, model.region) > model.config.exclude_radius]


def test_target_is_a_fixed_point(model):
    assert np.abs(model.velocity(model.target[None])).max() < 1e-6 * model.speed_scale


def test_lyapunov_decreases_on_fresh_points(model):
    U = fresh_points(model)
    assert np.mean(model.lyapunov_derivative(U) < 0) >= 0.999


def test_rollouts_from_random_starts_reach_the_target(model, demos):
    starts = sample_region(model.region, 50, np.random.default_rng(7))
    data_range = np.ptp(np.vstack([d.positions for d in demos]), axis=0).max()
    dist = convergence(model.velocity, starts, model.target, 50 * mean_duration(demos),
                       model.region)
    assert np.all(dist < 0.01 * data_range)


def test_report_tells_the_training_and_is_frozen(model):
    report = model.report
    assert report.iterations >= 1 and report.satisfaction > CONFIG.satisfaction
    assert report.constraint_samples >= 0 and report.seconds > 0
    assert 0.0 <= report.violation <= 1.0
    assert report.candidate == model.candidate.kind and report.certificate is None
    with pytest.raises(AttributeError):
        report.iterations = 0
    with pytest.raises(TypeError):
        report.lyapunov["iterations"] = 0


def test_save_with_meta_keeps_the_model_and_stores_the_meta(model, tmp_path):
    before = model.report
    path = model.save(tmp_path / "model.npz", meta={"figures": {"e_traj": np.float64(0.5)}})
    assert model.report is before
    assert StableDS.load_meta(path) == {"figures": {"e_traj": 0.5}}
    loaded = StableDS.load(path)
    assert loaded.report.to_dict() == json.loads(json.dumps(model.report.to_dict()))
    assert isinstance(loaded.report, FitReport)
    assert loaded.report.iterations == model.report.iterations
    assert loaded.report.violation == model.report.violation


def test_save_and_load_give_identical_velocities(model, tmp_path):
    path = model.save(tmp_path / "model.npz")
    loaded = StableDS.load(path)
    X = sample_region(model.region, 500, np.random.default_rng(8))
    # The file keeps the float64 arrays bit for bit (and their layout); the same code on them
    # in one process: bit-identical.
    np.testing.assert_array_equal(loaded.velocity(X), model.velocity(X))
    np.testing.assert_array_equal(loaded.lyapunov(X), model.lyapunov(X))
    assert loaded.config == model.config and loaded.candidate.kind == model.candidate.kind


def test_unconstrained_elm_has_spurious_attractors_or_diverges():
    demos = load_lasa("Angle", n_demos=3, subsample=10)
    elm = fit_elm(demos, seed=0)
    starts = sample_region(elm.region, 100, np.random.default_rng(9))
    # Over 10 demonstration durations (over 50 too: none of these 100 starts arrives; the
    # flows sit at spurious attractors or diverge, and the stiff ones cost 5x the time).
    with np.errstate(all="ignore"):
        dist = convergence(elm.velocity, starts, elm.target, 10 * mean_duration(demos),
                           elm.region)
    assert np.mean(dist < 0.5) < 1.0  # Fig. 3: not every start reaches x*
    with pytest.raises(ValueError, match="no Lyapunov candidate"):
        elm.lyapunov(starts)


def test_stages_compose_like_learn(demos):
    cand = fit_lyapunov(demos, kind="quadratic", config=CONFIG, seed=3)
    staged = fit_stable_ds(demos, cand, config=CONFIG, seed=3)
    direct = learn(demos, candidate="quadratic", config=CONFIG, seed=3)
    X = sample_region(direct.region, 100, np.random.default_rng(10))
    np.testing.assert_allclose(staged.velocity(X), direct.velocity(X))


# -- model files -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def saved(tmp_path_factory, demos):
    m = learn(demos, candidate="quadratic", config=CONFIG, seed=1)
    return m.save(tmp_path_factory.mktemp("m") / "model.npz")


def test_model_of_another_format_version_is_refused(saved, tmp_path):
    with np.load(saved, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("__meta__")))
    meta["format_version"] = 99
    np.savez(tmp_path / "v99.npz", __meta__=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ModelFileError, match="format version 99"):
        StableDS.load(tmp_path / "v99.npz")


def test_model_file_without_a_fit_report_is_refused(saved, tmp_path):
    """A file whose metadata lacks the fit report (an ``info`` dict instead, a layout of the
    development tree that no release wrote) is refused, naming what is missing."""
    with np.load(saved, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("__meta__")))
    meta["info"] = {"figures": meta.pop("report")}
    np.savez(tmp_path / "old.npz", __meta__=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ModelFileError, match=r"old.npz.* no 'report'.*found.*'info'"):
        StableDS.load(tmp_path / "old.npz")


def test_truncated_model_is_refused(saved, tmp_path):
    data = saved.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match="truncated or corrupted"):
        StableDS.load(tmp_path / "cut.npz")


def test_tampered_array_shape_is_refused(saved, tmp_path):
    with np.load(saved, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["ds_readout"] = arrays["ds_readout"][:, :-1]
    np.savez(tmp_path / "t.npz", **arrays)
    with pytest.raises(ModelFileError, match="ds_readout"):
        StableDS.load(tmp_path / "t.npz")


def test_missing_model_file(tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        StableDS.load(tmp_path / "nope.npz")


# -- bad input ---------------------------------------------------------------------------

def test_demonstration_validation():
    t = np.linspace(0, 1, 10)
    with pytest.raises(ValueError, match="positions must have 2 dimension"):
        Demonstration(t, np.zeros(10))
    with pytest.raises(ValueError, match="one row per time"):
        Demonstration(t, np.zeros((9, 2)))
    with pytest.raises(ValueError, match="at least 2 samples"):
        Demonstration(t[:1], np.zeros((1, 2)))
    bad = np.zeros((10, 2))
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="positions contains 1 NaN or inf"):
        Demonstration(t, bad)
    with pytest.raises(ValueError, match="velocities contains"):
        Demonstration(t, np.zeros((10, 2)), np.full((10, 2), np.inf))
    with pytest.raises(ValueError, match="strictly increasing"):
        Demonstration(t[::-1], np.zeros((10, 2)))
    with pytest.raises(ValueError, match="shape of positions"):
        Demonstration(t, np.zeros((10, 2)), np.zeros((10, 3)))


def test_learn_rejects_bad_input(demos):
    with pytest.raises(ValueError, match="different dimensions"):
        learn([demos[0], Demonstration(demos[0].times, np.zeros((demos[0].n_samples, 3)) +
                                       np.arange(demos[0].n_samples)[:, None])], config=CONFIG)
    with pytest.raises(ValueError, match="demos is empty"):
        learn([], config=CONFIG)
    with pytest.raises(ValueError, match="outside the region"):
        learn(demos, target=np.array([1e6, 0.0]), config=CONFIG)
    with pytest.raises(ValueError, match=r"target must have shape \(2,\)"):
        learn(demos, target=np.zeros(3), config=CONFIG)
    with pytest.raises(ValueError, match="kind must be"):
        learn(demos, candidate="cubic", config=CONFIG)
    with pytest.raises(TypeError, match="config must be a LearnerConfig"):
        learn(demos, config={"n_hidden": 5})
    model = learn(demos, candidate="quadratic", config=CONFIG)
    with pytest.raises(ValueError, match=r"X must have shape \(n, 2\)"):
        model.velocity(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="NaN or inf"):
        model.velocity(np.array([[np.nan, 0.0]]))


def test_config_validation():
    with pytest.raises(ValueError, match="satisfaction must be in"):
        LearnerConfig(satisfaction=1.5)
    with pytest.raises(TypeError, match="n_hidden must be an int"):
        LearnerConfig(n_hidden=2.5)
    with pytest.raises(ValueError, match="unknown LearnerConfig field"):
        LearnerConfig.from_dict({"hidden": 3})
