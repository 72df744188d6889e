"""The stable DS as users meet it: learn(), its stability on fresh points, model files, bad
input."""
import json

import numpy as np
import pytest

from stable_ds_ros.learning import (
    Certificate,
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
    with np.errstate(all="ignore"):
        dist = convergence(elm.velocity, starts, elm.target, 50 * mean_duration(demos),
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


def test_model_file_of_the_layout_before_the_report_loads(saved, tmp_path):
    """Files written before the fit report kept one ``info`` dict: the fit's figures, and,
    from a certified job, ``certificate``, ``repair_rounds``, ``repair_points`` and the
    job's ``figures``."""
    model = StableDS.load(saved)
    with np.load(saved, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("__meta__")))
    del meta["report"], meta["job"]
    d = model.n_dims
    cert = Certificate(proven=True, status="proven", certified_fraction=1.0,
                       counterexamples=np.zeros((0, d)), nonpositive=np.zeros((0, d)),
                       region=model.region, exclude_radius=0.01, residual_radius=0.0,
                       boxes=1234, seconds=0.5, positive_fraction=1.0, level=0.1)
    meta["info"] = {"iterations": 7, "draws": 3, "constraint_samples": 6, "exact_solves": 1,
                    "satisfaction": 0.999995, "seconds_ds": 0.2, "seconds_lyapunov": 0.0,
                    "seconds": 0.2, "lyapunov": {"seconds": 0.0}, "violation": 0.03,
                    "candidate": "quadratic", "repair_points": [[1.0, 2.0]],
                    "seconds_repair": 0.4, "repair_rounds": 1,
                    "certificate": cert.to_dict(), "figures": {"n_demos": 4}}
    np.savez(tmp_path / "old.npz", __meta__=np.array(json.dumps(meta)), **arrays)
    with pytest.warns(UserWarning, match="records no digest"):
        old = StableDS.load(tmp_path / "old.npz")
    X = sample_region(model.region, 200, np.random.default_rng(4))
    np.testing.assert_array_equal(old.velocity(X), model.velocity(X))  # the same arrays: exact
    report = old.report
    assert (report.iterations, report.draws, report.constraint_samples) == (7, 3, 6)
    assert report.violation == 0.03 and report.candidate == "quadratic"
    assert report.repair_rounds == 1 and report.repair_points.tolist() == [[1.0, 2.0]]
    # Its certificate records no digest of the model it proved: kept, but never read as
    # proven (issue 15; the controller proves such a model again).
    assert report.certificate.boxes == 1234 and report.certificate.level == 0.1
    assert not report.certificate.proven and report.certificate.status == "unbound"
    assert "the file said proven" in report.certificate.reason
    assert StableDS.load_meta(tmp_path / "old.npz") == {"figures": {"n_demos": 4}}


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
