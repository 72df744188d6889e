"""Fit time and quality of the learning library on the 26 LASA shapes.

For each shape (default: the 26 single-pattern shapes, ``--shapes all``; all 7 demonstrations,
every ``--subsample``-th sample (default all; Table I: 10), R = 100, eps_RR = 1e-8,
N_C = 1e5) and each method (unconstrained ELM, L_q, L_P, L_ELM): fit time of both stages, M,
E_velo, E_traj, the share of L-dot < 0 on 1e5 fresh points of the sampling region, and the
share of 100 random starts in Omega that end within 1 % of the data range from x*. Prints a
markdown table and writes it to benchmarks/results/fit_time.md, the rows to fit_time.json.
``--compare OLD.json`` puts the L_ELM figures of an earlier run (e.g. of the previous commit,
run with ``PYTHONPATH=<its checkout>``) next to the new ones.

    MPLBACKEND=Agg .venv/bin/python benchmarks/fit_time.py [--seed 0] [--repeat 3] [--shapes ...]
        [--methods elm] [--subsample 1] [--compare OLD.json] [--json OUT.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from machine import print_report, report
from results_log import RESULTS

from stable_ds_ros.learning import LearnerConfig, fit_elm, learn
from stable_ds_ros.learning.demonstration import mean_duration
from stable_ds_ros.learning.lasa import lasa_shapes, load_lasa
from stable_ds_ros.learning.lyapunov import CANDIDATES
from stable_ds_ros.learning.metrics import convergence, e_traj, e_velo
from stable_ds_ros.learning.region import sample_region, sampling_box, unit_distance

METHODS = ("none", *CANDIDATES)
LABEL = {"none": "ELM (unconstrained)", "quadratic": "L_q", "matrix": "L_P", "elm": "L_ELM"}


def evaluate(shape: str, method: str, seed: int, config: LearnerConfig, repeat: int,
             subsample: int = 1) -> dict:
    demos = load_lasa(shape, subsample=subsample)
    times, cpu = [], []
    for _ in range(repeat):  # the same seed: the same model each time, only the clock varies
        t0, c0 = time.perf_counter(), time.process_time()
        model = fit_elm(demos, config, seed) if method == "none" else learn(
            demos, candidate=method, config=config, seed=seed)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    seconds = statistics.median(times)
    # CPU time of this process: on a loaded shared machine closer to the quiet wall time
    # than the wall time itself (run with OMP_NUM_THREADS=1 so that both mean one core)
    row = {"shape": shape, "method": method, "seconds": seconds,
           "cpu_seconds": statistics.median(cpu),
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
        row["iterations"] = (model.report.lyapunov.get("iterations", 0)
                             + model.report.iterations)
    starts = sample_region(model.region, 100, rng)
    data_range = np.ptp(np.vstack([d.positions for d in demos]), axis=0).max()
    with np.errstate(all="ignore"):
        dist = convergence(model.velocity, starts, model.target, 50 * mean_duration(demos),
                           model.region)
    row["reached"] = float(np.mean(dist < 0.01 * data_range))
    return row


def fmt(row: dict, key: str, spec: str) -> str:
    return format(row[key], spec) if key in row else "-"


def all_shapes() -> list[str]:
    """The 26 single-pattern LASA shapes (``Multi_Models_*`` mix several motions)."""
    return [s for s in lasa_shapes() if not s.startswith("Multi_Models")]


def comparison(rows: list[dict], old: list[dict]) -> str:
    """L_ELM per shape, old and new side by side, with medians and means."""
    old = {r["shape"]: r for r in old if r["method"] == "elm"}
    new = [r for r in rows if r["method"] == "elm" and r["shape"] in old]
    if not new:
        return ""
    lines = ["| shape | time old [s] | time new [s] | CPU old [s] | CPU new [s] | "
             "iterations old / new | M old | M new | "
             "E_traj old | E_traj new | L-dot<0 old / new | reach old / new |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in new:
        o = old[r["shape"]]
        lines.append(f"| {r['shape']} | {o['seconds']:.3f} | {r['seconds']:.3f} | "
                     f"{o['cpu_seconds']:.3f} | {r['cpu_seconds']:.3f} | "
                     f"{o.get('iterations', '-')} / {r.get('iterations', '-')} | "
                     f"{o['M']:.5f} | {r['M']:.5f} | {o['E_traj']:.4f} | {r['E_traj']:.4f} | "
                     f"{o['ldot_negative']:.5f} / {r['ldot_negative']:.5f} | "
                     f"{o['reached']:.2f} / {r['reached']:.2f} |")

    def agg(f, key, group):
        return f([g[key] for g in group])
    olds = [old[r["shape"]] for r in new]
    lines.append(f"| **median / mean** | {agg(statistics.median, 'seconds', olds):.3f} | "
                 f"{agg(statistics.median, 'seconds', new):.3f} | "
                 f"{agg(statistics.median, 'cpu_seconds', olds):.3f} | "
                 f"{agg(statistics.median, 'cpu_seconds', new):.3f} | | "
                 f"{agg(statistics.mean, 'M', olds):.5f} | {agg(statistics.mean, 'M', new):.5f} | "
                 f"{agg(statistics.mean, 'E_traj', olds):.4f} | "
                 f"{agg(statistics.mean, 'E_traj', new):.4f} | "
                 f"{agg(min, 'ldot_negative', olds):.5f} / {agg(min, 'ldot_negative', new):.5f} "
                 f"(least) | {agg(min, 'reached', olds):.2f} / {agg(min, 'reached', new):.2f} "
                 "(least) |")
    return (f"## L_ELM, old and new, {len(new)} shapes\n\nTime: median of the repeats per "
            "shape; last row: median time, mean M and E_traj, least L-dot share and reach.\n\n"
            + "\n".join(lines) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--shapes", nargs="+", default=["all"],
                        help="shape names, or 'all' for the 26 single-pattern shapes")
    parser.add_argument("--subsample", type=int, default=1,
                        help="keep every n-th of the 1000 samples of each demonstration "
                             "(Table I: 10)")
    parser.add_argument("--compare", help="fit_time.json of an earlier run to put side by side")
    parser.add_argument("--json", default=str(RESULTS / "fit_time.json"))
    parser.add_argument("--from-json", help="report the rows of an earlier run instead of fitting")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--repeat", type=int, default=3,
                        help="fits per shape and method; the time is their median")
    parser.add_argument("--out", default=str(RESULTS / "fit_time.md"))
    args = parser.parse_args()
    machine = print_report()
    config = LearnerConfig()
    shapes = all_shapes() if args.shapes == ["all"] else args.shapes
    rows = json.loads(Path(args.from_json).read_text()) if args.from_json else []
    for shape in shapes if not args.from_json else []:
        for method in args.methods:
            rows.append(evaluate(shape, method, args.seed, config, args.repeat, args.subsample))
            rows[-1]["load"] = os.getloadavg()[0]
            r = rows[-1]
            print(f"{shape:9s} {LABEL[method]:20s} {r['seconds']:6.3f} s (CPU "
                  f"{r['cpu_seconds']:.3f} s)  E_traj {r['E_traj']:.4f}  load "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
    lines = ["| shape | method | time [s] | M | E_velo | E_traj | L-dot<0 on 1e5 fresh | "
             "constraints | starts reaching x* |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['shape']} | {LABEL[r['method']]} | {r['seconds']:.2f} | "
                     f"{fmt(r, 'M', '.5f')} | {r['E_velo']:.4f} | {r['E_traj']:.4f} | "
                     f"{fmt(r, 'ldot_negative', '.5f')} | {fmt(r, 'constraints', 'd')} | "
                     f"{r['reached']:.2f} |")
    elm_times = [r["seconds"] for r in rows if r["method"] == "elm"]
    elm_rows = [r for r in rows if r["method"] == "elm"]
    summary = (f"L_ELM fit time (both stages), median over {len(elm_times)} shapes: "
               f"{statistics.median(elm_times):.3f} s (CPU "
               f"{statistics.median(r['cpu_seconds'] for r in elm_rows):.3f} s); mean E_traj "
               f"{statistics.mean(r['E_traj'] for r in elm_rows):.4f}, mean M "
               f"{statistics.mean(r['M'] for r in elm_rows):.5f}, least L-dot<0 share "
               f"{min(r['ldot_negative'] for r in elm_rows):.5f}, least reach "
               f"{min(r['reached'] for r in elm_rows):.2f}" if elm_times else "")
    load = os.getloadavg()[0]
    loads = (f"load average {min(r['load'] for r in rows):.1f}-"
             f"{max(r['load'] for r in rows):.1f} during the fits, ")
    header = (f"# Fit time and quality, seed {args.seed}\n\n"
              f"`MPLBACKEND=Agg .venv/bin/python benchmarks/fit_time.py --seed {args.seed} "
              f"--repeat {args.repeat} --subsample {args.subsample} --methods "
              f"{' '.join(args.methods)}` (time: median of the {args.repeat} fits) on "
              f"{platform.machine()}, {os.cpu_count()} cores, {loads}{load:.1f} at the end, "
              f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. Defaults of LearnerConfig "
              f"(R = 100, eps_RR = 1e-8, N_C = 1e5, p = {config.satisfaction}), all 7 "
              f"demonstrations of each shape, every {args.subsample}-th sample.\n\n"
              f"```\n{report(machine)}\n```\n\n")
    text = header + "\n".join(lines) + "\n\n" + summary + "\n"
    if args.compare:
        text += "\n" + comparison(rows, json.loads(Path(args.compare).read_text()))
    if not args.from_json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1))
    print("\n" + text)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
