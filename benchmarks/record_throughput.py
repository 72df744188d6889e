"""Recorder throughput: a 32-joint JointState stream at 1 kHz over DDS, recorded without loss?

Three processes: this one (orchestration), ``stable-ds-record`` (``python -m
stable_ds_ros.nodes.record``) and a publisher (this file with ``--publisher``), which waits for
the recorder's subscription, publishes ``rate * duration`` messages (reliable, KEEP_ALL: a
full reader holds the writer back instead of losing a sample) on an absolute 1 kHz schedule,
waits until the recorder has acknowledged all of them and exits. The recorder is then stopped
with SIGINT and the bag is read back with rosbags. The table gives messages published vs
recorded, the recorder's CPU time as a share of one core (from ``/proc/<pid>/stat`` over the
stream, and from ``wait4`` over its whole life) and the publisher's timing.

Writes ``benchmarks/results/record_throughput.md`` (appends one section per run).

Run: ``.venv/bin/python benchmarks/record_throughput.py [--duration 60] [--rate 1000]``.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import print_report, report
from results_log import RESULTS

from stable_ds_ros.nodes.domain import isolate

REPORT = RESULTS / "record_throughput.md"
JOINTS = 32
_TICK = os.sysconf("SC_CLK_TCK")


def publisher(rate: float, duration: float) -> int:
    """The ``--publisher`` process: stream, then print ``sent N p99 max acked span``."""
    import numpy as np
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("record_throughput_publisher")
    pub = node.create_publisher(JointState, "/joint_states", QoSProfile(
        history=HistoryPolicy.KEEP_ALL, depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() < 1:  # polling the graph: discovery runs in DDS threads
        if time.monotonic() > deadline:
            print("error: the recorder never subscribed", flush=True)
            return 1
        time.sleep(0.01)
    print("matched", flush=True)
    msg = JointState()
    msg.name = [f"joint_{i}" for i in range(JOINTS)]
    n = int(round(rate * duration))
    period = 1.0 / rate
    lateness = np.empty(n)
    start = time.monotonic() + 0.05
    for k in range(n):
        due = start + k * period
        remaining = due - time.monotonic()
        if remaining > 0.0005:
            time.sleep(remaining - 0.0005)
        while time.monotonic() < due:
            pass
        lateness[k] = time.monotonic() - due
        stamp = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.position = [k * 1e-3 + j for j in range(JOINTS)]
        msg.velocity = [0.1] * JOINTS
        msg.effort = [0.0] * JOINTS
        pub.publish(msg)
    span = time.monotonic() - start
    acked = pub.wait_for_all_acked(Duration(seconds=60))
    print(f"sent {n} {np.percentile(lateness, 99) * 1e3:.3f} {lateness.max() * 1e3:.3f} "
          f"{int(acked)} {span:.3f}", flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` from ``/proc/<pid>/stat``."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICK


def measure(rate: float, duration: float, compression: str) -> dict:
    isolate()  # a DDS domain of this run's own, on this machine only
    from rosbags.rosbag2 import Reader

    folder = Path(tempfile.mkdtemp(prefix="record_throughput_"))
    bag = folder / "bag"
    log = open(folder / "recorder.log", "w")
    recorder = subprocess.Popen(
        [sys.executable, "-m", "stable_ds_ros.nodes.record", "--topics", "/joint_states",
         "--out", str(bag), "--compression", compression], stderr=log)
    born = time.monotonic()
    pub = subprocess.Popen([sys.executable, __file__, "--publisher", "--rate", str(rate),
                            "--duration", str(duration)], stdout=subprocess.PIPE, text=True)
    first = pub.stdout.readline().strip()
    if first != "matched":
        recorder.kill()
        raise RuntimeError(f"publisher: {first}")
    cpu0, wall0 = cpu_seconds(recorder.pid), time.monotonic()
    last = pub.stdout.readline().split()
    cpu1, wall1 = cpu_seconds(recorder.pid), time.monotonic()
    pub.wait(timeout=60)
    if not last or last[0] != "sent":
        recorder.kill()
        raise RuntimeError(f"publisher ended with {last}")
    recorder.send_signal(signal.SIGINT)
    _pid, status, usage = os.wait4(recorder.pid, 0)
    recorder.returncode = os.waitstatus_to_exitcode(status)
    died = time.monotonic()
    log.close()
    if recorder.returncode != 0:
        raise RuntimeError(f"recorder exited {recorder.returncode}: "
                           f"{(folder / 'recorder.log').read_text()[-2000:]}")
    with Reader(bag) as reader:
        recorded = sum(1 for c, _t, _raw in reader.messages() if c.topic == "/joint_states")
    size = sum(p.stat().st_size for p in bag.iterdir())
    return {
        "published": int(last[1]), "recorded": recorded, "acked": last[4] == "1",
        "late_p99_ms": float(last[2]), "span_s": float(last[5]), "late_max_ms": float(last[3]),
        "stream_s": wall1 - wall0, "cpu_stream": (cpu1 - cpu0) / (wall1 - wall0),
        "cpu_life": (usage.ru_utime + usage.ru_stime) / (died - born),
        "life_s": died - born, "max_rss_mb": usage.ru_maxrss / 1024, "bag_mb": size / 1e6,
        "bag": bag,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="messages per second")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of streaming")
    parser.add_argument("--compression", default="none", help="recorder --compression")
    parser.add_argument("--publisher", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publisher:
        return publisher(args.rate, args.duration)
    machine = print_report()
    load = os.getloadavg()[0]
    r = measure(args.rate, args.duration, args.compression)
    lost = r["published"] - r["recorded"]
    rows = [
        "| what | value |", "|---|---:|",
        f"| messages published | {r['published']} |",
        f"| messages recorded (read back by rosbags) | {r['recorded']} |",
        f"| lost | {lost} |",
        f"| all acknowledged by the recorder's reader | {r['acked']} |",
        f"| publishing span [s] (achieved rate [msg/s]) | {r['span_s']:.2f} "
        f"({r['published'] / r['span_s']:.0f}) |",
        f"| stream duration incl. the final acknowledgement [s] | {r['stream_s']:.2f} |",
        f"| recorder CPU during the stream [% of one core] | {100 * r['cpu_stream']:.1f} |",
        f"| recorder CPU over its life ({r['life_s']:.1f} s, start-up and close included) "
        f"[% of one core] | {100 * r['cpu_life']:.1f} |",
        f"| recorder peak RSS [MB] | {r['max_rss_mb']:.0f} |",
        f"| bag size [MB] (compression {args.compression}) | {r['bag_mb']:.1f} |",
        f"| publisher lateness p99 / max [ms] | {r['late_p99_ms']:.2f} / "
        f"{r['late_max_ms']:.2f} |",
    ]
    verdict = "nothing lost" if lost == 0 else f"LOST {lost} MESSAGES"
    section = "\n".join([
        f"## {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}: {JOINTS}-joint JointState "
        f"at {args.rate:g} Hz for {args.duration:g} s over DDS -- {verdict}", "",
        f"Command: `python benchmarks/record_throughput.py --rate {args.rate:g} --duration "
        f"{args.duration:g} --compression {args.compression}`",
        f"Machine: {os.cpu_count()} cores shared with other work, 1-min load average "
        f"{load:.2f} at the start; Python {sys.version.split()[0]}, rmw_fastrtps (wheels).", "",
        "```", report(machine), "```", "",
        *rows, ""])
    print(section)
    REPORT.parent.mkdir(parents=True, exist_ok=True)
    new = not REPORT.exists()
    with REPORT.open("a", encoding="utf-8") as stream:
        if new:
            stream.write("# Recorder throughput (`benchmarks/record_throughput.py`)\n\n")
        stream.write(section + "\n")
    return 0 if lost == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
