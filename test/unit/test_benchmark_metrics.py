"""The LASA table's measures (``metrics.evaluate``) agree with the paper's formulas; the
benchmark script aggregates and reports them."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stable_ds_ros.learning import lasa_protocol, metrics
from stable_ds_ros.learning.demonstration import Demonstration, mean_duration, stack
from stable_ds_ros.learning.seds import fit_seds

#: The benchmark script, run as a program (tests import the library, not benchmarks).
LASA_TABLE = Path(__file__).resolve().parents[2] / "benchmarks" / "lasa_table.py"


class LinearField:
    """Stand-in model ``v = A (x - x*)`` with candidate ``L = (x - x*)^T P (x - x*)``."""

    def __init__(self, A, target, P=None):
        self.A = np.asarray(A, dtype=float)
        self.target = np.asarray(target, dtype=float)
        self.P = np.eye(len(self.target)) if P is None else np.asarray(P, dtype=float)

    def velocity(self, X):
        return (np.asarray(X) - self.target) @ self.A.T

    def lyapunov(self, X):
        E = np.asarray(X) - self.target
        return np.einsum("ni,ij,nj->n", E, self.P, E)

    def lyapunov_gradient(self, X):
        return 2.0 * (np.asarray(X) - self.target) @ self.P


def _spiral_demos(n=80):
    """Demonstrations that follow ``x' = A x`` exactly, A a stable spiral."""
    A = np.array([[-1.0, 3.0], [-3.0, -1.0]])
    demos = []
    for x0 in ([4.0, 0.0], [0.0, -5.0], [-3.0, 3.0]):
        t = np.linspace(0.0, 4.0, n)
        # closed form of the linear flow: exp(A t) x0
        vals, vecs = np.linalg.eig(A)
        coef = np.linalg.solve(vecs, np.asarray(x0, dtype=complex))
        pos = np.real((vecs[None] * (coef * np.exp(np.outer(t, vals)))[:, None, :]).sum(axis=2))
        demos.append(Demonstration(t, pos, pos @ A.T))
    return demos, A


#: Short horizons for the tests (the table uses 50 and 10 mean durations).
HORIZONS = {"start_horizon": 3.0, "early_horizon": 1.5}


def test_evaluate_matches_library_functions():
    demos, A = _spiral_demos()
    target = np.zeros(2)
    model = LinearField(0.7 * A + np.array([[0.0, 0.5], [0.0, 0.0]]), target)
    X, V = stack(demos)
    region = np.array([[-6.0, -6.0], [6.0, 6.0]])
    starts = metrics.random_starts(region, 30, "Spiral", 0)
    out = metrics.evaluate(model, demos, target, region, starts, **HORIZONS)
    # evaluate() calls these functions on the same inputs in this process: bit-identical.
    assert out["violation"] == metrics.violation(model.lyapunov_gradient, X, V, region)
    assert out["violation_fraction"] == metrics.violation_fraction(model.lyapunov_gradient, X, V)
    assert out["e_velo"] == metrics.e_velo(model.velocity, demos)
    assert out["e_traj"] == metrics.e_traj(model.velocity, demos, horizon=3.0)
    final = metrics.convergence(model.velocity, starts, target,
                                HORIZONS["start_horizon"] * mean_duration(demos), region)
    # A share of starts, not a float: every final distance is < 2 % of the tolerance, far
    # beyond the rounding between flow() with one output time and with two.
    assert out["reached"] == np.mean(final <= out["tolerance"])
    np.testing.assert_allclose(out["tolerance"], 0.01 * np.linalg.norm([12.0, 12.0]))


def test_measures_follow_the_paper_formulas():
    demos, A = _spiral_demos(400)
    target = np.zeros(2)
    X, V = stack(demos)
    region = np.array([[-6.0, -6.0], [6.0, 6.0]])
    starts = metrics.random_starts(region, 30, "Spiral", 1)
    exact = metrics.evaluate(LinearField(A, target), demos, target, region, starts, **HORIZONS)
    # the data follow the field: no velocity error, reproductions on the demonstrations
    assert exact["e_velo"] < 1e-4     # only the eps of Eq. 16 remains
    # (what remains is the gap between samples: min over the discrete x(l) of Eq. 17)
    assert exact["e_traj"] < 2e-3
    assert exact["reached"] == 1.0 and exact["reached_early"] == 1.0
    assert exact["left_region"] == 0.0
    # L_q is never violated by a contracting spiral (grad L^T v = 2 x^T A x < 0)
    assert exact["violation"] == 0.0 and exact["violation_fraction"] == 0.0
    # Eq. 16 by hand for a field at half the speed: cosine term 0, magnitude term 1/4
    slow = metrics.evaluate(LinearField(0.5 * A, target), demos, target, region, starts,
                            **HORIZONS)
    speed2 = np.sum(V * V, axis=1)
    keep = speed2 > 0
    by_hand = np.mean(np.sqrt(0.4 * 0.25 * speed2[keep] / (speed2[keep] + 1e-6)))
    np.testing.assert_allclose(slow["e_velo"], by_hand, rtol=1e-6)
    # a stretched candidate the spiral data violate in part: Eq. 11-12 by hand
    P = np.diag([1.0, 12.0])
    skew = metrics.evaluate(LinearField(A, target, P), demos, target, region, starts,
                            **HORIZONS)
    dot = np.einsum("ni,ni->n", 2.0 * X @ P, V)
    assert skew["violation_fraction"] == pytest.approx(np.mean(dot > 0))
    assert 0.1 < skew["violation_fraction"] < 0.9
    assert skew["violation"] > 0.0 and exact["violation"] == 0.0
    # an expanding field: nothing reaches x*
    grown = metrics.evaluate(LinearField(np.eye(2), target), demos, target, region, starts,
                             **HORIZONS)
    assert grown["reached"] == 0.0 and grown["reached_early"] == 0.0
    assert grown["left_region"] == 1.0
    assert grown["final_distance_max"] > 6.0

def test_seds_is_judged_with_its_quadratic_energy():
    demos, _ = _spiral_demos(40)
    target = np.zeros(2)
    model = fit_seds(demos, target=target, n_components=2, max_iter=30)
    X, V = stack(demos)
    region = np.array([[-6.0, -6.0], [6.0, 6.0]])
    starts = metrics.random_starts(region, 10, "Spiral", 0)
    out = metrics.evaluate(model, demos, target, region, starts, **HORIZONS)
    lq = LinearField(np.zeros((2, 2)), target)
    assert out["violation"] == pytest.approx(
        metrics.violation(lq.lyapunov_gradient, X, V, region))
    assert out["violation_fraction"] == pytest.approx(
        np.mean(np.einsum("ni,ni->n", 2.0 * X, V) > 0))
    assert out["reached"] == 1.0


def test_random_starts_are_shared_and_inside_omega():
    region = np.array([[-1.0, 2.0], [3.0, 5.0]])
    a = metrics.random_starts(region, 50, "Angle", 3)
    b = metrics.random_starts(region, 50, "Angle", 3)
    c = metrics.random_starts(region, 50, "Angle", 4)
    np.testing.assert_array_equal(a, b)  # the same seed, the same stream: exact
    assert not np.allclose(a, c)
    assert np.all((a >= region[0]) & (a <= region[1]))


def test_aggregate_means_over_shapes_then_seeds():
    records = []
    for seed in range(3):
        for shape, base in (("A", 1.0), ("B", 3.0)):
            records.append({"shape": shape, "method": "lq", "seed": seed, "ok": True,
                            "time": base + seed, "violation": 0.0, "violation_fraction": 0.0,
                            "e_velo": base, "e_traj": base * seed, "reached": 1.0,
                            "reached_early": 1.0, "left_region": 0.0})
    records.append({"shape": "A", "method": "lq", "seed": 9, "ok": False, "error": "X: y"})
    group = lasa_protocol.aggregate(records, ["A", "B"], "all run shapes (2)")
    entry = group["methods"]["lq"]
    assert entry["failed"] == 1 and entry["fits"] == 7
    # per seed means over the two shapes: e_traj = 2 * seed -> 0, 2, 4
    assert entry["e_traj"]["mean"] == pytest.approx(2.0)
    assert entry["e_traj"]["std"] == pytest.approx(np.std([0.0, 2.0, 4.0]))
    assert entry["time_per_fit"]["median"] == pytest.approx(np.median([1, 2, 3, 3, 4, 5]))
    assert entry["reached_all"]
    single = lasa_protocol.aggregate(records, ["B"], "B")["methods"]["lq"]
    assert single["e_traj"]["mean"] == pytest.approx(3.0)


def test_shape_list_and_arguments():
    shapes = lasa_protocol.single_pattern_shapes()
    assert len(shapes) == 26
    assert "Angle" in shapes and "JShape_2" in shapes
    assert not any(s.startswith("Multi_Models") for s in shapes)
    for bad, message in ((["--shapes", "NoSuchShape"], "unknown shape 'NoSuchShape'"),
                         (["--seeds", "0"], "--seeds must be >= 1, got 0")):
        run = _lasa_table(*bad)
        assert run.returncode == 2 and message in run.stderr


def _lasa_table(*args: str) -> subprocess.CompletedProcess:
    """``benchmarks/lasa_table.py args`` as a program, with this tree's package first."""
    env = {**os.environ, "PYTHONPATH": str(LASA_TABLE.parents[1]), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, str(LASA_TABLE), *args], capture_output=True,
                          text=True, timeout=120, env=env, check=False)


def test_report_is_rebuilt_from_the_json(tmp_path):
    runs = []
    for seed in range(2):
        for method in lasa_protocol.METHODS:
            runs.append({"shape": "Angle", "method": method, "seed": seed, "ok": True,
                         "time": 0.5, "violation": None if method == "elm" else 0.01,
                         "violation_fraction": None if method == "elm" else 0.02,
                         "e_velo": 0.3, "e_traj": 0.02 if method != "lelm" else 0.01,
                         "reached": 0.5 if method == "elm" else 1.0,
                         "reached_early": 1.0, "left_region": 0.0})
    payload = {"command": ["lasa_table.py", "--shapes", "Angle", "--jobs", "2"],
               "protocol": {}, "wall_seconds": 3.0, "shapes": ["Angle"], "seeds": [0, 1],
               "runs": runs}
    (tmp_path / "lasa_table.json").write_text(json.dumps(payload))
    run = _lasa_table("--report-only", "--out", str(tmp_path), "--shapes", "Angle")
    assert run.returncode == 0, run.stderr
    text = (tmp_path / "lasa_table.md").read_text()
    assert "--jobs 2" in text and "**A-shape**" in text and "Paper, Table I, A-shape" in text
    assert "| L_ELM | 0.50 ± 0.00 |" in text
    assert "PASS: the unconstrained ELM does NOT reach the target" in text
    assert "PASS: L_ELM reaches the target from 100 %" in text
