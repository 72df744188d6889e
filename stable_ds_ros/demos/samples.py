"""Samples of one demonstration topic read from a bag: times and task-space positions."""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..bags import BagReader, to_ns

JOINT_STATE = "sensor_msgs/msg/JointState"
POSE = "geometry_msgs/msg/PoseStamped"
POINT = "geometry_msgs/msg/PointStamped"
MARKER = "std_msgs/msg/String"
#: Topic of the ``std_msgs/String`` start/stop markers around each demonstration.
MARKER_TOPIC = "/demonstration"
#: Types each ``source`` accepts on the demonstration topic.
SOURCE_TYPES = {"joint_states": (JOINT_STATE,), "pose": (POSE,), "point": (POINT,),
                "auto": (JOINT_STATE, POSE, POINT)}


def source_types(source: str) -> tuple[str, ...]:
    """Message types a demonstration ``source`` accepts, or raise naming the valid sources."""
    if source not in SOURCE_TYPES:
        raise ValueError(f"source must be one of {sorted(SOURCE_TYPES)}, got {source!r}")
    return SOURCE_TYPES[source]


@dataclass
class StreamReport:
    """What reading one bag found and repaired (all counts are samples)."""

    bag: str
    topic: str
    type: str
    n_messages: int = 0
    nan_dropped: int = 0
    out_of_order: int = 0
    duplicates_dropped: int = 0
    log_time_fallbacks: int = 0
    markers: list = field(default_factory=list)


@dataclass
class Stream:
    """Time-ordered samples of one bag.

    Attributes
    ----------
    times : ndarray, shape (N,)
        Header stamps [s] (log time where the stamp is zero), strictly increasing.
    log_times : ndarray, shape (N,)
        Log times [s] of the same samples, to place marker messages.
    positions : ndarray, shape (N, d)
        Joint positions (``joint_states``) or task-space positions.
    """

    times: np.ndarray
    log_times: np.ndarray
    positions: np.ndarray
    report: StreamReport


class _JointPicker:
    """Positions of ``joints`` out of JointState messages whose name order may change."""

    def __init__(self, joints: Sequence[str], bag: str, topic: str):
        self.joints = tuple(joints)
        self.where = f"{bag}: {topic}"
        self._index: dict[tuple, np.ndarray] = {}

    def __call__(self, message) -> np.ndarray:
        names = tuple(message.name)
        index = self._index.get(names)
        if index is None:
            lookup = {name: i for i, name in enumerate(names)}
            missing = [j for j in self.joints if j not in lookup]
            if missing:
                raise ValueError(f"{self.where}: JointState lacks joint(s) {missing}; the "
                                 f"message has {list(names)}")
            index = self._index[names] = np.array([lookup[j] for j in self.joints])
        position = np.asarray(message.position, dtype=float)
        if position.shape[0] != len(names):
            raise ValueError(f"{self.where}: JointState has {len(names)} names but "
                             f"{position.shape[0]} positions")
        return position[index]


def read_stream(bag, topic: str, source: str = "auto", joints: Sequence[str] | None = None,
                marker_topic: str | None = None) -> Stream:
    """Read the demonstration samples of ``topic`` (and markers of ``marker_topic``) from ``bag``.

    Samples are ordered by stamp; repeated stamps keep the first sample, samples with NaN or inf
    are dropped; each repair is counted in the report. Positions stay in joint space for
    ``JointState`` (in the order of ``joints``).

    Raises
    ------
    BagError
        Unreadable bag, absent topic, or a topic type ``source`` does not accept.
    ValueError
        A joint missing from a message, no usable samples.
    """
    expected = source_types(source)
    reader = bag if isinstance(bag, BagReader) else BagReader(bag)
    type_name = reader.check_topic(topic, expected)
    report = StreamReport(bag=str(reader.path), topic=topic, type=type_name)
    if type_name == JOINT_STATE:
        if not joints:
            raise ValueError("joints must name the joints to read from JointState messages")
        extract: Callable = _JointPicker(joints, str(reader.path), topic)
    elif type_name == POSE:
        def extract(m):
            p = m.pose.position
            return np.array((p.x, p.y, p.z))
    else:
        def extract(m):
            p = m.point
            return np.array((p.x, p.y, p.z))
    topics = [topic]
    if marker_topic is not None and marker_topic in reader.topics:
        reader.check_topic(marker_topic, MARKER)
        topics.append(marker_topic)
    stamps, logs, rows = [], [], []
    for name, message, log_time in reader.messages(topics):
        if name != topic:
            report.markers.append((log_time * 1e-9, str(message.data)))
            continue
        report.n_messages += 1
        row = extract(message)
        if not np.all(np.isfinite(row)):
            report.nan_dropped += 1
            continue
        stamp = to_ns(message.header.stamp)
        if stamp == 0:
            stamp = log_time
            report.log_time_fallbacks += 1
        stamps.append(stamp)
        logs.append(log_time)
        rows.append(row)
    if not rows:
        raise ValueError(f"{reader.path}: no usable samples on {topic} ({report.n_messages} "
                         f"messages, {report.nan_dropped} with NaN)")
    stamps_ns = np.asarray(stamps, dtype=np.int64)
    report.out_of_order = int(np.count_nonzero(np.diff(stamps_ns) < 0))
    order = np.argsort(stamps_ns, kind="stable")
    stamps_ns = stamps_ns[order]
    keep = np.r_[True, np.diff(stamps_ns) > 0]
    report.duplicates_dropped = int(np.count_nonzero(~keep))
    order = order[keep]
    t0 = stamps_ns[keep][0]
    times = (stamps_ns[keep] - t0) * 1e-9
    log_times = np.asarray(logs, dtype=np.int64)[order] * 1e-9
    return Stream(times=times, log_times=log_times, positions=np.asarray(rows)[order],
                  report=report)


def check_bag_paths(bags) -> list:
    """``bags`` (one path or several) as a non-empty list."""
    if isinstance(bags, (str, bytes)) or hasattr(bags, "__fspath__") or isinstance(bags, BagReader):
        bags = [bags]
    bags = list(bags)
    if not bags:
        raise ValueError("bags is empty: give at least one bag path")
    return bags


__all__ = ["Stream", "StreamReport", "check_bag_paths", "read_stream", "source_types"]
