"""A synthetic kinesthetic teaching session of any arm, recorded as a rosbag2 bag.

The session of :mod:`stable_ds_ros.demos.icub_teaching` (around the tower, three times, with
rests and ``start`` / ``stop`` markers on ``/demonstration``) with the tower moved where the
arm's hand is at its rest posture: the waypoints keep their shape and are translated so that
the middle of their bounding box is the hand position of
:meth:`~stable_ds_ros.robot.kinematics.ArmKinematics.home`. Every joint of the URDF is published
on ``/joint_states`` (the chain's from the IK, the others where the kinematics locks them), in
an order shuffled anew for each message when ``shuffle``.

Run ``python -m stable_ds_ros.demos.arm_teaching --urdf-path U --ee-frame E --out DIR``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..bags import BagWriter, to_time
from ..robot.description import RobotDescription
from ..robot.kinematics import ArmKinematics
from .icub_teaching import TOWER_PATH, TeachingConfig, teaching_session
from .samples import MARKER, MARKER_TOPIC


def arm_waypoints(kinematics: ArmKinematics, scale: float = 1.0) -> np.ndarray:
    """:data:`TOWER_PATH` scaled by ``scale`` about its middle and centred on the hand at home.

    Returns an array (k, 3) [m] in the chain's base frame.
    """
    if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
    middle = 0.5 * (TOWER_PATH.min(axis=0) + TOWER_PATH.max(axis=0))
    return kinematics.forward(kinematics.home()) + scale * (TOWER_PATH - middle)


def write_arm_teaching_bag(out, kinematics: ArmKinematics, seed: int = 0,
                           cfg: TeachingConfig | None = None, *, scale: float = 1.0,
                           shuffle: bool = True, start_time: float = 1_700_000_000.0
                           ) -> tuple[Path, np.ndarray]:
    """Write the teaching session of ``kinematics`` as a bag at ``out`` (``cfg`` default
    :class:`TeachingConfig`).

    Returns
    -------
    path : Path
    end_posture : ndarray, shape (n,)
        Chain joints [rad] of the last sample (noise-free): its hand position is the target.
    """
    cfg = TeachingConfig() if cfg is None else cfg
    waypoints = arm_waypoints(kinematics, scale)
    times, q, markers, kin = teaching_session(seed, cfg, kinematics, waypoints)
    rng = np.random.default_rng([seed, 1])
    names = np.array(kin.model_joint_names)
    chain = np.array([list(names).index(j) for j in kin.joints])
    full = np.tile([kin.model_positions[n] for n in names], (len(times), 1))
    full[:, chain] = q + rng.normal(0.0, cfg.encoder_noise, q.shape)
    velocity = np.zeros_like(full)
    velocity[:, chain] = np.gradient(q, times, axis=0)
    stamps_ns = np.round((start_time + times) * 1e9).astype(np.int64)
    log_ns = stamps_ns + int(cfg.transport_delay * 1e9)
    orders = (np.argsort(rng.random((len(times), len(names))), axis=1) if shuffle
              else np.tile(np.arange(len(names)), (len(times), 1)))
    events = [(int(log_ns[k]), 0, k) for k in range(len(times))]
    events += [(int(round((start_time + tm) * 1e9)), 1, text) for tm, text in markers]
    with BagWriter(out) as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        bag.add_topic(MARKER_TOPIC, MARKER)
        for log_time, kind, item in sorted(events, key=lambda e: (e[0], e[1])):
            if kind == 1:
                bag.write(MARKER_TOPIC, String(data=item), log_time)
                continue
            order = orders[item]
            msg = JointState()
            msg.header.stamp = to_time(stamps_ns[item])
            msg.name = names[order].tolist()
            msg.position = full[item, order].tolist()
            msg.velocity = velocity[item, order].tolist()
            bag.write("/joint_states", msg, log_time)
    return Path(out), q[-1].copy()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stable_ds_ros.demos.arm_teaching",
        description="Write a synthetic kinesthetic teaching bag of any arm (three "
                    "demonstrations around a tower in front of its hand).")
    parser.add_argument("--out", required=True, help="bag folder to create (must not exist)")
    parser.add_argument("--urdf-path", default="", help="URDF file (default: the iCub)")
    parser.add_argument("--joints", nargs="+", default=[], help="chain joints")
    parser.add_argument("--ee-frame", default="", help="hand frame")
    parser.add_argument("--base-frame", default="", help="base frame")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--scale", type=float, default=1.0, help="size of the tower path")
    args = parser.parse_args(argv)
    try:
        robot = RobotDescription(urdf_path=args.urdf_path, joints=tuple(args.joints),
                                 ee_frame=args.ee_frame, base_frame=args.base_frame)
        kin = robot.kinematics(null_space_gain=0.2, velocity_limit=2.0)
        path, end = write_arm_teaching_bag(args.out, kin, args.seed, scale=args.scale)
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}; target (hand at the end posture) "
          f"{np.round(kin.forward(end), 4).tolist()} m in {kin.base_frame}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
