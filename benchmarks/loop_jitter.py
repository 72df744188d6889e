"""Loop period jitter of the controller at 100 Hz over DDS (controller and sim arm as processes).

Starts ``stable_ds_ros.nodes.sim_arm`` and ``stable_ds_ros.nodes.controller`` as separate
processes with a model fitted by ``learn()`` on synthetic reaches, pushes the hand every 3 s so
the arm keeps moving, and records every ``~/joint_command``: its header stamp (the controller's
clock when the loop published) and its arrival time here. Jitter is ``|period - 1/rate|``.

Run: ``.venv/bin/python benchmarks/loop_jitter.py [--duration 60] [--realtime-priority 0 50]``
(one run per priority; 0 is the default scheduler, >0 SCHED_FIFO for the controller loop).
Writes ``benchmarks/results/loop_jitter.md``.
"""
from __future__ import annotations

import argparse
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import Vector3Stamped
from machine import print_report, report
from rclpy.executors import SingleThreadedExecutor
from results_log import RESULTS
from sensor_msgs.msg import JointState

from stable_ds_ros.demos.reaching import TARGET_POSTURE, reaching_model
from stable_ds_ros.nodes.domain import isolate
from stable_ds_ros.robot import ArmKinematics

REPORT = RESULTS / "loop_jitter.md"


def _floats(values) -> str:
    return "[" + ", ".join(f"{float(v):.6f}" for v in values) + "]"


def jitter_row(label: str, times_s: np.ndarray, period: float) -> tuple[str, dict]:
    periods = np.diff(times_s)
    jitter_ms = np.abs(periods - period) * 1e3
    return label, {
        "period_mean": periods.mean() * 1e3,
        "median": np.median(jitter_ms),
        "p99": np.percentile(jitter_ms, 99),
        "max": jitter_ms.max(),
        "late": int(np.sum(periods > 1.5 * period)),
        "n": len(periods),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="measured seconds")
    ap.add_argument("--rate", type=float, default=100.0, help="controller rate [Hz]")
    ap.add_argument("--realtime-priority", type=int, nargs="+", default=[0, 50],
                    help="controller SCHED_FIFO priorities to run, 0 = default scheduler (one "
                         "run each)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    machine = print_report()
    isolate()  # a DDS domain of this run's own, on this machine only

    kin = ArmKinematics()
    target = kin.forward(np.array(TARGET_POSTURE))
    tmp = Path(tempfile.mkdtemp(prefix="loop_jitter_"))
    model = reaching_model(target, 100)
    model_path = model.save(tmp / "reach.npz")
    tables = []
    for priority in args.realtime_priority:
        tables += run(args, tmp, model_path, priority) + [""]
    text = "\n".join([
        f"# Controller loop jitter at {args.rate:g} Hz over {args.duration:g} s (DDS, separate "
        "processes)",
        "",
        f"Command: `python benchmarks/loop_jitter.py {' '.join(argv or sys.argv[1:])}`",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs shared with other work; rclpy "
        f"SingleThreadedExecutor timer; RMW "
        f"{os.environ.get('RMW_IMPLEMENTATION', 'default (Fast DDS)')}. "
        "Jitter = |period - 1/rate|; 'publish stamps' are the controller's header stamps (its "
        "loop), 'arrival' adds DDS delivery to another process.",
        "", "```", report(machine), "```", "",
    ] + tables)
    print(text)
    if not args.no_write:
        REPORT.parent.mkdir(parents=True, exist_ok=True)
        REPORT.write_text(text)
        print(f"wrote {REPORT}")
    return 0


def run(args, tmp: Path, model_path: Path, priority: int) -> list[str]:
    """One measurement with the controller at SCHED_FIFO ``priority`` (0: default); table lines."""
    params = tmp / f"params_{priority}.yaml"
    params.write_text(
        "stable_ds_controller:\n  ros__parameters:\n"
        f"    model_path: '{model_path}'\n    rate: {args.rate}\n"
        f"    realtime_priority: {priority}\n    autostart: true\n"
        f"    rest_positions: {_floats(TARGET_POSTURE)}\n"
        "stable_ds_sim_arm:\n  ros__parameters:\n"
        f"    initial_positions: {_floats(TARGET_POSTURE)}\n"
    )
    procs = [subprocess.Popen([sys.executable, "-m", mod, "--ros-args", "--params-file",
                               str(params)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for mod in ("stable_ds_ros.nodes.sim_arm", "stable_ds_ros.nodes.controller")]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("loop_jitter_probe", context=context)
    stamps, arrivals = [], []

    def on_command(msg: JointState) -> None:
        arrivals.append(time.perf_counter())
        stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    node.create_subscription(JointState, "/stable_ds_controller/joint_command", on_command, 100)
    push = node.create_publisher(Vector3Stamped, "/stable_ds_sim_arm/push", 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    rng = np.random.default_rng(0)
    try:
        deadline = time.monotonic() + 60.0
        while len(stamps) < 100 and time.monotonic() < deadline:  # startup and discovery
            executor.spin_once(timeout_sec=0.05)
        if len(stamps) < 100:
            raise RuntimeError("no joint commands from the controller within 60 s")
        stamps.clear()
        arrivals.clear()
        start = time.monotonic()
        next_push = start
        while time.monotonic() - start < args.duration:
            if time.monotonic() >= next_push:
                msg = Vector3Stamped()
                msg.header.frame_id = "root_link"
                vector = msg.vector
                vector.x, vector.y, vector.z = (float(c) for c in rng.uniform(-0.03, 0.03, 3))
                push.publish(msg)
                next_push += 3.0
            executor.spin_once(timeout_sec=0.05)
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)

    period = 1.0 / args.rate
    rows = [jitter_row("publish stamps (controller loop)", np.array(stamps), period),
            jitter_row("arrival at a subscriber (loop + DDS)", np.array(arrivals), period)]
    try:
        load = f"{os.getloadavg()[0]:.2f}"
    except OSError:
        load = "n/a"
    mode = f"SCHED_FIFO priority {priority}" if priority else "default scheduler (SCHED_OTHER)"
    lines = [
        f"## Controller under {mode}; 1-min load average {load} at the end",
        "",
        "| series | mean period [ms] | median jitter [ms] | p99 jitter [ms] | max jitter [ms] | "
        "periods > 1.5 T | n |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, st in rows:
        lines.append(f"| {label} | {st['period_mean']:.3f} | {st['median']:.3f} | "
                     f"{st['p99']:.3f} | {st['max']:.3f} | {st['late']} | {st['n']} |")
    p99 = rows[0][1]["p99"]
    lines += ["", f"Target: p99 jitter <= 2 ms. Controller publish stamps: {p99:.3f} ms -> "
                  f"{'met' if p99 <= 2.0 else 'NOT met'}."]
    print("\n".join(lines), flush=True)
    return lines


if __name__ == "__main__":
    sys.exit(main())
