"""E_traj's nearest-sample distance: all pairs in numpy or a k-d tree, the same distances."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from stable_ds_ros.learning import metrics


@pytest.mark.parametrize("n, m, d", [(600, 600, 3), (10, 700, 2), (1, 5, 3), (900, 900, 2)])
def test_nearest_distance_equals_the_k_d_tree(n, m, d):
    rng = np.random.default_rng(n + m + d)
    points = rng.normal(size=(n, d)).cumsum(axis=0)
    queries = points[rng.integers(0, n, m)] + 0.1 * rng.normal(size=(m, d))
    ours = metrics.nearest_distance(points, queries)
    np.testing.assert_allclose(ours, cKDTree(points).query(queries)[0], rtol=1e-15, atol=0)
    assert n * m > metrics.BRUTE_FORCE_PAIRS or np.all(ours >= 0)


def test_a_query_on_a_sample_is_at_distance_zero_and_ties_do_not_matter():
    points = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    queries = np.array([[1.0, 0.0], [0.5, 0.5], [-3.0, 4.0]])
    np.testing.assert_allclose(metrics.nearest_distance(points, queries),
                               [0.0, np.sqrt(0.5), 3.0 * np.sqrt(2.0)], rtol=1e-15)
