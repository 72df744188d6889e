"""Demonstrations from bags: joint states (through the arm kinematics) or task-space poses.

Pipeline, per bag: read the topic (stamps from headers, log time where a stamp is zero; samples
sorted, repeated stamps and NaN samples dropped and counted), map joint positions to the hand
position, resample to a uniform rate, Savitzky-Golay smoothing and differentiation, cut into
demonstrations at ``std_msgs/String`` markers or at rests, trim the rest at both ends. Over all
demonstrations: align the end points to one common target.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..bags import BagReader
from ..learning.demonstration import Demonstration
from ..robot.kinematics import ArmKinematics
from .filtering import resample, smooth_and_differentiate, uniform_rate
from .samples import (
    JOINT_STATE,
    MARKER_TOPIC,
    StreamReport,
    check_bag_paths,
    read_stream,
    source_types,
)
from .segments import SPLITS, split_at_markers, split_at_rests, trim_rests

_LOG = logging.getLogger(__name__)


@dataclass
class ExtractionReport:
    """What :func:`extract_demonstrations` read, repaired and produced.

    Attributes
    ----------
    streams : list of StreamReport
        Per bag: message count, NaN samples dropped, out-of-order and duplicate stamps, markers.
    samples : list of int
        Samples of each demonstration returned.
    too_short : int
        Movements dropped for having fewer than ``min_samples`` samples.
    end_spread : float
        Largest distance between two end points before alignment (task-space units).
    target : ndarray, shape (d,)
        The common end point.
    """

    streams: list[StreamReport] = field(default_factory=list)
    samples: list[int] = field(default_factory=list)
    too_short: int = 0
    end_spread: float = 0.0
    target: np.ndarray | None = None

    def summary(self) -> str:
        """One line per bag and one for the result."""
        lines = [f"{s.bag} {s.topic}: {s.n_messages} messages, {s.nan_dropped} NaN dropped, "
                 f"{s.out_of_order} out of order, {s.duplicates_dropped} duplicate stamps, "
                 f"{s.log_time_fallbacks} without header stamp" for s in self.streams]
        lines.append(f"{len(self.samples)} demonstrations of {self.samples} samples, "
                     f"{self.too_short} too short, end spread {self.end_spread:.4g} before "
                     "alignment")
        return "\n".join(lines)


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
        rest_duration: float = 0.3, rate: float | None = None, smoothing: float = 0.11,
        min_samples: int = 20, align: bool = True, target: Sequence[float] | None = None,
) -> tuple[list[Demonstration], ExtractionReport]:
    """:func:`extract_demonstrations`, also returning the :class:`ExtractionReport`."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    for name, value in (("rest_speed", rest_speed), ("rest_duration", rest_duration),
                        ("smoothing", smoothing)):
        if not np.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    if not isinstance(min_samples, int) or min_samples < 2:
        raise ValueError(f"min_samples must be an int >= 2, got {min_samples!r}")
    report = ExtractionReport()
    pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for bag in check_bag_paths(bags):
        use_markers = split in ("auto", "markers")
        stream, kinematics = _read(bag, topic, source, joints, kinematics,
                                   marker_topic if use_markers else None)
        report.streams.append(stream.report)
        where = f"{stream.report.bag}: {topic}"
        if split == "markers" and not stream.report.markers:
            raise ValueError(f"{where}: split='markers' but the bag has no messages on "
                             f"{marker_topic}")
        hz = uniform_rate(stream.times) if rate is None else float(rate)
        for window in _windows(stream, split, hz, smoothing, rest_speed, rest_duration, where):
            piece = _movement(stream, window, hz, smoothing, rest_speed, min_samples)
            if piece is None:
                report.too_short += 1
            else:
                pieces.append(piece)
    if not pieces:
        raise ValueError(f"no demonstration of at least {min_samples} samples found in "
                         f"{[s.bag for s in report.streams]} (rest_speed={rest_speed})")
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


def _windows(stream, split, hz, smoothing, rest_speed, rest_duration, where
             ) -> list[tuple[float, float]]:
    """Stamp-time windows ``(t_start, t_stop)`` of the demonstrations in one stream."""
    times = stream.times
    if stream.report.markers and split != "rests":
        # Markers carry log times; map them onto the samples' stamp clock.
        log_times = np.maximum.accumulate(stream.log_times)
        return [(float(np.interp(a, log_times, times)), float(np.interp(b, log_times, times)))
                for a, b in split_at_markers(stream.report.markers, log_times, where)]
    if split == "none":
        return [(float(times[0]), float(times[-1]))]
    grid, raw = resample(times, stream.positions, hz)
    _, v = smooth_and_differentiate(raw, hz, smoothing)
    ranges = split_at_rests(np.linalg.norm(v, axis=1), hz, rest_speed, rest_duration)
    return [(float(grid[a]), float(grid[b - 1])) for a, b in ranges]


def _movement(stream, window, hz, smoothing, rest_speed, min_samples):
    """``(times, x, v)`` of the movement inside ``window``, rests trimmed; None if too short.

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
    return grid[a:b] - grid[a], x[a:b], v[a:b]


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
        Cut at ``std_msgs/String`` messages on ``marker_topic`` ("start" ... "stop"), at rests,
        or not at all; "auto" uses markers when the bag has them, rests otherwise.
    marker_topic : str
    rest_speed : float
        Speed [units/s] below which the hand rests (default 0.01, i.e. 1 cm/s in metres).
    rest_duration : float
        Seconds of rest that separate two movements.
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

    Returns
    -------
    list of Demonstration
        Times from 0 [s], positions (N, d) and velocities (N, d) on the uniform grid.

    Raises
    ------
    BagError
        Missing or damaged bag, absent topic, topic of another type.
    ValueError
        Joint missing from the messages, no demonstration found, bad options.
    """
    demos, report = extract_demonstrations_with_report(bags, source, topic, **options)
    _LOG.info("%s", report.summary())
    for stream in report.streams:
        repaired = stream.nan_dropped + stream.out_of_order + stream.duplicates_dropped
        if repaired:
            _LOG.warning("%s %s: dropped %d NaN samples and %d duplicate stamps; %d stamps "
                         "were out of order", stream.bag, stream.topic, stream.nan_dropped,
                         stream.duplicates_dropped, stream.out_of_order)
    return demos


__all__ = ["ExtractionReport", "extract_demonstrations", "extract_demonstrations_with_report"]
