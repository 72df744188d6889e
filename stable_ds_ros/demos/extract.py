"""Demonstrations from bags: joint states (through the arm kinematics) or task-space poses.

Pipeline, per bag: read the topic in the bag's order (messages recorded twice and NaN samples
dropped and counted; a time base from the header stamps, or log time where a stamp is zero,
refitted where the stamps jitter, repeat or run backwards), map joint positions to the hand
position, resample to a uniform rate, Savitzky-Golay smoothing and differentiation. Then cut
into demonstrations at ``std_msgs/String`` markers, or else by the session rule of
:mod:`.session` over all bags: a demonstration is a movement that ends at rest at the common
target (found from the data); the pauses inside it (told from rests by time and by the session)
are joined, other movements (return motions, aborted attempts) dropped and reported. Trim the
rest at both ends of each demonstration and align the end points to one common target.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ..bags import BagReader
from ..learning.demonstration import Demonstration
from ..robot.kinematics import ArmKinematics
from .filtering import resample, smooth_and_differentiate, uniform_rate
from .report import DemoInfo, Drop, ExtractionReport, Trace
from .samples import JOINT_STATE, MARKER_TOPIC, check_bag_paths, read_stream, source_types
from .segments import SPLITS, split_at_markers, trim_rests
from .session import classify, find_target, movements, pause_threshold

_LOG = logging.getLogger(__name__)


def _ramp_to(target: np.ndarray, times: np.ndarray, x: np.ndarray, v: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Move the end of ``x`` (N, d) onto ``target`` by an offset ramped in smoothly over time.

    .. math:: x'(t) = x(t) + w(s)\\,(x^* - x(T)),\\quad w(s) = 3s^2 - 2s^3,\\quad s = t / T

    so the start stays where it was and ``v`` gains the exact derivative of the offset.
    """
    span = times[-1] - times[0]
    s = (times - times[0]) / span
    offset = target - x[-1]
    w = s * s * (3.0 - 2.0 * s)
    dw = 6.0 * s * (1.0 - s) / span
    return x + w[:, None] * offset, v + dw[:, None] * offset


def _end_spread(ends: np.ndarray) -> float:
    if len(ends) < 2:
        return 0.0
    return float(np.max(np.linalg.norm(ends[:, None, :] - ends[None, :, :], axis=-1)))


def extract_demonstrations_with_report(
        bags, source: str = "joint_states", topic: str = "/joint_states", *,
        joints: Sequence[str] | None = None, kinematics=None, split: str = "auto",
        marker_topic: str = MARKER_TOPIC, rest_speed: float = 0.01,
        rest_duration: float = 0.3, max_pause: float | None = None,
        target_radius: float | None = None,
        rate: float | None = None, smoothing: float = 0.11, min_samples: int = 20,
        align: bool = True, target: Sequence[float] | None = None,
) -> tuple[list[Demonstration], ExtractionReport]:
    """:func:`extract_demonstrations`, also returning the :class:`ExtractionReport`."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    for name, value in (("rest_speed", rest_speed), ("rest_duration", rest_duration),
                        ("smoothing", smoothing)):
        if not np.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    if max_pause is not None and not (np.isfinite(max_pause) and max_pause > 0):
        raise ValueError(f"max_pause must be a positive number of seconds or None (estimated "
                         f"from the session's rests), got {max_pause!r}")
    if target_radius is not None and not (np.isfinite(target_radius) and target_radius > 0):
        raise ValueError(f"target_radius must be a positive number, got {target_radius!r}")
    if not isinstance(min_samples, int) or min_samples < 2:
        raise ValueError(f"min_samples must be an int >= 2, got {min_samples!r}")
    report = ExtractionReport()
    streams, windows, cut = [], [], []
    for bag in check_bag_paths(bags):
        use_markers = split in ("auto", "markers")
        stream, kinematics = _read(bag, topic, source, joints, kinematics,
                                   marker_topic if use_markers else None)
        report.streams.append(stream.report)
        report.notes.append(f"{stream.report.bag}: {stream.report.time_base.describe()}")
        where = f"{stream.report.bag}: {topic}"
        if split == "markers" and not stream.report.markers:
            raise ValueError(f"{where}: split='markers' but the bag has no messages on "
                             f"{marker_topic}")
        hz = uniform_rate(stream.times) if rate is None else float(rate)
        streams.append((stream, hz))
        i = len(streams) - 1
        times = stream.times
        grid, raw = resample(times, stream.positions, hz)
        x, v = smooth_and_differentiate(raw, hz, smoothing)
        speed = np.linalg.norm(v, axis=1)
        report.traces.append(Trace(stream.report.bag, grid, speed, x))
        if stream.report.markers and split != "rests":
            # Markers carry log times; map them onto the samples' clock.
            log_times = np.maximum.accumulate(stream.log_times)
            windows += [(i, float(np.interp(a, log_times, times)),
                         float(np.interp(b, log_times, times)), ())
                        for a, b in split_at_markers(stream.report.markers, log_times, where)]
        elif split == "none":
            windows.append((i, float(times[0]), float(times[-1]), ()))
        else:
            cut.append(movements(i, grid, x, speed, hz, rest_speed))
    names = [s.bag for s in report.streams]
    if cut:
        windows += _cut_sessions(cut, names, report, rest_speed, rest_duration, max_pause,
                                 min_samples, target_radius, target)
    pieces = []
    for i, t0, t1, pauses in sorted(windows):
        stream, hz = streams[i]
        piece = _movement(stream, (t0, t1), hz, smoothing, rest_speed, min_samples)
        if piece is None:
            report.too_short += 1
            report.dropped.append(Drop(names[i], t0, t1, f"fewer than min_samples={min_samples} "
                                                         "samples once its rests are trimmed"))
            continue
        start, times, x, v = piece
        pieces.append((times, x, v))
        report.joined_pauses += len(pauses)
        arc = float(np.sum(np.linalg.norm(np.diff(x, axis=0), axis=1)))
        report.demonstrations.append(DemoInfo(names[i], start, float(times[-1]), len(times),
                                              arc, len(pauses), list(pauses)))
    report.dropped.sort(key=lambda d: (names.index(d.bag), d.start))
    if not pieces:
        raise ValueError(f"no demonstration of at least {min_samples} samples found in "
                         f"{names} (rest_speed={rest_speed})")
    ends = np.array([p[1][-1] for p in pieces])
    report.end_spread = _end_spread(ends)
    goal = ends.mean(axis=0) if target is None else np.asarray(target, dtype=float)
    if goal.shape != ends.shape[1:]:
        raise ValueError(f"target must have shape {ends.shape[1:]}, got {goal.shape}")
    report.target = goal
    demos = []
    for times, x, v in pieces:
        if align:
            x, v = _ramp_to(goal, times, x, v)
        demos.append(Demonstration(times, x, v))
        report.samples.append(len(times))
    return demos, report


def _cut_sessions(cut, names, report, rest_speed, rest_duration, max_pause, min_samples,
                  radius, target) -> list[tuple[int, float, float, tuple]]:
    """Windows ``(bag, t0, t1, pauses)`` of the demonstrations in bags cut by the target rule,
    ``pauses`` their ``(time, duration)``; the notes, drops and undecided stops go into
    ``report``."""
    every = [p for pieces in cut for p in pieces]
    if not every:
        raise ValueError(f"no demonstration of at least {min_samples} samples found in "
                         f"{names}: the hand only rests (speed below rest_speed={rest_speed} "
                         "throughout)")
    found = find_target(every, names, rest_speed, rest_duration, min_samples, radius, target,
                        max_pause)
    pause = pause_threshold(every, found, max_pause)
    report.notes += [found.note, pause.note]
    windows = []
    for pieces in cut:
        groups, drops, undecided = classify(pieces, found, pause)
        windows += [(g[0].bag, g[0].t0, g[-1].t1, tuple((p.t1, p.rest_after) for p in g[:-1]))
                    for g in groups]
        report.dropped += [Drop(names[r[0].bag], r[0].t0, r[-1].t1, why) for r, why in drops]
        report.undecided += [replace(u, bag=names[u.bag]) for u in undecided]
    return windows


def _movement(stream, window, hz, smoothing, rest_speed, min_samples):
    """``(start, times, x, v)`` of the movement inside ``window``, rests trimmed; None if too
    short. ``start`` is its first time on the stream's clock, ``times`` count from 0.

    Resampling and smoothing run on the window alone, so neighbouring demonstrations and the
    moves between them never leak into its ends.
    """
    inside = (stream.times >= window[0]) & (stream.times <= window[1])
    if np.count_nonzero(inside) < max(min_samples, 2):
        return None
    grid, raw = resample(stream.times[inside], stream.positions[inside], hz)
    x, v = smooth_and_differentiate(raw, hz, smoothing)
    trimmed = trim_rests(np.linalg.norm(v, axis=1), rest_speed)
    if trimmed is None or trimmed[1] - trimmed[0] < min_samples:
        return None
    a, b = trimmed
    return float(grid[a]), grid[a:b] - grid[a], x[a:b], v[a:b]


def _read(bag, topic, source, joints, kinematics, marker_topic):
    """One bag's stream, joint positions turned into hand positions; and the kinematics used.

    The default :class:`ArmKinematics` is built on the first JointState bag and reused.
    """
    reader = bag if isinstance(bag, BagReader) else BagReader(bag)
    if reader.check_topic(topic, source_types(source)) != JOINT_STATE:
        return read_stream(reader, topic, source, marker_topic=marker_topic), kinematics
    if kinematics is None:
        kinematics = ArmKinematics(joints=joints)
    stream = read_stream(reader, topic, source, joints=tuple(kinematics.joints),
                         marker_topic=marker_topic)
    stream.positions = np.array([kinematics.forward(q) for q in stream.positions])
    return stream, kinematics


def extract_demonstrations(bags, source: str = "joint_states", topic: str = "/joint_states",
                           **options) -> list[Demonstration]:
    """Demonstrations recorded in rosbag2 bags.

    Parameters
    ----------
    bags : path or sequence of paths
        Bag folders or single ``.mcap``/``.db3`` files; each holds one or more demonstrations.
    source : {"joint_states", "pose", "point", "auto"}
        What ``topic`` carries: ``sensor_msgs/JointState`` (mapped to the hand position by the
        arm kinematics), ``geometry_msgs/PoseStamped`` or ``PointStamped``; ``"auto"`` takes
        whichever of these the topic has.
    topic : str
        The demonstration topic.
    joints : sequence of str, optional
        Chain for the default kinematics (ignored when ``kinematics`` is given); JointState
        messages may list them in any order, extra joints are ignored.
    kinematics : object, optional
        Has ``joints`` and ``forward(q) -> (3,)``; default
        :class:`stable_ds_ros.robot.kinematics.ArmKinematics` (iCub right arm).
    split : {"auto", "markers", "rests", "none"}
        Cut at ``std_msgs/String`` messages on ``marker_topic`` ("start" ... "stop"; a window
        never closed is an error), by the session rule (see above; "rests"), or not at all;
        "auto" uses markers in a bag that has them, the session rule otherwise.
    marker_topic : str
    rest_speed : float
        Speed [units/s] below which the hand rests (default 0.01, i.e. 1 cm/s in metres).
    rest_duration : float
        Seconds of rest after a movement for its end point to count toward finding the target
        (full weight from 1 s on; the end of a bag counts fully).
    max_pause : float, optional
        A stop short of the target shorter than this [s] is a pause inside a demonstration
        (the stop counts the slowing down and speeding up around the hesitation too); default
        estimated per session from its rests (:func:`.session.pause_threshold`). A longer stop
        is a pause too when the movement before it began at a start.
    target_radius : float, optional
        End points within this distance of the target end there; default 0.15 times the
        longest start-to-end distance of the movements that end at rest.
    rate : float, optional
        Resampling rate [Hz]; default the recording's median rate.
    smoothing : float
        Savitzky-Golay window [s] (cubic) for positions and velocities.
    min_samples : int
        Movements with fewer samples are dropped (and counted).
    align : bool
        Ramp each demonstration's end onto the common target (the mean end point, or
        ``target``) with a smooth offset that leaves its start in place.
    target : array_like, shape (d,), optional
        The target, for the session rule and the alignment, instead of finding it.

    Returns
    -------
    list of Demonstration
        Times from 0 [s], positions (N, d) and velocities (N, d) on the uniform grid.

    Raises
    ------
    BagError
        Missing or damaged bag, absent topic, topic of another type.
    ValueError
        Joint missing from the messages, no demonstration found (only rests, no movement
        ending at a common target: the end points found are named), a marker window never
        closed, bad options.
    """
    demos, report = extract_demonstrations_with_report(bags, source, topic, **options)
    _LOG.info("%s", report.summary())
    for stream in report.streams:
        repaired = (stream.nan_dropped + stream.out_of_order + stream.duplicates_dropped
                    + stream.repeated)
        if repaired:
            _LOG.warning("%s %s: dropped %d NaN samples and %d messages recorded twice; %d "
                         "stamps ran backwards, %d repeated (%s)", stream.bag, stream.topic,
                         stream.nan_dropped, stream.duplicates_dropped, stream.out_of_order,
                         stream.repeated, stream.time_base.describe())
    for drop in report.dropped:
        _LOG.info("dropped %s %.2f-%.2f s: %s", drop.bag, drop.start, drop.stop, drop.reason)
    return demos
