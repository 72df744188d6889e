"""Each equation on its own: ELM gradients (Eq. 15), ridge read-out (Eq. 4), candidates, QP,
metrics."""
import numpy as np
import pytest

from stable_ds_ros.learning import ConstraintError, Demonstration, LearnerConfig, fit_lyapunov
from stable_ds_ros.learning.elm import (
    TANH_FROM_EXP_ERROR,
    random_input_layer,
    ridge_readout,
    tanh_from_exp,
)
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.lyapunov import CANDIDATES
from stable_ds_ros.learning.metrics import (
    e_traj,
    e_velo,
    integrate,
    reproduce,
    resample_path,
    rollout,
    violation,
)
from stable_ds_ros.learning.qp import SampledConstraintQP, least_distance
from stable_ds_ros.learning.region import default_region, sample_region, sampling_box

REGION = np.array([[-2.0, -1.0, 0.0], [3.0, 1.0, 0.5]])


def finite_difference(fn, X, h=1e-6):
    cols = []
    for i in range(X.shape[1]):
        e = np.zeros(X.shape[1])
        e[i] = h
        cols.append((fn(X + e) - fn(X - e)) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.fixture(scope="module")
def layer():
    return random_input_layer(REGION, 40, 3.0, 3.0, np.random.default_rng(0))


def test_hidden_gradient_matches_finite_differences(layer):
    X = sample_region(REGION, 25, np.random.default_rng(1))
    _, dh = layer.hidden_gradient(X)
    numeric = np.stack([finite_difference(lambda Y, j=j: layer.hidden(Y)[:, j], X)
                        for j in range(layer.n_hidden)], axis=2)
    np.testing.assert_allclose(dh, numeric, atol=1e-7)


def test_tanh_states_give_f_and_f_prime_read_outs(layer):
    # combine(C) = C f(a) and slope_combine(C) = C f'(a) from t = tanh(a/2), over several
    # blocks with a padded last one
    X = sample_region(REGION, 2500, np.random.default_rng(5))
    states = layer.tanh_states(X, squares=True)
    C = np.random.default_rng(6).uniform(-1, 1, (3, layer.n_hidden))
    h = layer.hidden(X)
    np.testing.assert_allclose(states.combine(C), C @ h.T, atol=1e-5)
    np.testing.assert_allclose(states.slope_combine(C), C @ (h * (1 - h)).T, atol=1e-5)


def test_tanh_from_exp_stays_within_its_bound_and_saturates_without_nan():
    # every 7th float32 of three binades below 1 (where exp(-2y) is near 1, the bound's worst
    # case, and the - 1 cancels), of [1, 2) and of [16, 32) (deep in the saturation), both
    # signs, then random ones over the whole range and past the overflow of exp
    parts = []
    for low in (2.0 ** -3, 2.0 ** -2, 0.5, 1.0, 16.0):
        a, b = (np.array([low, 2 * low], dtype=np.float32).view(np.uint32)).tolist()
        parts.append(np.arange(a, b, 7, dtype=np.uint32).view(np.float32))
    parts.append(np.random.default_rng(3).uniform(-120, 120, 2_000_000).astype(np.float32))
    parts.append(np.array([0.0, -0.0, 88.7, 89.0, 1e4, -1e4, np.inf, -np.inf], np.float32))
    x = np.concatenate(parts + [-p for p in parts[:-2]])
    t = tanh_from_exp(x.copy())
    assert t.dtype == np.float32 and np.all(np.isfinite(t))
    err = np.abs(t - np.tanh(-0.5 * x.astype(np.float64)))
    assert err.max() <= TANH_FROM_EXP_ERROR
    assert err.max() > 0  # it is an approximation: the bound is not vacuous
    assert t[x == np.inf][0] == -1.0 and t[x == -np.inf][0] == 1.0


def test_ridge_readout_zeroes_the_gradient_of_eq4(layer):
    X = sample_region(REGION, 200, np.random.default_rng(3))
    H, Y = layer.hidden(X), np.sin(X)
    W = ridge_readout(H, Y, 1e-3)
    grad = (W @ H.T - Y.T) @ H / len(X) + 1e-3 * W  # d/dW of the objective, halved
    assert np.abs(grad).max() < 1e-10


@pytest.mark.parametrize("kind", list(CANDIDATES))
def test_candidate_gradients_match_finite_differences(kind):
    demos = load_lasa("Angle", n_demos=3, subsample=20)
    cand = fit_lyapunov(demos, kind=kind, config=LearnerConfig(n_candidates=20_000), seed=1)
    X = sample_region(cand.region, 30, np.random.default_rng(4))
    np.testing.assert_allclose(cand.gradient(X), finite_difference(cand.value, X, h=1e-4),
                               rtol=1e-5, atol=1e-6 * np.abs(cand.gradient(X)).max())
    assert cand.value(cand.target[None])[0] == pytest.approx(0.0, abs=1e-9)
    assert np.abs(cand.gradient(cand.target[None])).max() < 1e-6


def test_matrix_candidate_respects_eigenvalue_bounds():
    demos = load_lasa("JShape_2", n_demos=3, subsample=20)
    cand = fit_lyapunov(demos, kind="matrix", config=LearnerConfig(alpha=0.1))
    eig = np.linalg.eigvalsh(np.asarray(cand.info["P_unit"]))
    assert eig.min() >= 0.1 - 1e-7 and eig.max() <= 1 + 1e-7
    X = np.vstack([d.positions for d in demos])
    V = np.vstack([d.velocities for d in demos])
    identity = violation(lambda Y: 2 * (Y - cand.target), X, V, cand.region)
    assert cand.info["violation"] <= identity + 1e-12


def test_elm_candidate_meets_constraints_a_to_d_on_fresh_points():
    demos = load_lasa("Sharpc", n_demos=3, subsample=10)
    config = LearnerConfig(n_candidates=20_000)
    cand = fit_lyapunov(demos, kind="elm", config=config, seed=2)
    x_star = cand.target[None]
    assert abs(cand.value(x_star)[0]) < 1e-6                              # (a)
    assert np.abs(cand.gradient(x_star)).max() < 1e-6                      # (c)
    U = sample_region(sampling_box(None, cand.region, config.sampling_margin), 100_000,
                      np.random.default_rng(99))
    scale = 2.0 / (cand.region[1] - cand.region[0])
    U = U[np.linalg.norm((U - cand.target) * scale, axis=1) > config.exclude_radius]
    assert np.mean(cand.value(U) > 0) >= 0.999                              # (b)
    radial = np.einsum("ni,ni->n", cand.gradient(U), U - cand.target)
    assert np.mean(radial > 0) >= 0.999                                     # (d)


def test_qp_solution_satisfies_its_constraints():
    rng = np.random.default_rng(5)
    F, y = rng.normal(size=(60, 8)), rng.normal(size=60)
    E = rng.normal(size=(2, 8))
    qp = SampledConstraintQP(F.T @ F, F.T @ y, 1e-8, E, name="test QP")
    free = qp.solve()
    np.testing.assert_allclose(E @ free, 0.0, atol=1e-6)
    # a point that meets the equalities, strictly inside every row, keeps the QP feasible
    null = np.linalg.svd(E)[2][2:]
    w0 = null.T @ rng.normal(size=6)
    A = rng.normal(size=(40, 8))
    upper = A @ w0 + 0.1
    assert np.any(A @ free > upper)  # the rows do cut off the equality-only optimum
    qp.add(A, np.full(40, -np.inf), upper)
    w = qp.solve(iteration=1)
    assert np.all(A @ w <= upper + 1e-5)
    np.testing.assert_allclose(E @ w, 0.0, atol=1e-5)
    # optimal among feasible points: no worse than the feasible w0, worse than the free optimum
    cost = lambda v: np.sum((F @ v - y) ** 2)  # noqa: E731
    assert cost(free) - 1e-9 <= cost(w) <= cost(w0) + 1e-9
    # KKT of min |Fw - y|^2 + ridge |w|^2 s.t. Ew = 0, Aw <= u: the gradient is a combination
    # of E's rows and of the active rows of A with multipliers >= 0
    active = A @ w >= upper - 1e-7
    grad = 2 * (F.T @ (F @ w - y) + 1e-8 * w)
    basis = np.vstack([E, A[active]]).T
    mult, *_ = np.linalg.lstsq(basis, -grad, rcond=None)
    np.testing.assert_allclose(basis @ mult, -grad, atol=1e-6 * np.abs(grad).max())
    assert np.all(mult[E.shape[0]:] >= -1e-8)


def test_exact_least_distance_solve_is_the_projection():
    # argmin |y - y0| s.t. x >= 0, y <= 0.5, x + y >= 1.5 from y0 = (-1, -2)
    rows = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    exact = least_distance(np.array([-1.0, -2.0]), rows, np.array([0.0, -np.inf, 1.5]),
                           np.array([np.inf, 0.5, np.inf]))
    np.testing.assert_allclose(exact, [1.25, 0.25], atol=1e-12)  # projection on x + y = 1.5


def test_least_distance_proves_infeasibility():
    rows = np.array([[1.0, 0.0], [1.0, 0.0]])
    assert least_distance(np.zeros(2), rows, np.array([1.0, -np.inf]),
                          np.array([np.inf, 0.0])) is None


def test_infeasible_qp_names_iteration_and_count():
    qp = SampledConstraintQP(np.eye(3), np.ones(3), 1e-8, np.zeros((0, 3)), name="test QP")
    qp.add(np.array([[1.0, 0, 0], [-1.0, 0, 0]]), np.array([1.0, 1.0]), np.array([np.inf, np.inf]))
    with pytest.raises(ConstraintError, match=r"infeasible at iteration 7 with 2 sampled"):
        qp.solve(iteration=7)


def line_demo(scale=1.0, duration=8.0):
    t = np.linspace(0.0, duration, int(100 * duration) + 1)
    x = scale * np.column_stack([np.exp(-t), 2 * np.exp(-t)])
    return Demonstration(t, x, -x)


def test_e_traj_of_the_generating_field_is_near_zero_and_dimensionless():
    demo = line_demo()
    # not exactly 0: Eq. 17 measures to the demonstration's samples, not to its polyline
    assert e_traj(lambda X: -X, [demo]) < 3e-3
    shifted = e_traj(lambda X: -(X - np.array([0.1, 0.0])), [demo])
    big = line_demo(1000.0)
    shifted_big = e_traj(lambda X: -(X - np.array([100.0, 0.0])), [big])
    assert shifted > 0.01
    assert shifted_big == pytest.approx(shifted, rel=1e-6)  # T normalises the units away


def test_e_velo_values():
    demo = line_demo(duration=3.0)  # speeds stay far above eps
    assert e_velo(lambda X: -X, [demo]) == pytest.approx(0.0, abs=1e-3)
    # reversed velocities: direction term (1 - (-1))^2 = 4, magnitude term 4
    assert e_velo(lambda X: X, [demo]) == pytest.approx(np.sqrt(0.6 * 4 + 0.4 * 4), rel=1e-4)


def test_violation_counts_only_samples_against_the_gradient():
    demo = line_demo()
    X, V = demo.positions, demo.velocities
    region = default_region(X, 0.1)
    assert violation(lambda Y: 2 * Y, X, V, region) == 0.0
    assert violation(lambda Y: -2 * Y, X, V, region) > 0.05


def test_rollout_rk4_and_step_limit():
    path = rollout(lambda X: -X, np.array([[1.0, 0.0]]), 0.01, 100)
    assert path[-1, 0, 0] == pytest.approx(np.exp(-1.0), rel=1e-8)
    def constant_speed(X):  # 1000 units/s towards the origin: RK4 at dt = 0.01 would jump 10
        return -1e3 * X / np.maximum(np.linalg.norm(X, axis=1, keepdims=True), 1e-12)

    fast = rollout(constant_speed, np.array([[1.0, 0.0]]), 0.01, 300, max_step=0.01)
    assert np.all(np.isfinite(fast)) and abs(fast[-1, 0, 0]) <= 0.01 + 1e-12
    assert np.max(np.abs(np.diff(fast[:, 0, 0]))) <= 0.01 + 1e-12


def test_a_batch_rollout_with_a_step_per_start_equals_separate_rollouts():
    A = np.array([[-1.0, 3.0], [-3.0, -0.5]])
    def field(X):
        return X @ A.T
    starts = np.array([[1.0, 0.0], [0.0, 4.0], [-2.0, 1.0]])
    dt, cap = np.array([0.01, 0.03, 0.002]), np.array([0.5, 0.02, 1.0])
    batch = rollout(field, starts, dt, 200, cap)
    # (3, 2) @ (2, 2) and (1, 2) @ (2, 2) are different BLAS calls, with or without FMA by CPU
    # (measured: bit-equal with OPENBLAS_CORETYPE=Sandybridge, 6e-17 apart on Haswell). So the
    # paths agree to 1e-12 of the starts' scale, not to the bit; a start integrated with
    # another start's step or cap differs by > 0.06.
    scale = np.abs(starts).max()
    for i in range(3):
        alone = rollout(field, starts[i], dt[i], 200, cap[i])[:, 0]
        np.testing.assert_allclose(batch[:, i], alone, rtol=0.0, atol=1e-12 * scale)
    with pytest.raises(ValueError, match="dt must be a float or one per start"):
        rollout(field, starts, dt[:2], 10)
    with pytest.raises(ValueError, match="dt > 0"):
        rollout(field, starts, [0.01, 0.0, 0.01], 10)


def test_reproduce_gives_each_demonstration_its_own_step_and_length():
    slow = line_demo()
    fast = Demonstration(slow.times[:400:3] * 0.5, slow.positions[:400:3],
                         2.0 * slow.velocities[:400:3])
    paths = reproduce(lambda X: -X, [slow, fast], horizon=3.0)
    for demo, path in zip([slow, fast], paths):
        dt = float(np.mean(np.diff(demo.times)))
        steps = int(np.ceil(3.0 * (demo.times[-1] - demo.times[0]) / dt))
        cap = 5.0 * float(np.max(np.linalg.norm(np.diff(demo.positions, axis=0), axis=1)))
        np.testing.assert_allclose(path, rollout(lambda X: -X, demo.positions[0], dt, steps,
                                                 cap)[:, 0], rtol=1e-13, atol=1e-15)


def test_adaptive_integration_matches_the_exact_flow_and_stops_escaping_paths():
    from scipy.linalg import expm

    A = np.array([[-1.0, 3.0], [-3.0, -0.5]])
    x0 = np.array([[1.0, 0.0], [0.0, 40.0], [-5.0, 5.0]])
    times = [0.3, 2.0, 9.0]
    out = integrate(lambda X: X @ A.T, x0, times, rtol=1e-9, atol=1e-12)
    for state, t in zip(out, times):
        np.testing.assert_allclose(state, x0 @ expm(A * t).T, rtol=1e-6, atol=1e-9)
    # x' = x^2 from 1 blows up at t = 1; from -1 it decays as -1 / (1 + t)
    out = integrate(lambda X: X ** 2, np.array([[1.0], [-1.0]]), [0.5, 2.0],
                    escape=np.array([[-100.0], [100.0]]))
    np.testing.assert_allclose(out[:, 1, 0], [-1 / 1.5, -1 / 3.0], rtol=1e-5)
    np.testing.assert_allclose(out[0, 0, 0], 2.0, rtol=1e-5)
    assert np.isinf(out[1, 0, 0])
    with pytest.raises(ValueError, match="increasing and positive"):
        integrate(lambda X: X, x0, [1.0, 0.5])


def test_resample_path_is_equidistant():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    pts = resample_path(path, 5)
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), 1.0)


def test_float32_false_violations_are_judged_again_in_float64():
    from stable_ds_ros.learning.sampling import Scored, _checked

    class Family:  # float32 scoring that cancels badly at point 1, exact float64 values
        def value(self, features, w):
            return np.array([-1.0, 1e-7, -2.0], dtype=np.float32)

        def exact(self, points, w):
            return -np.abs(points[:, 0])

    cache = Scored(np.array([[1.0], [3e-6], [2.0]]), np.zeros(3), None)
    np.testing.assert_allclose(_checked(Family(), cache, np.zeros(1)), [-1.0, -3e-6, -2.0],
                               rtol=1e-6)


def test_the_point_picked_as_worst_is_judged_in_float64():
    # Point 0 is in the QP already: exactly it meets its margin (-2e-5 <= -1e-5), but float32
    # puts it within the margin (-5e-6), above the one real violator (point 2, 1e-6 + 1e-6).
    # Picking the worst must pick point 2, or the loop re-adds point 0 for ever.
    from stable_ds_ros.learning.sampling import Scored, _checked, most_violating

    class Family:
        def value(self, features, w):
            return np.array([-5e-6, -1.0, 1e-6], dtype=np.float32)

        def exact(self, points, w):
            return points[:, 0]

    cache = Scored(np.array([[-2e-5], [-1.0], [1e-6]]), np.array([1e-5, 1e-5, 1e-6]), None)
    values = _checked(Family(), cache, np.zeros(1))
    np.testing.assert_allclose(values, [-2e-5, -1.0, 1e-6], rtol=1e-6)
    assert most_violating(values + cache.margin, 1).tolist() == [2]


def test_work_sets_are_scored_from_exact_rows():
    # a small work set is scored from its float64 rows, a large one from the float32 value
    # with its near points judged from the same rows: both agree with family.exact there
    from stable_ds_ros.learning import sampling

    class Family:  # value(u) = u . w - 1 < 0, float32 features off by 1e-3
        def prepare(self, cand):
            return sampling.Scored(cand.points, np.full(len(cand.points), 1e-3),
                                   cand.points.astype(np.float32))

        def value(self, features, w):
            return features @ w.astype(np.float32) - 1.0 + 1e-3

        def rows(self, points, margin):
            return points, np.full(len(points), -np.inf), 1.0 - margin

        def exact(self, points, w):
            return points @ w - 1.0

    rng = np.random.default_rng(7)
    w = np.array([1.0, 0.02])  # about 1 % of the points within the margin
    for n in (1000, sampling.EXACT_WORK + 1000):
        points = rng.uniform(0, 1, (n, 2))
        cache = sampling._work_cache(Family(), sampling.Candidates(points, np.ones(n)))
        v = sampling._work_values(Family(), cache, w)
        near = np.flatnonzero(v + 1e-3 >= 0)
        assert near.size
        np.testing.assert_allclose(v[near], points[near] @ w - 1.0, atol=1e-12)


def test_adaptive_integration_gives_up_on_a_start_whose_field_turns_non_finite():
    def field(X):  # finite for x < 1, NaN beyond: the step shrinks until it is abandoned
        return np.where(X < 1.0, 1.0, np.nan)

    out = integrate(field, np.array([[0.0], [-5.0]]), [3.0])
    assert np.isinf(out[0, 0, 0])
    np.testing.assert_allclose(out[0, 1, 0], -2.0, rtol=1e-9)


def test_sampling_loop_scores_a_family_only_after_the_ones_before_it_are_met():
    # Two families on w = (w0, w1), both violated at the unconstrained optimum (-1, -1):
    # family i demands w_i > u for candidates u in [0, 1]. The second is scored only in
    # iterations where the first meets p on the draw; the loop ends with both met.
    from stable_ds_ros.learning.sampling import Candidates, Scored, sampling_loop

    log = []

    class Threshold:
        def __init__(self, i):
            self.i = i

        def prepare(self, cand):
            return Scored(cand.points, np.full(len(cand.points), 0.01), cand.points[:, 0])

        def value(self, features, w):
            v = features - w[self.i]
            log.append((self.i, float(np.mean(v < 0))))
            return v

        def rows(self, points, margin):
            row = np.zeros((len(points), 2))
            row[:, self.i] = 1.0
            return row, points[:, 0] + margin, np.full(len(points), np.inf)

        def exact(self, points, w):
            return points[:, 0] - w[self.i]

    rng = np.random.default_rng(0)
    qp = SampledConstraintQP(np.eye(2), -np.ones(2), 1e-9, np.zeros((0, 2)))
    result = sampling_loop(qp, [Threshold(0), Threshold(1)],
                           lambda: Candidates(rng.uniform(0, 1, (1000, 1)), np.ones(1000)),
                           satisfaction=0.999, max_iterations=50, points_per_iteration=1)
    assert min(result.fractions) > 0.999 and np.all(result.readout > 1.0)
    for (first, satisfied), after in zip(log, log[1:] + [(None, None)]):
        if first == 0 and satisfied <= 0.999:
            assert after[0] != 1  # the second family waited
    assert any(i == 1 for i, _ in log)


def test_lyapunov_input_range_sets_the_l_elm_layer_only():
    demos = load_lasa("Angle", n_demos=2, subsample=20)
    config = LearnerConfig(n_candidates=5_000, lyapunov_input_range=10.0)
    cand = fit_lyapunov(demos, kind="elm", config=config, seed=0)
    weights, biases = np.abs(cand.layer.weights), np.abs(cand.layer.biases)
    assert 3.0 < weights.max() <= 10.0 and 3.0 < biases.max() <= 10.0
    from stable_ds_ros.learning import fit_stable_ds
    model = fit_stable_ds(demos, cand, config=config, seed=0)
    assert np.abs(model.layer.weights).max() <= config.weight_range
    with pytest.raises(ValueError, match="lyapunov_input_range"):
        LearnerConfig(lyapunov_input_range=0.0)
