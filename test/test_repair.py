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
    for box in fit_boxes + boxes:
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
