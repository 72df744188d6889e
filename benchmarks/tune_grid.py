#!/usr/bin/env python3
"""How much each grid entry of ``tune()`` and the draw matter: E_traj per shape, entry and seed.

For each shape (default: the 26 single-pattern LASA shapes; all 7 demonstrations, every
sample, x* the origin) and each candidate entry (overrides of ``LearnerConfig``): L_ELM fitted
on all demonstrations with seeds ``0 .. draws-1``, E_traj (Eq. 17) on all of them. Prints and
writes ``benchmarks/results/tune_grid.md`` (median and best draw per shape and entry, mean over
shapes) and the raw values to ``tune_grid.json``. This is the measurement behind
``tune.DEFAULT_GRID`` (docs/learning.md "Tuning").

    MPLBACKEND=Agg .venv/bin/python benchmarks/tune_grid.py --jobs 2 [--draws 10]
        [--shapes Khamesh Angle] [--report-only]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import machine  # noqa: E402
import numpy as np  # noqa: E402
from results_log import RESULTS  # noqa: E402

from stable_ds_ros.learning import LearnerConfig, learn  # noqa: E402
from stable_ds_ros.learning.lasa import lasa_shapes, load_lasa  # noqa: E402
from stable_ds_ros.learning.metrics import e_traj  # noqa: E402
from stable_ds_ros.learning.qp import ConstraintError  # noqa: E402
from stable_ds_ros.learning.tune_tasks import candidate_config  # noqa: E402

#: The entries measured: the default grid's and the ones it left out.
ENTRIES = {"defaults": {}, "lir6": {"lyapunov_input_range": 6.0}, "ridge1e-6": {"ridge": 1e-6},
           "wb2": {"weight_range": 2.0, "bias_range": 2.0},
           "wb5": {"weight_range": 5.0, "bias_range": 5.0}, "R200": {"n_hidden": 200},
           "ridge1e-7": {"ridge": 1e-7}, "lir2": {"lyapunov_input_range": 2.0}}


def run_shape(task: tuple[str, int]) -> tuple[str, dict]:
    """E_traj of every entry and draw on one shape (inf where the fit failed)."""
    shape, draws = task
    demos = load_lasa(shape)
    values = {}
    for name, overrides in ENTRIES.items():
        config = candidate_config(LearnerConfig(), overrides)
        row = []
        for seed in range(draws):
            try:
                model = learn(demos, target=np.zeros(2), config=config, seed=seed)
            except ConstraintError:
                row.append(float("inf"))
                continue
            with np.errstate(all="ignore"):
                row.append(float(e_traj(model.velocity, demos)))
        values[name] = row
    return shape, values


def report(results: dict, command: str) -> str:
    names = list(ENTRIES)
    lines = ["# E_traj per grid entry and draw (L_ELM, all samples, x* = origin)", "",
             f"Command: `{command}`. Each cell: median over the draws (seeds 0 .. n-1) / best "
             "draw. Entries: " + "; ".join(f"{k} = {v or 'LearnerConfig()'}"
                                            for k, v in ENTRIES.items()) + ".", "",
             "| shape | seed 0 defaults | " + " | ".join(names) + " |",
             "|---|---|" + "---|" * len(names)]
    for shape in sorted(results):
        row = results[shape]
        lines.append(f"| {shape} | {row['defaults'][0]:.4f} | " + " | ".join(
            f"{np.median(row[n]):.4f} / {np.min(row[n]):.4f}" for n in names) + " |")
    lines.append("| **mean** | " + f"{np.mean([r['defaults'][0] for r in results.values()]):.4f}"
                 + " | " + " | ".join(
                     f"{np.mean([np.median(r[n]) for r in results.values()]):.4f} / "
                     f"{np.mean([np.min(r[n]) for r in results.values()]):.4f}" for n in names)
                 + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="+", default=None)
    parser.add_argument("--draws", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", default=str(RESULTS))
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args()
    facts = machine.print_report()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "tune_grid.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    if not args.report_only:
        shapes = args.shapes or [s for s in lasa_shapes() if not s.startswith("Multi")]
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            for shape, values in pool.imap_unordered(run_shape,
                                                     [(s, args.draws) for s in shapes]):
                results[shape] = values
                print(shape, {k: round(float(np.median(v)), 4) for k, v in values.items()},
                      flush=True)
                path.write_text(json.dumps(results, indent=1) + "\n")
    text = report(results, "benchmarks/tune_grid.py " + " ".join(sys.argv[1:]))
    text += "\n\n```\n" + machine.report(facts) + "\n```"
    print(text)
    (out / "tune_grid.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
