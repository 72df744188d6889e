"""Replay timing: ``stable-ds-bag-play`` in one process, a subscriber in another.

For every pair of consecutive ``/joint_states`` messages the subscriber's inter-arrival time is
compared with the recorded log-time interval divided by the rate; the table gives the error
percentiles for two arrival clocks: ``dds``, the middleware's reception timestamp in the
subscriber process (``MessageInfo.received_timestamp``), and ``callback``, the time the Python
executor ran the callback (adds the subscriber's own scheduling delay on a loaded machine).
Writes ``benchmarks/results/bag_replay_timing.txt``.

Run: ``MPLBACKEND=Agg .venv/bin/python benchmarks/bag_replay_timing.py [--rate 1.0]``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from results_log import machine_line, publish
from sensor_msgs.msg import JointState

from stable_ds_ros.bags import BagReader
from stable_ds_ros.nodes.domain import isolate
from stable_ds_ros.robot.realtime import set_realtime_priority

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "icub_kinesthetic"


def measure(bag: Path, rate: float, priority: int, topic: str = "/joint_states") -> dict:
    if priority:
        refused = set_realtime_priority(priority)
        if refused:
            raise RuntimeError(f"SCHED_FIFO refused: {refused}")
    recorded = np.array([t for _, _, t in BagReader(bag).raw_messages([topic])], dtype=np.int64)
    isolate()  # a DDS domain of this run's own, on this machine only
    rclpy.init()
    node = rclpy.create_node("replay_timing_probe")
    arrivals: list[int] = []
    received: list[int] = []

    def on_message(_msg, info) -> None:
        arrivals.append(time.monotonic_ns())
        received.append(int(info["received_timestamp"]))

    node.create_subscription(JointState, topic, on_message,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
                             raw=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    player = subprocess.Popen(
        [sys.executable, "-m", "stable_ds_ros.nodes.bag_play", str(bag), "--topics", topic,
         "--rate", str(rate), "--wait-for-subscribers", "1", "--priority", str(priority)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while player.poll() is None or len(arrivals) < len(recorded):
            executor.spin_once(timeout_sec=0.05)
            if player.poll() is not None and len(arrivals) < len(recorded):
                # the player has finished; drain what is still in flight, then stop
                for _ in range(20):
                    executor.spin_once(timeout_sec=0.05)
                break
    finally:
        out, err = player.communicate(timeout=30)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    if player.returncode != 0:
        raise RuntimeError(f"player exited {player.returncode}: {err.strip()}")
    n = min(len(arrivals), len(recorded))
    expected = np.diff(recorded[:n]) / rate
    result = {"sent": len(recorded), "received": len(arrivals),
              "mean_interval_ms": expected.mean() * 1e-6}
    for clock, times in (("dds", received), ("callback", arrivals)):
        error_ms = np.abs(np.diff(np.array(times[:n], dtype=np.int64)) - expected) * 1e-6
        result[clock] = [np.percentile(error_ms, q) for q in (50, 95, 99)] + [error_ms.max()]
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag", default=str(BAG))
    parser.add_argument("--rate", type=float, nargs="+", default=[1.0])
    parser.add_argument("--priority", type=int, default=0,
                        help="SCHED_FIFO priority of player and subscriber (0: normal)")
    args = parser.parse_args()
    rows = []
    for rate in args.rate:
        r = measure(Path(args.bag), rate, args.priority)
        for clock in ("dds", "callback"):
            p50, p95, p99, worst = r[clock]
            rows.append(f"{rate:>5.2f} {clock:>8} {r['sent']:>6d} {r['received']:>8d} "
                        f"{r['mean_interval_ms']:>7.2f} {p50:>8.3f} {p95:>8.3f} {p99:>8.3f} "
                        f"{worst:>8.3f}")
    header = ("rate    clock   sent received  dt[ms]  err_p50  err_p95  err_p99  err_max   "
              "(inter-arrival error, ms)")
    policy = (f"SCHED_FIFO {args.priority}" if args.priority else
              f"normal (SCHED_OTHER), nice {os.nice(0)}")
    publish("bag_replay_timing", "\n".join(
        [f"bag: {args.bag}", f"scheduling: {policy}; {machine_line()}", header, *rows]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
