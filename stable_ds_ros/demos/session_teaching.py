"""A synthetic continuous teaching session of the iCub right arm, with its truth.

A session as people record one: the arm rests at a start, the operator guides the hand around
the tower to the target (``TOWER_PATH``), hesitating almost to a stop at a via point partway,
lets it rest at the target, guides it back by hand to a new start, rests, demonstrates again.
The via point is on the tower path, or (``via_angle``) off it in any direction from the start:
behind it (away from the target, as when reaching over an obstacle first), sideways, toward the
target; the return motions may pass near it (``return_via``).
The hand path goes through the arm's differential IK (at 50 Hz, a cubic spline in between) into
joint positions of all 32 iCub joints (published in a shuffled order, encoder noise) at 200 Hz.
Header stamps are taken at publish time: they jitter, come in bursts, repeat and run backwards;
a few messages are recorded twice, one carries a NaN; an unrelated topic is recorded too; the
session may be split over bags.

Unlike :mod:`stable_ds_ros.demos.icub_teaching` (the bundled bag: markers around each
demonstration, no pauses) this session carries no markers: it is what
:mod:`stable_ds_ros.demos.session` cuts into demonstrations. ``write_session(out, seed, cfg)``
returns the bag paths and, per bag, the truth (:class:`BagTruth`): the time windows [s from the
bag's first sample] of the demonstrations, their arc lengths, and those of the return motions.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from ..bags import BagWriter, to_time
from ..bags.writer import serialize
from .icub_teaching import TOWER_PATH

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
    # Via point off the tower path: its direction from the start at this angle [deg] from the
    # direction away from the target (0: behind the start, 90: sideways, 180: toward the
    # target), a number or a (low, high) range drawn per demonstration, the azimuth at random;
    # None: the hesitation on the tower path.
    via_angle: float | tuple[float, float] | None = None
    via_distance: tuple[float, float] = (0.06, 0.1)    # from the start
    return_via: bool = False              # return motions pass within ~1 cm of the via point


@dataclass
class BagTruth:
    """The truth of one bag: windows [s from its first sample] and arc lengths [m]."""

    demos: list = field(default_factory=list)      # (t_start, t_stop)
    demo_arcs: list = field(default_factory=list)
    demo_peaks: list = field(default_factory=list)  # peak hand speed [m/s] (forward kinematics)
    returns: list = field(default_factory=list)    # (t_start, t_stop)
    aborted: list = field(default_factory=list)    # an attempt and the move to the next start
    pauses: int = 0
    pause_windows: list = field(default_factory=list)  # (t_start, t_stop) of each via pause
    demo_ends: list = field(default_factory=list)   # (start, end) hand positions [m]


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
    return path(s), (n1, n1 + n_p)


def _via_point(rng, cfg, start, reachable):
    """A via point ``cfg.via_distance`` from ``start`` at ``cfg.via_angle`` from the direction
    away from the target, drawn again while the arm cannot reach it (or the way to it)."""
    away = start - _tower(cfg)[-1]
    away /= np.linalg.norm(away)
    for _ in range(100):
        side = np.cross(away, rng.normal(0.0, 1.0, 3))
        side /= np.linalg.norm(side)
        angle = np.radians(rng.uniform(*np.broadcast_to(cfg.via_angle, 2)))
        via = start + rng.uniform(*cfg.via_distance) * (np.cos(angle) * away + np.sin(angle) * side)
        if reachable is None or all(reachable(start + f * (via - start)) for f in (0.5, 1.0)):
            return via
    raise ValueError(f"no reachable via point at {cfg.via_angle} deg, {cfg.via_distance} m from "
                     f"the start {start}")


def _via_demo(rng, cfg, start, reachable):
    """One demonstration to a via point off the tower path: a leg to it, a pause, a leg to the
    target around the tower (its waypoints closer to the target than the via point)."""
    via = _via_point(rng, cfg, start, reachable)
    tower = _tower(cfg)
    end = tower[-1] + rng.normal(0.0, cfg.end_noise, 3)
    bend = 0.5 * (start + via) + rng.normal(0.0, 0.004, 3)
    middle = tower[1:-1] + rng.normal(0.0, 0.006, (len(tower) - 2, 3))
    middle = middle[np.linalg.norm(middle - end, axis=1) < np.linalg.norm(via - end)]
    legs = [CubicSpline([0.0, 0.5, 1.0], [start, bend, via], bc_type="clamped")]
    points = np.vstack([via, middle, end])
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    legs.append(CubicSpline(chord / chord[-1], points, bc_type="clamped"))
    total = rng.uniform(*cfg.demo_time)
    share = np.linalg.norm(via - start) / (np.linalg.norm(via - start) + chord[-1])
    t1 = total * np.clip(share, 0.3, 0.5)
    n1, n_p, n2 = (int(round(t * cfg.rate)) for t in (t1, rng.uniform(*cfg.pause), total - t1))
    creep = rng.normal(0.0, 1.0, 3)
    creep *= cfg.pause_creep / np.linalg.norm(creep)
    first = legs[0](_min_jerk(np.arange(n1) / n1))
    pause = via + creep * (np.arange(n_p) / max(n_p, 1))[:, None]
    second = legs[1](_min_jerk(np.arange(n2 + 1) / n2)) + creep
    return np.vstack([first, pause, second]), via, (n1, n1 + n_p)


def session_path(seed: int, cfg: SessionConfig = SessionConfig(), reachable=None):
    """Hand positions (M, 3) at ``cfg.rate`` and the event list of the whole session.

    ``reachable(point) -> bool`` (optional) keeps the via points where the arm reaches them.

    Events are ``(kind, k0, k1, arc)`` sample ranges: kind "demo", "return", "aborted",
    "rest" or "pause" (the via-point pause inside the demonstration before it).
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
        if cfg.via_angle is None:
            points, pause = _demo(rng, cfg, _demo_points(rng, cfg, start))
        else:
            points, via, pause = _via_demo(rng, cfg, start, reachable)
        add("demo", points, _arc(points))
        events.append(("pause", count - len(points) + pause[0], count - len(points) + pause[1],
                       0.0))
        rest(points[-1])
        if i + 1 < cfg.n_demos or cfg.end_with_return:
            start = new_start()
            over = ((via if cfg.return_via and cfg.via_angle is not None
                     else _tower(cfg)[2] + [0.03, 0.0, 0.06]) + rng.normal(0, 0.01, 3))
            back = CubicSpline([0.0, 0.5, 1.0], [points[-1], over, start], bc_type="clamped")
            n = int(round(rng.uniform(*cfg.return_time) * cfg.rate))
            ret = back(_min_jerk(np.arange(n + 1) / n))
            add("return", ret, _arc(ret))
            if i + 1 == cfg.n_demos:
                rest(start)
    return np.concatenate(chunks), events


def _settle(kinematics, point, q, gain, dt, tolerance, steps):
    """Differential IK from ``q`` toward ``point`` until the hand is within ``tolerance`` m of
    it (at most ``steps`` steps); returns the joints and the hand's distance to ``point``."""
    for _ in range(steps):
        error = point - kinematics.forward(q)
        if np.linalg.norm(error) < tolerance:
            break
        q = kinematics.ik_step(q, gain * error, dt)
    else:
        error = point - kinematics.forward(q)
    return q, float(np.linalg.norm(error))


def _joints(positions, rate, kinematics, ik_rate=50.0):
    """Joints tracking the hand ``positions`` (at ``rate``) by differential IK at about
    ``ik_rate`` (every few samples, the last one included), a cubic spline through them at the
    samples (inside the limits), and the hand positions they give (forward kinematics)."""
    q, _ = _settle(kinematics, positions[0], kinematics.home(), 3.0, 1.0 / rate, 1e-6, 3000)
    n = len(positions)
    knots = np.unique(np.r_[0:n:max(1, int(round(rate / ik_rate))), n - 1])
    solved = np.empty((len(knots), kinematics.n))
    at, before = kinematics.forward(q), 0
    for k, sample in enumerate(knots):
        dt = max(sample - before, 1) / rate
        q = kinematics.ik_step(q, (positions[sample] - at) / dt, dt)
        at, before, solved[k] = kinematics.forward(q), sample, q
    out = kinematics.clip(CubicSpline(knots, solved)(np.arange(n))) if n > 1 else solved
    return out, np.array([kinematics.forward(qk) for qk in out])


def _reaches(kinematics, point, tolerance=1e-3):
    """The arm's IK settles on ``point`` (within ``tolerance`` m in 300 steps) from its home
    posture."""
    _, error = _settle(kinematics, point, kinematics.home(), 8.0, 0.01, tolerance, 300)
    return bool(error < tolerance)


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


JOINT_STATE, POINT_STAMPED = "sensor_msgs/msg/JointState", "geometry_msgs/msg/PointStamped"


def _cdr_rows(make, stamp_ns, values):
    """The CDR bytes ``BagWriter.write`` writes for one message per row, shape (n, size) uint8.

    ``make(stamp, row)`` builds the rclpy message of a stamp and a row of ``values`` (n, m):
    the row's doubles lie in it one after the other, after the header. It is serialized once;
    each row is those bytes with its own stamp and doubles in place (checked on the first and
    last row against serializing the message itself).
    """
    n, m = values.shape
    marker = np.pi + np.arange(m) / 7.0  # doubles found once in the bytes
    data = serialize(make(to_time(0x1234_5678_9ABC_DEF0), marker))
    order = "<" if data[1] & 1 else ">"
    at = data.find(marker.astype(order + "f8").tobytes())
    if data[4:12] != struct.pack(order + "iI", *divmod(0x1234_5678_9ABC_DEF0, 10 ** 9)) or at < 0:
        raise RuntimeError("the message's CDR layout is not header first, doubles together")
    rows = np.tile(np.frombuffer(data, np.uint8), (n, 1))
    stamp = np.empty(n, [("sec", order + "i4"), ("nanosec", order + "u4")])
    stamp["sec"], stamp["nanosec"] = np.divmod(stamp_ns, 10 ** 9)
    rows[:, 4:12] = stamp.view(np.uint8).reshape(n, 8)
    rows[:, at:at + 8 * m] = np.ascontiguousarray(values, order + "f8").view(np.uint8).reshape(
        n, 8 * m)
    for k in {0, n - 1} if n else ():
        if rows[k].tobytes() != serialize(make(to_time(int(stamp_ns[k])), values[k])):
            raise RuntimeError(f"row {k}: not the bytes of its message")
    return rows


def _gaze_samples(log, n):
    """The samples before which the head's gaze (30 Hz of log time) is recorded: the j-th gaze
    message with the first sample logged at j / 30 s or later, one a sample at most."""
    j = np.arange(int(np.floor(log[-1] * 30.0)) + 1)
    first = np.searchsorted(log, j / 30.0)
    at = j + np.maximum.accumulate(first - j)
    return at[at < n]


def write_session(out, seed: int = 0, cfg: SessionConfig = SessionConfig(), kinematics=None):
    """Write the session of ``seed`` under ``out`` (one bag per entry of ``cfg.split``).

    Returns
    -------
    bags : list of Path
    truth : list of BagTruth
    """
    from geometry_msgs.msg import Point, PointStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    if kinematics is None:
        from ..robot.kinematics import ArmKinematics
        kinematics = ArmKinematics(null_space_gain=0.2, velocity_limit=2.0)
    rng = np.random.default_rng([seed, 7])
    positions, events = session_path(seed, cfg, lambda p: _reaches(kinematics, p))
    q, hands = _joints(positions, cfg.rate, kinematics)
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
        for kind, a, e, _ in events:
            if kind in ("demo", "return") and a >= k0 and e <= k1:
                window = (true[a - k0], true[e - 1 - k0])
                if kind == "demo":
                    hand = hands[a:e]
                    speed = np.linalg.norm(np.gradient(hand, 1.0 / cfg.rate, axis=0), axis=1)
                    truth.demos.append(window)
                    truth.demo_arcs.append(_arc(hand))  # what the hand did
                    truth.demo_peaks.append(float(speed.max()))
                    truth.demo_ends.append((hand[0], hand[-1]))
                    truth.pauses += 1
                else:
                    truth.returns.append(window)
            elif kind == "pause" and a >= k0 and e <= k1:
                truth.pause_windows.append((true[a - k0], true[e - 1 - k0]))
            elif kind == "aborted" and a >= k0 and e <= k1:
                truth.aborted.append((true[a - k0], true[e - 1 - k0]))
        nan_at = int(rng.integers(n // 4, 3 * n // 4)) if cfg.nan_sample else -1
        twice = set(rng.choice(np.arange(10, n - 10), cfg.recorded_twice, replace=False).tolist())
        rows = np.tile([full[nm] for nm in names], (n, 1))
        held = [c for c, i in enumerate(index) if i is not None]
        rows[:, held] = (q[k0:k1] + rng.normal(0.0, cfg.encoder_noise, (n, q.shape[1])))[
            :, [index[c] for c in held]]
        if nan_at >= 0:
            rows[nan_at, index.index(0)] = np.nan
        stamp_ns = np.round((T0 + stamps) * 1e9).astype(np.int64)
        log_ns = np.round((T0 + log) * 1e9).astype(np.int64)
        joint_states = _cdr_rows(
            lambda stamp, row, names=names: JointState(header=Header(stamp=stamp), name=names,
                                                       position=row.tolist()), stamp_ns, rows)
        gaze_at = _gaze_samples(log, n) if cfg.extra_topic else np.arange(0)
        gaze = _cdr_rows(
            lambda stamp, row: PointStamped(header=Header(stamp=stamp), point=Point(
                x=row[0], y=row[1], z=row[2])), log_ns[gaze_at],
            np.c_[rng.normal(size=len(gaze_at)), np.zeros((len(gaze_at), 2))])
        gaze_of = dict(zip(gaze_at.tolist(), gaze))
        path = Path(out) / f"session_{seed}_{b}"
        with BagWriter(path) as bag:
            bag.add_topic("/joint_states", JOINT_STATE)
            if cfg.extra_topic:
                bag.add_topic("/head/gaze", POINT_STAMPED)
            for k, (data, ns) in enumerate(zip(joint_states, log_ns.tolist())):
                if k in gaze_of:
                    bag.write_serialized("/head/gaze", POINT_STAMPED, gaze_of[k].tobytes(), ns)
                bag.write_serialized("/joint_states", JOINT_STATE, data.tobytes(), ns)
                if k in twice:
                    bag.write_serialized("/joint_states", JOINT_STATE, data.tobytes(), ns + 1000)
        paths.append(path)
        truths.append(truth)
    return paths, truths
