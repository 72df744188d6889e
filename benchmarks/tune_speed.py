#!/usr/bin/env python3
"""tune() of another tree (the old one) against this tree's, back to back, per shape and seed.

For each (shape, seed): one process per tune (one BLAS thread per fit), the old tree's
``tune`` and this tree's alternately, on all 7 demonstrations with every sample and x* the
origin (the protocol of ``tune_lasa.py --subsample 1 --target zeros``). Prints and writes
``benchmarks/results/tune_speed.md``: seconds of each, the load average before each, whether
the CPU seconds of each (the process and its workers, imports included), whether the
validation ranking, the kept entries and the chosen (config, seed) are the same, and the
chosen draw's E_traj on all demonstrations of both.

    git archive <old commit> stable_ds_ros | tar -x -C /tmp/old
    .venv/bin/python benchmarks/tune_speed.py --old /tmp/old [--shapes Angle] [--seeds 0 1 2]
        [--workers 2]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
from pathlib import Path

from results_log import RESULTS, machine_summary

TREE = Path(__file__).resolve().parent.parent


def one(shape: str, seed: int, workers: int | None, small: bool = False) -> dict:
    """Tune one shape in this process (whichever ``stable_ds_ros`` is on the path); ``small``:
    the configuration of ``test/unit/test_tune.py`` instead (3 demonstrations, every 20th sample,
    30 neurons, 3000 candidates, its grid of 3, 2 seeds, keep 2, 3 draws)."""
    import time

    import numpy as np

    from stable_ds_ros.learning import LearnerConfig, tune
    from stable_ds_ros.learning.demonstration import stack
    from stable_ds_ros.learning.lasa import load_lasa
    from stable_ds_ros.learning.region import default_region

    demos = load_lasa(shape, n_demos=3 if small else None, subsample=20 if small else 1)
    region = default_region(stack(demos)[0], 0.1)
    kwargs = {} if workers is None else {"workers": workers}
    if small:
        kwargs.update(config=LearnerConfig(n_hidden=30, lyapunov_n_hidden=30,
                                           n_candidates=3000, satisfaction=0.999),
                      grid=[{}, {"ridge": 1e-6, "weight_range": 2.0, "bias_range": 2.0},
                            {"lyapunov_input_range": 6.0}], seeds=2, keep=2, draws=3)
    stages = []
    t0 = time.perf_counter()
    result = tune(demos, target=np.zeros(2), seed=seed, region=region, **kwargs,
                  progress=lambda line: stages.append(f"{time.perf_counter() - t0:.1f} {line}")
                  if not line.startswith(("tune: validation ", "tune: draw ")) or " done " in line
                  or "fits" in line else None)
    tuning = result.model.report.tuning
    ranking = sorted(range(len(result.entries)), key=lambda i: (result.entries[i].key, i))
    return {"seconds": result.seconds, "ranking": ranking, "kept": tuning["kept"],
            "overrides": tuning["overrides"], "seed": tuning["seed"],
            "fit_e_traj": tuning["fit_e_traj"], "certificate": tuning["certificate"],
            "scores": [e.score for e in result.entries], "stages": stages,
            "cpu_stages": tuning.get("cpu_seconds")}


def run(tree: Path, shape: str, seed: int, workers: int | None, small: bool = False) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    # This script again, in its --one mode, with the tree first on PYTHONPATH.
    task = json.dumps([shape, seed, workers, small])
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--one", task],
                         env=env, capture_output=True, text=True, check=True, cwd=tree)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    record = json.loads(out.stdout.strip().splitlines()[-1])
    record["load"] = load
    # CPU seconds of the process and its workers (imports included): the work, which a
    # loaded machine inflates far less than the wall-clock
    record["cpu"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return record


def main() -> None:
    if sys.argv[1:2] == ["--one"]:  # one tune, in the tree of PYTHONPATH (see run)
        print(json.dumps(one(*json.loads(sys.argv[2]))))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", required=True, help="a tree holding the old stable_ds_ros")
    parser.add_argument("--shapes", nargs="+", default=["Angle"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--workers", type=int, default=None,
                        help="this tree's tune(workers=...); default: its default")
    parser.add_argument("--small", action="store_true",
                        help="the configuration of test/unit/test_tune.py (see one())")
    parser.add_argument("--out", default=None,
                        help="default: results/tune_speed.md (tune_speed_small.md for --small)")
    args = parser.parse_args()
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                if line.startswith("model name")), "unknown CPU")
    lines = ["# tune(): old tree against this tree, back to back", "",
             f"Command: `benchmarks/tune_speed.py {' '.join(sys.argv[1:])}`; "
             + ("test/unit/test_tune.py's configuration" if args.small else "all samples")
             + f", x* the origin; {cpu}, {os.cpu_count()} cores shared with other jobs "
             "(1-minute load average before each tune in the table).", "",
             f"Machine (calibration run in this process before the tunes): {machine_summary()}",
             "",
             "| shape | seed | old [s] (load) | new [s] (load) | speed-up | CPU old [s] | "
             "CPU new [s] | same ranking | same kept | same choice | chosen | E_traj old | "
             "E_traj new | new CPU: validation / draws / certificate [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for shape in args.shapes:
        for seed in args.seeds:
            old = run(Path(args.old), shape, seed, None, args.small)
            new = run(TREE, shape, seed, args.workers, args.small)
            print(json.dumps({"shape": shape, "seed": seed, "old": old, "new": new}),
                  flush=True)
            same = (old["overrides"], old["seed"]) == (new["overrides"], new["seed"])
            chosen = ", ".join(f"{k}={v}" for k, v in new["overrides"].items()) or "defaults"
            lines.append(
                f"| {shape} | {seed} | {old['seconds']:.1f} ({old['load']:.1f}) | "
                f"{new['seconds']:.1f} ({new['load']:.1f}) | "
                f"{old['seconds'] / new['seconds']:.2f} | {old['cpu']:.1f} | {new['cpu']:.1f} | "
                f"{old['ranking'] == new['ranking']} | "
                f"{old['kept'] == new['kept']} | {same} | {chosen}; seed {new['seed']} | "
                f"{old['fit_e_traj']:.5f} | {new['fit_e_traj']:.5f} | "
                + (" / ".join(f"{v:.1f}" for v in new["cpu_stages"].values())
                   if new.get("cpu_stages") else "-") + " |")
    lines += ["", f"1-minute load average at the end: {os.getloadavg()[0]:.1f}"]
    text = "\n".join(lines) + "\n"
    print(text)
    out = args.out or RESULTS / ("tune_speed_small.md" if args.small else "tune_speed.md")
    Path(out).write_text(text)


if __name__ == "__main__":
    main()
