"""The lower bound on the violation M that the data impose on every candidate."""
import numpy as np
import pytest

from stable_ds_ros.learning import QuadraticCandidate
from stable_ds_ros.learning.demonstration import stack
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.metrics import violation
from stable_ds_ros.learning.region import default_region
from stable_ds_ros.learning.violation_bound import gradient_turn, violation_lower_bound

SQUARE = np.array([[-2.0, -2.0], [2.0, 2.0]])


def test_two_samples_that_no_gradient_direction_serves():
    # Both at (1, 0), x* at the origin: (d) wants g_x > 0; v1 = (0.5, 1), v2 = (0.5, -1).
    # With one direction g for both, max(0, g.v1) + max(0, g.v2) is least at
    # g = (2, 1) / sqrt(5): 2 / sqrt(5) = 0.894, i.e. 0.8 in units of the largest speed
    # sqrt(1.25); M is the mean over the two samples.
    X = np.array([[1.0, 0.0], [1.0, 0.0]])
    V = np.array([[0.5, 1.0], [0.5, -1.0]])
    bound = violation_lower_bound(X, V, np.zeros(2), SQUARE, cell=0.5)
    assert 0.4 - 2e-3 < bound.value <= 0.4
    [(members, share)] = bound.cells
    assert sorted(members.tolist()) == [0, 1] and share == bound.value
    # Allowed to turn a quarter circle inside the cell, each sample gets its own direction.
    assert violation_lower_bound(X, V, np.zeros(2), SQUARE, cell=0.5, turn=91.0).value == 0.0


def test_a_sample_at_the_target_counts_nothing():
    # grad L vanishes at x*, so M never counts a sample there, whatever its velocity.
    X = np.array([[0.0, 0.0], [0.2, 0.2], [0.2, -0.2]])
    V = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert violation_lower_bound(X, V, np.zeros(2), SQUARE, cell=1.0).value == 0.0


def test_demonstrations_heading_into_the_target_force_nothing():
    X = np.c_[np.linspace(1.5, 0.1, 30), np.linspace(-1.0, 0.0, 30)]
    V = -X / np.linalg.norm(X, axis=1, keepdims=True)
    bound = violation_lower_bound(X, V, np.zeros(2), SQUARE, cell=0.3)
    assert bound.value == 0.0 and bound.cells == []


def test_the_bound_holds_for_a_candidate_that_meets_its_assumption():
    demos = load_lasa("JShape_2", subsample=4)
    X, V = stack(demos)
    target = np.mean([d.positions[-1] for d in demos], axis=0)
    region = default_region(X, 0.1)
    far = np.linalg.norm(X - target, axis=1) > 5.0  # around x* L_q's gradient turns fully
    X, V = X[far], V[far]
    cand = QuadraticCandidate(target, region)
    cell = 2.0
    # The turn L_q needs for the bound's assumption, on the bound's four grids.
    turn = gradient_turn(cand.gradient, X, target, region, cell)
    assert turn < 45.0
    bound = violation_lower_bound(X, V, target, region, cell, turn).value
    measured = violation(cand.gradient, X, V, region)
    print(f"turn {turn:.1f} deg, bound {bound:.2e}, M(L_q) {measured:.2e}")
    assert 0.0 < bound <= measured


def test_gradient_turn_is_half_the_spread_within_a_cell():
    X = np.array([[1.0, 0.0], [1.1, 0.0], [-1.5, -1.5]])
    G = np.array([[1.0, 0.0], [0.0, 1.0], [5.0, 5.0]])  # 90 degrees apart in one cell
    assert gradient_turn(lambda Y: G, X, np.zeros(2), SQUARE, cell=0.5) == pytest.approx(45.0)
    # Samples within ``near`` of x* are left out.
    assert gradient_turn(lambda Y: G, X, np.zeros(2), SQUARE, cell=0.5, near=1.5) == 0.0


@pytest.mark.parametrize("change, message", [
    (dict(X=np.zeros((3, 3)), V=np.zeros((3, 3))), "shape"),
    (dict(V=np.array([[np.nan, 0.0], [0.0, 0.0]])), "V contains NaN"),
    (dict(cell=0.0), "cell must be > 0"),
    (dict(turn=200.0), "turn must be in"),
    (dict(n_directions=10), "n_directions"),
])
def test_bad_input_is_named(change, message):
    args = dict(X=np.array([[1.0, 0.0], [0.5, 0.0]]), V=np.array([[-1.0, 0.0], [-1.0, 0.0]]),
                target=np.zeros(2), region=SQUARE, cell=0.5)
    args.update(change)
    with pytest.raises(ValueError, match=message):
        violation_lower_bound(**args)
