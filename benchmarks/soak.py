"""Soak: controller + simulated arm at 100 Hz over DDS for minutes, a push every 10 s.

One lane of the main job (``stable_ds_ros.experiment.system.ArmSystem``: controller and simulated
arm as separate processes, torso + right arm, an isolated DDS domain on localhost), an L_ELM
model learned from ``bags/icub_kinesthetic``, the controller enabled through ``~/enable``.
Every ``--push-every`` seconds the hand is pushed to a random start in Omega (seeded); a push is
recovered when the hand comes within ``--tolerance`` of x* before the next one. Reported:

* resident memory (VmRSS) of the controller and the sim arm after the first push cycle and at
  the end (growth target <= 5 MB);
* pushes recovered, time to recover (median, max);
* loop jitter |period - 1/rate| of the controller's published joint commands (header stamps:
  the loop's clock), p50 / p99 / max;
* commands that are NaN/inf, outside the joint limits or faster than ``joint_velocity_limit``.

Run: ``MPLBACKEND=Agg .venv/bin/python benchmarks/soak.py --minutes 10``
(takes the minutes asked plus ~20 s; one core). Writes ``benchmarks/results/soak.md``.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import print_report, report
from results_log import RESULTS

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "icub_kinesthetic"
REPORT = RESULTS / "soak.md"
VELOCITY_LIMIT = 1.0  # the controller's joint_velocity_limit default [rad/s]


def rss_mb(pid: int) -> float:
    """Resident set size of process ``pid`` [MB] from /proc (nan where there is none)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


class CommandWatch:
    """Every joint command of one lane: stamps, and whatever breaks a limit."""

    def __init__(self, kinematics):
        self.kinematics = kinematics
        self.stamps: list[float] = []
        self.bad: list[str] = []
        self.count = 0

    def __call__(self, msg) -> None:
        self.count += 1
        self.stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
        q, qd = np.asarray(msg.position), np.asarray(msg.velocity)
        if not (np.isfinite(q).all() and np.isfinite(qd).all()):
            self.bad.append(f"non-finite command #{self.count}")
        elif not self.kinematics.within_limits(self.kinematics.select(msg.name, q), tol=1e-9):
            self.bad.append(f"command #{self.count} outside the joint limits")
        elif np.abs(qd).max(initial=0.0) > VELOCITY_LIMIT + 1e-9:
            self.bad.append(f"command #{self.count} at {np.abs(qd).max():.3f} rad/s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--push-every", type=float, default=10.0, help="[s]")
    ap.add_argument("--tolerance", type=float, default=0.005, help="recovered within [m]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=REPORT)
    args = ap.parse_args(argv)
    machine = print_report()

    from sensor_msgs.msg import JointState

    from stable_ds_ros.experiment.lanes import CHAIN, isolated_environment, posture_from_bag
    from stable_ds_ros.experiment.system import ArmSystem
    from stable_ds_ros.learn_job import LearnOptions, learn_model, load_demonstrations, save_model

    work = Path(tempfile.mkdtemp(prefix="soak_"))
    options = LearnOptions(candidate="elm", seed=args.seed)
    demos, figures = load_demonstrations(BAG, options)
    result = learn_model(demos, options, figures=figures, evaluate=False)
    path = save_model(result, work / "icub_elm.npz")
    model = result.model
    rng = np.random.default_rng(args.seed)
    lo, hi = model.region
    env = isolated_environment()
    pushes, recovered, recover_s = 0, 0, []
    with ArmSystem(path, posture_from_bag(BAG, CHAIN), work / "lane", env, n_lanes=1) as system:
        lane = system.lanes[0]
        watch = CommandWatch(system.kinematics)
        system.node.create_subscription(
            JointState, lane.topic("stable_ds_controller/joint_command"), watch, 200)
        system.enable(timeout=60.0)
        system.wait_ready(model.target, 0.02, timeout=60.0)
        pids = {name: proc.pid for name, proc in lane.processes.items()}
        rss0, rss_max = None, {name: 0.0 for name in pids}
        t_start = time.monotonic()
        end = t_start + 60.0 * args.minutes
        print(f"soak: {args.minutes} min, push every {args.push_every} s, pids {pids}", flush=True)
        while time.monotonic() < end:
            t_push = time.monotonic()
            start = rng.uniform(lo, hi)
            system.push(lane, start - lane.hand)
            pushes += 1
            deadline = min(end, t_push + args.push_every)
            # Leave the hand a moment to move away before judging the recovery.
            system.spin_until(lambda: np.linalg.norm(lane.hand - model.target) > 2 * args.tolerance,
                              1.0)
            if system.spin_until(lambda: np.linalg.norm(lane.hand - model.target) < args.tolerance,
                                 max(0.0, deadline - time.monotonic())):
                recovered += 1
                recover_s.append(time.monotonic() - t_push)
            system.spin_until(lambda: False, max(0.0, deadline - time.monotonic()))
            rss = {name: rss_mb(pid) for name, pid in pids.items()}
            rss_max = {name: max(rss_max[name], rss[name]) for name in pids}
            if rss0 is None:
                rss0 = rss  # after the first cycle: imports, model and DDS discovery are done
            if pushes % 6 == 0:
                print(f"  {(time.monotonic() - t_start) / 60:.1f} min: {recovered}/{pushes} "
                      f"recovered, RSS {', '.join(f'{k} {v:.1f} MB' for k, v in rss.items())}",
                      flush=True)
        rss1 = {name: rss_mb(pid) for name, pid in pids.items()}
        seconds = time.monotonic() - t_start
    stamps = np.asarray(watch.stamps)
    periods = np.diff(stamps)
    jitter_ms = np.abs(periods - 0.01) * 1e3
    growth = {name: rss1[name] - rss0[name] for name in pids}
    load = os.getloadavg()[0]
    lines = [
        f"# Soak: controller + simulated arm at 100 Hz over DDS, {args.minutes:g} min",
        "",
        f"Command: `MPLBACKEND=Agg .venv/bin/python benchmarks/soak.py --minutes {args.minutes:g}`"
        f" (push every {args.push_every:g} s, seed {args.seed}). Machine: {platform.machine()}, "
        f"{os.cpu_count()} CPUs shared with other work; 1-min load average {load:.2f} at the end. "
        "One lane of the main job (torso + right arm, L_ELM model from bags/icub_kinesthetic, "
        "controller enabled by ~/enable). RSS baseline after the first push cycle.",
        "", "```", report(machine), "```", "",
        "| figure | value | target |",
        "|---|---:|---|",
    ]
    for name in pids:
        lines.append(f"| {name} RSS start / end / max [MB] | {rss0[name]:.1f} / {rss1[name]:.1f}"
                     f" / {rss_max[name]:.1f} | |")
        lines.append(f"| {name} RSS growth [MB] | {growth[name]:+.2f} | <= 5 |")
    med = f"{np.median(recover_s):.2f}" if recover_s else "-"
    mx = f"{np.max(recover_s):.2f}" if recover_s else "-"
    lines += [
        f"| pushes recovered within {args.tolerance * 1000:g} mm | {recovered} / {pushes} | all |",
        f"| time to recover median / max [s] | {med} / {mx} | |",
        f"| joint commands | {watch.count} in {seconds:.0f} s | |",
        f"| loop jitter p50 / p99 / max [ms] | {np.median(jitter_ms):.3f} / "
        f"{np.percentile(jitter_ms, 99):.3f} / {jitter_ms.max():.3f} | |",
        f"| periods > 15 ms | {int(np.sum(periods > 0.015))} | |",
        f"| commands NaN, outside limits or > {VELOCITY_LIMIT} rad/s | {len(watch.bad)} | 0 |",
    ]
    if watch.bad:
        lines += ["", "First bad commands: " + "; ".join(watch.bad[:5])]
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"written to {args.out}")
    ok = recovered == pushes and not watch.bad and all(g <= 5.0 for g in growth.values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
