"""tune's tasks split per Lyapunov candidate off the caller: the same results as whole tasks."""
import numpy as np

from stable_ds_ros.learning import LearnerConfig
from stable_ds_ros.learning.demonstration import stack
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.region import default_region
from stable_ds_ros.learning.tune import DEFAULT_GRID
from stable_ds_ros.learning.tune_tasks import TuneData, candidate_groups, run_groups

BASE = LearnerConfig(n_hidden=30, lyapunov_n_hidden=30, n_candidates=3000, satisfaction=0.999)
GRID = [{}, {"lyapunov_input_range": 6.0}, {"ridge": 1e-6, "weight_range": 2.0,
                                             "bias_range": 2.0}]


def test_entries_group_by_the_candidate_they_share():
    # Alg. 2 reads lyapunov_input_range; ridge and the input ranges are the read-out's alone.
    assert candidate_groups(LearnerConfig(), DEFAULT_GRID) == [[0, 2, 3, 4], [1]]
    assert candidate_groups(BASE, GRID) == [[0, 2], [1]]
    assert candidate_groups(BASE, [{}, {}]) == [[0, 1]]


def test_parts_on_a_pool_give_the_results_of_whole_tasks_in_the_caller():
    demos = load_lasa("Angle", n_demos=3, subsample=20)
    region = default_region(stack(demos)[0], BASE.region_margin)
    data = TuneData(tuple(demos), np.zeros(2), region, "elm", BASE)
    tasks = [(GRID, 4, 1), (GRID, 4, None)]
    cpu_serial, cpu_pool, lines = [], [], []
    serial = run_groups(data, tasks, workers=1, cpu=cpu_serial)
    pooled = run_groups(data, tasks, workers=2, cpu=cpu_pool, progress=lines.append)
    for whole, parts in zip(serial, pooled):
        assert len(parts) == len(GRID)  # every entry's result, in grid order
        assert [(r.e_traj, r.reached, r.error) for r in parts] == \
            [(r.e_traj, r.reached, r.error) for r in whole]
    points = np.random.default_rng(3).uniform(region[0], region[1], size=(40, 2))
    for whole, part in zip(serial[1], pooled[1]):  # fits on all carry their models
        np.testing.assert_array_equal(part.model.velocity(points), whole.model.velocity(points))
    assert all(r.model is None for r in pooled[0])
    # one CPU figure per task in the caller, per part (task x candidate) on the pool
    assert len(cpu_serial) == 2 and len(cpu_pool) == 4
    assert all(c > 0 for c in cpu_serial + cpu_pool)
    assert len(lines) == 2 * len(GRID)  # one line per fit
