"""StableDS.translated: the field, its candidate, Omega and the certificate moved to a new goal."""
import numpy as np
import pytest

from stable_ds_ros.learning import LearnerConfig, StableDS, fit_elm, learn
from stable_ds_ros.learning.certify import certify
from stable_ds_ros.learning.demonstration import mean_duration
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.lyapunov import CANDIDATES
from stable_ds_ros.learning.metrics import convergence
from stable_ds_ros.learning.region import sample_region, sampling_box, unit_distance

from support.stand_ins import linear_demos


@pytest.fixture(scope="module")
def demos():
    return load_lasa("Sharpc", n_demos=4, subsample=10)


@pytest.fixture(scope="module", params=list(CANDIDATES))
def model(request, demos):
    return learn(demos, candidate=request.param, config=LearnerConfig(n_candidates=20_000),
                 seed=3)


def _goal(model, fraction=(0.3, -0.2)):
    """A goal a fraction of Omega's extent away from x* (so Omega really moves)."""
    return model.target + np.asarray(fraction) * np.ptp(model.region, axis=0)


def _snapshot(model):
    return (model.target.copy(), model.region.copy(), model.layer.normalizer.offset.copy(),
            model.readout.copy())


def test_translated_field_and_candidate_are_the_originals_shifted(model):
    before = _snapshot(model)
    goal = _goal(model)
    moved = model.translated(goal)
    shift = goal - model.target
    for a, b in zip(before, _snapshot(model)):  # the original is untouched
        np.testing.assert_array_equal(a, b)
    assert moved is not model and moved.candidate is not model.candidate
    np.testing.assert_array_equal(moved.target, goal)
    np.testing.assert_allclose(moved.region, model.region + shift, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(moved.candidate.target, goal)
    X = sample_region(model.region, 500, np.random.default_rng(0))
    scale = model.speed_scale
    np.testing.assert_allclose(moved.velocity(X + shift), model.velocity(X), rtol=1e-9,
                               atol=1e-9 * scale)
    L = model.lyapunov(X)
    np.testing.assert_allclose(moved.lyapunov(X + shift), L, rtol=1e-9, atol=1e-9 * L.max())
    # Moving back gives the original field.
    back = moved.translated(model.target)
    np.testing.assert_allclose(back.velocity(X), model.velocity(X), rtol=1e-9, atol=1e-9 * scale)


def test_translated_attractor_is_the_goal(model, demos):
    goal = _goal(model)
    moved = model.translated(goal)
    assert np.abs(moved.velocity(goal[None])).max() < 1e-6 * moved.speed_scale
    starts = sample_region(moved.region, 50, np.random.default_rng(7))
    data_range = np.ptp(np.vstack([d.positions for d in demos]), axis=0).max()
    dist = convergence(moved.velocity, starts, goal, 50 * mean_duration(demos), moved.region)
    assert np.all(dist < 0.01 * data_range)
    # The goal is not where the original field converges: the test would test nothing.
    assert np.linalg.norm(goal - model.target) > 0.1 * data_range


def test_lyapunov_decreases_on_fresh_points_of_the_translated_omega(model):
    moved = model.translated(_goal(model, (-0.25, 0.4)))
    box = sampling_box(moved.candidate, moved.region, moved.config.sampling_margin)
    U = sample_region(box, 100_000, np.random.default_rng(321))
    U = U[unit_distance(U, moved.target, moved.region) > moved.config.exclude_radius]
    assert np.mean(moved.lyapunov_derivative(U) < 0) >= 0.999
    assert np.all(moved.lyapunov(U) > 0)


def test_translated_model_saves_and_loads(model, tmp_path):
    moved = model.translated(_goal(model))
    loaded = StableDS.load(moved.save(tmp_path / "moved.npz"))
    X = sample_region(moved.region, 200, np.random.default_rng(1))
    # The file keeps the float64 arrays bit for bit; the same code on them: bit-identical.
    np.testing.assert_array_equal(loaded.velocity(X), moved.velocity(X))
    np.testing.assert_array_equal(loaded.lyapunov(X), moved.lyapunov(X))
    np.testing.assert_array_equal(loaded.target, moved.target)
    np.testing.assert_array_equal(loaded.region, moved.region)


@pytest.fixture(scope="module", params=["elm", "quadratic"])
def certified(request):
    """A small model, its certificate, and the model carrying it in its report."""
    model = learn(linear_demos(), candidate=request.param,
                  config=LearnerConfig(n_hidden=20, n_candidates=20_000))
    cert = certify(model, max_seconds=20)
    assert cert.proven, cert.summary()
    return model.with_report(model.report.with_changes(certificate=cert)), cert


def test_certify_of_the_translated_model_gives_the_same_result(certified):
    model, cert = certified
    goal = model.target + np.array([3.5, -2.0])
    moved = model.translated(goal)
    again = certify(moved, max_seconds=20)
    assert again.status == cert.status == "proven", again.summary()
    assert again.certified_fraction == pytest.approx(cert.certified_fraction, abs=1e-9)
    assert again.positive_fraction == pytest.approx(cert.positive_fraction, abs=1e-9)
    assert again.level == pytest.approx(cert.level, rel=1e-6)
    np.testing.assert_allclose(again.region, cert.region + (goal - model.target), atol=1e-12)


def test_the_report_certificate_carries_over_with_its_points_moved(certified, tmp_path):
    model, cert = certified
    shift = np.array([-1.5, 4.0])
    moved = model.translated(model.target + shift)
    carried = moved.report.certificate
    # Carried over, not recomputed: level and fractions are the same floats.
    assert carried is not cert and carried.proven and carried.level == cert.level
    assert carried.certified_fraction == cert.certified_fraction
    np.testing.assert_allclose(carried.region, cert.region + shift, atol=1e-12)
    np.testing.assert_array_equal(model.report.certificate.region, cert.region)  # untouched
    loaded = StableDS.load(moved.save(tmp_path / "moved.npz")).report.certificate
    assert loaded.proven and loaded.level == cert.level
    np.testing.assert_array_equal(loaded.region, carried.region)
    # The carried sublevel set is the original one moved: same points inside.
    X = sample_region(cert.region, 2000, np.random.default_rng(4))
    inside = model.lyapunov(X) < cert.level
    assert 0 < inside.sum() < len(X)
    # Two paths (the shift is in the normaliser) differ by < 2e-13 of the level; the nearest
    # of these points is 0.9 % of the level away from it, so none can change sides.
    np.testing.assert_array_equal(moved.lyapunov(X + shift) < carried.level, inside)


def test_counterexamples_and_repair_points_move_with_the_field(certified):
    model, cert = certified
    points = np.array([[1.0, 2.0], [3.0, -1.0]])
    marked = model.with_report(model.report.with_changes(
        certificate=type(cert)(**{**cert.__dict__, "counterexamples": points}),
        repair_points=points))
    shift = np.array([0.5, -0.25])
    moved = marked.translated(marked.target + shift)
    np.testing.assert_allclose(moved.report.certificate.counterexamples, points + shift)
    np.testing.assert_allclose(moved.report.repair_points, points + shift)


def test_unconstrained_elm_translates_and_bad_goals_are_named(demos):
    elm = fit_elm(demos, LearnerConfig(n_hidden=50), seed=0)
    goal = elm.target + 5.0
    moved = elm.translated(goal)
    assert moved.candidate is None
    X = sample_region(elm.region, 100, np.random.default_rng(2))
    np.testing.assert_allclose(moved.velocity(X + 5.0), elm.velocity(X), rtol=1e-9,
                               atol=1e-9 * elm.speed_scale)
    with pytest.raises(ValueError, match=r"goal must have shape \(2,\), got \(3,\)"):
        elm.translated([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="goal must be finite"):
        elm.translated([np.nan, 0.0])
    with pytest.raises(ValueError, match="goal must be finite"):
        elm.translated([np.inf, 0.0])


def test_a_translation_never_makes_a_foreign_certificate_valid(model):
    # The certificate of one field attached to another (the field negated): as it stands it
    # does not belong to its model, and translating the model must not re-bind it.
    cert = certify(model, max_seconds=30.0)
    proven = model.with_report(model.report.with_changes(certificate=cert))
    foreign = StableDS(model.layer, -model.readout, model.speed_scale, model.target,
                       model.region, model.candidate, model.config, proven.report)
    goal = _goal(model)
    honest = proven.translated(goal).report.certificate
    moved = foreign.translated(goal).report.certificate
    assert honest.check_binding(*proven.translated(goal).binding())[0]
    assert not moved.proven and moved.status == "mismatch"
