"""Ex-post certificates of learned models: the four LASA shapes, the iCub model, Fig. 3's ELM.

For every shape: ``learn(load_lasa(name), candidate="elm")``, :func:`certify`, and if refused
:func:`certify_and_repair` (counterexamples become constraints of Alg. 1) until proven or
``--max-rounds``. Prints a table and appends it to ``benchmarks/results/certify_lasa.txt``.
The unconstrained ELM of Fig. 3 (``fit_elm``, Angle) is certified against L_q and against the
Angle model's L_ELM: refused, and a short rollout from its worst counterexample shows L rise.

    MPLBACKEND=Agg .venv/bin/python benchmarks/certify_lasa.py [--icub] [--shapes Angle ...]

With ``--all`` it measures what a user gets from
``certify_and_repair(demos, candidate="elm", seed=seed, max_seconds=60)`` on every LASA shape
for each of ``--seeds`` (learning timed apart), checks every proven certificate against 2e5
uniform points of its region (none may have L-dot >= 0 or L <= 0 outside the residual ball),
adds the iCub model at eps_RR = 1e-5 and 1e-8, and writes
``benchmarks/results/certify_lasa_all.txt``:

    .venv/bin/python benchmarks/certify_lasa.py --all --seeds 0 1 2
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from results_log import machine_line, publish

from stable_ds_ros.demos import extract_demonstrations
from stable_ds_ros.learning import LearnerConfig, QuadraticCandidate, fit_elm, learn
from stable_ds_ros.learning.certify import certify
from stable_ds_ros.learning.lasa import REPORT_SHAPES, lasa_shapes, load_lasa
from stable_ds_ros.learning.metrics import e_velo, rollout
from stable_ds_ros.learning.repair import certify_and_repair


def _row(name, demos, learn_seconds, model, first, final, rounds, repair_seconds, e0, e1):
    level = "-" if final.level is None else f"{final.level:.4g}"
    roa = "-" if final.attraction_fraction is None else f"{100 * final.attraction_fraction:.1f}"
    return (f"| {name} | {model.n_dims} | {learn_seconds:.1f} | {first.status} | "
            f"{100 * first.certified_fraction:.3f} | {len(first.counterexamples)} | "
            f"{first.seconds:.1f} | {rounds} | {repair_seconds:.1f} | {final.status} | "
            f"{100 * final.certified_fraction:.3f} | {final.boxes} | {final.seconds:.1f} | "
            f"{final.exclude_radius:.3g} | {final.residual_radius:.2g} | {level} | {roa} | "
            f"{e0:.4f} | {e1:.4f} |")


def shape_row(name: str, demos, max_seconds: float, max_rounds: int, seed: int) -> str:
    t0 = time.perf_counter()
    model = learn(demos, candidate="elm", seed=seed)
    learn_seconds = time.perf_counter() - t0
    first = certify(model, max_seconds=max_seconds)
    e0 = e_velo(model.velocity, demos)
    final, rounds, repair_seconds, repaired = first, 0, 0.0, model
    if not first.proven:
        t0 = time.perf_counter()
        repaired, final = certify_and_repair(demos, seed=seed, max_rounds=max_rounds,
                                             max_seconds=max_seconds, model=model)
        repair_seconds = time.perf_counter() - t0
        rounds = repaired.report.repair_rounds
    e1 = e_velo(repaired.velocity, demos)
    print(f"{name}: {final.summary()}", flush=True)
    return _row(name, demos, learn_seconds, model, first, final, rounds, repair_seconds, e0, e1)


def fig3_rows(max_seconds: float, seed: int) -> list[str]:
    """Fig. 3's unconstrained ELM (Angle) against L_q and against the learned L_ELM."""
    demos = load_lasa("Angle")
    elm = fit_elm(demos, seed=seed)
    stable = learn(demos, candidate="elm", seed=seed)
    rows = []
    for label, candidate in (("L_q", QuadraticCandidate(elm.target, elm.region)),
                             ("L_ELM", stable.candidate)):
        cert = certify(elm, lyapunov=candidate, max_seconds=max_seconds)
        X = cert.counterexamples
        text = "-"
        if len(X):
            phi = np.einsum("ni,ni->n", candidate.gradient(X), elm.velocity(X))
            worst = X[np.argmax(phi)]
            speed = float(np.linalg.norm(elm.velocity(worst)))
            dt = 1e-3 * float(np.ptp(elm.region)) / max(speed, 1e-12)
            L = candidate.value(rollout(elm.velocity, worst, dt, 10)[:, 0])
            text = (f"x = {np.round(worst, 2).tolist()}: L {L[0]:.5g} -> {L[-1]:.5g} "
                    f"over 10 RK4 steps ({'rises' if L[-1] > L[0] else 'falls'})")
        rows.append(f"| fit_elm Angle vs {label} | {cert.status} | "
                    f"{100 * cert.certified_fraction:.2f} | {len(X)} | {cert.seconds:.1f} | "
                    f"{text} |")
    return rows


def dense_check(model, cert, n: int = 200_000, seed: int = 0) -> int:
    """Uniform points of the certified region, outside the residual ball, with L-dot >= 0 or
    L <= 0 (0 for a sound proof)."""
    region = np.asarray(cert.region)
    U = np.random.default_rng(seed).uniform(region[0], region[1], size=(n, region.shape[1]))
    r = np.linalg.norm(2.0 * (U - model.target) / (region[1] - region[0]), axis=1)
    U = U[r > cert.residual_radius]
    bad = (model.lyapunov_derivative(U) >= 0) | (model.lyapunov(U) <= 0)
    return int(np.count_nonzero(bad))


def all_row(label: str, demos, seed: int, max_seconds: float, config=None) -> tuple[str, dict]:
    """One model: learn, then ``certify_and_repair`` on it (what ``certify_and_repair`` without
    ``model=`` does, timed apart)."""
    t0 = time.perf_counter()
    model = learn(demos, candidate="elm", seed=seed, config=config)
    learn_s = time.perf_counter() - t0
    first = certify(model, max_seconds=max_seconds)
    t0 = time.perf_counter()
    repaired, cert = certify_and_repair(demos, seed=seed, max_seconds=max_seconds, model=model)
    total = time.perf_counter() - t0
    bad = dense_check(repaired, cert, seed=seed) if cert.proven else -1
    rounds = repaired.report.repair_rounds
    row = (f"| {label} | {seed} | {learn_s:.1f} | {first.status} | {first.seconds:.2f} | "
           f"{rounds} | {cert.status} | {100 * cert.certified_fraction:.5f} | {total:.2f} | "
           f"{cert.boxes} | {cert.boxes_per_second:.0f} | {cert.exclude_radius:.3g} | "
           f"{cert.residual_radius:.2g} | {'-' if bad < 0 else bad} | {cert.reason or '-'} |")
    print(row, flush=True)
    return row, {"seconds": total, "proven": cert.proven, "bad": bad}


def run_all(seeds, max_seconds: float) -> int:
    header = ("| model | seed | learn s | first | first cert s | repair rounds | final | "
              "proven % | certify+repair s | boxes | boxes/s | ball r | residual | "
              "dense check (2e5) | reason |\n|" + "---|" * 15)
    rows, summary = [], []
    for seed in seeds:
        stats = []
        for name in lasa_shapes():
            row, stat = all_row(name, load_lasa(name), seed, max_seconds)
            rows.append(row)
            stats.append(stat)
        times = np.array([s["seconds"] for s in stats])
        summary.append(f"seed {seed}: {sum(s['proven'] for s in stats)}/{len(stats)} proven, "
                       f"certify+repair median {np.median(times):.2f} s, max {times.max():.2f} s, "
                       f"dense-check failures {sum(max(s['bad'], 0) for s in stats)}")
        print(summary[-1], flush=True)
    bag = Path(__file__).resolve().parents[1] / "bags" / "icub_kinesthetic"
    for ridge in (1e-5, 1e-8):
        row, _ = all_row(f"iCub eps_RR={ridge:g}", extract_demonstrations(bag), 0, max_seconds,
                         LearnerConfig(ridge=ridge))
        rows.append(row)
    table = "\n".join([f"certify_lasa --all (seeds {list(seeds)}, max_seconds {max_seconds:g}, "
                       f"{machine_line()})", header, *rows, "", *summary])
    publish("certify_lasa_all", table)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="*", default=list(REPORT_SHAPES))
    parser.add_argument("--icub", action="store_true", help="also the bundled iCub bag (3D)")
    parser.add_argument("--max-seconds", type=float, default=60.0)
    parser.add_argument("--icub-max-seconds", type=float, default=300.0)
    parser.add_argument("--max-rounds", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--all", action="store_true",
                        help="every LASA shape for each of --seeds, and the iCub model at "
                             "eps_RR 1e-5 and 1e-8, through certify_and_repair")
    parser.add_argument("--seeds", type=int, nargs="*", default=[0])
    args = parser.parse_args(argv)
    if args.all:
        return run_all(args.seeds, args.max_seconds)
    header = ("| model | d | learn s | first | proven % | cex | cert s | repair rounds | "
              "repair s | final | proven % | boxes | cert s | ball r | residual | level | "
              "RoA % | E_velo | E_velo repaired |\n|" + "---|" * 19)
    rows = []
    for name in args.shapes:
        rows.append(shape_row(name, load_lasa(name), args.max_seconds, args.max_rounds,
                              args.seed))
    if args.icub:
        bag = Path(__file__).resolve().parents[1] / "bags" / "icub_kinesthetic"
        rows.append(shape_row("iCub kinesthetic", extract_demonstrations(bag),
                              args.icub_max_seconds, args.max_rounds, args.seed))
    fig3 = ["| Fig. 3 model | status | proven % | cex | cert s | rollout from worst "
            "counterexample |", "|---|---|---|---|---|---|"] + fig3_rows(args.max_seconds,
                                                                      args.seed)
    table = "\n".join([f"certify_lasa (seed {args.seed}, {machine_line()})", header, *rows, "",
                       *fig3])
    publish("certify_lasa", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
