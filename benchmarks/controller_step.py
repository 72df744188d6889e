"""Time of one controller step in-process (joint state in, commands out, no DDS).

Runs :class:`ArmController` against a :class:`SimulatedArm` at 100 Hz from random hand starts,
timing ``update_state + step`` and, separately, its parts (model velocity, forward kinematics,
IK) and the node's whole timer callback (step + building and publishing every message, no
subscribers). The model is fitted by ``learn()`` to synthetic reaches (R = 100 hidden neurons,
the paper's size) unless ``--model`` names a StableDS file.

Run: ``.venv/bin/python benchmarks/controller_step.py [--steps 20000] [--model reach.npz]
[--realtime-priority 0 50]`` (one run per priority; 0 is the default scheduler, >0 SCHED_FIFO).
Writes ``benchmarks/results/controller_step.md``.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from machine import print_report, report
from rclpy.parameter import Parameter
from results_log import RESULTS

from stable_ds_ros.demos.reaching import TARGET_POSTURE, reaching_model
from stable_ds_ros.learning import StableDS
from stable_ds_ros.nodes.controller import ControllerNode
from stable_ds_ros.robot import ArmController, ArmKinematics, SimulatedArm
from stable_ds_ros.robot.realtime import set_realtime_priority

REPORT = RESULTS / "controller_step.md"


def stats_us(ns: np.ndarray) -> dict:
    us = ns / 1e3
    return {"median": np.median(us), "p90": np.percentile(us, 90), "p99": np.percentile(us, 99),
            "max": us.max(), "n": len(us)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="timed controller steps")
    ap.add_argument("--model", type=Path, default=None, help="StableDS .npz (default: fit one)")
    ap.add_argument("--n-hidden", type=int, default=100, help="R of the fitted model")
    ap.add_argument("--realtime-priority", type=int, nargs="+", default=[0, 50],
                    help="run once per priority: 0 = default scheduler, >0 = SCHED_FIFO for "
                         "this process")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    machine = print_report()

    kin = ArmKinematics(rest=TARGET_POSTURE)
    target = kin.forward(np.array(TARGET_POSTURE))
    model = StableDS.load(args.model) if args.model else reaching_model(target, args.n_hidden)
    lines = [
        "# Controller step, in-process (no DDS)",
        "",
        f"Command: `python benchmarks/controller_step.py {' '.join(argv or sys.argv[1:])}`",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs shared with other work, "
        f"Python {platform.python_version()}; model R = {model.layer.n_hidden}, "
        f"{'file ' + str(args.model) if args.model else 'fitted by learn() on synthetic reaches'}.",
        "", "```", report(machine), "```", "",
    ]
    for priority in args.realtime_priority:
        lines += measure(args, kin, model, priority) + [""]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        REPORT.parent.mkdir(parents=True, exist_ok=True)
        REPORT.write_text(text)
        print(f"wrote {REPORT}")
    return 0


def _scheduler(priority: int) -> str:
    """Switch this process to ``priority`` (0: default scheduler); the mode, as a table title."""
    refused = set_realtime_priority(priority)
    if priority <= 0:
        return "default scheduler (SCHED_OTHER)"
    if refused:
        return f"default scheduler (SCHED_FIFO {priority} refused: {refused})"
    return f"SCHED_FIFO priority {priority}"


def measure(args, kin: ArmKinematics, model, priority: int) -> list[str]:
    """Time the step, its parts and the node callback under one scheduling mode; table lines."""
    mode = _scheduler(priority)
    try:
        load = f"{os.getloadavg()[0]:.2f}"
    except OSError:
        load = "n/a"
    push_kin = ArmKinematics(velocity_limit=100.0, null_space_gain=0.0)
    ctrl = ArmController(kin, model)
    rng = np.random.default_rng(0)
    initial = dict(zip(kin.joints, TARGET_POSTURE, strict=True))
    dt = 1.0 / ctrl.config.rate
    lo, hi = model.region

    step_ns = np.empty(args.steps, dtype=np.int64)
    statuses: dict[str, int] = {}
    k, now = 0, 0.0
    clock = time.perf_counter_ns
    while k < args.steps:
        sim = SimulatedArm(push_kin, initial=initial)
        sim.push(rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo)) - sim.hand())
        ctrl.reset()
        for _ in range(300):  # 3 s episodes: motion and convergence
            if k == args.steps:
                break
            names, positions = sim.names, sim.positions.tolist()
            t0 = clock()
            ctrl.update_state(names, positions, now)
            out = ctrl.step(now)
            step_ns[k] = clock() - t0
            statuses[out.status.name] = statuses.get(out.status.name, 0) + 1
            sim.command(kin.joints, out.q_target)
            sim.step(dt)
            now += dt
            k += 1

    # Parts, on states from the same distribution.
    X = rng.uniform(lo, hi, size=(2000, 3))
    qs = [kin.clip(np.array(TARGET_POSTURE) + rng.normal(scale=0.2, size=7)) for _ in range(2000)]
    parts = {}
    for label, fn in (
        ("model.velocity (1 point)", lambda i: model.velocity(X[i][None, :])),
        ("forward kinematics (pose)", lambda i: kin.pose(qs[i])),
        ("IK step (ik_velocity)",
         lambda i: kin.ik_velocity(qs[i], np.array([0.05, -0.02, 0.03]), dt)),
    ):
        ns = np.empty(len(X), dtype=np.int64)
        for i in range(len(X)):
            t0 = clock()
            fn(i)
            ns[i] = clock() - t0
        parts[label] = stats_us(ns)
    node_stats = _node_callback(model, args.steps // 4)
    _scheduler(0)

    rows = [("controller step (update_state + step)", stats_us(step_ns))] + list(parts.items())
    rows.append(("node timer callback (step + publish all)", node_stats))
    lines = [
        f"## {mode}; 1-min load average {load} at the start",
        "",
        f"Statuses over the timed steps: {dict(sorted(statuses.items()))}",
        "",
        "| what | median [us] | p90 [us] | p99 [us] | max [us] | n |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for label, st in rows:
        lines.append(f"| {label} | {st['median']:.1f} | {st['p90']:.1f} | {st['p99']:.1f} | "
                     f"{st['max']:.1f} | {st['n']} |")
    step = stats_us(step_ns)
    ok = step["median"] <= 100 and step["p99"] <= 300
    lines += ["", f"Targets: median <= 100 us, p99 <= 300 us. Measured: median "
                  f"{step['median']:.1f} us, p99 {step['p99']:.1f} us -> "
                  f"{'met' if ok else 'NOT met'}."]
    print("\n".join(lines), flush=True)
    return lines


def _node_callback(model, steps: int) -> dict:
    """Time ControllerNode's timer callback with a fed state; publishers have no subscribers."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = ControllerNode(context=context, parameter_overrides=[
            Parameter("rest_positions", value=[float(v) for v in TARGET_POSTURE]),
            Parameter("autostart", value=True),
            Parameter("trajectory_topic", value="/bench/joint_trajectory")])
        # An in-memory model, not a file: nothing to re-verify (the status says so).
        node.set_model(model, {"status": "uncertified", "proven": False, "verified": False,
                               "result": "in-memory benchmark model"}, "<benchmark>")
        sim = SimulatedArm(ArmKinematics(velocity_limit=100.0, null_space_gain=0.0),
                           initial=dict(zip(node.kinematics.joints, TARGET_POSTURE, strict=True)))
        sim.push([0.03, -0.03, 0.02])
        ns = np.empty(steps, dtype=np.int64)
        for k in range(steps):
            node.controller.update_state(sim.names, sim.positions.tolist(), node._now())
            t0 = time.perf_counter_ns()
            node._on_timer()
            ns[k] = time.perf_counter_ns() - t0
            if node._last_out is not None and node._last_out.command:
                sim.command(node.kinematics.joints, node._last_out.q_target)
            sim.step(0.01)
        node.destroy_node()
        return stats_us(ns)
    finally:
        rclpy.shutdown(context=context)


if __name__ == "__main__":
    sys.exit(main())
