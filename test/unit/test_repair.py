"""Repair: counterexamples become Alg. 1 constraints, sampled in the fit's S, within the budget."""
import types

import numpy as np
import pytest

from stable_ds_ros.learning import (
    ConstraintError,
    LearnerConfig,
    StableDS,
    certify_and_repair,
    learn,
    readout,
    refit_with_points,
    sampling,
)
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.region import enlarge, sampling_box, unit_distance

CONFIG = LearnerConfig(n_candidates=5_000)


@pytest.fixture(scope="module")
def demos():
    return load_lasa("Angle", n_demos=3, subsample=20)


@pytest.fixture(scope="module")
def quadratic(demos):
    return learn(demos, candidate="quadratic", config=CONFIG, seed=1)


def _recording_draws(monkeypatch):
    boxes = []
    draw = readout.draw_candidates

    def recording(box, *args):
        boxes.append(np.array(box))
        return draw(box, *args)

    monkeypatch.setattr(readout, "draw_candidates", recording)
    return boxes


def test_repair_samples_the_fits_sampling_box(demos, monkeypatch):
    boxes = _recording_draws(monkeypatch)
    model = learn(demos, candidate="quadratic", config=CONFIG, seed=1)
    fit_boxes, boxes[:] = list(boxes), []
    points = model.target + 0.3 * (model.region[1] - model.region[0]) * np.array([[1.0, -1.0]])
    refit_with_points(model, demos, points, seed=2)
    S = sampling_box(model.candidate, model.region, CONFIG.sampling_margin)
    # For L_q, S reaches past Omega enlarged by the margin (the sublevel set through Omega's
    # highest corner), so the box tells the two apart.
    assert not np.allclose(S, enlarge(model.region, CONFIG.sampling_margin))
    assert fit_boxes and boxes
    for box in fit_boxes + boxes:  # sampling_box of the same inputs in this process: exact
        np.testing.assert_array_equal(box, S)


def test_repair_constrains_the_points_and_counts_them(quadratic, demos):
    rng = np.random.default_rng(5)
    points = rng.uniform(quadratic.region[0], quadratic.region[1], size=(4, 2))
    points = points[unit_distance(points, quadratic.target, quadratic.region) > 0.1]
    first = refit_with_points(quadratic, demos, points, seed=3)
    G = quadratic.candidate.gradient(points)
    G /= np.linalg.norm(G, axis=1, keepdims=True)
    demanded = -CONFIG.constraint_margin * unit_distance(points, quadratic.target,
                                                         quadratic.region)
    decrease = np.einsum("ni,ni->n", G, first.velocity(points)) / first.speed_scale
    assert np.all(decrease <= demanded + 1e-6)
    second = refit_with_points(first, demos, points[:1], seed=4)
    assert second.report.repair_points.shape == (points.shape[0] + 1, 2)
    assert second.report.constraint_samples >= points.shape[0] + 1
    assert second.report.seconds_repair > first.report.seconds_repair > 0
    assert quadratic.report.repair_points.size == 0  # the fitted model is not changed


def test_repair_stops_at_max_seconds(quadratic, demos, monkeypatch):
    clock = iter(range(0, 10**6, 10))  # every reading of the loop's clock is 10 s later
    monkeypatch.setattr(sampling, "time", types.SimpleNamespace(monotonic=lambda: next(clock)))
    m = quadratic
    strict = StableDS(m.layer, m.readout, m.speed_scale, m.target, m.region, m.candidate,
                      LearnerConfig(n_candidates=5_000, max_seconds=25.0), m.report)
    points = quadratic.target + 0.4 * (quadratic.region[1] - quadratic.region[0]) * np.array(
        [[1.0, 1.0], [-1.0, 1.0]])
    with pytest.raises(ConstraintError, match="time budget of 25 s"):
        refit_with_points(strict, demos, points, seed=5)


def test_certify_and_repair_reports_the_certificate_on_a_new_model(quadratic, demos):
    model, cert = certify_and_repair(demos, max_rounds=1, max_seconds=5.0, model=quadratic)
    assert model.report.certificate is cert
    assert model.report.repair_rounds in (0, 1)
    assert model.report.repair_rounds == 0 or len(model.report.repair_points) > 0
    assert quadratic.report.certificate is None
    with pytest.raises(ValueError, match="max_rounds"):
        certify_and_repair(demos, max_rounds=-1, model=quadratic)


@pytest.fixture(scope="module")
def elm_model(demos):
    return learn(demos, candidate="elm", config=CONFIG, seed=1)


def test_repair_refits_the_candidate_at_points_with_nonpositive_l(elm_model, demos):
    m = elm_model
    rng = np.random.default_rng(8)
    points = rng.uniform(m.region[0], m.region[1], size=(6, 2))
    points = points[unit_distance(points, m.target, m.region) > 0.05]
    # The candidate's lowest points of a dense draw, where L <= 0 would show first.
    dense = rng.uniform(m.region[0], m.region[1], size=(20_000, 2))
    dense = dense[unit_distance(dense, m.target, m.region) > 0.05]
    r2 = unit_distance(dense, m.target, m.region) ** 2
    points = np.vstack([points, dense[np.argsort(m.candidate.value(dense) / r2)[:4]]])
    refit = refit_with_points(m, demos, np.zeros((0, 2)), seed=3, positive=points)
    demanded = CONFIG.lyapunov_margin * unit_distance(points, m.target, m.region) ** 2
    assert np.all(refit.candidate.value(points) >= demanded - 1e-6)
    assert refit.candidate is not m.candidate
    assert refit.candidate.layer is m.candidate.layer  # same input layer, new read-out
    assert refit.report.repair_positive.shape == points.shape
    assert m.report.repair_positive.size == 0
    with pytest.raises(ValueError, match="only an L_ELM candidate"):
        quadratic_model = learn(demos, candidate="quadratic", config=CONFIG, seed=1)
        refit_with_points(quadratic_model, demos, np.zeros((0, 2)), positive=points)


def test_repair_gets_the_learners_budget(quadratic, demos, monkeypatch):
    clock = iter(range(0, 10**6, 10))
    monkeypatch.setattr(sampling, "time", types.SimpleNamespace(monotonic=lambda: next(clock)))
    assert quadratic.config.max_seconds > 25.0
    points = quadratic.target + 0.4 * (quadratic.region[1] - quadratic.region[0]) * np.array(
        [[1.0, 1.0], [-1.0, 1.0]])
    with pytest.raises(ConstraintError, match="time budget of 25 s"):
        refit_with_points(quadratic, demos, points, seed=5, max_seconds=25.0)


def _cert(d, **arrays):
    from stable_ds_ros.learning import Certificate
    empty = np.zeros((0, d))
    values = dict(counterexamples=empty, nonpositive=empty, undecided=empty,
                  undecided_positive=empty)
    values.update(arrays)
    return Certificate(proven=False, status="undecided", certified_fraction=0.999,
                       region=np.array([[-1.0, -1.0], [1.0, 1.0]]), exclude_radius=0.01,
                       residual_radius=0.0, boxes=10, seconds=1.0, positive_fraction=1.0,
                       **values)


def test_undecided_boxes_are_repaired_when_there_is_no_counterexample(quadratic, demos,
                                                                      monkeypatch):
    from stable_ds_ros.learning import repair

    centres = np.array([[0.5, 0.5], [-0.4, 0.3]])
    calls = []
    certs = iter([_cert(2, undecided=centres), _cert(2)])
    monkeypatch.setattr(repair, "certify", lambda model, max_seconds: next(certs))

    def refit(model, demos, points, seed, positive, max_seconds):
        calls.append((points, positive, max_seconds))
        return model

    monkeypatch.setattr(repair, "refit_with_points", refit)
    model, cert = certify_and_repair(demos, model=quadratic, max_seconds=7.0)
    assert len(calls) == 1 and model.report.repair_rounds == 1
    np.testing.assert_array_equal(calls[0][0], centres)
    assert calls[0][1].shape[0] == 0 and calls[0][2] == 7.0  # L_q: nothing for Alg. 2
    # A counterexample comes before the undecided centres.
    points, _ = repair._repair_points(_cert(2, counterexamples=centres[:1], undecided=centres))
    np.testing.assert_array_equal(points, centres[:1])


def test_a_failed_repair_round_ends_with_its_reason(quadratic, demos, monkeypatch):
    from stable_ds_ros.learning import repair

    monkeypatch.setattr(repair, "certify", lambda model, max_seconds: _cert(
        2, counterexamples=np.array([[0.5, 0.5]])))

    def refit(*args, **kwargs):
        raise ConstraintError("stable read-out (Alg. 1, repair): time budget of 1 s used up")

    monkeypatch.setattr(repair, "refit_with_points", refit)
    model, cert = certify_and_repair(demos, model=quadratic, max_seconds=1.0)
    assert model.report.repair_rounds == 0 and not cert.proven
    assert "repair round 1 failed" in cert.reason and "time budget" in cert.reason
    assert cert.seal == cert.sealed().seal  # still a sealed certificate
