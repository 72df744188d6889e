"""Ex-post certificate: enclosures really enclose, exact systems are proven, bad ones refused."""
import json

import numpy as np
import pytest
from scipy.optimize import brentq

from stable_ds_ros.cli.certify import main as certify_main
from stable_ds_ros.learning import (
    ElmCandidate,
    LearnerConfig,
    MatrixCandidate,
    QuadraticCandidate,
    StableDS,
    fit_elm,
    learn,
)
from stable_ds_ros.learning.bounds import SigmoidField, SigmoidScalar, lie_derivative_enclosure
from stable_ds_ros.learning.certify import Certificate, _decrease_bound, _positive_bound, certify
from stable_ds_ros.learning.elm import random_input_layer
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.metrics import rollout
from stable_ds_ros.learning.taylor import taylor_lie_bounds

from support.stand_ins import linear_demos

SQUARE = np.array([[-1.0, -1.0], [1.0, 1.0]])


@pytest.fixture(scope="module")
def angle_elm():
    """The unconstrained ELM of Fig. 3 on the Angle shape (large, cancelling read-out weights)."""
    return fit_elm(load_lasa("Angle"))


def _boxes(region, n, rng):
    extent = region[1] - region[0]
    centre = rng.uniform(region[0], region[1], size=(n, region.shape[1]))
    half = extent * 10.0 ** rng.uniform(-3.5, -0.5, size=(n, 1)) * rng.uniform(0.2, 1.0, (n, 2))
    return centre, half


def _dense(centre, half, rng, n=400):
    """Random points of the box plus its corners."""
    d = centre.shape[0]
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * d, indexing="ij")).reshape(d, -1).T
    return centre + half * np.vstack([rng.uniform(-1, 1, size=(n, d)), corners])


@pytest.mark.parametrize("kind", ["elm", "matrix", "quadratic"])
def test_every_box_bound_encloses_dense_samples(angle_elm, kind):
    rng = np.random.default_rng(3)
    region, target = angle_elm.region, angle_elm.target
    if kind == "elm":
        layer = random_input_layer(region, 30, 3.0, 3.0, rng)
        candidate = ElmCandidate(target, region, layer, rng.normal(size=30))
    elif kind == "matrix":
        Q = rng.normal(size=(2, 2))
        candidate = MatrixCandidate(target, region, Q @ Q.T + 0.1 * np.eye(2))
    else:
        candidate = QuadraticCandidate(target, region)
    field, lyap = SigmoidField.from_model(angle_elm), SigmoidScalar.from_candidate(candidate)
    decrease, positive = _decrease_bound(field, lyap), _positive_bound(lyap)
    centre, half = _boxes(region, 60, rng)
    enclosure = lie_derivative_enclosure(field, lyap, centre, half, order=0)[0]
    _, upper = decrease(centre, half)[:2]  # the third: which bound (for the witness)
    _, minus_lower = positive(centre, half)[:2]
    for k in range(centre.shape[0]):
        X = _dense(centre[k], half[k], rng)
        phi = np.einsum("ni,ni->n", candidate.gradient(X), angle_elm.velocity(X))
        L = candidate.value(X)
        assert phi.max() <= upper[k], (k, phi.max(), upper[k])
        assert np.all(np.abs(phi - enclosure[0][k]) <= enclosure[1][k])
        assert L.min() >= -minus_lower[k], (k, L.min(), -minus_lower[k])
    # The bounds are useful, not vacuous: small boxes are within a few percent of the range.
    assert np.median(upper - enclosure[0]) < np.median(enclosure[1])


def test_search_bound_is_the_cheaper_form_finite_on_wide_boxes(angle_elm):
    # The search bounds with coarse=True; on boxes over which preactivations span more than 1
    # that form falls back to the Fermi derivatives' global maxima: finite, tagged by the
    # order that is negative, and it encloses phi at dense samples of the box.
    rng = np.random.default_rng(4)
    region, target = angle_elm.region, angle_elm.target
    layer = random_input_layer(region, 30, 3.0, 3.0, rng)
    candidate = ElmCandidate(target, region, layer, rng.normal(size=30))
    field, lyap = SigmoidField.from_model(angle_elm), SigmoidScalar.from_candidate(candidate)
    extent = region[1] - region[0]
    centre = rng.uniform(region[0], region[1], size=(40, 2))
    half = extent * rng.uniform(0.1, 0.5, size=(40, 2))
    assert np.all(field._layer.preactivations(centre, half)[2].max(axis=1) > 1.0)
    assert np.all(lyap._layer.preactivations(centre, half)[2].max(axis=1) > 1.0)
    _, upper, tag = _decrease_bound(field, lyap)(centre, half)
    _, c1, c2 = taylor_lie_bounds(field, lyap, centre, half, coarse=True)
    np.testing.assert_array_equal(upper, np.minimum(c1, c2))
    assert np.all(np.isfinite(upper))
    np.testing.assert_array_equal(tag, np.where(c1 < 0, 1, 2))
    for k in range(centre.shape[0]):
        X = _dense(centre[k], half[k], rng)
        phi = np.einsum("ni,ni->n", candidate.gradient(X), angle_elm.velocity(X))
        assert phi.max() <= upper[k]


def test_3d_box_bounds_enclose_dense_samples():
    rng = np.random.default_rng(5)
    target = np.array([0.1, -0.2, 0.3])
    field = SigmoidField(target, -np.eye(3), rng.normal(0, 3, (25, 3)), rng.normal(0, 2, 25),
                         rng.normal(0, 2, (3, 25)))
    Q = rng.normal(size=(3, 3))
    lyap = SigmoidScalar(target, Q @ Q.T, rng.normal(0, 3, (15, 3)), rng.normal(0, 2, 15),
                         rng.normal(0, 1, 15))
    decrease, positive = _decrease_bound(field, lyap), _positive_bound(lyap)
    centre = rng.uniform(-1, 1, size=(40, 3))
    half = 10.0 ** rng.uniform(-3, -0.5, size=(40, 1)) * rng.uniform(0.2, 1.0, (40, 3))
    _, upper = decrease(centre, half)[:2]  # the third: which bound (for the witness)
    _, minus_lower = positive(centre, half)[:2]
    for k in range(centre.shape[0]):
        X = _dense(centre[k], half[k], rng)
        phi = np.einsum("ni,ni->n", lyap.gradient(X), field.velocity(X))
        assert phi.max() <= upper[k]
        assert lyap.value(X).min() >= -minus_lower[k]


def test_field_and_candidate_conversions_match_the_library(angle_elm):
    rng = np.random.default_rng(0)
    X = rng.uniform(angle_elm.region[0], angle_elm.region[1], size=(200, 2))
    field = SigmoidField.from_model(angle_elm)
    scale = np.abs(angle_elm.velocity(X)).max()
    assert np.allclose(field.velocity(X), angle_elm.velocity(X), atol=1e-12 * scale)
    eps = 1e-6 * (angle_elm.region[1] - angle_elm.region[0])
    J = field.jacobian(X[:5])
    for i in range(2):
        e = np.zeros(2)
        e[i] = eps[i]
        fd = (angle_elm.velocity(X[:5] + e) - angle_elm.velocity(X[:5] - e)) / (2 * eps[i])
        assert np.allclose(J[:, :, i], fd, rtol=1e-5, atol=1e-6 * scale)


def test_stable_linear_system_is_proven_with_its_sublevel_set():
    A = np.array([[-1.0, 2.0], [-2.5, -1.5]])  # sym(A) negative definite: L_q decreases
    system = SigmoidField.linear(A, np.zeros(2))
    cert = certify(system, lyapunov=QuadraticCandidate(np.zeros(2), SQUARE), region=SQUARE,
                   max_seconds=20)
    assert cert.proven and cert.status == "proven", cert.summary()
    assert cert.certified_fraction == pytest.approx(1.0)
    assert len(cert.counterexamples) == 0 and cert.residual_radius < 1e-12
    # min |x|^2 on the boundary of [-1, 1]^2 is 1; the sublevel set is the unit disc.
    assert 0.99 <= cert.level <= 1.0
    assert cert.attraction_fraction == pytest.approx(np.pi / 4, abs=0.02)


def test_stable_3d_linear_system_with_a_matrix_candidate_is_proven():
    rng = np.random.default_rng(1)
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    A = -Q @ np.diag([1.0, 2.0, 3.0]) @ Q.T + 0.3 * np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 0]])
    target = np.array([0.2, -0.1, 0.3])
    region = np.array([[-1.0, -2.0, -1.0], [1.0, 1.0, 2.0]])
    cert = certify(SigmoidField.linear(A, target, region),
                   lyapunov=MatrixCandidate(target, region, np.eye(3)), max_seconds=20)
    assert cert.proven, cert.summary()


def test_hurwitz_system_that_increases_the_candidate_is_refused_near_the_target():
    A = np.array([[-1.0, 10.0], [0.0, -1.0]])  # stable, but L_q grows along x1 = x2
    cert = certify(SigmoidField.linear(A, np.zeros(2)),
                   lyapunov=QuadraticCandidate(np.zeros(2), SQUARE), region=SQUARE,
                   max_seconds=20)
    assert not cert.proven and cert.status == "refuted"
    X = cert.counterexamples
    assert len(X) > 0
    assert np.all(2.0 * np.einsum("ni,ij,nj->n", X, A, X) >= 0)


def _spurious_system():
    """``v = -x + 3 f(4 (x1 - 2)) e1`` on [-4, 4]^2: x* = 0 and a second attractor near x1 = 3."""
    target = np.zeros(2)
    system = SigmoidField(target, -np.eye(2), np.array([[4.0, 0.0]]), np.array([-8.0]),
                          np.array([[3.0], [0.0]]), 4.0 * np.array([[-1.0, -1.0], [1.0, 1.0]]))
    v1 = lambda x1: system.velocity(np.array([[x1, 0.0]]))[0, 0]  # noqa: E731
    spurious = np.array([brentq(v1, 2.6, 3.5), 0.0])
    return system, spurious


def test_system_with_a_spurious_attractor_is_refused_at_that_point():
    system, spurious = _spurious_system()
    assert np.allclose(system.velocity(spurious), 0.0, atol=1e-12)
    cert = certify(system, lyapunov=QuadraticCandidate(system.target, system.region),
                   max_seconds=20)
    assert cert.status == "refuted" and not cert.proven
    X = cert.counterexamples
    phi = np.einsum("ni,ni->n", 2.0 * X, system.velocity(X))
    assert np.all(phi >= 0)
    nearest = X[np.argmin(np.linalg.norm(X - spurious, axis=1))]
    assert np.linalg.norm(nearest - spurious) < 0.3
    # From there the system really goes to the spurious attractor, not to x*.
    end = rollout(system.velocity, nearest, 0.05, 400)[-1, 0]
    assert np.linalg.norm(end - spurious) < 1e-3
    # The part of Omega that is certified excludes the basin boundary region only.
    assert 0.5 < cert.certified_fraction < 1.0


def test_unconstrained_elm_is_refused_where_a_rollout_does_not_decrease_L(angle_elm):
    candidate = QuadraticCandidate(angle_elm.target, angle_elm.region)
    cert = certify(angle_elm, lyapunov=candidate, max_seconds=20)
    assert cert.status == "refuted"
    X = cert.counterexamples
    phi = np.einsum("ni,ni->n", candidate.gradient(X), angle_elm.velocity(X))
    assert np.all(phi >= 0)
    worst = X[np.argmax(phi)]
    speed = np.linalg.norm(angle_elm.velocity(worst))
    path = rollout(angle_elm.velocity, worst, 1e-3 * np.ptp(angle_elm.region) / speed, 10)
    L = candidate.value(path[:, 0])
    assert L[-1] > L[0]


@pytest.fixture(scope="module")
def small_model():
    return learn(linear_demos(), candidate="elm",
                 config=LearnerConfig(n_hidden=20, n_candidates=20_000))


def test_learned_model_certificate_round_trips_through_the_model_file(small_model, tmp_path):
    cert = certify(small_model, max_seconds=20)
    assert cert.proven, cert.summary()
    assert np.all(small_model.lyapunov_derivative(
        np.random.default_rng(0).uniform(*small_model.region, size=(5000, 2))) < 0)
    certified = small_model.with_report(small_model.report.with_changes(certificate=cert))
    assert small_model.report.certificate is None
    path = certified.save(tmp_path / "model.npz")
    loaded = StableDS.load(path).report.certificate
    assert loaded.proven and loaded.boxes == cert.boxes
    assert np.array_equal(loaded.region, cert.region)  # stored floats round-trip bit for bit
    assert loaded.to_dict() == json.loads(json.dumps(cert.to_dict()))


def test_cli_exit_codes(small_model, tmp_path, capsys):
    good = small_model.save(tmp_path / "good.npz")
    assert certify_main([str(good), "--max-seconds", "20"]) == 0
    assert "PROVEN" in capsys.readouterr().out
    bad = StableDS(small_model.layer, -small_model.readout, small_model.speed_scale,
                   small_model.target, small_model.region, small_model.candidate,
                   small_model.config)
    assert certify_main([str(bad.save(tmp_path / "bad.npz")), "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["status"] == "refuted"
    assert certify_main([str(tmp_path / "missing.npz")]) == 2
    assert certify_main([str(good), "--region", "0", "1", "2"]) == 2
    far = [100.0, 100.0, 200.0, 200.0]  # does not contain x*
    assert certify_main([str(good), "--region", *map(str, far)]) == 2
    assert "outside the region" in capsys.readouterr().err
    assert certify_main([str(good), "--write"]) == 0
    assert StableDS.load(good).report.certificate.proven is True


def test_bad_input_is_named(small_model, angle_elm):
    with pytest.raises(ValueError, match="no Lyapunov candidate"):
        certify(angle_elm)
    with pytest.raises(ValueError, match="exclude_radius"):
        certify(small_model, exclude_radius=2.0)
    with pytest.raises(ValueError, match="outside the region"):
        certify(small_model, region=[[50.0, 50.0], [60.0, 60.0]])
    with pytest.raises(TypeError, match="sigmoid-network field"):
        certify(object(), lyapunov=small_model.candidate)
    with pytest.raises(TypeError, match="Lyapunov candidate"):
        certify(small_model, lyapunov="quadratic")
    with pytest.raises(ValueError, match="malformed certificate"):
        Certificate.from_dict({"proven": True})


def test_what_proven_claims_holds_on_a_dense_sample(small_model):
    # "Proven": L-dot < 0 and L > 0 at every point of Omega outside the residual ball (the
    # exclusion ball is part of the claim), as a dense check of 2e5 points tests it.
    cert = certify(small_model, max_seconds=20)
    assert cert.proven, cert.summary()
    region = cert.region
    U = np.random.default_rng(7).uniform(region[0], region[1], size=(200_000, 2))
    r = np.linalg.norm(2.0 * (U - small_model.target) / (region[1] - region[0]), axis=1)
    assert 0 < cert.residual_radius < cert.exclude_radius
    U = U[r > cert.residual_radius]
    assert np.all(small_model.lyapunov_derivative(U) < 0)
    assert np.all(small_model.lyapunov(U) > 0)
    assert cert.boxes_per_second > 0 and cert.digests and cert.seal
