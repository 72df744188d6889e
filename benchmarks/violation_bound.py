"""How low the violation M can go on each LASA shape, next to what L_ELM reaches.

For each shape (all 7 demonstrations, every sample, x* the mean end point, Omega the library
default): the lower bound of :func:`stable_ds_ros.learning.violation_bound.violation_lower_bound`
on M for every candidate that meets (d) of Eq. 14 at the data and whose gradient directions
within each 1 mm cell lie within 10, 30 or 60 degrees of one direction, and the least such turn
that lets the bound drop below the target M of 1e-4; then the L_ELM of Alg. 2 (library defaults,
seed 0): its M, how far its gradient directions spread within 1 mm cells, the bound at that
turn, and whether it meets (d) at the samples of the cells that carry that bound (then the
bound applies to it).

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
from stable_ds_ros.learning.violation_bound import gradient_turn, violation_lower_bound

CELL = 1.0  # mm
TURNS = (10.0, 30.0, 60.0)
TARGET_M = 1e-4  # the M the project aims for
def turn_needed(X, V, target, region, level: float) -> float:
    """Least turn (degrees, to 0.5) at which the bound drops below ``level`` (it does not
    grow with the turn), by bisection."""
    low, high = 0.0, 180.0
    if violation_lower_bound(X, V, target, region, CELL, low).value < level:
        return 0.0
    while high - low > 0.5:
        middle = 0.5 * (low + high)
        if violation_lower_bound(X, V, target, region, CELL, middle).value < level:
            high = middle
        else:
            low = middle
    return high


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
             + f" | turn for a bound < {TARGET_M:g} | L_ELM M | L_ELM's turn | bound at it "
             "| L_ELM meets (d) in its cells |", "|---|" + "---|" * (len(TURNS) + 5)]
    rows = []
    for shape in shapes:
        demos = load_lasa(shape)
        X, V = stack(demos)
        target = np.mean([d.positions[-1] for d in demos], axis=0)
        region = default_region(X, 0.1)
        bounds = [violation_lower_bound(X, V, target, region, CELL, t).value for t in TURNS]
        needed = turn_needed(X, V, target, region, TARGET_M)
        cand = fit_lyapunov(demos, target, kind="elm", seed=0, region=region)
        M = violation(cand.gradient, X, V, region)
        turn = gradient_turn(cand.gradient, X, target, region, CELL, near=2.0)
        own = violation_lower_bound(X, V, target, region, CELL, turn)
        members = (np.concatenate([m for m, _ in own.cells]) if own.cells
                   else np.zeros(0, dtype=int))
        radial = np.einsum("ni,ni->n", cand.gradient(X[members]), X[members] - target)
        rows.append((bounds, M, own.value))
        lines.append(f"| {shape} | " + " | ".join(f"{b:.1e}" for b in bounds)
                     + f" | {needed:.1f} deg | {M:.1e} | {turn:.1f} deg | {own.value:.1e} | "
                     f"{int(np.count_nonzero(radial > 0))} of {members.size} samples |")
        print(lines[-1], flush=True)
    if len(rows) > 1:
        lines.append("| mean | " + " | ".join(f"{b:.1e}" for b in np.mean([r[0] for r in rows], 0))
                     + f" | | {np.mean([r[1] for r in rows]):.1e} | | "
                     f"{np.mean([r[2] for r in rows]):.1e} | |")
    table = (f"Lower bound on M (cells of {CELL:g} mm) and L_ELM seed 0, all samples of all 7 "
             f"demonstrations; L_ELM's turn: largest half-spread of its gradient directions "
             f"within a cell more than 2 mm from x*, over the bound's four grids; "
             f"{machine_line()}, {time.perf_counter() - t0:.0f} s\n" + "\n".join(lines))
    publish("violation_bound", table)


if __name__ == "__main__":
    main()
