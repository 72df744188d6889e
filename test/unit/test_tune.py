"""tune(): leave-one-demonstration-out choice of config and seed, serial and on dask."""
import math
from dataclasses import replace

import numpy as np
import pytest

from stable_ds_ros.learning import (
    ConstraintError,
    LearnerConfig,
    StableDS,
    TuneResult,
    certify,
    learn,
    tune,
)
from stable_ds_ros.learning.demonstration import stack
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.metrics import convergence, e_traj
from stable_ds_ros.learning.region import default_region
from stable_ds_ros.learning.stable_ds import READOUT_FIELDS, learn_many
from stable_ds_ros.learning.tune import DEFAULT_GRID, MAX_FOLDS, derived_seeds, fold_indices
from stable_ds_ros.learning.tune_tasks import (
    StackedField,
    TuneData,
    validate_fold,
    validate_group,
)

# Small and fast, but the real pipeline: L_ELM + Alg. 1 on three LASA demonstrations.
BASE = LearnerConfig(n_hidden=30, lyapunov_n_hidden=30, n_candidates=3000, satisfaction=0.999)
GRID = [{}, {"ridge": 1e-6, "weight_range": 2.0, "bias_range": 2.0},
        {"lyapunov_input_range": 6.0}]
SEEDS, KEEP, DRAWS = 2, 2, 3
POINTS = np.random.default_rng(7).uniform([-40, -10], [5, 45], size=(50, 2))


#: Flows judged over 10 demonstration durations, not 50: these fits arrive within 5, and
#: the judgement's cost grows with the horizon (the tests check behaviour, not figures).
HORIZON = 10.0


def small_tune(demos, **kw):
    args = dict(target=np.zeros(2), grid=GRID, config=BASE, seeds=SEEDS, keep=KEEP,
                draws=DRAWS, seed=3, workers=1, reach_horizon=HORIZON)
    return tune(demos, **{**args, **kw})


@pytest.fixture(scope="module")
def demos():
    return load_lasa("Angle", n_demos=3, subsample=20)


@pytest.fixture(scope="module")
def serial(demos):
    lines = []
    result = small_tune(demos, progress=lines.append)
    return result, lines


def test_validation_ranks_the_entries_and_keeps_the_best(serial):
    result, _ = serial
    tuning = result.model.report.tuning
    assert [dict(e.overrides) for e in result.entries] == GRID
    for entry in result.entries:
        assert entry.seeds == tuple(derived_seeds(3, SEEDS))
        assert len(entry.folds) == SEEDS * 3  # every validated draw left out each demo once
        assert len(entry.fits) == SEEDS  # and fitted on all of them
        assert all(f.ok and 0 < f.e_traj < 1 for f in (*entry.folds, *entry.fits))
        assert entry.e_traj == pytest.approx(np.mean([f.e_traj for f in entry.folds]))
        assert entry.fit_e_traj == pytest.approx(np.mean([f.e_traj for f in entry.fits]))
        assert entry.score == pytest.approx(np.sqrt(entry.e_traj * entry.fit_e_traj))
    # The ranking, recomputed from the raw results: geometric mean of the two means.
    keys = [(sum(not f.ok for f in (*e.folds, *e.fits)),
             math.sqrt(np.mean([f.e_traj for f in e.folds]) * np.mean([f.e_traj for f in e.fits])))
            for e in result.entries]
    order = sorted(range(len(GRID)), key=lambda i: (keys[i], i))
    assert tuning["kept"] == [GRID[i] for i in order[:KEEP]]
    assert GRID[order[-1]] not in tuning["kept"]


def test_validation_results_belong_to_their_entry_seed_and_fold(demos, serial):
    result = serial[0]
    data = TuneData(tuple(demos), np.zeros(2), result.model.region, "elm", BASE, HORIZON)
    assert result.model.report.tuning["reach_horizon"] == HORIZON
    entry = result.entries[1]
    # The same pure function (one BLAS thread) on equal inputs in this process: bit-identical.
    for j, seed in enumerate(entry.seeds):
        for f in range(3):
            fold = validate_fold(data, GRID[1], seed, f)
            assert (entry.folds[j * 3 + f].e_traj, entry.folds[j * 3 + f].reached) == \
                (fold.e_traj, fold.reached)
        assert entry.fits[j].e_traj == validate_fold(data, GRID[1], seed, None).e_traj


def test_the_best_draw_of_the_kept_entries_is_refitted_on_all_demos(demos, serial):
    result, _ = serial
    assert isinstance(result, TuneResult) and isinstance(result.model, StableDS)
    tuning = result.model.report.tuning
    assert len(result.scores) == KEEP * DRAWS
    assert tuning["draws"] == derived_seeds(3, DRAWS)
    assert tuning["draws"][:SEEDS] == tuning["seeds"] == derived_seeds(3, SEEDS)
    assert [dict(s.overrides) for s in result.scores[::DRAWS]] == tuning["kept"]
    assert [s.seed for s in result.scores[:DRAWS]] == tuning["draws"]
    # The validated draws' fits on all demonstrations are reused, not fitted again.
    for score in result.scores:
        if score.seed in tuning["seeds"]:
            assert score.fit is score.validation.fits[tuning["seeds"].index(score.seed)]
    best = min(result.scores, key=lambda s: s.key)
    assert result.chosen is best and tuning["seed"] == best.seed
    assert tuning["overrides"] == dict(best.overrides)
    assert tuning["validation_e_traj"] == best.validation.e_traj
    assert all(best.fit.e_traj <= s.fit.e_traj for s in result.scores if s.fit.ok)
    assert result.config == LearnerConfig.from_dict({**BASE.to_dict(), **best.overrides})
    assert result.model.config == result.config
    assert tuning["folds"] == [0, 1, 2]
    assert tuning["fits"] == len(GRID) * SEEDS * 4 + KEEP * (DRAWS - SEEDS)  # no refit
    # Certified like any other model, proven at the first try, so no repair changed it.
    assert tuning["certificate"] == "proven" and result.model.report.certificate.proven
    assert result.model.report.repair_rounds == 0 and tuning["rank"] == 0
    # The final model is the chosen draw fitted on all demonstrations, nothing else.
    again = learn(demos, target=np.zeros(2), config=result.config, seed=best.seed,
                  region=result.model.region)
    np.testing.assert_allclose(again.velocity(POINTS), result.model.velocity(POINTS),
                               rtol=1e-9, atol=1e-9)
    # Judged in a batch with the other entries and on one BLAS thread there, alone and on the
    # default threads here (OpenBLAS splits some sums by thread count): equal to 1e-9, far
    # below the E_traj differences between configs or seeds (3 % and more here).
    assert best.fit.e_traj == pytest.approx(e_traj(result.model.velocity, demos), rel=1e-9)
    assert result.seconds > 0


def test_tuned_model_reaches_target_and_keeps_its_tuning_in_the_file(serial, tmp_path):
    model = serial[0].model
    starts = np.random.default_rng(1).uniform(model.region[0], model.region[1], size=(10, 2))
    dist = convergence(model.velocity, starts, model.target, 200.0, model.region)
    assert np.all(dist < 0.01 * np.linalg.norm(model.region[1] - model.region[0]))
    # Certified like any other model: the ex-post proof goes through this small one.
    certified = certify(model, max_seconds=20.0)
    assert certified.proven and len(certified.counterexamples) == 0
    loaded = StableDS.load(model.save(tmp_path / "tuned.npz"))
    assert loaded.report.tuning["seed"] == model.report.tuning["seed"]
    assert loaded.report.tuning["overrides"] == model.report.tuning["overrides"]
    # The file keeps the float64 arrays bit for bit; the same code on them: bit-identical.
    np.testing.assert_array_equal(loaded.velocity(POINTS), model.velocity(POINTS))


def test_progress_reports_every_fit(serial):
    _, lines = serial
    assert lines[0] == f"tune: validation: {len(GRID)} configs x {SEEDS} seeds x (3 folds + " \
                       f"all) = {len(GRID) * SEEDS * 4} fits in {SEEDS * 4} tasks"
    assert sum(line.startswith("tune: validation ") and " seed " in line
               for line in lines) == len(GRID) * SEEDS * 4
    assert sum(line.startswith("tune: draw ") and "all demonstrations" in line
               for line in lines) == KEEP * (DRAWS - SEEDS)
    assert any(line.startswith("tune: validation done at ") and "; ranks " in line
               for line in lines)
    assert any(line.startswith("tune: draws done at ") for line in lines)
    assert lines[-1].startswith("tune: done")


def test_same_seed_same_result_other_seed_other_draws(demos, serial):
    first = serial[0]
    second = small_tune(demos)  # the same call on the same inputs in this process: bit-identical
    assert repr(second.config) == repr(first.config)
    np.testing.assert_array_equal(second.model.velocity(POINTS), first.model.velocity(POINTS))
    assert [s.fit.e_traj for s in second.scores] == [s.fit.e_traj for s in first.scores]
    assert derived_seeds(4, 3) != derived_seeds(3, 3)


def test_a_failing_config_scores_as_bad_and_is_never_chosen(demos):
    # max_iterations=0: every sampling loop raises ConstraintError.
    grid = [{"max_iterations": 0}, {}]
    result = tune(demos, target=np.zeros(2), grid=grid, config=BASE, seeds=1, keep=2, draws=1,
                  folds=2, reach_horizon=HORIZON)
    failing = result.entries[0]
    assert failing.failures == 3 and math.isinf(failing.e_traj)
    assert all("ConstraintError" in f.error for f in (*failing.folds, *failing.fits))
    assert result.model.report.tuning["kept"] == [{}, {"max_iterations": 0}]
    assert "ConstraintError" in result.scores[1].fit.error and result.scores[1].key[0]
    assert result.model.report.tuning["overrides"] == {}
    assert result.config.max_iterations == BASE.max_iterations


def test_a_draw_whose_certificate_is_refused_is_passed_over(demos, serial, monkeypatch):
    import importlib

    tune_module = importlib.import_module("stable_ds_ros.learning.tune")  # not the function

    real, calls = tune_module.certify_and_repair, []

    def first_refused(*args, **kwargs):
        model, cert = real(*args, **kwargs)
        calls.append(args[3])  # the draw's seed
        if len(calls) == 1:
            cert = replace(cert, status="refuted", proven=False, reason="test").sealed()
            model = model.with_report(model.report.with_changes(certificate=cert))
        return model, cert

    monkeypatch.setattr(tune_module, "certify_and_repair", first_refused)
    lines = []
    result = small_tune(demos, progress=lines.append)
    ranked = sorted(serial[0].scores, key=lambda s: s.key)
    tuning = result.model.report.tuning
    assert calls == [ranked[0].seed, ranked[1].seed]
    assert tuning["rank"] == 1 and tuning["seed"] == ranked[1].seed
    assert tuning["certificate"] == "proven" and result.chosen is result.scores[
        serial[0].scores.index(ranked[1])]
    assert tuning["fits"] == len(GRID) * SEEDS * 4 + KEEP * (DRAWS - SEEDS)
    assert sum(line.startswith("tune: certificate refuted") for line in lines) == 1
    # Nothing proven: MAX_CERTIFY_TRIES draws tried, the best one returned, refused.
    calls.clear()

    def all_refused(*args, **kwargs):
        model, cert = real(*args, **kwargs)
        calls.append(args[3])
        cert = replace(cert, status="refuted", proven=False, reason="test").sealed()
        return model.with_report(model.report.with_changes(certificate=cert)), cert

    monkeypatch.setattr(tune_module, "certify_and_repair", all_refused)
    refused = small_tune(demos)
    assert calls == [s.seed for s in ranked[:tune_module.MAX_CERTIFY_TRIES]]
    assert refused.model.report.tuning["rank"] == 0
    assert refused.model.report.tuning["seed"] == ranked[0].seed
    assert refused.model.report.tuning["certificate"] == "refuted"
    assert not refused.model.report.certificate.proven
    monkeypatch.setattr(tune_module, "certify_and_repair", real)
    # Without a certificate the best draw is returned as validated.
    plain = small_tune(demos, certify_seconds=None)
    assert plain.model.report.certificate is None and plain.model.report.tuning["rank"] == 0
    with pytest.raises(ValueError, match="certify_seconds"):
        small_tune(demos, certify_seconds=0.0)


def test_every_draw_failing_raises_without_refitting_them(demos):
    lines = []
    with pytest.raises(ConstraintError, match="every draw failed its fit on all"):
        tune(demos, target=np.zeros(2), grid=[{"max_iterations": 0}], config=BASE, seeds=1,
             keep=1, draws=2, folds=2, progress=lines.append)
    assert not any(line.startswith("tune: best draw") for line in lines)


def test_validate_fold_leaves_the_fold_out(demos):
    region = default_region(stack(demos)[0], BASE.region_margin)
    data = TuneData(tuple(demos), np.zeros(2), region, "elm", BASE, HORIZON)
    held_out = validate_fold(data, {}, 0, 1)
    # A model fitted with demonstration 1 reproduces it at least as well as one without it.
    fitted = learn(demos, target=np.zeros(2), config=BASE, seed=0, region=data.region)
    assert held_out.ok and e_traj(fitted.velocity, [demos[1]]) < held_out.e_traj


def test_seeds_and_folds():
    seeds = derived_seeds(5, 4)
    assert seeds[0] == 5 and len(set(seeds)) == 4 and seeds == derived_seeds(5, 4)
    assert fold_indices(7, None) == fold_indices(7, MAX_FOLDS)
    assert fold_indices(MAX_FOLDS, None) == list(range(MAX_FOLDS))
    assert fold_indices(7, 3) == [0, 3, 6]
    assert fold_indices(4, [2, 0]) == [2, 0]
    assert len(fold_indices(40, None)) == MAX_FOLDS
    with pytest.raises(ValueError, match="at least 2"):
        fold_indices(1, None)
    with pytest.raises(ValueError, match="folds"):
        fold_indices(3, [0, 0])
    with pytest.raises(ValueError, match="folds"):
        fold_indices(3, 5)
    with pytest.raises(ValueError, match="seed"):
        derived_seeds(-1, 2)


def test_bad_grid_raises_before_any_fit(demos):
    with pytest.raises(ValueError, match="n_hiden"):
        tune(demos, grid=[{"n_hiden": 5}], config=BASE)
    with pytest.raises(TypeError, match="grid"):
        tune(demos, grid={"n_hidden": 5}, config=BASE)
    with pytest.raises(ValueError, match="candidate"):
        tune(demos, candidate="gmm", config=BASE)
    with pytest.raises(ValueError, match=r"draws \(1\) must be >= seeds \(2\)"):
        tune(demos, config=BASE, seeds=2, draws=1)
    with pytest.raises(ValueError, match="keep must be an int >= 1"):
        tune(demos, config=BASE, keep=0)
    with pytest.raises(ValueError, match="workers must be an int >= 1, got 0"):
        tune(demos, config=BASE, workers=0)
    for horizon in (0.0, -1.0, True, "10"):
        with pytest.raises(ValueError, match="reach_horizon must be in"):
            tune(demos, config=BASE, reach_horizon=horizon)
    assert all(isinstance(entry, type(DEFAULT_GRID[0])) for entry in DEFAULT_GRID)


def test_dask_cluster_gives_the_serial_result(demos, serial):
    import distributed  # the test extra installs dask[distributed]

    # A grid entry given twice makes equal tasks (one dask key); draws == seeds.
    twice = dict(grid=[{}, {}], config=BASE, target=np.zeros(2), seeds=1, keep=2, draws=1,
                 folds=2, certify_seconds=None, reach_horizon=HORIZON)
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        lines = []
        result = small_tune(demos, client=client, progress=lines.append)
        on_dask = tune(demos, client=client, **twice)
    first = serial[0]
    # The same choice, and the same figures to rounding: the fits run with one BLAS thread in
    # the workers, but dask's and the pool's processes are two code paths, and the final
    # refit here ran 2.2e-11 (relative 1e-11) apart from the serial one once under load.
    assert repr(result.config) == repr(first.config)
    np.testing.assert_allclose(result.model.velocity(POINTS), first.model.velocity(POINTS),
                               rtol=1e-9, atol=1e-12)
    assert [s.fit.e_traj for s in result.scores] == \
        pytest.approx([s.fit.e_traj for s in first.scores], rel=1e-9)
    assert [[f.e_traj for f in e.folds] for e in result.entries] == \
        [pytest.approx([f.e_traj for f in e.folds], rel=1e-9) for e in first.entries]
    assert sum(line.startswith(("tune: validation ", "tune: draw ")) and "seed" in line
               for line in lines) == len(GRID) * SEEDS * 4 + KEEP * (DRAWS - SEEDS)
    alone = tune(demos, workers=1, **twice)
    assert repr(on_dask.config) == repr(alone.config)
    assert [s.fit.e_traj for s in on_dask.scores] == \
        pytest.approx([s.fit.e_traj for s in alone.scores], rel=1e-9)
    assert on_dask.entries[0].folds == on_dask.entries[1].folds  # one dask key, one result
    assert [f.e_traj for f in on_dask.entries[0].folds] == \
        pytest.approx([f.e_traj for f in alone.entries[0].folds], rel=1e-9)


def test_two_worker_processes_give_the_serial_result(demos, serial):
    lines = []
    parallel = small_tune(demos, workers=2, progress=lines.append)
    first = serial[0]
    assert lines[0].endswith(f"in {SEEDS * 4} tasks on 2 processes")
    assert parallel.model.report.tuning["workers"] == 2
    assert repr(parallel.config) == repr(first.config)
    assert parallel.model.report.tuning["seed"] == first.model.report.tuning["seed"]
    assert [s.fit.e_traj for s in parallel.scores] == [s.fit.e_traj for s in first.scores]
    assert [e.folds for e in parallel.entries] == [e.folds for e in first.entries]
    np.testing.assert_array_equal(parallel.model.velocity(POINTS), first.model.velocity(POINTS))
    # one line per fit, whichever process finished first
    assert sum(line.startswith(("tune: validation ", "tune: draw ")) and " seed " in line
               for line in lines) == len(GRID) * SEEDS * 4 + KEEP * (DRAWS - SEEDS)


def test_configs_differing_in_the_readout_share_one_candidate(demos):
    configs = [LearnerConfig.from_dict({**BASE.to_dict(), **entry}) for entry in
               ({}, {"ridge": 1e-6}, {"weight_range": 2.0, "bias_range": 2.0},
                {"lyapunov_input_range": 6.0}, {})]
    models = learn_many(demos, configs, target=np.zeros(2), seed=5)
    assert models[0].candidate is models[1].candidate is models[2].candidate
    assert models[3].candidate is not models[0].candidate  # Alg. 2 reads lyapunov_input_range
    assert models[4] is models[0]  # equal configs, one model
    assert {"ridge", "weight_range", "bias_range"} <= READOUT_FIELDS
    assert not READOUT_FIELDS & {f for f in BASE.to_dict() if f.startswith("lyapunov")}
    for config, model in zip(configs, models):
        alone = learn(demos, target=np.zeros(2), config=config, seed=5)
        assert model.config == config
        np.testing.assert_allclose(model.velocity(POINTS), alone.velocity(POINTS),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(model.lyapunov(POINTS), alone.lyapunov(POINTS),
                                   rtol=1e-12, atol=1e-12)
        assert model.report.violation == pytest.approx(alone.report.violation, abs=1e-12)
    # A failing candidate fails every config that shares it, and only those.
    failing = [replace(configs[0], max_iterations=0), replace(configs[1], max_iterations=0)]
    out = learn_many(demos, failing + configs[:1], target=np.zeros(2), seed=5)
    assert all(isinstance(m, ConstraintError) for m in out[:2]) and isinstance(out[2], StableDS)


def test_a_model_judged_in_a_batch_is_judged_as_alone(demos):
    models = learn_many(demos, [BASE, replace(BASE, n_hidden=20)], target=np.zeros(2), seed=2)
    owner = np.repeat([0, 1], len(POINTS))
    field = StackedField(models, owner)
    X = np.vstack([POINTS, POINTS])
    V = field(X)
    for i, model in enumerate(models):  # layers of different sizes, padded
        np.testing.assert_allclose(V[owner == i], model.velocity(POINTS), rtol=1e-10,
                                   atol=1e-12)
    rows = np.arange(0, len(X), 3)
    np.testing.assert_allclose(field(X[rows], rows), V[rows], rtol=1e-12, atol=1e-15)
    region = default_region(stack(demos)[0], BASE.region_margin)
    data = TuneData(tuple(demos), np.zeros(2), region, "elm", BASE, HORIZON)
    grid = [{}, {"n_hidden": 20}, {"lyapunov_input_range": 6.0}]
    for fold in (1, None):
        group = validate_group(data, grid, 2, fold)
        for entry, result in zip(grid, group):
            alone = validate_fold(data, entry, 2, fold)
            assert result.e_traj == pytest.approx(alone.e_traj, rel=1e-9)
            assert result.reached == alone.reached
            assert (result.model is None) == (fold is not None)
    fitted = group[0].model  # a fit on all demonstrations carries its model
    assert fitted.config == BASE and fitted.report.violation is not None


def test_a_fitted_model_survives_a_trip_to_a_worker_process(serial):
    import pickle

    model = serial[0].model
    back = pickle.loads(pickle.dumps(model))
    assert dict(back.report.tuning) == dict(model.report.tuning)
    assert dict(back.report.lyapunov) == dict(model.report.lyapunov)
    assert back.report.certificate.proven
    np.testing.assert_array_equal(back.velocity(POINTS), model.velocity(POINTS))
    with pytest.raises(TypeError):
        back.report.tuning["seed"] = 1  # still read-only


def test_direction_memo_remembers_point_sets_by_content_within_its_budget():
    from stable_ds_ros.learning.readout import DirectionMemo

    calls = []

    def compute(value):
        def run():
            calls.append(value)
            return np.full((2, 4), float(value), dtype=np.float32)
        return run

    memo = DirectionMemo(max_bytes=2 * 32)  # two (2, 4) float32 arrays
    points = np.arange(8.0).reshape(4, 2)
    first = memo.get(points, compute(1))
    assert memo.get(points.copy(), compute(2)) is first and calls == [1]  # equal content
    assert not first.flags.writeable and memo.hits == 1
    memo.get(points + 1, compute(3))
    memo.get(points + 2, compute(4))  # over budget: the oldest set is dropped
    assert memo.bytes <= 2 * 32
    assert memo.get(points, compute(5))[0, 0] == 5.0 and calls == [1, 3, 4, 5]


def test_indexed_integration_gives_each_start_its_own_field():
    from stable_ds_ros.learning.metrics import integrate

    rates = np.array([1.0, 3.0])  # x' = -rate x, one rate per start

    def field(x, rows):
        return -rates[rows][:, None] * x

    starts = np.array([[1.0, -2.0], [0.5, 4.0]])
    together = integrate(field, starts, [0.5, 1.0], rtol=1e-9, atol=1e-12, indexed=True)
    for i in range(2):
        alone = integrate(lambda x, r=rates[i]: -r * x, starts[i:i + 1], [0.5, 1.0], rtol=1e-9,
                          atol=1e-12)
        np.testing.assert_allclose(together[:, i], alone[:, 0], rtol=1e-12)
        np.testing.assert_allclose(together[:, i], np.exp(-rates[i] * np.array([[0.5], [1.0]]))
                                   * starts[i], rtol=1e-7)
