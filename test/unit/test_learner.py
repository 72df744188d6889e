"""One-shot learner (``stable-ds-learn --bag ...``): model, figures, atomic write, one-line errors;
the learner parameter table behind it."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from stable_ds_ros.cli.learn import build_parser, main
from stable_ds_ros.demos.session_teaching import SessionConfig
from stable_ds_ros.learn_job import LearnError, LearnOptions, learn_model, load_demonstrations
from stable_ds_ros.learn_params import (
    CONFIG_FIELDS,
    DEFAULTS,
    ICUB_CONFIG,
    LEARNER_PARAMS,
    bag_topic,
    read_params_file,
)
from stable_ds_ros.learning import LearnerConfig, StableDS
from stable_ds_ros.learning.metrics import rollout
from stable_ds_ros.learning.tune import (
    DEFAULT_DRAWS,
    DEFAULT_GRID,
    DEFAULT_KEEP,
    DEFAULT_SEEDS,
    derived_seeds,
)

pytestmark = pytest.mark.timeout(120)

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "bags" / "icub_kinesthetic"
FAST = ["--candidate", "quadratic", "--n-hidden", "40", "--n-candidates", "5000", "--seed", "3"]
#: The learner's defaults (R = 100, N_C = 1e5, certificate with repair) for the L_q candidate.
DEFAULT_QUADRATIC = ["--candidate", "quadratic"]


def run_main(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """The console script on the bundled bag, as a user runs it."""
    out = tmp_path_factory.mktemp("oneshot") / "model.npz"
    exe = Path(sys.executable).with_name("stable-ds-learn")
    proc = subprocess.run([str(exe), "--bag", str(BAG), *DEFAULT_QUADRATIC, "--out", str(out)],
                          capture_output=True, text=True, timeout=100,
                          env=dict(os.environ, MPLBACKEND="Agg"))
    return proc, out


def test_one_shot_writes_a_model_that_reaches_the_target(learned):
    proc, out = learned
    assert proc.returncode == 0, proc.stderr
    model = StableDS.load(out)
    demos, _ = load_demonstrations(BAG, LearnOptions())
    np.testing.assert_allclose(model.target, np.mean([d.positions[-1] for d in demos], axis=0),
                               atol=1e-9)
    # L-dot < 0 on fresh points of Omega away from x*.
    rng = np.random.default_rng(11)
    lo, hi = model.region
    X = rng.uniform(lo, hi, size=(3000, 3))
    far = np.linalg.norm((X - model.target) / (hi - lo), axis=1) > 0.05
    ldot = np.einsum("ni,ni->n", model.lyapunov_gradient(X[far]), model.velocity(X[far]))
    assert np.all(ldot < 0)
    starts = np.array([d.positions[0] for d in demos])
    final = rollout(model.velocity, starts, 0.02, 2000)[-1]
    assert np.all(np.linalg.norm(final - model.target, axis=1) < 0.01)


def test_one_shot_prints_progress_and_figures(learned):
    proc, out = learned
    text = proc.stdout
    assert "3 demonstrations of [586, 630, 554] samples" in text
    progress = [line for line in text.splitlines() if "[DS] iteration" in line]
    assert progress and all("constraint samples" in p and "satisfaction" in p for p in progress)
    for figure in ("M ", "E_velo", "E_traj", "iterations", "times: extract", f"written to {out}"):
        assert figure in text
    assert "certificate proven: 100.0000% of Omega" in text


@pytest.mark.parametrize("extra, message", [
    (["--bag", "/nonexistent/bag"], "no such bag"),
    (["--bag", str(BAG), "--topic", "/pose"], "no topic /pose"),
    (["--bag", str(BAG), "--topic", "/demonstration"], "std_msgs/msg/String"),
    (["--bag", str(BAG), "--min-samples", "5000"], "no demonstration of at least 5000 samples"),
    (["--bag", str(BAG), "--max-end-spread", "0.001"], "end 0.006844 apart"),
    (["--bag", str(BAG), "--min-demonstrations", "4"], "need at least 4 demonstrations"),
    (["--bag", str(BAG), "--out", "model.txt"], "must end with .npz"),
    (["--bag", str(BAG), "--satisfaction", "1.5"], "satisfaction"),
])
def test_bad_input_gives_one_line_and_exit_1(extra, message, capsys, tmp_path):
    argv = [*extra] if "--out" in extra else [*extra, "--out", str(tmp_path / "m.npz")]
    code, _, err = run_main(argv + ["--quiet"], capsys)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stable-ds-learn: error:"), err
    assert message in lines[0]
    assert not (tmp_path / "m.npz").exists()


def test_failed_learning_leaves_the_old_model_untouched(capsys, tmp_path):
    out = tmp_path / "model.npz"
    out.write_bytes(b"previous model")
    code, _, err = run_main(["--bag", str(BAG), *FAST, "--max-iterations", "1", "--quiet",
                             "--out", str(out)], capsys)
    assert code == 1 and "learning quadratic failed" in err
    assert out.read_bytes() == b"previous model"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.npz"]


def test_tune_flag_tunes_with_progress_lines_and_certifies_the_chosen_model(capsys, tmp_path):
    out = tmp_path / "tuned.npz"
    code, text, err = run_main(["--bag", str(BAG), *FAST, "--tune", "--out", str(out)], capsys)
    assert code == 0, err
    assert "tuning quadratic (R=40, N_C=5000)" in text
    lines = text.splitlines()
    validation = [line for line in lines if line.startswith("tune: validation ")
                  and " fold " in line]
    draws = [line for line in lines if line.startswith("tune: draw ")]
    # The bundled bag has 3 demonstrations: every one is left out once.
    assert len(validation) == len(DEFAULT_GRID) * DEFAULT_SEEDS * 3
    assert len(draws) == DEFAULT_KEEP * (DEFAULT_DRAWS - DEFAULT_SEEDS)
    model = StableDS.load(out)
    tuning = model.report.tuning
    assert tuning["overrides"] in [dict(e) for e in DEFAULT_GRID]
    assert tuning["seed"] in derived_seeds(3, DEFAULT_DRAWS)
    assert model.config.n_hidden == 40 and model.config.n_candidates == 5000  # the base config
    assert f"tuned: {tuning['overrides'] or 'defaults'} seed {tuning['seed']}" in text
    assert "certificate proven" in text
    figures = StableDS.load_meta(out)["figures"]
    assert figures["tuning"]["seed"] == tuning["seed"] and figures["tuning"]["fits"] > 40


def test_tuning_one_demonstration_is_a_clear_error():
    demos, _ = load_demonstrations(BAG, LearnOptions())
    with pytest.raises(LearnError, match="tuning quadratic failed: tune needs at least 2 "
                                         "demonstrations"):
        learn_model(demos[:1], LearnOptions(candidate="quadratic", tune=True))
    with pytest.raises(TypeError, match="tune must be a bool"):
        LearnOptions(tune="yes")


def test_config_yaml_holds_the_defaults():
    values = yaml.safe_load((ROOT / "config" / "learner.yaml").read_text())
    (key,) = values
    assert key == "/**/stable_ds_learner"  # applies in any namespace
    params = values[key]["ros__parameters"]
    assert set(params) == set(DEFAULTS)
    for name, value in DEFAULTS.items():
        assert params[name] == value, name
    assert params["ridge"] == params["lyapunov_ridge"] == 1e-5  # eps_RR of the iCub experiment


def test_params_file_sets_options_and_refuses_unknown_names(tmp_path, capsys):
    good = tmp_path / "good.yaml"
    good.write_text("stable_ds_learner:\n  ros__parameters:\n    min_samples: 5000\n")
    assert read_params_file(good) == {"min_samples": 5000}
    code, _, err = run_main(["--bag", str(BAG), "--params-file", str(good), "--quiet",
                             "--out", str(tmp_path / "m.npz")], capsys)
    assert code == 1 and "at least 5000 samples" in err
    assert read_params_file(ROOT / "config" / "learner.yaml") == DEFAULTS
    wildcard = tmp_path / "wildcard.yaml"
    wildcard.write_text("/**:\n  ros__parameters:\n    seed: 4\n    min_samples: 60\n"
                        "/**/stable_ds_learner:\n  ros__parameters:\n    min_samples: 70\n")
    assert read_params_file(wildcard) == {"seed": 4, "min_samples": 70}
    bad = tmp_path / "bad.yaml"
    bad.write_text("stable_ds_learner:\n  ros__parameters:\n    n_hiden: 10\n")
    with pytest.raises(ValueError, match=r"unknown parameters \['n_hiden'\]"):
        read_params_file(bad)


def test_node_options_without_bag_are_refused(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--candidate", "elm"])
    assert exit_info.value.code == 2
    assert "only apply with --bag" in capsys.readouterr().err


def test_learn_options_take_their_defaults_from_the_table():
    options = LearnOptions()
    assert LearnOptions.from_parameters(DEFAULTS) == options
    for param in LEARNER_PARAMS:
        if param.config:
            assert getattr(options.config, param.name) == param.default, param.name
        elif hasattr(options, param.name):
            assert getattr(options, param.name) == param.default, param.name
    assert options.config == ICUB_CONFIG


def _inside(low, high):
    """Values strictly inside [low, high] (ints: the ends too, which LearnerConfig accepts)."""
    if isinstance(low, int) and isinstance(high, int):
        return [low, (low + high) // 2, high]
    width = high - low
    return [low + 1e-6 * width, low + 0.5 * width, high - 1e-6 * width]


def _outside(low, high):
    if isinstance(low, int) and isinstance(high, int):
        return [low - 1, high + 1]
    return [low - 1e-6 * (high - low), high + 1e-6 * (high - low)]


@pytest.mark.parametrize("param", [p for p in LEARNER_PARAMS if p.config], ids=lambda p: p.name)
def test_config_ranges_agree_with_learner_config(param):
    low, high = param.range
    for value in _inside(low, high):
        assert getattr(LearnerConfig(**{param.name: value}), param.name) == value
    for value in _outside(low, high):
        with pytest.raises(ValueError, match=param.name):
            LearnerConfig(**{param.name: value})


@pytest.mark.parametrize("name", ["seed", "min_samples", "min_demonstrations", "max_end_spread",
                                  "certify_seconds", "repair_rounds"])
def test_option_ranges_start_where_learn_options_refuse(name):
    param = next(p for p in LEARNER_PARAMS if p.name == name)
    low, high = param.range
    for value in _inside(low, high):
        assert getattr(LearnOptions(**{name: value}), name) == value
    below = low - 1 if isinstance(low, int) else 0.0
    with pytest.raises(ValueError, match=name):
        LearnOptions(**{name: below})


def test_cli_flags_come_from_the_table():
    parser = build_parser()
    flags = {flag for action in parser._actions for flag in action.option_strings}
    for param in LEARNER_PARAMS:
        flag = "--" + param.name.replace("_", "-")
        assert (flag in flags) == param.one_shot, param.name
    ns = parser.parse_args(["--bag", "b", "--n-candidates", "7", "--no-certify"])
    assert ns.n_candidates == 7 and ns.certify is False and set(CONFIG_FIELDS) <= set(vars(ns))


def test_bag_topics_resolve_relative_names_under_the_root():
    assert DEFAULTS["topic"] == "joint_states" and DEFAULTS["marker_topic"] == "demonstration"
    assert bag_topic("joint_states") == "/joint_states"
    assert bag_topic("/r1/joint_states") == "/r1/joint_states"
    for bad in ("", "~/joint_states", "/r1/", "a//b"):
        with pytest.raises(ValueError, match="topic must be a topic name"):
            bag_topic(bad)
    # The relative defaults and the absolute names read the same demonstrations.
    relative, _ = load_demonstrations(BAG, LearnOptions())
    absolute, _ = load_demonstrations(BAG, LearnOptions(topic="/joint_states",
                                                        marker_topic="/demonstration"))
    # Counts from thresholds on the bundled bag's fixed bytes: its nearest hand speed is 0.5 %
    # from rest_speed, so the CPU's last bits in the FK and filters cannot change them.
    assert [d.n_samples for d in relative] == [d.n_samples for d in absolute] == [586, 630, 554]
    with pytest.raises(LearnError, match="topic must be a topic name"):
        load_demonstrations(BAG, LearnOptions(topic="~/joint_states"))


def test_bags_as_one_flag_or_repeated():
    parser = build_parser()
    assert parser.parse_args(["--bag", "a", "b", "--bag", "c"]).bag == ["a", "b", "c"]
    assert parser.parse_args(["--bag", "a", "--bag", "b"]).bag == ["a", "b"]


def test_load_demonstrations_passes_the_report_on():
    demos, figures, report = load_demonstrations(BAG, LearnOptions(), with_report=True)
    assert len(report.demonstrations) == len(demos) == 3
    lines = figures["extraction"]
    assert all(isinstance(line, str) for line in lines)
    assert sum(line.startswith("demonstration ") for line in lines) == 3


@pytest.fixture(scope="module")
def session(teaching_session):
    """A continuous session of 2 + 1 demonstrations in two bags, with return motions."""
    return teaching_session(1, SessionConfig(split=(2, 1)))


def test_session_report_names_demonstrations_and_drops_and_plot_is_written(session, tmp_path):
    bags, truth = session
    out, plot = tmp_path / "model.npz", tmp_path / "seg.png"
    exe = Path(sys.executable).with_name("stable-ds-learn")
    proc = subprocess.run([str(exe), "--bag", *map(str, bags), *FAST, "--no-certify",
                           "--plot", str(plot), "--out", str(out)],
                          capture_output=True, text=True, timeout=100,
                          env=dict(os.environ, MPLBACKEND="Agg"))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    demos = [line for line in lines if line.startswith("demonstration ")]
    expected = [(str(bag), window) for bag, t in zip(bags, truth) for window in t.demos]
    assert len(demos) == len(expected) == 3, proc.stdout
    for line, (bag, window) in zip(demos, expected):
        assert bag in line and "samples" in line and "arc length" in line, line
        start = float(line.split(" from ")[1].split(" s,")[0])
        assert window[0] - 0.5 < start < window[1], (line, window)
    dropped = [line for line in lines if line.startswith("dropped: ")]
    returns = [(str(bag), window) for bag, t in zip(bags, truth) for window in t.returns]
    assert returns and len(dropped) == len(returns), proc.stdout
    for line, (bag, _window) in zip(dropped, returns):
        assert bag in line and "return motion" in line, line
    assert any("pauses joined" in line for line in lines)
    assert any("target" in line for line in lines)  # how the target was found
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 10_000
    assert f"figure written to {plot}" in proc.stdout
    saved = StableDS.load_meta(out)["figures"]["extraction"]  # lines, saved with the model
    assert saved == [line for line in lines if line in saved] and len(saved) >= 5


@pytest.fixture(scope="module")
def via_session(teaching_session):
    """2 + 1 demonstrations in two bags, each first away from the target to a via point where
    it stops for about 0.5 s, then to the target; return motions past the via point."""
    cfg = SessionConfig(split=(2, 1), path_scale=0.7, via_angle=(0.0, 60.0),
                        via_distance=(0.04, 0.07), pause=(0.4, 0.6), rest=(1.0, 3.0),
                        return_via=True)
    return teaching_session(21, cfg)


def test_a_via_point_away_from_the_target_keeps_its_demonstrations_whole(via_session, capsys,
                                                                         tmp_path):
    bags, truth = via_session
    code, out, err = run_main(["--bag", *map(str, bags), *FAST, "--no-certify",
                               "--out", str(tmp_path / "m.npz")], capsys)
    assert code == 0, err
    lines = out.splitlines()
    demos = [line for line in lines if line.startswith("demonstration ")]
    arcs = [arc for t in truth for arc in t.demo_arcs]
    assert len(demos) == len(arcs) == 3, out
    for line, arc in zip(demos, arcs):  # whole, with the via point's pause joined
        assert float(line.split("arc length ")[1].split(",")[0]) == pytest.approx(arc, rel=0.05)
        assert "1 pauses joined: at " in line, line
    dropped = [line for line in lines if line.startswith("dropped: ")]
    assert len(dropped) == sum(len(t.returns) for t in truth) == 2, out
    assert all("a return motion" in line for line in dropped)
    assert any(line.startswith("pause threshold") for line in lines)
    # max_pause overrides the estimate
    code, out, _ = run_main(["--bag", *map(str, bags), *FAST, "--no-certify",
                             "--max-pause", "1.5", "--out", str(tmp_path / "m2.npz")], capsys)
    assert code == 0 and "pause threshold 1.50 s (max_pause given)" in out
    with pytest.raises(ValueError, match=r"max_pause must be a number of seconds >= 0"):
        LearnOptions(max_pause=-0.5)


def test_session_without_common_target_is_one_line_and_writes_nothing(tmp_path, capsys):
    from support.bagtools import smooth_move, write_pose_bag

    A, B, C = np.array([0.3, 0.2, 0.1]), np.zeros(3), np.array([0.1, -0.2, 0.05])
    for name, (a, b) in (("w1", (A, B)), ("w2", (B, C))):  # each ends at rest elsewhere
        write_pose_bag(tmp_path / name, np.vstack([np.repeat(a[None], 150, 0),
                                                   smooth_move(a, b, 150),
                                                   np.repeat(b[None], 150, 0)]))
    code, _, err = run_main(["--bag", str(tmp_path / "w1"), str(tmp_path / "w2"), "--quiet",
                             "--source", "pose", "--topic", "pose",
                             "--plot", str(tmp_path / "seg.png"),
                             "--out", str(tmp_path / "m.npz")], capsys)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stable-ds-learn: error:"), err
    assert "no movement ends at a common target" in lines[0]
    assert "(0.000, 0.000, 0.000)" in lines[0] and "(0.100, -0.200, 0.050)" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w1", "w2"]


def test_demonstrations_far_apart_print_the_report_then_one_error_line(session, capsys,
                                                                       tmp_path):
    bags, _ = session
    code, out, err = run_main(["--bag", *map(str, bags), "--max-end-spread", "1e-5",
                               "--out", str(tmp_path / "m.npz")], capsys)
    assert code == 1
    assert sum(line.startswith("demonstration ") for line in out.splitlines()) == 3, out
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "more than max_end_spread=1e-05" in lines[0], err
    assert not (tmp_path / "m.npz").exists()


def test_bad_plot_file_is_refused_before_anything_is_written(capsys, tmp_path):
    code, _, err = run_main(["--bag", str(BAG), "--quiet", "--plot", str(tmp_path / "seg.xyz"),
                             "--out", str(tmp_path / "m.npz")], capsys)
    assert code == 1 and "--plot must end with one of" in err
    assert sorted(tmp_path.iterdir()) == []
