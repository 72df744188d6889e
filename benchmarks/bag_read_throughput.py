"""Reading throughput of ``BagReader``: JointState messages per second, per storage and codec.

Writes a bag of iCub-sized JointState messages (10 joints, positions and velocities) per
configuration, then times full reads: raw CDR bytes, and deserialized rclpy messages. Best of
``--repeat`` runs. Writes ``benchmarks/results/bag_read_throughput.txt``.

Run: ``.venv/bin/python benchmarks/bag_read_throughput.py [--messages 50000]``.
"""
from __future__ import annotations

import argparse
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from results_log import machine_line, publish
from sensor_msgs.msg import JointState

from stable_ds_ros.bags import BagReader, BagWriter
from stable_ds_ros.bags.cdr import canonical_cdr

NAMES = ["torso_yaw", "torso_roll", "torso_pitch", "r_shoulder_pitch", "r_shoulder_roll",
         "r_shoulder_yaw", "r_elbow", "r_wrist_prosup", "r_wrist_pitch", "r_wrist_yaw"]


def _messages(n: int):
    rng = np.random.default_rng(0)
    for k in range(n):
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 10_000_000, 1_000_000_000)
        msg.name = NAMES
        msg.position = rng.normal(size=10).tolist()
        msg.velocity = rng.normal(size=10).tolist()
        yield k * 10_000_000 + 1, msg


def _write_sqlite(path: Path, n: int) -> None:
    """A minimal rosbag2 sqlite3 file (topics and messages tables) with the same messages."""
    path.mkdir()
    connection = sqlite3.connect(path / "bag_0.db3")
    connection.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, "
                       "type TEXT NOT NULL, serialization_format TEXT NOT NULL, "
                       "offered_qos_profiles TEXT NOT NULL)")
    connection.execute("CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,"
                       " timestamp INTEGER NOT NULL, data BLOB NOT NULL)")
    connection.execute("INSERT INTO topics VALUES (1, '/joint_states', "
                       "'sensor_msgs/msg/JointState', 'cdr', '')")
    connection.executemany("INSERT INTO messages(topic_id, timestamp, data) VALUES (1, ?, ?)",
                           ((ns, canonical_cdr(serialize_message(m), JointState))
                            for ns, m in _messages(n)))
    connection.commit()
    connection.close()


def _best(fn, repeat: int) -> tuple[float, int]:
    best, count = float("inf"), 0
    for _ in range(repeat):
        start = time.perf_counter()
        count = fn()
        best = min(best, time.perf_counter() - start)
    return best, count


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=50_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        configs = [("mcap", "zstd"), ("mcap", "lz4"), ("mcap", "none"), ("sqlite3", "-")]
        for storage, codec in configs:
            path = Path(tmp) / f"{storage}_{codec}"
            if storage == "mcap":
                with BagWriter(path, compression=codec) as bag:
                    for ns, msg in _messages(args.messages):
                        bag.write("/joint_states", msg, ns)
            else:
                _write_sqlite(path, args.messages)
            reader = BagReader(path)
            size = sum(f.stat().st_size for f in reader.files) / 1e6
            raw_s, n_raw = _best(lambda r=reader: sum(1 for _ in r.raw_messages()), args.repeat)
            msg_s, n_msg = _best(lambda r=reader: sum(1 for _ in r.messages()), args.repeat)
            assert n_raw == n_msg == args.messages
            rows.append(f"{storage:>8} {codec:>5} {n_msg:>8d} {size:>8.2f} "
                        f"{n_raw / raw_s:>12,.0f} {n_msg / msg_s:>14,.0f}")
    header = (f"{'storage':>8} {'codec':>5} {'messages':>8} {'MB':>8} {'raw msg/s':>12} "
              f"{'rclpy msg/s':>14}")
    publish("bag_read_throughput", "\n".join(
        [f"JointState (10 joints), best of {args.repeat}; {machine_line()}", header, *rows]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
