#!/usr/bin/env python3
"""tune() serially and on a dask cluster: seconds, the same config, the same field.

For each shape (default Khamesh; all 7 demonstrations, every sample, x* the origin):
``tune(demos, target=0, seed=seed, workers=1)`` in this process, then with
``client=Client(LocalCluster(n_workers=N))`` (or a running scheduler, ``--address``). Prints
and writes ``benchmarks/results/tune_dask.md``: seconds of both, whether ``repr(config)`` is
the same, the largest difference of the two fields on 1000 points of Omega, and E_traj.

    .venv/bin/python benchmarks/tune_dask.py [--shapes Khamesh] [--seed 0] [--workers 2]
        [--address tcp://SCHEDULER:8786]
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from machine import print_report, report
from results_log import RESULTS

from stable_ds_ros.learning import tune
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.metrics import e_traj


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="+", default=["Khamesh"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--address", default=None, help="a running scheduler instead")
    args = parser.parse_args()
    machine = print_report()
    from distributed import Client, LocalCluster  # the dask extra

    lines = ["# tune() serially and on dask", "",
             f"Command: `benchmarks/tune_dask.py {' '.join(sys.argv[1:])}`; all samples, x* the "
             f"origin, seed {args.seed}; cluster: "
             f"{args.address or f'LocalCluster(n_workers={args.workers})'}.", "",
             "```", report(machine), "```", "",
             "| shape | serial [s] | dask [s] | same config | max abs field difference | "
             "E_traj | fits |", "|---|---|---|---|---|---|---|"]
    cluster = None if args.address else LocalCluster(n_workers=args.workers,
                                                     dashboard_address=None)
    with Client(args.address or cluster) as client:
        for shape in args.shapes:
            demos = load_lasa(shape)
            t0 = time.perf_counter()
            serial = tune(demos, target=np.zeros(2), seed=args.seed, workers=1)
            t1 = time.perf_counter()
            dask = tune(demos, target=np.zeros(2), seed=args.seed, client=client)
            t2 = time.perf_counter()
            region = serial.model.region
            X = np.random.default_rng(0).uniform(region[0], region[1], size=(1000, 2))
            diff = float(np.max(np.abs(serial.model.velocity(X) - dask.model.velocity(X))))
            lines.append(f"| {shape} | {t1 - t0:.1f} | {t2 - t1:.1f} | "
                         f"{repr(serial.config) == repr(dask.config)} | {diff:.3g} | "
                         f"{e_traj(serial.model.velocity, demos):.4f} | "
                         f"{serial.model.report.tuning['fits']} |")
            print(lines[-1], flush=True)
    if cluster is not None:
        cluster.close()
    text = "\n".join(lines)
    print(text)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "tune_dask.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
