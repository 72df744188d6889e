"""``stable-ds-demo`` (``make demo``): the paper's iCub experiment end to end.

``--robot panda`` (or ``ur5``) runs the same job on that arm (``config/NAME.yaml``): its
teaching bag is generated first (:mod:`stable_ds_ros.demos.arm_teaching`), then learned from,
proven, pushed and given new goals the same way.

1. Learn L_q, L_P and L_ELM models from the bundled teaching bag ``bags/icub_kinesthetic``
   (eps_RR = 1e-5 as in Sec. V), with M, E_velo, E_traj, times and the ex-post certificate.
2. Start controllers and rigid-body simulated arms as separate ROS processes in an isolated DDS
   domain (``ROS_DOMAIN_ID`` of its own, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), driving
   the L_ELM model.
3. 75 pushes by force (``~/push_force``, random directions, 10-60 N for 0.2 s) on the converged
   hands; per push the peak displacement, the time to recover and the tracking error against
   the learned field's own rollout from where the push left the hand.
4. The goal moved five times (``stable_ds_controller/goal``, random points within
   ``max_goal_shift`` of x*): time to reach each, final error (skipped, saying so, when the
   controller reports no goal). Optionally (``--starts``) Sec. V's random starts in Omega,
   each reached by a ``~/push`` displacement.
5. ``report/``: figures (Fig. 7 reproductions, model-only rollouts, the pushes, the goal moves)
   and ``summary.md`` / ``summary.json``.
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

from ..learn_job import (
    LearnError,
    LearnOptions,
    format_figures,
    learn_model,
    load_demonstrations,
    save_model,
)
from ..learning.lyapunov import CANDIDATES
from ..learning.modelfile import jsonable
from .demo_setup import ROBOTS, robot_description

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
        description="Learn L_q, L_P, L_ELM from the bundled iCub bag, push the rigid-body "
                    "simulated arms 75 times by force over DDS, move the goal, write a report.")
    parser.add_argument("--out", default="report", help="report folder (default report)")
    parser.add_argument("--robot", default="icub", choices=ROBOTS,
                        help="the arm (default icub: the bundled bag; another arm's teaching "
                             "bag is generated into OUT/teaching_bag)")
    parser.add_argument("--bag", default=None, help="teaching bag (default: the bundled one, "
                                                    "or the generated one of --robot)")
    parser.add_argument("--pushes", type=int, default=75, help="pushes by force (default 75)")
    parser.add_argument("--force-range", type=float, nargs=2, default=(10.0, 60.0),
                        metavar=("LOW", "HIGH"), help="push force magnitudes [N] (10 60)")
    parser.add_argument("--push-duration", type=float, default=0.2,
                        help="how long each push acts [s] (default 0.2)")
    parser.add_argument("--goals", type=int, default=5, help="goal moves (default 5)")
    parser.add_argument("--max-goal-shift", type=float, default=0.1,
                        help="goals within this distance of x* [m]; also the controllers' "
                             "max_goal_shift (default 0.1)")
    parser.add_argument("--starts", type=int, default=0,
                        help="Sec. V random starts in Omega reached by ~/push (default 0)")
    parser.add_argument("--lanes", type=int, default=3,
                        help="controller + simulated arm pairs run side by side (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="learning and start seed")
    parser.add_argument("--candidates", nargs="+", default=list(CANDIDATES),
                        choices=CANDIDATES, help="candidates to learn (default all three)")
    parser.add_argument("--arm-candidate", default="elm", choices=CANDIDATES,
                        help="model that drives the arm (default elm)")
    parser.add_argument("--tolerance", type=float, default=0.005,
                        help="converged within this distance of x* [m] (default 0.005)")
    parser.add_argument("--timeout", type=float, default=15.0,
                        help="a push not recovered (a start, a goal not reached) after this "
                             "many seconds fails (default 15; goals and starts get 20)")
    parser.add_argument("--certify-seconds", type=float, default=60.0,
                        help="certificate budget per model; 0 skips it (default 60)")
    parser.add_argument("--n-candidates", type=int, default=None,
                        help="N_C of the learning (default the learner's, 1e5)")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID (default: a free one, claimed for the run)")
    return parser


def _learn_all(bag: Path, args, say, robot=None) -> dict:
    options = LearnOptions(seed=args.seed, certify=args.certify_seconds > 0,
                           allow_uncertified=True,
                           certify_seconds=max(args.certify_seconds, 1.0))
    if robot is not None:
        options = replace(options, robot=robot)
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


def _teaching_bag(robot, path: Path, seed: int, say) -> Path:
    """Write the teaching session of ``robot`` to ``path`` (replacing an earlier one)."""
    import shutil

    from ..demos.arm_teaching import write_arm_teaching_bag

    if path.exists():
        shutil.rmtree(path)
    kin = robot.kinematics(null_space_gain=0.2, velocity_limit=2.0)
    bag, end = write_arm_teaching_bag(path, kin, seed)
    say(f"teaching bag of {kin.full_model.name} ({list(kin.joints)}) written to {bag}; the "
        f"hand ends at {np.round(kin.forward(end), 4).tolist()} m in {kin.base_frame}")
    return bag


def _stats(values) -> dict:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if not len(v):
        return {"median": None, "max": None, "mean": None}
    return {"median": float(np.median(v)), "max": float(np.max(v)), "mean": float(np.mean(v))}


def _closed_loop(system, model, demos, args, out: Path, rng, say) -> dict:
    """Pushes by force, the goal moves and (``--starts``) the random starts on the lanes."""
    from .demo_figures import plot_goal_moves, plot_pushes, plot_recoveries
    from .demo_pushes import goal_support, random_forces, random_goals, run_goal_moves, run_pushes

    found = {}
    forces = random_forces(args.pushes, *args.force_range, rng)
    goals = random_goals(args.goals, model.target, args.max_goal_shift, rng)

    def on_push(push):
        k = sum(p is not None for p in found.setdefault("pushes", [])) + 1
        found["pushes"].append(push)
        if k % 5 == 0 or not push.recovered:
            say(f"  {k}/{args.pushes} pushes: last {push.lane} {np.linalg.norm(push.force):.0f} N,"
                f" peak {push.peak_displacement * 1000:.1f} mm, "
                f"{'recovered' if push.recovered else 'NOT recovered'} in "
                f"{push.seconds_to_recover:.2f} s, tracking max {push.tracking_max * 1000:.1f} mm")

    t = time.perf_counter()
    pushes = run_pushes(system, model, forces, push_duration=args.push_duration,
                        tolerance=args.tolerance, timeout=args.timeout, on_push=on_push)
    found["pushes_seconds"] = time.perf_counter() - t
    plot_pushes(pushes, demos, model.target, args.tolerance, out / "pushes.png")
    found["pushes"] = pushes
    lane = system.lanes[0]
    skipped = goal_support(lane) if args.goals else "--goals 0"
    found["goal_skipped"] = skipped
    found["goals"] = []
    t = time.perf_counter()
    if skipped:
        say(f"goal phase: {skipped}")
    else:
        say(f"moving the goal of {lane.namespace} {args.goals} times (within "
            f"{args.max_goal_shift:g} m of x*)")

        def on_move(m):
            say(f"  goal {m.index + 1}: {np.round(m.goal, 4).tolist()} "
                + (f"reached in {m.seconds_to_reach:.2f} s, final error "
                   f"{m.final_error * 1000:.2f} mm" if m.reached else
                   "refused" if not m.accepted else "NOT reached"))
        found["goals"] = run_goal_moves(system, lane, goals, tolerance=args.tolerance,
                                        timeout=20.0, on_move=on_move)
        system.send_goal(lane, model.target)  # restore the learned x*
        plot_goal_moves(found["goals"], demos, model.target, out / "goals.png")
    found["goals_seconds"] = time.perf_counter() - t
    found["trials"] = []
    if args.starts:
        lo, hi = model.region
        starts = rng.uniform(lo, hi, size=(args.starts, model.n_dims))
        system.send_goal(lane, model.target)
        system.wait_ready(model.target, 0.02, timeout=60.0)
        t = time.perf_counter()
        found["trials"] = system.run_trials(starts, model.target, tolerance=args.tolerance,
                                            timeout=20.0)
        found["trials_seconds"] = time.perf_counter() - t
        plot_recoveries(found["trials"], demos, model.target, model.region, args.tolerance,
                        out / "recoveries.png")
    return found


def run(args) -> dict:
    """The whole job; returns the summary (also written to ``args.out``)."""
    from .demo_figures import plot_reproductions, plot_rollouts
    from .demo_system import CHAIN, ArmSystem, isolated_environment, posture_from_bag

    wall0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def say(line):
        print(line, flush=True)

    robot = robot_description(args.robot)
    chain = CHAIN
    if args.robot != "icub":
        chain = robot.kinematics().joints
    bag = Path(args.bag) if args.bag else find_bag() if args.robot == "icub" else \
        _teaching_bag(robot, out / "teaching_bag", args.seed, say)
    t0 = time.perf_counter()
    results = _learn_all(bag, args, say, robot)
    learning_seconds = time.perf_counter() - t0
    arm = results[args.arm_candidate]
    model = arm.model
    demos = arm.demos
    plot_reproductions({k: results[k] for k in args.candidates}, out / "fig7_reproductions.png")

    rng = np.random.default_rng(args.seed)
    lo, hi = model.region
    model_starts = rng.uniform(lo, hi, size=(75, model.n_dims))
    _, model_final = plot_rollouts(model, model_starts, demos, out / "rollouts_model.png")

    posture = posture_from_bag(bag, chain)
    env = isolated_environment(args.domain_id)
    say(f"starting {args.lanes} controller + rigid-body simulated arm pairs (ROS_DOMAIN_ID="
        f"{env['ROS_DOMAIN_ID']}, discovery LOCALHOST), model {arm.path}")
    t1 = time.perf_counter()
    controller = {"max_goal_shift": float(args.max_goal_shift)}
    if args.robot != "icub":  # proving it again on loading may take long on a loaded machine
        controller["certificate_max_seconds"] = max(float(args.certify_seconds), 10.0)
    with ArmSystem(arm.path, posture, out / "logs", env, n_lanes=args.lanes, joints=chain,
                   controller=controller, sim_arm={"push_duration": float(args.push_duration)},
                   robot=robot) as system:
        system.enable(timeout=60.0)  # the controllers start disabled
        system.wait_ready(model.target, 0.02, timeout=60.0)
        startup = time.perf_counter() - t1
        say(f"lanes ready after {startup:.1f} s; pushing {args.pushes} times by force "
            f"({args.force_range[0]:g}-{args.force_range[1]:g} N for {args.push_duration:g} s)")
        found = _closed_loop(system, model, demos, args, out, rng, say)
    pushes, moves, trials = found["pushes"], found["goals"], found["trials"]
    accepted = [m for m in moves if m.accepted]
    summary = {
        "robot": args.robot,
        "bag": str(bag),
        "demonstrations": arm.figures["n_demos"],
        "samples": arm.figures["samples"],
        "models": {k: {**{f: v for f, v in r.figures.items() if f not in ("samples",)},
                       "path": str(r.path)} for k, r in results.items()},
        "arm_candidate": args.arm_candidate,
        "omega": [[float(c) for c in lo], [float(c) for c in hi]],
        "target": [float(c) for c in model.target],
        "chain": list(chain),
        "posture": [float(c) for c in posture],
        "lanes": args.lanes,
        "ros_domain_id": int(env["ROS_DOMAIN_ID"]),
        "tolerance": args.tolerance,
        "timeout": args.timeout,
        "model_rollouts": len(model_starts),
        "model_rollouts_within_tolerance": int(np.sum(model_final < args.tolerance)),
        "push_count": len(pushes),
        "push_force_range": list(args.force_range),
        "push_duration": args.push_duration,
        "recovered": int(sum(p.recovered for p in pushes)),
        "peak_displacement": _stats(p.peak_displacement for p in pushes),
        "seconds_to_recover": _stats(p.seconds_to_recover for p in pushes if p.recovered),
        "tracking_max": _stats(p.tracking_max for p in pushes),
        "tracking_rms": _stats(p.tracking_rms for p in pushes),
        "max_gap": _stats(p.max_gap for p in pushes),
        "pushes": [p.to_dict() for p in pushes],
        "goal_skipped": found["goal_skipped"],
        "max_goal_shift": args.max_goal_shift,
        "goal_moves": [m.to_dict() for m in moves],
        "goals_accepted": len(accepted),
        "goals_reached": int(sum(m.reached for m in accepted)),
        "starts": args.starts,
        "converged": int(sum(t.converged for t in trials)),
        "trials": [t.to_dict() for t in trials],
        "learning_seconds": learning_seconds,
        "startup_seconds": startup,
        "pushes_seconds": found["pushes_seconds"],
        "goals_seconds": found["goals_seconds"],
        "trials_seconds": found.get("trials_seconds", 0.0),
        "wall_seconds": time.perf_counter() - wall0,
    }
    (out / "summary.json").write_text(json.dumps(jsonable(summary, finite=True), indent=1))
    (out / "summary.md").write_text(summary_markdown(summary))
    return summary


def passed(s: dict) -> bool:
    """Every push recovered, every accepted goal reached, every start converged."""
    return (s["recovered"] == s["push_count"] and s["goals_reached"] == s["goals_accepted"]
            and s["converged"] == s["starts"])


def _mm(stats: dict, key: str) -> str:
    value = stats.get(key)
    return "n/a" if value is None else f"{value * 1000:.2f} mm"


def _s(stats: dict) -> str:
    return "n/a" if stats["median"] is None else \
        f"median {stats['median']:.2f} s, max {stats['max']:.2f} s"


def _fmt(value, scale=1.0, digits=2) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value * scale:.{digits}f}"


def summary_markdown(s: dict) -> str:
    """The summary as markdown (what ``make demo`` prints at the end)."""
    lines = [f"# stable_ds_ros demo: {s.get('robot', 'icub')} teaching bag, pushes by force, "
             "goal moves", "",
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
    lo, hi = s["push_force_range"]
    lines += ["", f"Model-only rollouts (Fig. 7 second) from {s['model_rollouts']} random starts "
              f"in Omega within tolerance: {s['model_rollouts_within_tolerance']} of "
              f"{s['model_rollouts']}.", "",
              f"Closed loop ({s['arm_candidate']} model, {s['lanes']} controller + rigid-body "
              f"simulated arm process pairs, ROS_DOMAIN_ID {s['ros_domain_id']}, chain "
              f"{len(s['chain'])} joints):", "",
              f"- **recovered: {s['recovered']} of {s['push_count']} pushes by force** "
              f"({lo:g}-{hi:g} N, random directions, {s['push_duration']:g} s each; back within "
              f"{s['tolerance'] * 1000:g} mm of x* and stopped, timeout {s['timeout']:g} s)",
              f"- peak displacement: median {_mm(s['peak_displacement'], 'median')}, max "
              f"{_mm(s['peak_displacement'], 'max')}",
              f"- time to recover (onset to the last sample outside {s['tolerance'] * 1000:g} "
              f"mm): {_s(s['seconds_to_recover'])}",
              "- tracking error against the field's rollout from the end of the push: max per "
              f"push median {_mm(s['tracking_max'], 'median')}, worst "
              f"{_mm(s['tracking_max'], 'max')}; RMS per push median "
              f"{_mm(s['tracking_rms'], 'median')}",
              f"- largest gap between the stamped hand samples of a push (states the probe missed "
              f"or late arm steps): "
              f"median {_fmt(s['max_gap']['median'], 1000, 0)} ms, max "
              f"{_fmt(s['max_gap']['max'], 1000, 0)} ms (the arms publish every 10 ms)"]
    if s["goal_skipped"]:
        lines.append(f"- goal moves: **skipped**: {s['goal_skipped']}")
    else:
        moves = [m for m in s["goal_moves"] if m["accepted"]]
        lines.append(f"- goal moves (within {s['max_goal_shift']:g} m of x*): "
                     f"**{s['goals_reached']} of {s['goals_accepted']} accepted goals reached**, "
                     f"{len(s['goal_moves']) - len(moves)} refused")
    if s["starts"]:
        lines.append(f"- Sec. V random starts by ~/push: {s['converged']} of {s['starts']} "
                     f"converged")
    lines += [f"- learning {s['learning_seconds']:.1f} s (3 models incl. certificates), "
              f"start-up {s['startup_seconds']:.1f} s, pushes {s['pushes_seconds']:.1f} s, "
              f"goals {s['goals_seconds']:.1f} s" + (f", starts {s['trials_seconds']:.1f} s"
                                                     if s["starts"] else "")
              + f", **wall time {s['wall_seconds']:.1f} s**", "",
              "| push | lane | force [N] | peak [mm] | recover [s] | tracking max [mm] | "
              "tracking RMS [mm] | final [mm] |", "|---:|---|---|---:|---:|---:|---:|---:|"]
    for p in s["pushes"]:
        f = p["force"]
        lines.append(f"| {p['index'] + 1} | {p['lane']} | {p['force_norm']:.0f} along "
                     f"[{f[0] / p['force_norm']:.2f}, {f[1] / p['force_norm']:.2f}, "
                     f"{f[2] / p['force_norm']:.2f}] | {_fmt(p['peak_displacement'], 1000, 1)} | "
                     f"{_fmt(p['seconds_to_recover'])}"
                     f"{'' if p['recovered'] else ' (NOT recovered)'} | "
                     f"{_fmt(p['tracking_max'], 1000, 1)} | {_fmt(p['tracking_rms'], 1000, 1)} | "
                     f"{_fmt(p['final_error'], 1000, 2)} |")
    if s["goal_moves"]:
        lines += ["", "| goal | point [m] | accepted | time to reach [s] | final error [mm] | "
                  "region |", "|---:|---|---|---:|---:|---|"]
        for m in s["goal_moves"]:
            lines.append(f"| {m['index'] + 1} | {np.round(m['goal'], 4).tolist()} | "
                         f"{'yes' if m['accepted'] else 'refused'} | "
                         f"{_fmt(m['seconds_to_reach'])} | {_fmt(m['final_error'], 1000)} | "
                         f"{m['region'] or 'n/a'} |")
    figures = ["fig7_reproductions.png", "rollouts_model.png", "pushes.png"]
    figures += [] if s["goal_skipped"] else ["goals.png"]
    figures += ["recoveries.png"] if s["starts"] else []
    lines += ["", "Figures: " + ", ".join(f"`{f}`" for f in figures) + "."]
    return "\n".join(lines) + "\n"


def main(args: list[str] | None = None) -> None:
    """Entry point of ``stable-ds-demo``."""
    ns = build_parser().parse_args(args)
    for name, value, least in (("pushes", ns.pushes, 1), ("lanes", ns.lanes, 1),
                               ("goals", ns.goals, 0), ("starts", ns.starts, 0)):
        if value < least:
            sys.exit(f"stable-ds-demo: error: --{name} must be >= {least}, got {value}")
    lo, hi = ns.force_range
    if not 0 < lo <= hi:
        sys.exit(f"stable-ds-demo: error: --force-range must be 0 < LOW <= HIGH, got {lo} {hi}")
    try:
        summary = run(ns)
    except (LearnError, FileNotFoundError, RuntimeError, ValueError) as exc:
        sys.exit(f"stable-ds-demo: error: {' '.join(str(exc).split())}")
    print(summary_markdown(summary), flush=True)
    sys.exit(0 if passed(summary) else 1)


if __name__ == "__main__":
    main()
