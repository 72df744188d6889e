"""The experiment's records and summary without ROS: each record's JSON keys (what summary.json
and summary.md rely on), strict JSON with NaN as null, the markdown rows, the pass rule, and the
options' checks and the CLI's defaults taken from them."""
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from stable_ds_ros.cli.demo import build_parser
from stable_ds_ros.experiment.goals import GoalMove
from stable_ds_ros.experiment.options import ExperimentOptions
from stable_ds_ros.experiment.pushes import Push
from stable_ds_ros.experiment.starts import StartTrial
from stable_ds_ros.experiment.summary import passed, summarise, summary_markdown, write_summary
from stable_ds_ros.experiment.trials import as_record

PUSH_KEYS = ["index", "lane", "force", "force_norm", "start", "recovered", "peak_displacement",
             "seconds_to_recover", "tracking_max", "tracking_rms", "final_error", "max_gap"]
GOAL_KEYS = ["index", "goal", "accepted", "reached", "seconds_to_reach", "final_error",
             "region"]
TRIAL_KEYS = ["index", "lane", "requested", "start", "final", "converged", "seconds",
              "final_error", "start_distance", "status"]


def records():
    push = Push(0, "/lane0", np.array([30.0, 40.0, 0.0]), start=np.zeros(3), recovered=True,
                peak_displacement=0.02, seconds_to_recover=1.5, tracking_max=0.003,
                tracking_rms=0.001, final_error=0.002, max_gap=0.01,
                times=np.arange(3.0), path=np.zeros((3, 3)), ideal=np.zeros((2, 3)))
    lost = Push(1, "/lane1", np.array([0.0, 0.0, 10.0]))  # NaN figures: not measured
    moves = [GoalMove(0, np.array([0.1, 0.2, 0.3]), accepted=True, reached=True,
                      seconds_to_reach=2.0, final_error=0.001, region="INSIDE_OMEGA",
                      times=np.arange(2.0), path=np.zeros((2, 3))),
             GoalMove(1, np.array([1.0, 0.0, 0.0]))]
    trial = StartTrial(0, "/lane0", np.array([0.1, 0.0, 0.0]), start=np.array([0.09, 0, 0]),
                       final=np.zeros(3), converged=True, seconds=3.0, final_error=0.001,
                       start_distance=0.09, status="CONVERGED", times=np.arange(2.0),
                       path=np.zeros((2, 3)))
    return [push, lost], moves, [trial]


def test_each_record_has_its_report_keys_and_no_sample_series():
    pushes, moves, trials = records()
    assert list(as_record(pushes[0])) == PUSH_KEYS
    assert list(as_record(moves[0])) == GOAL_KEYS
    assert list(as_record(trials[0])) == TRIAL_KEYS
    record = as_record(pushes[0])
    assert record["force"] == [30.0, 40.0, 0.0] and record["force_norm"] == 50.0
    assert all(type(c) is float for c in record["force"])  # Python numbers, not numpy
    assert math.isnan(as_record(pushes[1])["peak_displacement"])  # NaN until the summary


def summary_of(pushes, moves, trials, **options):
    opts = ExperimentOptions(pushes=len(pushes), goals=len(moves), starts=len(trials), **options)
    model = SimpleNamespace(region=(np.zeros(3), np.ones(3)), target=np.full(3, 0.5))
    arm = SimpleNamespace(model=model, figures={"n_demos": 3, "samples": 900, "violation": 0.0},
                          path="models/elm.npz")
    setup = {"bag": "bags/icub_kinesthetic", "results": {"elm": arm}, "chain": ("a", "b"),
             "posture": np.zeros(2), "ros_domain_id": 7, "model_rollouts": 75,
             "model_rollouts_within_tolerance": 75, "learning_seconds": 1.0,
             "startup_seconds": 2.0, "wall_seconds": 3.0}
    found = {"pushes": pushes, "goals": moves, "trials": trials, "goal_skipped": None,
             "pushes_seconds": 1.0, "goals_seconds": 1.0, "trials_seconds": 1.0}
    return summarise(opts, setup, found)


def test_summary_json_is_strict_and_the_markdown_has_a_row_per_trial(tmp_path):
    pushes, moves, trials = records()
    summary = summary_of(pushes, moves, trials)
    assert summary["recovered"] == 1 and summary["push_count"] == 2
    assert summary["goals_accepted"] == 1 and summary["goals_reached"] == 1
    assert summary["converged"] == 1 and not passed(summary)  # one push not recovered
    write_summary(summary, tmp_path)
    data = json.loads((tmp_path / "summary.json").read_text(),
                      parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    assert data["pushes"][1]["peak_displacement"] is None and data["pushes"][0]["lane"] == "/lane0"
    assert [list(p) for p in data["pushes"]] == [PUSH_KEYS] * 2
    text = (tmp_path / "summary.md").read_text()
    assert "**recovered: 1 of 2 pushes by force**" in text
    assert "| 2 | /lane1 | 10 along [0.00, 0.00, 1.00] | n/a |" in text
    assert "| 2 | [1.0, 0.0, 0.0] | refused |" in text
    assert text == summary_markdown(summary)


def test_every_push_recovered_goal_reached_start_converged_passes():
    pushes, moves, trials = records()
    summary = summary_of(pushes[:1], moves, trials)
    assert passed(summary)


def test_the_options_check_their_values_and_the_flags_take_their_defaults():
    assert ExperimentOptions(**vars(build_parser().parse_args([]))) == ExperimentOptions()
    for bad, word in (({"pushes": 0}, "pushes"), ({"lanes": 0}, "lanes"),
                      ({"goals": -1}, "goals"), ({"force_range": (20.0, 10.0)}, "force_range"),
                      ({"robot": "r2d2"}, "robot"), ({"candidates": ("spline",)}, "candidates")):
        with pytest.raises(ValueError, match=word):
            ExperimentOptions(**bad)
