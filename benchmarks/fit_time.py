"""Fit time and quality of the learning library on the four report shapes.

For each of Angle, JShape_2, Sharpc, Sshape (all 7 demonstrations, R = 100, eps_RR = 1e-8,
N_C = 1e5) and each method (unconstrained ELM, L_q, L_P, L_ELM): fit time of both stages, M,
E_velo, E_traj, the share of L-dot < 0 on 1e5 fresh points of the sampling region, and the
share of 100 random starts in Omega that end within 1 % of the data range from x*. Prints a
markdown table and writes it to benchmarks/results/fit_time.md.

    MPLBACKEND=Agg .venv/bin/python benchmarks/fit_time.py [--seed 0] [--repeat 3] [--shapes ...]
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from stable_ds_ros.learning import LearnerConfig, fit_elm, learn
from stable_ds_ros.learning.demonstration import mean_duration
from stable_ds_ros.learning.lasa import REPORT_SHAPES, load_lasa
from stable_ds_ros.learning.lyapunov import CANDIDATES
from stable_ds_ros.learning.metrics import convergence, e_traj, e_velo
from stable_ds_ros.learning.region import sample_region, sampling_box, unit_distance

METHODS = ("none", *CANDIDATES)
LABEL = {"none": "ELM (unconstrained)", "quadratic": "L_q", "matrix": "L_P", "elm": "L_ELM"}


def evaluate(shape: str, method: str, seed: int, config: LearnerConfig, repeat: int) -> dict:
    demos = load_lasa(shape)
    times = []
    for _ in range(repeat):  # the same seed: the same model each time, only the clock varies
        t0 = time.perf_counter()
        model = fit_elm(demos, config, seed) if method == "none" else learn(
            demos, candidate=method, config=config, seed=seed)
        times.append(time.perf_counter() - t0)
    seconds = statistics.median(times)
    row = {"shape": shape, "method": method, "seconds": seconds,
           "E_velo": e_velo(model.velocity, demos), "E_traj": e_traj(model.velocity, demos)}
    rng = np.random.default_rng(1000 + seed)
    if model.candidate is not None:
        box = sampling_box(model.candidate, model.region, config.sampling_margin)
        U = sample_region(box, 100_000, rng)
        U = U[unit_distance(U, model.target, model.region) > config.exclude_radius]
        row["ldot_negative"] = float(np.mean(model.lyapunov_derivative(U) < 0))
        row["M"] = model.report.violation
        row["constraints"] = (model.report.lyapunov.get("constraint_samples", 0)
                              + model.report.constraint_samples)
    starts = sample_region(model.region, 100, rng)
    data_range = np.ptp(np.vstack([d.positions for d in demos]), axis=0).max()
    with np.errstate(all="ignore"):
        dist = convergence(model.velocity, starts, model.target, 50 * mean_duration(demos),
                           model.region)
    row["reached"] = float(np.mean(dist < 0.01 * data_range))
    return row


def fmt(row: dict, key: str, spec: str) -> str:
    return format(row[key], spec) if key in row else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--shapes", nargs="+", default=list(REPORT_SHAPES))
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--repeat", type=int, default=3,
                        help="fits per shape and method; the time is their median")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "fit_time.md"))
    args = parser.parse_args()
    config = LearnerConfig()
    rows = []
    for shape in args.shapes:
        for method in args.methods:
            rows.append(evaluate(shape, method, args.seed, config, args.repeat))
            r = rows[-1]
            print(f"{shape:9s} {LABEL[method]:20s} {r['seconds']:6.2f} s  E_traj {r['E_traj']:.4f}",
                  flush=True)
    lines = ["| shape | method | time [s] | M | E_velo | E_traj | L-dot<0 on 1e5 fresh | "
             "constraints | starts reaching x* |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['shape']} | {LABEL[r['method']]} | {r['seconds']:.2f} | "
                     f"{fmt(r, 'M', '.5f')} | {r['E_velo']:.4f} | {r['E_traj']:.4f} | "
                     f"{fmt(r, 'ldot_negative', '.5f')} | {fmt(r, 'constraints', 'd')} | "
                     f"{r['reached']:.2f} |")
    elm_times = [r["seconds"] for r in rows if r["method"] == "elm"]
    summary = (f"L_ELM fit time (both stages), median over {len(elm_times)} shapes: "
               f"{statistics.median(elm_times):.2f} s" if elm_times else "")
    load = os.getloadavg()[0]
    header = (f"# Fit time and quality, seed {args.seed}\n\n"
              f"`MPLBACKEND=Agg .venv/bin/python benchmarks/fit_time.py --seed {args.seed} "
              f"--repeat {args.repeat}` (time: median of the {args.repeat} fits) on "
              f"{platform.machine()}, {os.cpu_count()} cores, load average {load:.1f} at the end, "
              f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. Defaults of LearnerConfig "
              f"(R = 100, eps_RR = 1e-8, N_C = 1e5, p = {config.satisfaction}), all 7 "
              "demonstrations of each shape.\n\n")
    text = header + "\n".join(lines) + "\n\n" + summary + "\n"
    print("\n" + text)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
