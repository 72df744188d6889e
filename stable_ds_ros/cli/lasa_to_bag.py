"""``stable-ds-lasa-to-bag``: LASA handwriting shapes as task-space rosbag2 bags.

One bag per shape: its demonstrations one after another as ``geometry_msgs/PoseStamped`` on
``/pose`` (metres, z = 0, target at the origin), each between ``start`` / ``stop`` markers on
``/demonstration`` with a short rest around it. Read them back with
``extract_demonstrations(bag, source="pose", topic="/pose", rest_speed=1e-4)`` (LASA moves
slowly: tens of mm/s).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String

from ..bags import BagWriter, to_time
from ..demos.samples import MARKER, MARKER_TOPIC
from ..learning.lasa import REPORT_SHAPES, load_lasa

POSE_TOPIC = "/pose"


def write_lasa_bag(shape: str, out, n_demos: int | None = None, rest: float = 0.5,
                   frame_id: str = "lasa", start_time: float = 1_700_000_000.0) -> Path:
    """Write the demonstrations of LASA ``shape`` as a bag at ``out`` (must not exist)."""
    demos = load_lasa(shape, n_demos=n_demos)
    t = start_time

    with BagWriter(out) as bag:
        bag.add_topic(POSE_TOPIC, "geometry_msgs/msg/PoseStamped")
        bag.add_topic(MARKER_TOPIC, MARKER)
        for demo in demos:
            dt = float(np.median(np.diff(demo.times)))
            positions = demo.positions * 1e-3  # LASA is in mm
            rests = int(round(rest / dt))
            padded = np.concatenate([np.repeat(positions[:1], rests, axis=0), positions,
                                     np.repeat(positions[-1:], rests, axis=0)])
            times = t + np.r_[np.arange(rests) * dt, rest + demo.times - demo.times[0],
                              rest + demo.times[-1] - demo.times[0] + (1 + np.arange(rests)) * dt]
            stamps_ns = np.round(times * 1e9).astype(np.int64)
            bag.write(MARKER_TOPIC, String(data="start"), int(stamps_ns[0]))
            for ns, point in zip(stamps_ns.tolist(), padded, strict=True):
                msg = PoseStamped()
                msg.header.stamp = to_time(ns)
                msg.header.frame_id = frame_id
                msg.pose.position.x, msg.pose.position.y = float(point[0]), float(point[1])
                msg.pose.orientation.w = 1.0
                bag.write(POSE_TOPIC, msg, ns)
            bag.write(MARKER_TOPIC, String(data="stop"), int(stamps_ns[-1]) + 1)
            t = times[-1] + rest
    return Path(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="stable-ds-lasa-to-bag",
        description="Write LASA handwriting shapes as rosbag2 bags of PoseStamped (one per shape).")
    parser.add_argument("--out", required=True, help="folder that receives one bag per shape")
    parser.add_argument("--shapes", nargs="+", default=list(REPORT_SHAPES),
                        help=f"LASA shape names (default: {' '.join(REPORT_SHAPES)})")
    parser.add_argument("--n-demos", type=int, default=None,
                        help="demonstrations per shape (default: all 7)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    try:
        for shape in args.shapes:
            path = write_lasa_bag(shape, out / shape, n_demos=args.n_demos)
            print(f"wrote {path}")
    except (ValueError, OSError) as exc:
        print(f"stable-ds-lasa-to-bag: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
