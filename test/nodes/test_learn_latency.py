"""What ``stable-ds-learn`` pays for: the imports of its path, the fast field of the rollouts, the
scores computed beside the certificate (and again for a repaired model)."""
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import stable_ds_ros.learn_job as learn_job
from stable_ds_ros.learn_job import LearnOptions, learn_model, load_demonstrations
from stable_ds_ros.learning import LearnerConfig
from stable_ds_ros.learning.metrics import e_traj, e_velo, reproduce

pytestmark = pytest.mark.timeout(300)

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "bags" / "icub_kinesthetic"
HEAVY = ("scipy", "matplotlib", "rclpy", "pandas", "numba")


def _modules_after(code: str) -> set:
    """Top-level packages loaded by ``code`` in a fresh interpreter."""
    script = code + "\nimport sys, json\nprint(json.dumps(sorted({m.split('.')[0] for m in " \
                    "sys.modules})))"
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=240, cwd=ROOT, env=dict(os.environ, MPLBACKEND="Agg"))
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


def test_importing_the_command_loads_no_scipy_matplotlib_or_rclpy():
    loaded = _modules_after("import stable_ds_ros.cli.learn")
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


def test_a_one_shot_run_with_its_certificate_loads_no_scipy_matplotlib_or_rclpy(tmp_path):
    out = tmp_path / "m.npz"
    loaded = _modules_after(
        "from stable_ds_ros.cli.learn import main\n"
        "try:\n"
        f"    main(['--bag', {str(BAG)!r}, '--out', {str(out)!r}, '--n-candidates', '5000',\n"
        "          '--allow-uncertified', '--quiet'])\n"
        "except SystemExit as e:\n"
        "    assert e.code == 0, e.code\n")
    assert out.exists()
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


@pytest.fixture(scope="module")
def bag_demos():
    return load_demonstrations([BAG], LearnOptions())[0]


def _options(**changes):
    config = LearnerConfig(n_hidden=40, lyapunov_n_hidden=40, n_candidates=5000)
    return replace(LearnOptions(candidate="elm", config=config, allow_uncertified=True),
                   **changes)


@pytest.fixture(scope="module")
def fitted(bag_demos):
    return learn_model(bag_demos, _options(certify=False), evaluate=False).model


def test_velocity_function_is_the_velocity_to_rounding(fitted):
    rng = np.random.default_rng(0)
    X = rng.uniform(fitted.region[0], fitted.region[1], size=(500, fitted.n_dims))
    exact = fitted.velocity(X)
    fast = fitted.velocity_function()
    scale = np.abs(exact).max()
    assert np.abs(fast(X) - exact).max() <= 1e-12 * scale
    assert np.abs(fast(X[:1]) - exact[:1]).max() <= 1e-12 * scale


def test_scores_beside_the_certificate_are_the_scores_of_the_written_model(bag_demos,
                                                                           monkeypatch):
    calls = []

    def counted(*args, **kwargs):
        calls.append(1)
        return reproduce(*args, **kwargs)

    monkeypatch.setattr(learn_job, "reproduce", counted)
    result = learn_model(bag_demos, _options())
    model = result.model
    # the certified copy of the fit is not scored twice; a repaired model is scored again
    assert len(calls) == (1 if result.figures["certificate"]["repair_rounds"] == 0 else 2)
    assert "certificate" in result.figures
    assert result.figures["e_traj"] == pytest.approx(e_traj(model.velocity, bag_demos),
                                                     rel=1e-9)
    assert result.figures["e_velo"] == pytest.approx(e_velo(model.velocity, bag_demos),
                                                     rel=1e-9)
    expected = reproduce(model.velocity, bag_demos)
    assert [r.shape for r in result.reproductions] == [r.shape for r in expected]
    for got, want in zip(result.reproductions, expected):
        assert np.allclose(got, want, rtol=0, atol=1e-9)


def test_a_repaired_model_is_scored_again(bag_demos, fitted, monkeypatch):
    """When the certificate hands back another model (a repair), the figures are its own,
    not those of the fit that the scoring thread started on."""
    other = learn_model(bag_demos, replace(_options(certify=False), seed=5),
                        evaluate=False).model

    def certify(model, demos, options, done=False):
        return other, {"proven": True, "status": "proven", "certified_fraction": 1.0,
                       "counterexamples": 0, "repair_rounds": 1, "seconds": 0.0}

    monkeypatch.setattr(learn_job, "_certify", certify)
    result = learn_model(bag_demos, _options())
    assert result.model is other
    assert result.figures["e_traj"] == pytest.approx(e_traj(other.velocity, bag_demos), rel=1e-9)
    assert result.figures["e_traj"] != pytest.approx(e_traj(fitted.velocity, bag_demos),
                                                     rel=1e-6)


def test_a_failing_score_is_raised_not_lost(bag_demos, fitted, monkeypatch):
    def broken(*args, **kwargs):
        raise ValueError("rollout failed")

    monkeypatch.setattr(learn_job, "reproduce", broken)
    with pytest.raises(ValueError, match="rollout failed"):
        learn_model(bag_demos, _options())


class _Worker:
    def __init__(self):
        self.jobs = []

    @property
    def pending(self):
        return self.jobs[-1] if self.jobs else ""

    def submit(self, path, context):
        self.jobs.append(path)


class _Logger:
    def info(self, _text):
        pass


class _Node:
    model_path = ""

    def get_logger(self):
        return _Logger()


def test_the_same_model_file_asked_for_twice_is_checked_once(tmp_path):
    """The learner sets model_path and announces the file on its topic: the second request of
    the unchanged file must not supersede (and so end) the proof of the first; a rewritten
    file is checked again."""
    from stable_ds_ros.nodes.controller_handoff import ModelHandoff

    handoff = ModelHandoff.__new__(ModelHandoff)
    handoff.node, handoff.worker, handoff._submitted = _Node(), _Worker(), ()
    handoff.check = lambda path: None
    handoff.context = lambda: None
    path = tmp_path / "model.npz"
    path.write_bytes(b"first")
    assert handoff.request(str(path), "model_path set")
    assert handoff.request(str(path), "model_path set")
    assert handoff.worker.jobs == [str(path)]
    fresh = tmp_path / "model.npz.tmp"
    fresh.write_bytes(b"second model")
    fresh.replace(path)  # an atomic rewrite, as the learner writes
    assert handoff.request(str(path), "model_path set")
    assert handoff.worker.jobs == [str(path)] * 2
    other = tmp_path / "other.npz"
    other.write_bytes(b"third")
    assert handoff.request(str(other), "model_path set")
    assert handoff.request(str(path), "model_path set")  # asked for again after another one
    assert handoff.worker.jobs == [str(path), str(path), str(other), str(path)]
