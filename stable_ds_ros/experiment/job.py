"""The experiment of ``stable-ds-demo`` (``make demo``): the paper's iCub experiment end to end.

:func:`run_experiment` with :class:`~.options.ExperimentOptions`; ``robot="panda"`` (or ``ur5``)
runs the same job on that arm (``config/NAME.yaml``): its teaching bag is generated first
(:mod:`stable_ds_ros.demos.arm_teaching`), then learned from, proven, pushed and given new goals
the same way.

1. Learn L_q, L_P and L_ELM models from the bundled teaching bag ``bags/icub_kinesthetic``
   (eps_RR = 1e-5 as in Sec. V), with M, E_velo, E_traj, times and the ex-post certificate.
2. Start controllers and rigid-body simulated arms as separate ROS processes in an isolated DDS
   domain (``ROS_DOMAIN_ID`` of its own, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), driving
   the L_ELM model (:mod:`.lanes`, :mod:`.system`).
3. 75 pushes by force (``~/push_force``, random directions, 10-60 N for 0.2 s) on the converged
   hands; per push the peak displacement, the time to recover and the tracking error against
   the learned field's own rollout from where the push left the hand (:mod:`.pushes`).
4. The goal moved five times (``stable_ds_controller/goal``, random points within
   ``max_goal_shift`` of x*): time to reach each, final error (skipped, saying so, when the
   controller reports no goal). Optionally (``starts``) Sec. V's random starts in Omega,
   each reached by a ``~/push`` displacement.
5. ``report/``: figures (Fig. 7 reproductions, model-only rollouts, the pushes, the goal moves;
   :mod:`.figures`) and ``summary.md`` / ``summary.json`` (:mod:`.summary`).
"""
from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..learn_job import LearnOptions, format_figures, learn_model, load_demonstrations, save_model
from .lanes import CHAIN, isolated_environment, posture_from_bag, robot_description
from .options import ExperimentOptions
from .summary import summarise, write_summary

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


def _learn_all(bag: Path, options: ExperimentOptions, say, robot=None) -> dict:
    """Learn every candidate of ``options`` (and the arm's) from ``bag``, saving each model."""
    learn = LearnOptions(seed=options.seed, certify=options.certify_seconds > 0,
                          allow_uncertified=True,
                          certify_seconds=max(options.certify_seconds, 1.0))
    if robot is not None:
        learn = replace(learn, robot=robot)
    if options.n_candidates:
        learn = learn.with_config(n_candidates=options.n_candidates)
    demos, base = load_demonstrations(bag, learn)
    say(f"{len(demos)} demonstrations of {base['samples']} samples from {bag}")
    results = {}
    for name in dict.fromkeys([*options.candidates, options.arm_candidate]):
        say(f"learning {name} ...")
        result = learn_model(demos, replace(learn, candidate=name), figures=base)
        save_model(result, Path(options.out) / "models" / f"{name}.npz")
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


def _closed_loop(system, model, demos, options: ExperimentOptions, out: Path, rng, say) -> dict:
    """Pushes by force, the goal moves and (``starts``) the random starts on the lanes."""
    from .figures import plot_goal_moves, plot_pushes, plot_recoveries
    from .goals import goal_support, random_goals, run_goal_moves
    from .pushes import random_forces, run_pushes
    from .starts import run_starts

    found = {}
    forces = random_forces(options.pushes, *options.force_range, rng)
    goals = random_goals(options.goals, model.target, options.max_goal_shift, rng)

    def on_push(push):
        k = sum(p is not None for p in found.setdefault("pushes", [])) + 1
        found["pushes"].append(push)
        if k % 5 == 0 or not push.recovered:
            say(f"  {k}/{options.pushes} pushes: last {push.lane} "
                f"{np.linalg.norm(push.force):.0f} N, peak {push.peak_displacement * 1000:.1f} mm, "
                f"{'recovered' if push.recovered else 'NOT recovered'} in "
                f"{push.seconds_to_recover:.2f} s, tracking max {push.tracking_max * 1000:.1f} mm")

    t = time.perf_counter()
    pushes = run_pushes(system, model, forces, push_duration=options.push_duration,
                        tolerance=options.tolerance, timeout=options.timeout, on_push=on_push)
    found["pushes_seconds"] = time.perf_counter() - t
    plot_pushes(pushes, demos, model.target, options.tolerance, out / "pushes.png")
    found["pushes"] = pushes
    lane = system.lanes[0]
    skipped = goal_support(lane) if options.goals else "--goals 0"
    found["goal_skipped"] = skipped
    found["goals"] = []
    t = time.perf_counter()
    if skipped:
        say(f"goal phase: {skipped}")
    else:
        say(f"moving the goal of {lane.namespace} {options.goals} times (within "
            f"{options.max_goal_shift:g} m of x*)")

        def on_move(m):
            say(f"  goal {m.index + 1}: {np.round(m.goal, 4).tolist()} "
                + (f"reached in {m.seconds_to_reach:.2f} s, final error "
                   f"{m.final_error * 1000:.2f} mm" if m.reached else
                   "refused" if not m.accepted else "NOT reached"))
        found["goals"] = run_goal_moves(system, lane, goals, tolerance=options.tolerance,
                                        timeout=20.0, on_move=on_move)
        system.send_goal(lane, model.target)  # restore the learned x*
        plot_goal_moves(found["goals"], demos, model.target, out / "goals.png")
    found["goals_seconds"] = time.perf_counter() - t
    found["trials"] = []
    if options.starts:
        lo, hi = model.region
        starts = rng.uniform(lo, hi, size=(options.starts, model.n_dims))
        system.send_goal(lane, model.target)
        system.wait_ready(model.target, 0.02, timeout=60.0)
        t = time.perf_counter()
        found["trials"] = run_starts(system, starts, model.target, tolerance=options.tolerance,
                                     timeout=20.0)
        found["trials_seconds"] = time.perf_counter() - t
        plot_recoveries(found["trials"], demos, model.target, model.region, options.tolerance,
                        out / "recoveries.png")
    return found


def _print(line: str) -> None:
    print(line, flush=True)


def run_experiment(options: ExperimentOptions, say=_print) -> dict:
    """The whole experiment; returns the summary (also written to ``options.out``).

    ``say`` takes each progress line (default: print it at once).
    """
    from .figures import plot_reproductions, plot_rollouts
    from .system import ArmSystem

    wall0 = time.perf_counter()
    out = Path(options.out)
    out.mkdir(parents=True, exist_ok=True)

    robot = robot_description(options.robot)
    chain = CHAIN
    if options.robot != "icub":
        chain = robot.kinematics().joints
    bag = Path(options.bag) if options.bag else find_bag() if options.robot == "icub" else \
        _teaching_bag(robot, out / "teaching_bag", options.seed, say)
    t0 = time.perf_counter()
    results = _learn_all(bag, options, say, robot)
    learning_seconds = time.perf_counter() - t0
    arm = results[options.arm_candidate]
    model = arm.model
    demos = arm.demos
    plot_reproductions({k: results[k] for k in options.candidates}, out / "fig7_reproductions.png")

    rng = np.random.default_rng(options.seed)
    lo, hi = model.region
    model_starts = rng.uniform(lo, hi, size=(75, model.n_dims))
    _, model_final = plot_rollouts(model, model_starts, demos, out / "rollouts_model.png")

    posture = posture_from_bag(bag, chain)
    env = isolated_environment(options.domain_id)
    say(f"starting {options.lanes} controller + rigid-body simulated arm pairs (ROS_DOMAIN_ID="
        f"{env['ROS_DOMAIN_ID']}, discovery LOCALHOST), model {arm.path}")
    t1 = time.perf_counter()
    controller = {"max_goal_shift": float(options.max_goal_shift)}
    if options.robot != "icub":  # proving it again on loading may take long on a loaded machine
        controller["certificate_max_seconds"] = max(float(options.certify_seconds), 10.0)
    with ArmSystem(arm.path, posture, out / "logs", env, n_lanes=options.lanes, joints=chain,
                   controller=controller, sim_arm={"push_duration": float(options.push_duration)},
                   robot=robot) as system:
        system.enable(timeout=60.0)  # the controllers start disabled
        system.wait_ready(model.target, 0.02, timeout=60.0)
        startup = time.perf_counter() - t1
        low, high = options.force_range
        say(f"lanes ready after {startup:.1f} s; pushing {options.pushes} times by force "
            f"({low:g}-{high:g} N for {options.push_duration:g} s)")
        found = _closed_loop(system, model, demos, options, out, rng, say)
    setup = {"bag": bag, "results": results, "chain": chain, "posture": posture,
             "ros_domain_id": int(env["ROS_DOMAIN_ID"]), "model_rollouts": len(model_starts),
             "model_rollouts_within_tolerance": int(np.sum(model_final < options.tolerance)),
             "learning_seconds": learning_seconds, "startup_seconds": startup,
             "wall_seconds": time.perf_counter() - wall0}
    summary = summarise(options, setup, found)
    write_summary(summary, out)
    return summary


__all__ = ["BAG", "find_bag", "run_experiment"]
