"""How low the violation M can go on each LASA shape, next to what L_ELM reaches.

For each shape (all 7 demonstrations, every sample, x* the mean end point, Omega the library
default): the lower bound of :func:`stable_ds_ros.learning.violation_bound.violation_lower_bound`
on M for every candidate that meets (d) of Eq. 14 at the data and whose gradient direction
turns by at most 10, 30 or 60 degrees within any 1 mm cell; then the L_ELM of Alg. 2 (library
defaults, seed 0): its M and how far its gradient direction actually turns within 1 mm cells
(99th percentile and largest half-spread, cells more than 2 mm from x*).

    MPLBACKEND=Agg .venv/bin/python benchmarks/violation_bound.py [--shapes ...] [--all]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from results_log import machine_line, publish
from stable_ds_ros.learning import fit_lyapunov
from stable_ds_ros.learning.demonstration import stack
from stable_ds_ros.learning.lasa import REPORT_SHAPES, lasa_shapes, load_lasa
from stable_ds_ros.learning.metrics import violation
from stable_ds_ros.learning.region import default_region
from stable_ds_ros.learning.violation_bound import violation_lower_bound

CELL = 1.0  # mm
TURNS = (10.0, 30.0, 60.0)


def gradient_turn(gradient, X, target, region, cell: float, near: float) -> np.ndarray:
    """Half-spread (degrees) of the gradient directions within each cell, unit-box
    coordinates, for the cells whose samples all lie more than ``near`` from x*."""
    G = gradient(X) * (region[1] - region[0]) / 2.0
    angle = np.degrees(np.arctan2(G[:, 1], G[:, 0]))
    keys = np.floor((X - target) / cell).astype(np.int64)
    _, cells = np.unique(keys, axis=0, return_inverse=True)
    cells = cells.ravel()
    distance = np.linalg.norm(X - target, axis=1)
    turns = []
    for c in np.unique(cells):
        members = cells == c
        if members.sum() < 2 or distance[members].min() <= near:
            continue
        a = angle[members]
        spread = (a[:, None] - a[None, :] + 180.0) % 360.0 - 180.0
        turns.append(0.5 * float(np.abs(spread).max()))
    return np.array(turns)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="+", default=list(REPORT_SHAPES))
    parser.add_argument("--all", action="store_true",
                        help="the 26 single-pattern shapes of the LASA table")
    args = parser.parse_args()
    shapes = ([s for s in lasa_shapes() if not s.startswith("Multi_Models")] if args.all
              else args.shapes)
    t0 = time.perf_counter()
    lines = ["| shape | " + " | ".join(f"bound, turn <= {t:g} deg" for t in TURNS)
             + " | L_ELM M | L_ELM turn p99 / max [deg] |",
             "|---|" + "---|" * (len(TURNS) + 2)]
    rows = []
    for shape in shapes:
        demos = load_lasa(shape)
        X, V = stack(demos)
        target = np.mean([d.positions[-1] for d in demos], axis=0)
        region = default_region(X, target, 0.1)
        bounds = [violation_lower_bound(X, V, target, region, CELL, t) for t in TURNS]
        cand = fit_lyapunov(demos, target, kind="elm", seed=0, region=region)
        M = violation(cand.gradient, X, V, region)
        turns = gradient_turn(cand.gradient, X, target, region, CELL, near=2.0)
        rows.append((bounds, M))
        lines.append(f"| {shape} | " + " | ".join(f"{b:.1e}" for b in bounds)
                     + f" | {M:.1e} | {np.percentile(turns, 99):.1f} / {turns.max():.1f} |")
        print(lines[-1], flush=True)
    if len(rows) > 1:
        mean_bounds = np.mean([r[0] for r in rows], axis=0)
        lines.append("| mean | " + " | ".join(f"{b:.1e}" for b in mean_bounds)
                     + f" | {np.mean([r[1] for r in rows]):.1e} | |")
    table = ("Lower bound on M (cells of 1 mm) and L_ELM seed 0, all samples of all 7 "
             f"demonstrations; {machine_line()}, {time.perf_counter() - t0:.0f} s\n"
             + "\n".join(lines))
    publish("violation_bound", table)


if __name__ == "__main__":
    main()
