"""Soundness in floating point: near-zero cases where an unrounded bound would claim a proof."""
import numpy as np
import pytest

from stable_ds_ros.learning import QuadraticCandidate, certify, rounding
from stable_ds_ros.learning.bounds import SigmoidField, SigmoidScalar, lie_derivative_enclosure
from stable_ds_ros.learning.taylor import affine_lyapunov_lower, taylor_lie_upper

TARGET = np.array([0.3, -0.7])
SKEW = np.array([[0.0, 1.3], [-1.3, 0.0]])


def _quadratic():
    """L_q = |x - x*|^2 as a SigmoidScalar (P = 2 I, exact)."""
    return SigmoidScalar(TARGET, 2.0 * np.eye(2), np.zeros((0, 2)), np.zeros(0), np.zeros(0))


def _orthogonal_network(rng, n=40):
    """Field and candidate with neurons whose exact L-dot is 0 everywhere: L depends on
    ``u^T x`` only (input weights k (3, 1)) and the field's read-out columns are m (1, -3);
    k and m have short mantissas, so every stored product of weights is exact and
    ``W'_s . c_r = 3 k m - 3 k m = 0`` holds exactly, while the sums over neurons round."""
    k = rng.integers(-64, 64, size=n) / 32.0
    m = rng.integers(-64, 64, size=n) / 16.0
    field = SigmoidField(TARGET, np.zeros((2, 2)), rng.normal(0, 2, (n, 2)),
                         rng.normal(0, 1, n), np.stack([m, -3.0 * m]))
    lyap = SigmoidScalar(TARGET, np.zeros((2, 2)), np.stack([3.0 * k, k], axis=1),
                         rng.normal(0, 1, n), rng.normal(0, 1, n))
    return field, lyap


def _points(rng, n=3000):
    return TARGET + rng.uniform(-3, 3, size=(n, 2))


CASES = {
    # exact zero: grad L^T v = 2 D^T S D = 0 for a skew S
    "skew": lambda rng: (SigmoidField.linear(SKEW, TARGET), _quadratic(), 0.0),
    # a tiny positive value: S + eps I gives 2 eps |D|^2 > 0
    "tiny positive": lambda rng: (SigmoidField.linear(SKEW + 2.0 ** -60 * np.eye(2), TARGET),
                                  _quadratic(), 2.0 ** -59),
    "orthogonal neurons": lambda rng: (*_orthogonal_network(rng), 0.0),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_rounded_bound_never_claims_a_false_proof(case, monkeypatch):
    rng = np.random.default_rng(11)
    field, lyap, eps = CASES[case](rng)
    centre = _points(rng)
    for half in (np.zeros_like(centre), np.full_like(centre, 1e-9)):
        _, upper = taylor_lie_upper(field, lyap, centre, half)
        # True L-dot at the centres is 0 or 2 eps |D|^2 >= 0: never below it.
        true = eps * np.sum((centre - TARGET) ** 2, axis=1)
        assert np.all(upper >= true), (case, float((upper - true).min()))
        enclosure = lie_derivative_enclosure(field, lyap, centre, half, order=0)[0]
        assert np.all(enclosure[0] + enclosure[1] >= true)
    # The same bound without its rounding allowance says L-dot < 0 at some point boxes:
    # the case is one where rounding decides.
    monkeypatch.setattr(rounding, "UNIT", 0.0)
    _, naive = taylor_lie_upper(field, lyap, centre, np.zeros_like(centre))
    assert np.any(naive < 0), case


def test_rounded_lower_bound_of_l_never_exceeds_the_true_value(monkeypatch):
    # L(x) = w^T f(W x + b) with a read-out that cancels: two copies of each neuron with
    # opposite weights, so L = 0 exactly while the computed sum rounds.
    rng = np.random.default_rng(4)
    W, b, w = rng.normal(0, 2, (30, 2)), rng.normal(0, 1, 30), rng.normal(0, 3, 30)
    order = rng.permutation(60)
    lyap = SigmoidScalar(TARGET, np.zeros((2, 2)), np.vstack([W, W])[order],
                         np.concatenate([b, b])[order], np.concatenate([w, -w])[order])
    centre = _points(rng)
    _, lower = affine_lyapunov_lower(lyap, centre, np.zeros_like(centre))
    assert np.all(lower <= 0)
    monkeypatch.setattr(rounding, "UNIT", 0.0)
    _, naive = affine_lyapunov_lower(lyap, centre, np.zeros_like(centre))
    assert np.any(naive > 0)


def test_a_rotation_is_not_proven():
    # grad L^T v = 0 exactly on all of Omega: nothing to prove, whatever the rounding.
    region = np.vstack([TARGET - 1.0, TARGET + 1.0])
    cert = certify(SigmoidField.linear(SKEW, TARGET, region),
                   lyapunov=QuadraticCandidate(TARGET, region), max_seconds=5.0)
    assert not cert.proven and cert.certified_fraction == 0.0


def test_gamma_and_outward_steps():
    assert rounding.gamma(100) == pytest.approx(100 * 2.0 ** -53, rel=1e-12)
    assert rounding.gamma(100) > 100 * 2.0 ** -53
    x = np.array([1.0, -2.0, 0.0])
    assert np.all(rounding.up(x) > x) and np.all(rounding.down(x) < x)
