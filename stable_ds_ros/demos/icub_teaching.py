"""A synthetic kinesthetic teaching session of the iCub right arm, recorded as a rosbag2 bag.

Paper Sec. V: the tutor moves the hand from the right of a small tower, around it, touches its
top and stops on its left; three times. Here each demonstration is a cubic spline through
waypoints (``TOWER_PATH``, perturbed per demonstration like a human would), timed by a
minimum-jerk profile with a little speed modulation, turned into joint positions by the arm's
differential IK, and published as ``/joint_states`` at 100 Hz with encoder noise and stamp jitter.
Between demonstrations the tutor rests and brings the arm back; ``/demonstration`` carries
``start`` / ``stop`` markers around each demonstration.

Run ``python -m stable_ds_ros.demos.icub_teaching --out bags/icub_kinesthetic --seed 0``.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..bags import BagWriter, to_time
from ..robot.kinematics import ArmKinematics
from .samples import MARKER, MARKER_TOPIC

#: Waypoints [m] in ``root_link``: right of the tower, around its front, its top, its left.
TOWER_PATH = np.array([
    [-0.19, 0.24, 0.02],
    [-0.24, 0.17, 0.07],
    [-0.22, 0.10, 0.12],
    [-0.21, 0.04, 0.07],
    [-0.19, 0.02, 0.02],
])
#: Samples per demonstration after the rests are trimmed (paper: 542 to 644).
SAMPLE_RANGE = (552, 634)
#: Joints published, in the order of the message (not the chain's order, on purpose).
TORSO = ("torso_yaw", "torso_roll", "torso_pitch")


@dataclass(frozen=True)
class TeachingConfig:
    """Parameters of the synthetic session (lengths in m, times in s, angles in rad)."""

    n_demos: int = 3
    rate: float = 100.0
    waypoint_noise: float = 0.008
    start_noise: float = 0.010
    end_noise: float = 0.0025
    encoder_noise: float = 1.5e-4
    stamp_jitter: float = 2e-4
    transport_delay: float = 1.5e-3
    rest: float = 1.0
    marker_margin: float = 0.3
    return_time: float = 2.5
    rest_speed: float = 0.01


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def _demo_path(rng: np.random.Generator, cfg: TeachingConfig, waypoints: np.ndarray
               ) -> CubicSpline:
    points = waypoints.copy()
    points[0] += rng.normal(0.0, cfg.start_noise, 3)
    points[1:-1] += rng.normal(0.0, cfg.waypoint_noise, (len(points) - 2, 3))
    end = rng.normal(0.0, cfg.end_noise, 3)
    points[-1] += end * min(1.0, 0.003 / max(np.linalg.norm(end), 1e-12))
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    return CubicSpline(chord / chord[-1], points, bc_type="clamped")


def _timed(path: CubicSpline, duration: float, wobble: float, rate: float) -> np.ndarray:
    """Positions (M, 3) along ``path`` over ``duration`` s, min-jerk timing with a wobble."""
    tau = np.linspace(0.0, 1.0, int(round(duration * rate)) + 1)
    tau = tau + wobble * np.sin(2 * np.pi * tau) / (2 * np.pi)  # monotonic for |wobble| < 1
    return path(_min_jerk(tau))


def _moving_samples(positions: np.ndarray, rate: float, rest_speed: float) -> int:
    speed = np.linalg.norm(np.gradient(positions, 1.0 / rate, axis=0), axis=1)
    return int(np.count_nonzero(speed > rest_speed)) + 2


def _duration_for(path, samples: int, wobble: float, cfg: TeachingConfig) -> float:
    """Duration whose movement (speed above the rest speed) lasts ``samples`` samples."""
    lo, hi = samples / cfg.rate, 3.0 * samples / cfg.rate
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _moving_samples(_timed(path, mid, wobble, cfg.rate), cfg.rate, cfg.rest_speed) < samples:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def teaching_session(seed: int = 0, cfg: TeachingConfig = TeachingConfig(), kinematics=None,
                     waypoints: np.ndarray = TOWER_PATH):
    """Joint trajectory and markers of a whole teaching session.

    ``waypoints`` (k, 3) [m, base frame] is the tower path (default :data:`TOWER_PATH`, where
    it stands in front of the iCub); another arm takes it where its hand can go
    (:mod:`stable_ds_ros.demos.arm_teaching`).

    Returns
    -------
    times : ndarray, shape (M,)
        Sample times [s] from 0, uniform at ``cfg.rate``.
    q : ndarray, shape (M, n)
        Noise-free chain joint positions (order of ``kinematics.joints``), inside the limits.
    markers : list of (float, str)
        ``(time, "start" | "stop")``.
    kinematics : ArmKinematics
    """
    if kinematics is None:
        kinematics = ArmKinematics(null_space_gain=0.2, velocity_limit=2.0)
    rng = np.random.default_rng(seed)
    dt = 1.0 / cfg.rate
    q = kinematics.home()
    waypoints = np.asarray(waypoints, dtype=float)
    paths = [_demo_path(rng, cfg, waypoints) for _ in range(cfg.n_demos)]
    for _ in range(3000):  # settle on the first start before recording begins
        q = kinematics.ik_step(q, 3.0 * (paths[0](0.0) - kinematics.forward(q)), dt)
    segments, markers, t = [], [], 0.0

    def hold(seconds):
        nonlocal t
        p = segments[-1][-1] if segments else kinematics.forward(q)
        segments.append(np.repeat(p[None], int(round(seconds * cfg.rate)), axis=0))
        t += segments[-1].shape[0] * dt

    for i, path in enumerate(paths):
        hold(cfg.rest)
        markers.append((t - cfg.marker_margin, "start"))
        samples = int(rng.integers(*SAMPLE_RANGE))
        wobble = float(rng.uniform(-0.25, 0.25))
        motion = _timed(path, _duration_for(path, samples, wobble, cfg), wobble, cfg.rate)
        segments.append(motion)
        t += motion.shape[0] * dt
        end = motion[-1]
        hold(cfg.rest)
        markers.append((t - cfg.rest + cfg.marker_margin, "stop"))
        if i + 1 < len(paths):  # the tutor brings the arm back over the tower
            back = CubicSpline([0.0, 0.5, 1.0], [end, waypoints[2] + [0.03, 0.0, 0.06],
                                                 paths[i + 1](0.0)], bc_type="clamped")
            tau = np.linspace(0.0, 1.0, int(round(cfg.return_time * cfg.rate)) + 1)
            segments.append(back(_min_jerk(tau)))
            t += segments[-1].shape[0] * dt
    hold(cfg.rest)
    targets = np.concatenate(segments)
    joints = np.empty((targets.shape[0], kinematics.n))
    for k, p in enumerate(targets):
        q = kinematics.ik_step(q, (p - kinematics.forward(q)) / dt, dt)
        joints[k] = q
    times = np.arange(targets.shape[0]) * dt
    return times, joints, markers, kinematics


def write_teaching_bag(out, seed: int = 0, cfg: TeachingConfig = TeachingConfig(),
                       start_time: float = 1_700_000_000.0) -> Path:
    """Write the session of ``seed`` as a rosbag2 bag at ``out``; return its path."""
    times, q, markers, kin = teaching_session(seed, cfg)
    rng = np.random.default_rng([seed, 1])
    names = list(TORSO) + list(kin.joints)
    torso = np.array([kin.model_positions[j] for j in TORSO])
    velocity = np.gradient(q, times, axis=0)
    noisy = kin.clip(q + rng.normal(0.0, cfg.encoder_noise, q.shape))
    stamps = start_time + times + rng.normal(0.0, cfg.stamp_jitter, times.shape)
    stamps_ns = np.round(stamps * 1e9).astype(np.int64)
    delays = cfg.transport_delay + np.abs(rng.normal(0.0, 0.5e-3, times.shape))
    log_ns = np.maximum.accumulate(np.round((stamps + delays) * 1e9).astype(np.int64))
    events = [(int(log_ns[k]), 0, k) for k in range(len(times))]
    events += [(int(round((start_time + tm) * 1e9)), 1, text) for tm, text in markers]
    with BagWriter(out) as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        bag.add_topic(MARKER_TOPIC, MARKER)
        for log_time, kind, item in sorted(events, key=lambda e: (e[0], e[1])):
            if kind == 1:
                bag.write(MARKER_TOPIC, String(data=item), log_time)
                continue
            k = item
            msg = JointState()
            msg.header.stamp = to_time(stamps_ns[k])
            msg.header.frame_id = ""
            msg.name = names
            msg.position = np.r_[torso + rng.normal(0.0, cfg.encoder_noise, 3),
                                 noisy[k]].tolist()
            msg.velocity = np.r_[np.zeros(3), velocity[k]].tolist()
            bag.write("/joint_states", msg, log_time)
    return Path(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stable_ds_ros.demos.icub_teaching",
        description="Write the synthetic iCub kinesthetic teaching bag (three demonstrations).")
    parser.add_argument("--out", required=True, help="bag folder to create (must not exist)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    args = parser.parse_args(argv)
    try:
        path = write_teaching_bag(args.out, args.seed)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
