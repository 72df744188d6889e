"""What the range of L_ELM's random input layer does to M and to the fit time.

Alg. 2 alone (``fit_lyapunov(kind="elm")``) on the 26 single-pattern LASA shapes with the
benchmark's protocol (every 10th sample of all 7 demonstrations), seeds 0-2, for each
``LearnerConfig.lyapunov_input_range``: mean M over all fits, M per shape, median fit time,
failed fits. Prints a table and appends it to ``benchmarks/results/lyapunov_input_range.txt``.

    MPLBACKEND=Agg .venv/bin/python benchmarks/lyapunov_input_range.py [--ranges 3 6 10]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from results_log import machine_line, publish

from stable_ds_ros.learning import ConstraintError, LearnerConfig, fit_lyapunov
from stable_ds_ros.learning.demonstration import stack
from stable_ds_ros.learning.lasa import REPORT_SHAPES, lasa_shapes, load_lasa
from stable_ds_ros.learning.metrics import violation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ranges", nargs="+", type=float, default=[3.0, 6.0, 10.0])
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    shapes = [s for s in lasa_shapes() if not s.startswith("Multi_Models")]
    demos = {shape: load_lasa(shape, subsample=10) for shape in shapes}
    data = {shape: stack(demos[shape]) for shape in shapes}
    t0 = time.perf_counter()
    summary, per_shape = [], {}
    for value in args.ranges:
        config = LearnerConfig(lyapunov_input_range=value)
        Ms, seconds, failed = {}, [], 0
        for shape in shapes:
            X, V = data[shape]
            for seed in range(args.seeds):
                start = time.perf_counter()
                try:
                    cand = fit_lyapunov(demos[shape], kind="elm", config=config, seed=seed)
                except ConstraintError:
                    failed += 1
                    continue
                seconds.append(time.perf_counter() - start)
                Ms.setdefault(shape, []).append(violation(cand.gradient, X, V, cand.region))
        all_M = [m for values in Ms.values() for m in values]
        report = [np.mean(Ms[s]) for s in REPORT_SHAPES if s in Ms]
        summary.append(f"| {value:g} | {np.mean(all_M):.2e} | {np.mean(report):.2e} | "
                       f"{statistics.median(seconds):.2f} | {failed} |")
        per_shape[value] = {s: np.mean(v) for s, v in Ms.items()}
        print(summary[-1], flush=True)
    lines = ["| lyapunov_input_range | mean M, 26 shapes | mean M, Angle/JShape_2/Sharpc/Sshape "
             "| median Alg. 2 time [s] | failed fits |", "|---|---|---|---|---|", *summary, "",
             "| shape | " + " | ".join(f"M at {v:g}" for v in args.ranges) + " |",
             "|---|" + "---|" * len(args.ranges)]
    for shape in shapes:
        lines.append(f"| {shape} | " + " | ".join(
            f"{per_shape[v].get(shape, float('nan')):.1e}" for v in args.ranges) + " |")
    table = (f"Alg. 2 with lyapunov_input_range in {args.ranges}, seeds 0-{args.seeds - 1}, "
             f"26 LASA shapes, every 10th sample; {machine_line()}, "
             f"{time.perf_counter() - t0:.0f} s\n" + "\n".join(lines))
    publish("lyapunov_input_range", table)


if __name__ == "__main__":
    main()
