"""tune's tasks on a pool report their CPU seconds and give the results of the caller's."""
import numpy as np

from stable_ds_ros.learning import LearnerConfig
from stable_ds_ros.learning.demonstration import stack
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.region import default_region
from stable_ds_ros.learning.tune_tasks import TuneData, run_groups, validate_draws, validate_group

BASE = LearnerConfig(n_hidden=30, lyapunov_n_hidden=30, n_candidates=3000, satisfaction=0.999)
GRID = [{}, {"lyapunov_input_range": 6.0}, {"ridge": 1e-6, "weight_range": 2.0,
                                             "bias_range": 2.0}]
#: Reach judged over 10 demonstration durations (these fits arrive within 5): behaviour, not
#: figures, is tested here.
HORIZON = 10.0


def test_tasks_on_a_pool_give_the_callers_results_and_their_cpu_seconds():
    demos = load_lasa("Angle", n_demos=3, subsample=20)
    region = default_region(stack(demos)[0], BASE.region_margin)
    data = TuneData(tuple(demos), np.zeros(2), region, "elm", BASE, horizon=HORIZON)
    tasks = [(GRID, 4, 1), (GRID, 4, None)]
    cpu_serial, cpu_pool, lines = [], [], []
    serial = run_groups(data, tasks, workers=1, cpu=cpu_serial)
    pooled = run_groups(data, tasks, workers=2, cpu=cpu_pool, progress=lines.append)
    for whole, pool in zip(serial, pooled):
        assert len(pool) == len(GRID)  # every entry's result, in grid order
        assert [(r.e_traj, r.reached, r.error) for r in pool] == \
            [(r.e_traj, r.reached, r.error) for r in whole]
    points = np.random.default_rng(3).uniform(region[0], region[1], size=(40, 2))
    for whole, part in zip(serial[1], pooled[1]):  # fits on all carry their models
        np.testing.assert_array_equal(part.model.velocity(points), whole.model.velocity(points))
    assert all(r.model is None for r in pooled[0])
    # one CPU figure per task, in the caller as on the pool
    assert len(cpu_serial) == len(cpu_pool) == len(tasks)
    assert all(c > 0 for c in cpu_serial + cpu_pool)
    assert len(lines) == 2 * len(GRID)  # one line per fit


def test_draws_judged_in_one_batch_give_the_results_of_one_task_per_seed():
    demos = load_lasa("Angle", n_demos=3, subsample=20)
    region = default_region(stack(demos)[0], BASE.region_margin)
    data = TuneData(tuple(demos), np.zeros(2), region, "elm", BASE, horizon=HORIZON)
    seeds = [5, 6, 7]
    alone = [validate_group(data, GRID, s, None) for s in seeds]
    batch = validate_draws(data, GRID, seeds)
    cpu_serial, cpu_pool = [], []
    serial = run_groups(data, [(GRID, s, None) for s in seeds], workers=1, cpu=cpu_serial)
    pooled = run_groups(data, [(GRID, s, None) for s in seeds], workers=2, cpu=cpu_pool)
    points = np.random.default_rng(4).uniform(region[0], region[1], size=(40, 2))
    for results in (batch, serial, pooled):
        assert len(results) == len(seeds)
        for got, want in zip(results, alone):
            assert [(r.e_traj, r.reached) for r in got] == [(r.e_traj, r.reached) for r in want]
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g.model.velocity(points), w.model.velocity(points))
    # one batch in the caller, one per process on the pool
    assert len(cpu_serial) == 1 and len(cpu_pool) == 2
