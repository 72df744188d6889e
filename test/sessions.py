"""Generator of continuous kinesthetic teaching sessions of the iCub right arm, with the truth.

A session as people record one: the arm rests at a start, the operator guides the hand around
the tower to the target (``TOWER_PATH``), hesitating almost to a stop at a via point partway,
lets it rest at the target, guides it back by hand to a new start, rests, demonstrates again.
The hand path goes through the arm's differential IK into joint positions of all 32 iCub joints
(published in a shuffled order, encoder noise) at 200 Hz. Header stamps are taken at publish
time: they jitter, come in bursts, repeat and run backwards; a few messages are recorded twice,
one carries a NaN; an unrelated topic is recorded too; the session may be split over bags.

``write_session(out, seed, cfg)`` returns the bag paths and, per bag, the truth: the time
windows [s from the bag's first sample] of the demonstrations, their arc lengths, and those
of the return motions.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from stable_ds_ros.bags import BagWriter, to_time
from stable_ds_ros.demos.icub_teaching import TOWER_PATH

T0 = 1_700_000_000.0


@dataclass(frozen=True)
class SessionConfig:
    """Parameters of a session (lengths in m, times in s)."""

    n_demos: int = 3
    split: tuple[int, ...] = ()           # demonstrations per bag, e.g. (2, 1); () one bag
    rate: float = 200.0
    pause: tuple[float, float] = (0.2, 1.0)   # via-point pause inside a demonstration
    pause_creep: float = 0.002            # the hand creeps this far during a pause
    rest: tuple[float, float] = (1.0, 2.5)    # rests at the target and at the starts
    demo_time: tuple[float, float] = (4.5, 6.0)
    return_time: tuple[float, float] = (2.0, 3.0)
    start_spread: float = 0.04            # starts differ by about this much
    end_noise: float = 0.002
    tremor: float = 3e-4                  # amplitude of the hand's sway at rest
    encoder_noise: float = 1e-4
    stamp_jitter: float = 0.02            # publish-time stamp noise (std)
    burst_period: float = 0.06            # the publisher stalls and releases in bursts (0: no)
    backwards: int = 6                    # stamps set a few samples back
    repeated: int = 6                     # stamps equal to the one before
    recorded_twice: int = 3               # messages written twice
    nan_sample: bool = True
    extra_topic: bool = True
    shuffle: bool = True
    end_with_return: bool = False         # the last bag ends after a return motion
    path_scale: float = 1.0               # the tower path shrunk about its end point
    cut_at: str = "start"                 # split bags in the rest at a "start" or the "target"
    aborted: tuple[int, ...] = ()         # before these demos: an attempt given up partway


@dataclass
class BagTruth:
    """The truth of one bag: windows [s from its first sample] and arc lengths [m]."""

    demos: list = field(default_factory=list)      # (t_start, t_stop)
    demo_arcs: list = field(default_factory=list)
    demo_peaks: list = field(default_factory=list)  # peak hand speed [m/s] (forward kinematics)
    returns: list = field(default_factory=list)    # (t_start, t_stop)
    aborted: list = field(default_factory=list)    # an attempt and the move to the next start
    pauses: int = 0


def _min_jerk(tau):
    tau = np.clip(tau, 0.0, 1.0)
    return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def _arc(points):
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def _tower(cfg):
    return TOWER_PATH[-1] + cfg.path_scale * (TOWER_PATH - TOWER_PATH[-1])


def _demo_points(rng, cfg, start):
    points = _tower(cfg)
    points[0] = start
    points[1:-1] += rng.normal(0.0, 0.006, (len(points) - 2, 3))
    points[-1] += rng.normal(0.0, cfg.end_noise, 3)
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    return CubicSpline(chord / chord[-1], points, bc_type="clamped")


def _demo(rng, cfg, path):
    """Positions of one demonstration: min-jerk to a via point, a pause, min-jerk to the end."""
    dt = 1.0 / cfg.rate
    total = rng.uniform(*cfg.demo_time)
    s_via = rng.uniform(0.35, 0.6)
    pause = rng.uniform(*cfg.pause)
    t1 = total * s_via
    t2 = total - t1
    creep = cfg.pause_creep / np.linalg.norm(TOWER_PATH[-1] - TOWER_PATH[0]) / 2 / cfg.path_scale
    n1, n_p, n2 = (int(round(t * cfg.rate)) for t in (t1, pause, t2))
    s = np.r_[(s_via - creep) * _min_jerk(np.arange(n1) / n1),
              s_via - creep + 2 * creep * np.arange(n_p) / max(n_p, 1),
              s_via + creep + (1 - s_via - creep) * _min_jerk(np.arange(n2 + 1) / n2)]
    return path(s), n1 * dt, pause


def session_path(seed: int, cfg: SessionConfig = SessionConfig()):
    """Hand positions (M, 3) at ``cfg.rate`` and the event list of the whole session.

    Events are ``(kind, k0, k1, arc)`` sample ranges: kind "demo", "return", "aborted" or
    "rest".
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / cfg.rate
    chunks, events = [], []
    count = 0

    def add(kind, points, arc=0.0):
        nonlocal count
        chunks.append(points)
        events.append((kind, count, count + len(points), arc))
        count += len(points)

    def rest(at):
        n = int(round(rng.uniform(*cfg.rest) * cfg.rate))
        phase = rng.uniform(0, 2 * np.pi, 3)
        t = np.arange(n) * dt
        sway = cfg.tremor * (np.sin(2 * np.pi * 0.4 * t[:, None] + phase) - np.sin(phase))
        add("rest", at + sway)

    def new_start():
        offset = rng.normal(0.0, 1.0, 3) * [1.0, 1.0, 0.5]
        return _tower(cfg)[0] + cfg.start_spread * offset / max(np.linalg.norm(offset), 1e-9)

    def move(a, b, kind):
        n = int(round(rng.uniform(*cfg.return_time) * cfg.rate))
        points = a + (b - a) * _min_jerk(np.arange(n + 1) / n)[:, None]
        add(kind, points, _arc(points))

    start = new_start()
    for i in range(cfg.n_demos):
        rest(start)
        if i in cfg.aborted:  # starts, gives up partway, takes the arm to another start
            attempt = _demo_points(rng, cfg, start)(rng.uniform(0.15, 0.3))
            move(start, attempt, "aborted")
            rest(attempt)
            start = new_start()
            move(attempt, start, "aborted")
            rest(start)
        path = _demo_points(rng, cfg, start)
        points, _, _ = _demo(rng, cfg, path)
        add("demo", points, _arc(points))
        rest(points[-1])
        if i + 1 < cfg.n_demos or cfg.end_with_return:
            start = new_start()
            over = _tower(cfg)[2] + [0.03, 0.0, 0.06] + rng.normal(0, 0.01, 3)
            back = CubicSpline([0.0, 0.5, 1.0], [points[-1], over, start], bc_type="clamped")
            n = int(round(rng.uniform(*cfg.return_time) * cfg.rate))
            ret = back(_min_jerk(np.arange(n + 1) / n))
            add("return", ret, _arc(ret))
            if i + 1 == cfg.n_demos:
                rest(start)
    return np.concatenate(chunks), events


def _joints(positions, rate, kinematics):
    dt = 1.0 / rate
    q = kinematics.home()
    for _ in range(3000):  # settle on the first point before recording begins
        q = kinematics.ik_step(q, 3.0 * (positions[0] - kinematics.forward(q)), dt)
    out = np.empty((len(positions), kinematics.n))
    for k, p in enumerate(positions):
        q = kinematics.ik_step(q, (p - kinematics.forward(q)) / dt, dt)
        out[k] = q
    return out


def _stamps(rng, cfg, n):
    """Publish-time header stamps and receive (log) times [s from the first sample] of n samples."""
    true = np.arange(n) / cfg.rate
    release = (np.ceil(true / cfg.burst_period - 1e-9) * cfg.burst_period  # bursts
               if cfg.burst_period > 0 else true)
    publish = release + np.abs(rng.normal(0.0, cfg.stamp_jitter, n))
    stamps = publish.copy()
    picks = rng.choice(np.arange(50, n - 50), cfg.backwards + cfg.repeated, replace=False)
    for k in picks[:cfg.backwards]:
        stamps[k] = stamps[k - 1] - rng.uniform(0.005, 0.03)
    for k in picks[cfg.backwards:]:
        stamps[k] = stamps[k - 1]
    log = np.maximum.accumulate(publish + 0.001 + np.abs(rng.normal(0, 3e-4, n)))
    return true, stamps, log


def write_session(out, seed: int = 0, cfg: SessionConfig = SessionConfig(), kinematics=None):
    """Write the session of ``seed`` under ``out`` (one bag per entry of ``cfg.split``).

    Returns
    -------
    bags : list of Path
    truth : list of BagTruth
    """
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState

    if kinematics is None:
        from stable_ds_ros.robot.kinematics import ArmKinematics
        kinematics = ArmKinematics(null_space_gain=0.2, velocity_limit=2.0)
    rng = np.random.default_rng([seed, 7])
    positions, events = session_path(seed, cfg)
    q = _joints(positions, cfg.rate, kinematics)
    split = cfg.split or (cfg.n_demos,)
    if sum(split) != cfg.n_demos:
        raise ValueError(f"split {split} does not add up to n_demos={cfg.n_demos}")
    demo_events = [e for e in events if e[0] == "demo"]
    cuts, done = [0], 0
    for n in split[:-1]:  # cut in the middle of the rest before the next bag's first demo
        done += n        # (or of the rest at the target after this bag's last one)
        if cfg.cut_at == "target":
            k0 = demo_events[done - 1][2]
            rest_at = [e for e in events if e[0] == "rest" and e[1] == k0][0]
        else:
            k0 = demo_events[done][1]
            rest_at = [e for e in events if e[0] == "rest" and e[2] == k0][0]
        cuts.append((rest_at[1] + rest_at[2]) // 2)
    cuts.append(len(positions))
    full = dict(kinematics.model_positions)
    chain = list(kinematics.joints)
    paths, truths = [], []
    for b, (k0, k1) in enumerate(zip(cuts[:-1], cuts[1:])):
        names = list(kinematics.model_joint_names)
        if cfg.shuffle:
            rng.shuffle(names)
        index = [chain.index(n) if n in chain else None for n in names]
        n = k1 - k0
        true, stamps, log = _stamps(rng, cfg, n)
        truth = BagTruth()
        for kind, a, e, arc in events:
            if kind in ("demo", "return") and a >= k0 and e <= k1:
                window = (true[a - k0], true[e - 1 - k0])
                if kind == "demo":
                    hand = np.array([kinematics.forward(qk) for qk in q[a:e]])
                    speed = np.linalg.norm(np.gradient(hand, 1.0 / cfg.rate, axis=0), axis=1)
                    truth.demos.append(window)
                    truth.demo_arcs.append(arc)
                    truth.demo_peaks.append(float(speed.max()))
                    truth.pauses += 1
                else:
                    truth.returns.append(window)
            elif kind == "aborted" and a >= k0 and e <= k1:
                truth.aborted.append((true[a - k0], true[e - 1 - k0]))
        nan_at = int(rng.integers(n // 4, 3 * n // 4)) if cfg.nan_sample else -1
        twice = set(rng.choice(np.arange(10, n - 10), cfg.recorded_twice, replace=False).tolist())
        path = Path(out) / f"session_{seed}_{b}"
        with BagWriter(path) as bag:
            bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
            if cfg.extra_topic:
                bag.add_topic("/head/gaze", "geometry_msgs/msg/PointStamped")
            gaze_next = 0.0
            for k in range(n):
                row = q[k0 + k] + rng.normal(0.0, cfg.encoder_noise, q.shape[1])
                msg = JointState()
                msg.header.stamp = to_time(int(round((T0 + stamps[k]) * 1e9)))
                msg.name = names
                msg.position = [float(row[i]) if i is not None else full[nm]
                                for nm, i in zip(names, index)]
                if k == nan_at:
                    msg.position[index.index(0)] = float("nan")
                log_ns = int(round((T0 + log[k]) * 1e9))
                if cfg.extra_topic and log[k] >= gaze_next:
                    gaze = PointStamped()
                    gaze.header.stamp = to_time(log_ns)
                    gaze.point.x = float(rng.normal())
                    bag.write("/head/gaze", gaze, log_ns)
                    gaze_next += 1.0 / 30.0
                bag.write("/joint_states", msg, log_ns)
                if k in twice:
                    bag.write("/joint_states", msg, log_ns + 1000)
        paths.append(path)
        truths.append(truth)
    return paths, truths
