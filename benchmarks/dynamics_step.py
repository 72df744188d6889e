"""Time of the rigid-body arm's 1 kHz step, and how fast the simulation runs against real time.

Times :class:`DynamicArm`'s 1 ms sub-step one call at a time in three situations -- holding
still, tracking a moving target (targets and velocities as the controller sends them), and under
an external wrench at the hand (the Jacobian is computed only then) -- then one ROS period
(``step(0.01)``: 10 sub-steps plus the lag model of the other joints) and a headless closed loop:
:class:`ArmController` with a model learned from the bundled iCub bag driving the arm at 100 Hz
from the bag's first posture, pushed by 40 N along +x for 0.2 s every 3 s (none in the last
3 s). Real-time factor = simulated time / wall time.

Run: ``.venv/bin/python benchmarks/dynamics_step.py [--steps 20000] [--loop-seconds 30]``.
Writes ``benchmarks/results/dynamics_step.md``.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from machine import print_report, report
from results_log import RESULTS

from stable_ds_ros.robot import ArmController, ArmKinematics
from stable_ds_ros.robot.dynamics import PHYSICS_DT, DynamicArm

ROOT = Path(__file__).resolve().parents[1]
REPORT = RESULTS / "dynamics_step.md"
CENTRAL = [-0.5, 1.25, 0.24, 1.32, 0.0, 0.0, 0.0]


def stats_us(ns: list[int]) -> dict:
    us = np.asarray(ns, dtype=float) / 1e3
    return {"median": np.median(us), "mean": us.mean(),
            "p90": np.percentile(us, 90), "p99": np.percentile(us, 99),
            "max": us.max(), "n": len(us)}


def time_substeps(arm: DynamicArm, steps: int, situation: str) -> list[int]:
    """Call the 1 ms sub-step ``steps`` times in ``situation``; return each call's ns."""
    q, v = arm._state()
    chain = arm._chain[arm._inv]
    qt, vt = arm.targets[chain].copy(), np.zeros(q.size)
    effort = np.zeros(q.size)
    rate = np.array([0.3, -0.3, 0.3, 0.3, 0.0, 0.0, 0.0])[arm._inv]
    q0 = q.copy()
    times = []
    clock = time.perf_counter_ns
    for k in range(steps):
        if situation == "tracking":
            # A 0.3 rad/s ramp back and forth (period 2 s), velocity feed-forward as sent.
            phase = (k % 2000) * PHYSICS_DT
            sign = 1.0 if phase < 1.0 else -1.0
            qt[:] = q0 + rate * (phase if sign > 0 else 2.0 - phase)
            vt[:] = sign * rate
        elif situation == "wrench" and not arm.wrench_active:
            arm.apply_wrench([40.0, 0.0, 0.0], duration=0.2)
        t0 = clock()
        arm._substep(q, v, qt, vt, effort)
        times.append(clock() - t0)
    return times


def bag_model():
    from stable_ds_ros.bags import BagReader
    from stable_ds_ros.demos import extract_demonstrations
    from stable_ds_ros.learning import LearnerConfig, learn

    bag = ROOT / "bags" / "icub_kinesthetic"
    model = learn(extract_demonstrations([bag]), candidate="quadratic",
                  config=LearnerConfig(n_candidates=5000), seed=0)
    _, first, _ = next(iter(BagReader(bag).messages(["/joint_states"])))
    return model, dict(zip(first.name, first.position))


def closed_loop(seconds: float) -> dict:
    """Controller + dynamic arm at 100 Hz; returns wall times and the final distance."""
    model, initial = bag_model()
    kin = ArmKinematics()
    ctrl = ArmController(kin, model)
    arm = DynamicArm(ArmKinematics(velocity_limit=50.0, null_space_gain=0.0), initial=initial)
    dt = 1.0 / ctrl.config.rate
    n = int(round(seconds / dt))
    sim_ns, ctrl_ns = [], 0
    clock = time.perf_counter_ns
    wall0 = clock()
    for k in range(n):
        now = k * dt
        if k % 300 == 150 and k < n - 300:
            arm.apply_wrench([40.0, 0.0, 0.0], duration=0.2)
        t0 = clock()
        ctrl.update_state(arm.names, arm.positions, now)
        out = ctrl.step(now)
        if out.command:
            arm.command(kin.joints, out.q_target, out.qdot)
        t1 = clock()
        arm.step(dt)
        sim_ns.append(clock() - t1)
        ctrl_ns += t1 - t0
    wall = (clock() - wall0) / 1e9
    return {"seconds": seconds, "wall": wall, "sim": sum(sim_ns) / 1e9, "ctrl": ctrl_ns / 1e9,
            "sim_median_us": float(np.median(sim_ns)) / 1e3,
            "distance": float(np.linalg.norm(arm.hand() - model.target))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="timed sub-steps per situation")
    ap.add_argument("--periods", type=int, default=2000, help="timed step(0.01) calls")
    ap.add_argument("--loop-seconds", type=float, default=30.0, help="simulated closed-loop time")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    machine = print_report()

    kin = ArmKinematics(velocity_limit=50.0, null_space_gain=0.0)
    initial = dict(zip(kin.joints, CENTRAL))
    load = f"{os.getloadavg()[0]:.2f}"
    rows = []
    for situation in ("holding", "tracking", "wrench"):
        arm = DynamicArm(kin, initial=initial)
        times = time_substeps(arm, args.steps, situation)
        rows.append((f"1 kHz sub-step, {situation}", stats_us(times)))
    arm = DynamicArm(kin, initial=initial)
    period = []
    for _ in range(args.periods):
        t0 = time.perf_counter_ns()
        arm.step(0.01)
        period.append(time.perf_counter_ns() - t0)
    rows.append(("ROS period step(0.01), 10 sub-steps", stats_us(period)))
    loop = closed_loop(args.loop_seconds)

    shown = argv if argv is not None else sys.argv[1:]
    lines = [
        "# Rigid-body arm (DynamicArm) step time",
        "",
        f"Command: `{' '.join(['python benchmarks/dynamics_step.py', *shown])}`",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs shared with other work, "
        f"Python {platform.python_version()}; default scheduler; 1-min load average {load} at "
        "the start.",
        "", "```", report(machine), "```", "",
        "| what | median [us] | p90 [us] | p99 [us] | max [us] | n |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, s in rows:
        lines.append(f"| {name} | {s['median']:.1f} | {s['p90']:.1f} | {s['p99']:.1f} | "
                     f"{s['max']:.1f} | {s['n']} |")
    worst = max(s["median"] for name, s in rows[:3])
    lines += [
        "",
        f"Target: one 1 kHz sub-step <= 50 us median. Measured: worst situation median "
        f"{worst:.1f} us -> {'met' if worst <= 50 else 'NOT met'}.",
        f"Real-time factor of the dynamics alone: {10_000 / rows[3][1]['median']:.0f}x from the "
        f"median ROS period, {10_000 / rows[3][1]['mean']:.0f}x from the mean (which carries "
        f"the preemptions of a shared machine).",
        "",
        f"Closed loop (ArmController + DynamicArm, bag model, 100 Hz, a 40 N +x push every 3 s): "
        f"{loop['seconds']:.0f} s simulated in {loop['wall']:.2f} s wall "
        f"(real-time factor {loop['seconds'] / loop['wall']:.1f}x; arm {loop['sim']:.2f} s, i.e. "
        f"{loop['seconds'] / loop['sim']:.1f}x for the simulation alone, median period "
        f"{loop['sim_median_us']:.0f} us; controller "
        f"{loop['ctrl']:.2f} s); final distance to the target {loop['distance'] * 1e3:.2f} mm. "
        f"Target: the sim >= 10x real time -> "
        f"{'met' if loop['seconds'] / loop['sim'] >= 10 else 'NOT met'}.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        REPORT.write_text(text)
        print(f"wrote {REPORT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
