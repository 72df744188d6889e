"""Helpers for the bag tests: synthetic joint-state and pose bags, and a toy kinematics."""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PointStamped, PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from stable_ds_ros.bags import BagWriter, to_time

T0_NS = 1_700_000_000 * 1_000_000_000


def joint_state(names, positions, stamp_ns: int) -> JointState:
    msg = JointState()
    msg.header.stamp = to_time(stamp_ns)
    msg.name = list(names)
    msg.position = [float(p) for p in positions]
    return msg


class ToyKinematics:
    """Three prismatic joints along x, y, z: the hand position is the joint vector."""

    joints = ("jx", "jy", "jz")

    @staticmethod
    def forward(q):
        return np.asarray(q, dtype=float).copy()


def smooth_move(start, end, n: int) -> np.ndarray:
    """``n`` positions (n, d) from ``start`` to ``end`` along a minimum-jerk profile."""
    tau = np.linspace(0.0, 1.0, n)
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    return np.asarray(start) + s[:, None] * (np.asarray(end) - np.asarray(start))


def write_joint_bag(path, segments, rate=100.0, names=("jz", "extra", "jx", "jy"),
                    rest=50, markers=False, stamp_of=None) -> BagWriter:
    """A JointState bag: each segment (n, 3) a movement of the toy arm, rests between.

    ``names`` fixes the order in the message (toy joints plus an extra one);
    ``stamp_of(k, ns)`` may change the header stamp of sample ``k``.
    """
    order = [("jx", "jy", "jz").index(n) if n in ("jx", "jy", "jz") else None for n in names]
    rows = []
    for seg in segments:
        seg = np.asarray(seg, dtype=float)
        rows += [(seg[0], None)] * rest
        rows.append((seg[0], "start") if markers else (seg[0], None))
        rows += [(p, None) for p in seg[1:]]
        rows.append((seg[-1], "stop") if markers else (seg[-1], None))
        rows += [(seg[-1], None)] * rest
    dt = int(round(1e9 / rate))
    with BagWriter(path) as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        if markers:
            bag.add_topic("/demonstration", "std_msgs/msg/String")
        for k, (p, marker) in enumerate(rows):
            ns = T0_NS + k * dt
            values = [p[j] if j is not None else 0.5 for j in order]
            header_ns = stamp_of(k, ns) if stamp_of else ns
            if marker == "start":
                bag.write("/demonstration", String(data="start"), ns)
            bag.write("/joint_states", joint_state(names, values, header_ns), ns)
            if marker == "stop":
                bag.write("/demonstration", String(data="stop"), ns + 1)
    return bag


def write_pose_bag(path, positions, rate=100.0, kind="pose"):
    dt = int(round(1e9 / rate))
    with BagWriter(path) as bag:
        for k, p in enumerate(np.asarray(positions, dtype=float)):
            ns = T0_NS + k * dt
            if kind == "pose":
                msg = PoseStamped()
                msg.header.stamp = to_time(ns)
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, p)
                bag.write("/pose", msg, ns)
            else:
                msg = PointStamped()
                msg.header.stamp = to_time(ns)
                msg.point.x, msg.point.y, msg.point.z = map(float, p)
                bag.write("/point", msg, ns)
