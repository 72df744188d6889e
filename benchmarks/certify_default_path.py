"""The learner's default path on the 26 LASA shapes: learn + certify + repair, each proof checked.

For each single-pattern shape (all 7 demonstrations, every sample, target x* = 0) it calls
``certify_and_repair(demos, candidate="elm", seed=SEED, target=np.zeros(2), max_seconds=60)``,
times it, and checks every proven certificate against 2e5 uniform points of its region (outside
the residual ball): no point may have L-dot >= 0 or L <= 0. Prints a table and writes it to
``benchmarks/results/certify_default_path.md``.

    MPLBACKEND=Agg .venv/bin/python benchmarks/certify_default_path.py [--seed 0]
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np
from machine import print_report, report
from results_log import RESULTS

from stable_ds_ros.learning.lasa import lasa_shapes, load_lasa
from stable_ds_ros.learning.region import unit_distance
from stable_ds_ros.learning.repair import certify_and_repair

DENSE = 200_000


def check(model, cert, rng) -> tuple[int, int]:
    """Points of ``DENSE`` uniform ones in the certificate's region with L-dot >= 0, L <= 0."""
    lo, hi = cert.region
    U = lo + (hi - lo) * rng.random((DENSE, lo.shape[0]))
    U = U[unit_distance(U, model.target, cert.region) > max(cert.residual_radius, 1e-9)]
    return (int(np.count_nonzero(model.lyapunov_derivative(U) >= 0)),
            int(np.count_nonzero(model.lyapunov(U) <= 0)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(RESULTS / "certify_default_path.md"))
    args = parser.parse_args()
    machine = print_report()
    lines = ["| shape | certificate | seconds | repair rounds | L-dot >= 0 | L <= 0 |",
             "|---|---|---:|---:|---:|---:|"]
    rows = []
    for shape in (s for s in lasa_shapes() if not s.startswith("Multi_Models")):
        demos = load_lasa(shape)
        t0 = time.perf_counter()
        model, cert = certify_and_repair(demos, candidate="elm", seed=args.seed,
                                         target=np.zeros(2), max_seconds=60)
        seconds = time.perf_counter() - t0
        bad = check(model, cert, np.random.default_rng(7)) if cert.proven else (-1, -1)
        rows.append((cert.proven, seconds, bad))
        lines.append(f"| {shape} | {cert.status} | {seconds:.2f} | {model.report.repair_rounds} "
                     f"| {bad[0]} | {bad[1]} |")
        print(lines[-1], flush=True)
    times = [r[1] for r in rows]
    summary = (f"seed {args.seed}: {sum(r[0] for r in rows)}/{len(rows)} proven; learn + certify "
               f"+ repair median {statistics.median(times):.2f} s, max {max(times):.2f} s; "
               f"proofs contradicted by the {DENSE} dense points: "
               f"{sum(r[2][0] > 0 or r[2][1] > 0 for r in rows)}")
    text = (f"# Learn + certify + repair, 26 LASA shapes, seed {args.seed}\n\n"
            f"`MPLBACKEND=Agg .venv/bin/python benchmarks/certify_default_path.py --seed "
            f"{args.seed}`, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the "
            f"end, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.\n\n"
            f"```\n{report(machine)}\n```\n\n"
            + "\n".join(lines) + f"\n\n{summary}\n")
    print(summary)
    Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
