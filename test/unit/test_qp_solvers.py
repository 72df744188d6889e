"""The QP backends (DAQP, our dual active set, OSQP) and the chunked stopping test of the loop."""
import numpy as np
import pytest

from stable_ds_ros.learning import ConstraintError
from stable_ds_ros.learning.active_set import DualActiveSet
from stable_ds_ros.learning.qp import SOLVERS, SampledConstraintQP, least_distance
from stable_ds_ros.learning.sampling import Candidates, Scored, _allowed, sampling_loop


def random_problem(rng, n=8, m=12):
    """A feasible least-distance problem: unit rows, one-sided bounds binding at y0 for many."""
    y0 = rng.normal(size=n)
    rows = rng.normal(size=(m, n))
    rows /= np.linalg.norm(rows, axis=1, keepdims=True)
    inside = rng.normal(size=n)  # a feasible point: every row holds at it with slack
    lower = np.full(m, -np.inf)
    upper = np.full(m, np.inf)
    value = rows @ inside
    half = m // 2
    lower[:half] = value[:half] - rng.uniform(0, 0.5, half)
    upper[half:] = value[half:] + rng.uniform(0, 0.5, m - half)
    return y0, rows, lower, upper


def identity_qp(y0, solver):
    n = y0.shape[0]
    return SampledConstraintQP(np.eye(n), y0, 0.0, np.zeros((0, n)), solver=solver)


def kkt_residuals(y, y0, rows, lower, upper):
    """(largest violation, stationarity residual, least multiplier) of the least-distance KKT
    system, the multipliers fitted on the rows active at ``y``."""
    a = rows @ y
    violation = max(np.max(lower - a), np.max(a - upper), 0.0)
    act_low = np.isfinite(lower) & (np.abs(a - lower) < 1e-8)
    act_up = np.isfinite(upper) & (np.abs(a - upper) < 1e-8)
    G = np.vstack([rows[act_low], -rows[act_up]])
    if G.shape[0] == 0:
        return violation, float(np.linalg.norm(y - y0)), 0.0
    lam = np.linalg.lstsq(G.T, y - y0, rcond=None)[0]
    return violation, float(np.linalg.norm(G.T @ lam - (y - y0))), float(lam.min())


@pytest.mark.parametrize("solver", SOLVERS)
def test_each_solver_gives_the_exact_least_distance_solution(solver):
    rng = np.random.default_rng(3)
    for _ in range(20):
        y0, rows, lower, upper = random_problem(rng)
        qp = identity_qp(y0, solver)
        for i in range(rows.shape[0]):  # rows arrive one at a time, as in the sampling loop
            qp.add(rows[i:i + 1], lower[i:i + 1], upper[i:i + 1])
            y = qp.solve(iteration=i)
        exact = least_distance(y0, rows, lower, upper)
        np.testing.assert_allclose(y, exact, atol=1e-8)
        violation, stationarity, least = kkt_residuals(y, y0, rows, lower, upper)
        assert violation <= 1e-7 and stationarity <= 1e-7 and least >= -1e-8


def test_dual_and_daqp_match_osqp_with_polishing():
    rng = np.random.default_rng(4)
    for _ in range(10):
        y0, rows, lower, upper = random_problem(rng, n=20, m=30)
        points = {}
        for solver in SOLVERS:
            qp = identity_qp(y0, solver)
            qp.add(rows, lower, upper)
            points[solver] = qp.solve()
        np.testing.assert_allclose(points["dual"], points["osqp"], atol=1e-8)
        np.testing.assert_allclose(points["daqp"], points["osqp"], atol=1e-8)


@pytest.mark.parametrize("solver", SOLVERS)
def test_nearly_parallel_rows_give_the_exact_solution(solver):
    # Rows crowd into one direction as samples pile up in one region: 6 rows within 1e-7 rad.
    rng = np.random.default_rng(5)
    n = 6
    y0 = rng.normal(size=n)
    base = rng.normal(size=n)
    base /= np.linalg.norm(base)
    rows = base + 1e-7 * rng.normal(size=(6, n))
    rows /= np.linalg.norm(rows, axis=1, keepdims=True)
    lower = rows @ y0 + 1.0 + 1e-8 * rng.normal(size=6)  # all violated by about 1 at y0
    upper = np.full(6, np.inf)
    qp = identity_qp(y0, solver)
    for i in range(6):
        qp.add(rows[i:i + 1], lower[i:i + 1], upper[i:i + 1])
        y = qp.solve(iteration=i)
    exact = least_distance(y0, rows, lower, upper)
    assert np.max(lower - rows @ y) <= 1e-7
    np.testing.assert_allclose(y, exact, atol=1e-6)


@pytest.mark.parametrize("solver", SOLVERS)
def test_infeasible_rows_raise_constraint_error_naming_iteration_and_count(solver):
    qp = identity_qp(np.ones(3), solver)
    qp.add(np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]), np.array([1.0, 0.0]),
           np.array([np.inf, np.inf]))  # x0 >= 1 and -x0 >= 0
    with pytest.raises(ConstraintError, match=r"infeasible at iteration 7 with 2 sampled"):
        qp.solve(iteration=7)


def test_warm_started_dual_state_equals_a_cold_solve():
    rng = np.random.default_rng(6)
    y0, rows, lower, upper = random_problem(rng, n=15, m=40)
    G = np.vstack([rows[np.isfinite(lower)], -rows[np.isfinite(upper)]])
    h = np.r_[lower[np.isfinite(lower)], -upper[np.isfinite(upper)]]
    warm = DualActiveSet(y0)
    for i in range(G.shape[0]):
        warm.add(G[i:i + 1], h[i:i + 1])
        warm.solve()
    cold = DualActiveSet(y0)
    cold.add(G, h)
    np.testing.assert_allclose(warm.solve(), cold.solve(), atol=1e-10)


def test_unknown_solver_is_named():
    with pytest.raises(ValueError, match="solver must be 'auto' or one of"):
        SampledConstraintQP(np.eye(2), np.ones(2), 1e-8, np.zeros((0, 2)), solver="cvx")


def test_allowed_violators_follow_nu_over_n_greater_than_p():
    assert _allowed(100_000, 0.99999) == 0  # 99999 / 1e5 is not > p
    assert _allowed(1000, 0.99) == 9
    assert _allowed(99_998, 0.99999) == 0


def test_the_loop_stops_only_on_a_whole_fresh_draw_and_abandons_failing_ones_early():
    # Candidates carry their draw number in column 1. The family demands w0 > u for u in [0, 1)
    # (margin 0.01). The loop must end on a draw none of whose points was added, every point of
    # which was scored with the final read-out; a hopeless draw is not scored to the end.
    rng = np.random.default_rng(0)
    scored, added, count = [], [], [0]

    class Threshold:
        def prepare(self, cand):
            return Scored(cand.points, np.full(len(cand.points), 0.01), cand.points)

        def value(self, features, w):
            scored.append((features[:, 1].copy(), features[:, 0].copy(), float(w[0])))
            return features[:, 0] - w[0]

        def rows(self, points, margin):
            added.extend(points[:, 1].tolist())
            row = np.zeros((len(points), 1))
            row[:, 0] = 1.0
            return row, points[:, 0] + margin, np.full(len(points), np.inf)

        def exact(self, points, w):
            return points[:, 0] - w[0]

    def draw():
        count[0] += 1
        u = rng.uniform(0, 1, 4000)
        return Candidates(np.c_[u, np.full(4000, count[0])], np.ones(4000))

    qp = SampledConstraintQP(np.eye(1), -np.ones(1), 1e-9, np.zeros((0, 1)))
    result = sampling_loop(qp, [Threshold()], draw, satisfaction=0.999, max_iterations=200,
                           points_per_iteration=1)
    last = count[0]
    assert result.draws == last and last not in added
    final_w = float(result.readout[0])  # the w the loop scored with, not recomputed: == holds
    final = np.concatenate([u[ids == last] for ids, u, w in scored if w == final_w])
    assert np.unique(final).size == 4000  # the whole last draw, with the final read-out
    assert result.fractions[0] > 0.999
    # the first draw (the unconstrained w0 = -1 violates everything) was abandoned as soon as
    # its violators outnumbered a slice of 4000 / 16 points: after two slices
    first = np.concatenate([u[ids == 1] for ids, u, _ in scored])
    assert np.unique(first).size == 500


def test_a_draw_with_few_violators_is_scored_to_the_end_and_all_of_them_are_worked_on():
    # w0 = 0.998 unconstrained: about 0.2 % of u in [0, 1) violate w0 > u. The first draw fails
    # but is scanned to its end, and every violator of it is in the set the loop works on.
    rng = np.random.default_rng(1)
    scored, built = [], []

    class Threshold:
        def prepare(self, cand):
            return Scored(cand.points, np.full(len(cand.points), 1e-4), cand.points[:, 0])

        def value(self, features, w):
            scored.append((features.copy(), float(w[0])))
            return features - w[0]

        def rows(self, points, margin):
            built.append(points[:, 0].copy())
            return np.ones((len(points), 1)), points[:, 0] + margin, np.full(len(points), np.inf)

        def exact(self, points, w):
            return points[:, 0] - w[0]

    u = rng.uniform(0, 1, 4000)
    draws = iter([Candidates(u[:, None], np.ones(4000))]
                 + [Candidates(rng.uniform(0, 0.99, (4000, 1)), np.ones(4000))] * 5)
    qp = SampledConstraintQP(np.eye(1), np.full(1, 0.998), 1e-9, np.zeros((0, 1)))
    sampling_loop(qp, [Threshold()], lambda: next(draws), satisfaction=0.9999,
                  max_iterations=50, points_per_iteration=1)
    start = scored[0][1]  # the unconstrained read-out, 0.998 up to the ridge
    first = np.concatenate([f for f, w in scored if w == start])
    violators = u[u >= start - 1e-4]
    assert violators.size >= 2
    assert np.unique(first).size == 4000  # the whole first draw, at the unconstrained w0
    # the work set (small: scored from its exact rows, built first thing after the draw)
    worked = built[0]
    assert set(violators) <= set(worked)
