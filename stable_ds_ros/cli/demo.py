"""``stable-ds-demo`` (``make demo``): the paper's iCub experiment end to end.

1. Learn L_q, L_P and L_ELM models from the bundled teaching bag ``bags/icub_kinesthetic``
   (eps_RR = 1e-5 as in Sec. V), with M, E_velo, E_traj, times and the ex-post certificate.
2. Start controllers and simulated arms as separate ROS processes in an isolated DDS domain
   (``ROS_DOMAIN_ID`` of its own, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), driving the
   L_ELM model.
3. Sec. V's perturbation experiment: 75 starts drawn uniformly in Omega, each reached by a
   ``~/push`` on the simulated arm; the DS brings the hand back.
4. ``report/``: figures (Fig. 7 reproductions, the 75 recoveries, model-only rollouts) and
   ``summary.md`` / ``summary.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..learn_job import (LearnError, LearnOptions, format_figures, learn_model,
                         load_demonstrations, save_model)
from ..learning.lyapunov import CANDIDATES
from ..learning.modelfile import _jsonable

BAG = Path("bags") / "icub_kinesthetic"


def find_bag() -> Path:
    """The bundled teaching bag: in the source tree, else in the installed share folder."""
    source = Path(__file__).resolve().parents[2] / BAG
    if (source / "metadata.yaml").exists():
        return source
    candidates = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            candidates.append(Path(get_package_share_directory("stable_ds_ros")) / BAG)
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    candidates.append(Path(sys.prefix) / "share" / "stable_ds_ros" / BAG)
    for path in candidates:
        if (path / "metadata.yaml").exists():
            return path
    raise FileNotFoundError(f"bundled bag {BAG} found neither in the source tree ({source}) nor "
                            f"in {[str(c) for c in candidates]}; pass --bag")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stable-ds-demo",
        description="Learn L_q, L_P, L_ELM from the bundled iCub bag, run the 75-start "
                    "perturbation experiment on simulated arms over DDS, write a report.")
    parser.add_argument("--out", default="report", help="report folder (default report)")
    parser.add_argument("--bag", default=None, help="teaching bag (default: the bundled one)")
    parser.add_argument("--starts", type=int, default=75, help="random starts (default 75)")
    parser.add_argument("--lanes", type=int, default=3,
                        help="controller + simulated arm pairs run side by side (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="learning and start seed")
    parser.add_argument("--candidates", nargs="+", default=list(CANDIDATES),
                        choices=CANDIDATES, help="candidates to learn (default all three)")
    parser.add_argument("--arm-candidate", default="elm", choices=CANDIDATES,
                        help="model that drives the arm (default elm)")
    parser.add_argument("--tolerance", type=float, default=0.005,
                        help="converged within this distance of x* [m] (default 0.005)")
    parser.add_argument("--timeout", type=float, default=20.0,
                        help="a start not converged after this many seconds fails (default 20)")
    parser.add_argument("--certify-seconds", type=float, default=60.0,
                        help="certificate budget per model; 0 skips it (default 60)")
    parser.add_argument("--n-candidates", type=int, default=None,
                        help="N_C of the learning (default the learner's, 1e5)")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID (default 100 + pid %% 100)")
    return parser


def _learn_all(bag: Path, args, say) -> dict:
    options = LearnOptions(seed=args.seed, certify=args.certify_seconds > 0,
                           allow_uncertified=True,
                           certify_seconds=max(args.certify_seconds, 1.0))
    if args.n_candidates:
        options = options.with_config(n_candidates=args.n_candidates)
    demos, base = load_demonstrations(bag, options)
    say(f"{len(demos)} demonstrations of {base['samples']} samples from {bag}")
    results = {}
    for name in dict.fromkeys([*args.candidates, args.arm_candidate]):
        say(f"learning {name} ...")
        opts = replace(options, candidate=name)
        result = learn_model(demos, opts, figures=base)
        save_model(result, Path(args.out) / "models" / f"{name}.npz")
        for line in format_figures(result.figures).splitlines()[1:]:
            say("  " + line)
        results[name] = result
    return results


def _stats(values) -> dict:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if not len(v):
        return {"median": None, "max": None, "mean": None}
    return {"median": float(np.median(v)), "max": float(np.max(v)), "mean": float(np.mean(v))}


def run(args) -> dict:
    """The whole job; returns the summary (also written to ``args.out``)."""
    from .demo_figures import plot_recoveries, plot_reproductions, plot_rollouts
    from .demo_system import CHAIN, ArmSystem, isolated_environment, posture_from_bag

    wall0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def say(line):
        print(line, flush=True)

    bag = Path(args.bag) if args.bag else find_bag()
    t0 = time.perf_counter()
    results = _learn_all(bag, args, say)
    learning_seconds = time.perf_counter() - t0
    arm = results[args.arm_candidate]
    model = arm.model
    demos = arm.demos
    plot_reproductions({k: results[k] for k in args.candidates}, out / "fig7_reproductions.png")

    rng = np.random.default_rng(args.seed)
    lo, hi = model.region
    starts = rng.uniform(lo, hi, size=(args.starts, model.n_dims))
    _, model_final = plot_rollouts(model, starts, demos, out / "rollouts_model.png")

    posture = posture_from_bag(bag, CHAIN)
    env = isolated_environment(args.domain_id)
    say(f"starting {args.lanes} controller + simulated arm pairs (ROS_DOMAIN_ID="
        f"{env['ROS_DOMAIN_ID']}, discovery LOCALHOST), model {arm.path}")
    t1 = time.perf_counter()
    done = []

    def on_trial(trial):
        done.append(trial)
        if len(done) % 5 == 0 or not trial.converged:
            say(f"  {len(done)}/{args.starts} starts: last {trial.lane} "
                f"{'converged' if trial.converged else 'NOT converged'} in {trial.seconds:.2f} s "
                f"from {trial.start_distance:.3f} m, final error {trial.final_error * 1000:.2f} mm")

    with ArmSystem(arm.path, posture, out / "logs", env, n_lanes=args.lanes) as system:
        system.enable(timeout=60.0)  # the controllers start disabled
        system.wait_ready(model.target, 0.02, timeout=60.0)
        startup = time.perf_counter() - t1
        t2 = time.perf_counter()
        trials = system.run_trials(starts, model.target, tolerance=args.tolerance,
                                   timeout=args.timeout, on_trial=on_trial)
        trials_seconds = time.perf_counter() - t2
    plot_recoveries(trials, demos, model.target, model.region, args.tolerance,
                    out / "recoveries.png")
    converged = sum(t.converged for t in trials)
    summary = {
        "bag": str(bag),
        "demonstrations": arm.figures["n_demos"],
        "samples": arm.figures["samples"],
        "models": {k: {**{f: v for f, v in r.figures.items() if f not in ("samples",)},
                       "path": str(r.path)} for k, r in results.items()},
        "arm_candidate": args.arm_candidate,
        "omega": [[float(c) for c in lo], [float(c) for c in hi]],
        "target": [float(c) for c in model.target],
        "chain": list(CHAIN),
        "posture": [float(c) for c in posture],
        "lanes": args.lanes,
        "ros_domain_id": int(env["ROS_DOMAIN_ID"]),
        "starts": args.starts,
        "tolerance": args.tolerance,
        "timeout": args.timeout,
        "converged": int(converged),
        "final_error": _stats(t.final_error for t in trials),
        "seconds_to_converge": _stats(t.seconds for t in trials if t.converged),
        "start_distance": _stats(t.start_distance for t in trials),
        "start_offset": _stats(float(np.linalg.norm(t.start - t.requested))
                               for t in trials if t.start is not None),
        "model_rollouts_within_tolerance": int(np.sum(model_final < args.tolerance)),
        "learning_seconds": learning_seconds,
        "startup_seconds": startup,
        "trials_seconds": trials_seconds,
        "wall_seconds": time.perf_counter() - wall0,
        "trials": [t.to_dict() for t in trials],
    }
    (out / "summary.json").write_text(json.dumps(_jsonable(summary, finite=True), indent=1))
    (out / "summary.md").write_text(summary_markdown(summary))
    return summary


def _mm(stats: dict, key: str) -> str:
    value = stats.get(key)
    return "n/a" if value is None else f"{value * 1000:.2f} mm"


def summary_markdown(s: dict) -> str:
    """The summary as markdown (what ``make demo`` prints at the end)."""
    lines = ["# stable_ds_ros demo: iCub teaching bag, 75-start perturbation experiment", "",
             f"Bag `{s['bag']}`: {s['demonstrations']} demonstrations of {s['samples']} samples.",
             "", "| candidate | M | E_velo | E_traj | iterations (DS) | constraint samples (DS) | "
             "learn [s] | certificate |", "|---|---|---|---|---|---|---|---|"]
    for name, f in s["models"].items():
        cert = f.get("certificate")
        cert_text = "not run" if not cert else \
            f"{cert['status']} ({cert['certified_fraction']:.2%}, " \
            f"{cert.get('repair_rounds', 0)} repair rounds, {cert['seconds']:.1f} s)"
        lines.append(f"| {name} | {f.get('violation', math.nan):.4g} | "
                     f"{f.get('e_velo', math.nan):.4g} | {f.get('e_traj', math.nan):.4g} | "
                     f"{f.get('iterations')} | {f.get('constraint_samples')} | "
                     f"{f.get('seconds_learn', math.nan):.1f} | {cert_text} |")
    fe, tc, sd = s["final_error"], s["seconds_to_converge"], s["start_distance"]
    lines += ["", f"Closed loop ({s['arm_candidate']} model, {s['lanes']} controller + simulated "
              f"arm process pairs, ROS_DOMAIN_ID {s['ros_domain_id']}, chain {len(s['chain'])} "
              "joints):", "",
              f"- **converged: {s['converged']} of {s['starts']}** (within "
              f"{s['tolerance'] * 1000:g} mm of x*, timeout {s['timeout']:g} s)",
              f"- final error: median {_mm(fe, 'median')}, max {_mm(fe, 'max')}",
              "- time to converge: median "
              + ("n/a" if tc["median"] is None else f"{tc['median']:.2f} s, max {tc['max']:.2f} s"),
              f"- start distance to x*: median {_mm(sd, 'median')}, max {_mm(sd, 'max')}; "
              f"start offset from the drawn point: max {_mm(s['start_offset'], 'max')}",
              f"- model-only rollouts from the same starts within tolerance: "
              f"{s['model_rollouts_within_tolerance']} of {s['starts']}",
              f"- Omega: {np.round(s['omega'], 4).tolist()}",
              f"- learning {s['learning_seconds']:.1f} s (3 models incl. certificates), "
              f"start-up {s['startup_seconds']:.1f} s, trials {s['trials_seconds']:.1f} s, "
              f"**wall time {s['wall_seconds']:.1f} s**", "",
              "Figures: `fig7_reproductions.png`, `recoveries.png`, `rollouts_model.png`."]
    return "\n".join(lines) + "\n"


def main(args: list[str] | None = None) -> None:
    """Entry point of ``stable-ds-demo``."""
    ns = build_parser().parse_args(args)
    for name, value in (("starts", ns.starts), ("lanes", ns.lanes)):
        if value < 1:
            sys.exit(f"stable-ds-demo: error: --{name} must be >= 1, got {value}")
    try:
        summary = run(ns)
    except (LearnError, FileNotFoundError, RuntimeError, ValueError) as exc:
        sys.exit(f"stable-ds-demo: error: {' '.join(str(exc).split())}")
    print(summary_markdown(summary), flush=True)
    sys.exit(0 if summary["converged"] == summary["starts"] else 1)


if __name__ == "__main__":
    main()
