"""QP solvers side by side on the QP sequences of real fits (issue 16, section 1).

Records the least-distance programs ``min ||y - y0||^2 s.t. l <= A y <= u`` (unit-norm rows,
after the Cholesky / null-space transform of ``stable_ds_ros.learning.qp``) that Alg. 2 and
Alg. 1 solve during ``learn(..., candidate="elm")`` on a few LASA shapes (all 7
demonstrations, every 10-th sample, seed 0), then replays every sequence with each solver:

* ``dual``: our incremental dual active-set method (``learning/active_set.py``), rows added
  to the state of the previous solve, as the fit uses it;
* ``osqp``: ``SampledConstraintQP(solver="osqp")`` as the fit used it before (one workspace,
  ``update`` + warm start, polishing, the exact solve where polishing fails);
* ``daqp``: ``daqp.solve`` from scratch, warm-started with the previous active set;
* ``proxsuite``: ``proxsuite.proxqp.dense`` set up per solve, warm-started with the previous x;
* ``quadprog``: Goldfarb-Idnani from scratch;
* ``nnls``: the exact least-distance solve ``qp.least_distance`` (Lawson-Hanson NNLS).

For each solver: median and total time per solve, the largest constraint violation of its
solutions, and the largest objective gap and distance to the reference (``quadprog``'s or
``nnls``'s point, whichever is feasible with the lower objective, per QP). Prints a markdown
table and writes it to benchmarks/results/qp_solvers.md.

    .venv/bin/python benchmarks/qp_solvers.py [--shapes Angle BendedLine Khamesh Sshape]
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from machine import print_report, report
from results_log import RESULTS

from stable_ds_ros.learning import learn
from stable_ds_ros.learning import qp as qpmod
from stable_ds_ros.learning.lasa import load_lasa

SHAPES = ("Angle", "BendedLine", "Khamesh", "Sshape")


def record(shapes) -> list[dict]:
    """QP sequences of real fits: one dict per (shape, stage) with ``y0`` and the growing rows
    (``rows``, ``lower``, ``upper`` of the last solve; solve ``i`` used the first ``sizes[i]``)."""
    sequences: dict[int, dict] = {}
    original = qpmod.SampledConstraintQP.solve

    def solve(self, iteration=None):
        if self.n_constraints:
            seq = sequences.setdefault(id(self), {"name": self.name, "y0": self._y0.copy(),
                                                  "sizes": []})
            seq["rows"], seq["lower"], seq["upper"] = self._rows, self._lower, self._upper
            seq["sizes"].append(self.n_constraints)
        return original(self, iteration)

    qpmod.SampledConstraintQP.solve = solve
    out = []
    try:
        for shape in shapes:
            sequences.clear()
            learn(load_lasa(shape, subsample=10), seed=0)
            for seq in sequences.values():
                seq["shape"] = shape
                out.append(dict(seq))
    finally:
        qpmod.SampledConstraintQP.solve = original
    return out


def _one_sided(rows, lower, upper):
    low, up = np.isfinite(lower), np.isfinite(upper)
    return np.vstack([rows[low], -rows[up]]), np.r_[lower[low], -upper[up]]


def run_incremental(seq, solver):
    """``SampledConstraintQP`` on the identity Hessian, rows added as the fit added them."""
    n = seq["y0"].shape[0]
    qp = qpmod.SampledConstraintQP(np.eye(n), seq["y0"], 0.0, np.zeros((0, n)), eps=1e-4,
                                   solver=solver)
    times, points, done = [], [], 0
    for size in seq["sizes"]:
        t0 = time.perf_counter()
        qp.add(seq["rows"][done:size], seq["lower"][done:size], seq["upper"][done:size])
        points.append(qp.solve())
        times.append(time.perf_counter() - t0)
        done = size
    return times, points


def run_daqp(seq):
    import daqp

    n = seq["y0"].shape[0]
    H = np.eye(n)
    f = -seq["y0"]
    times, points, sense = [], [], np.zeros(0, dtype=np.int32)
    for size in seq["sizes"]:
        t0 = time.perf_counter()
        A = np.ascontiguousarray(seq["rows"][:size])
        lo = np.where(np.isfinite(seq["lower"][:size]), seq["lower"][:size], -1e30)
        up = np.where(np.isfinite(seq["upper"][:size]), seq["upper"][:size], 1e30)
        s = np.zeros(size, dtype=np.int32)
        s[:sense.shape[0]] = sense
        x, _, flag, info = daqp.solve(H, f, A, up, lo, s, primal_tol=qpmod.DAQP_PRIMAL_TOL)
        times.append(time.perf_counter() - t0)
        lam = np.asarray(info["lam"]) if isinstance(info, dict) and "lam" in info else None
        sense = (np.abs(lam) > 0).astype(np.int32) if lam is not None else s
        points.append(np.asarray(x) if flag >= 1 else None)
    return times, points


def run_proxsuite(seq):
    from proxsuite import proxqp

    n = seq["y0"].shape[0]
    times, points, x = [], [], None
    for size in seq["sizes"]:
        t0 = time.perf_counter()
        qp = proxqp.dense.QP(n, 0, size)
        qp.settings.eps_abs = 1e-9
        qp.settings.verbose = False
        qp.settings.initial_guess = (proxqp.InitialGuess.WARM_START if x is not None
                                     else proxqp.InitialGuess.NO_INITIAL_GUESS)
        lo = np.where(np.isfinite(seq["lower"][:size]), seq["lower"][:size], -1e30)
        up = np.where(np.isfinite(seq["upper"][:size]), seq["upper"][:size], 1e30)
        qp.init(np.eye(n), -seq["y0"], None, None, seq["rows"][:size], lo, up)
        if x is not None:
            qp.solve(x, None, None)
        else:
            qp.solve()
        x = np.array(qp.results.x)
        times.append(time.perf_counter() - t0)
        points.append(x)
    return times, points


def run_quadprog(seq):
    import quadprog

    n = seq["y0"].shape[0]
    times, points = [], []
    for size in seq["sizes"]:
        t0 = time.perf_counter()
        G, h = _one_sided(seq["rows"][:size], seq["lower"][:size], seq["upper"][:size])
        try:
            x = quadprog.solve_qp(np.eye(n), seq["y0"], G.T.copy(), h, 0)[0]
        except ValueError:
            x = None
        times.append(time.perf_counter() - t0)
        points.append(x)
    return times, points


def run_nnls(seq):
    times, points = [], []
    for size in seq["sizes"]:
        t0 = time.perf_counter()
        points.append(qpmod.least_distance(seq["y0"], seq["rows"][:size], seq["lower"][:size],
                                           seq["upper"][:size]))
        times.append(time.perf_counter() - t0)
    return times, points


RUNNERS = {"dual": lambda s: run_incremental(s, "dual"),
           "osqp": lambda s: run_incremental(s, "osqp"),
           "daqp": run_daqp, "proxsuite": run_proxsuite, "quadprog": run_quadprog,
           "nnls": run_nnls}


def violation(seq, size, y):
    a = seq["rows"][:size] @ y
    return float(max(np.max(seq["lower"][:size] - a), np.max(a - seq["upper"][:size]), 0.0))


def objective(seq, y):
    return 0.5 * float(np.sum((y - seq["y0"]) ** 2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="+", default=list(SHAPES))
    parser.add_argument("--solvers", nargs="+", default=list(RUNNERS), choices=list(RUNNERS))
    parser.add_argument("--out", default=str(RESULTS / "qp_solvers.md"))
    args = parser.parse_args()
    machine = print_report()
    sequences = record(args.shapes)
    results = {name: [RUNNERS[name](seq) for seq in sequences] for name in args.solvers}
    # reference per QP: the feasible point (violation <= 1e-7) with the lowest objective among
    # the two exact methods (quadprog, nnls)
    refs = []
    for i, seq in enumerate(sequences):
        ref = []
        for j, size in enumerate(seq["sizes"]):
            cands = [results[r][i][1][j] for r in ("quadprog", "nnls") if r in results]
            cands = [y for y in cands if y is not None and violation(seq, size, y) <= 1e-7]
            ref.append(min(cands, key=lambda y: objective(seq, y)) if cands else None)
        refs.append(ref)
    n_qp = sum(len(s["sizes"]) for s in sequences)
    lines = ["| solver | median per solve [ms] | total [ms] | max violation | "
             "max objective gap (rel.) | max distance to reference | "
             "farther than 1e-8 | failed |",
             "|---|---|---|---|---|---|---|---|"]
    for name in args.solvers:
        times, viol, gap, dist, failed, off = [], 0.0, 0.0, 0.0, 0, 0
        for i, seq in enumerate(sequences):
            t, pts = results[name][i]
            times += t
            for j, (size, y) in enumerate(zip(seq["sizes"], pts)):
                if y is None:
                    failed += 1
                    continue
                viol = max(viol, violation(seq, size, y))
                if refs[i][j] is not None:
                    f_ref = objective(seq, refs[i][j])
                    gap = max(gap, (objective(seq, y) - f_ref) / max(1.0, f_ref))
                    dist = max(dist, float(np.linalg.norm(y - refs[i][j])))
                    off += int(np.linalg.norm(y - refs[i][j]) > 1e-8)
        lines.append(f"| {name} | {1e3 * statistics.median(times):.3f} | "
                     f"{1e3 * sum(times):.1f} | {viol:.1e} | {gap:.1e} | {dist:.1e} | {off} | "
                     f"{failed} |")
    sizes = ", ".join(f"{s['shape']} {s['name'].split(' ')[0]} {len(s['sizes'])} QPs "
                      f"(n = {s['y0'].shape[0]}, up to {s['sizes'][-1]} rows)" for s in sequences)
    text = (f"# QP solvers on the QP sequences of real fits\n\n"
            f"`.venv/bin/python benchmarks/qp_solvers.py --shapes {' '.join(args.shapes)}` on "
            f"{platform.machine()}, {os.cpu_count()} cores, load average "
            f"{os.getloadavg()[0]:.1f} at the end, "
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. {n_qp} QPs: {sizes}.\n\n"
            "Time per solve includes adding the new rows (incremental solvers) or setting the "
            "problem up (the others). Violation: largest `l - a^T y` or `a^T y - u` over the "
            "unit-norm rows. Objective gap: `(f(y) - f(ref)) / max(1, f(ref))`, `f = ||y - y0||^2"
            " / 2`, reference the feasible exact solution (quadprog or NNLS) with the lower "
            f"objective.\n\n```\n{report(machine)}\n```\n\n" + "\n".join(lines) + "\n")
    print(text)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
