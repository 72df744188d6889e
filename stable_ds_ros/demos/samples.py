"""Samples of one demonstration topic read from a bag: times and task-space positions."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..bags import BagError, BagReader, to_ns
from ..bags.fastcdr import decode_joint_state, decode_string
from .timebase import TimeBase, time_base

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
    """What reading one bag found and repaired (all counts are samples).

    ``out_of_order`` and ``repeated`` count header stamps smaller than / equal to the one
    before; ``duplicates_dropped`` counts messages identical to the one before (same stamp and
    positions), recorded twice; ``time_base`` says how the sample times were made; ``frame``
    is the ``header.frame_id`` of the first pose or point ("" for joint states).
    """

    bag: str
    topic: str
    type: str
    n_messages: int = 0
    nan_dropped: int = 0
    out_of_order: int = 0
    duplicates_dropped: int = 0
    log_time_fallbacks: int = 0
    repeated: int = 0
    markers: list = field(default_factory=list)
    time_base: TimeBase | None = None
    frame: str = ""


@dataclass
class Stream:
    """Time-ordered samples of one bag.

    Attributes
    ----------
    times : ndarray, shape (N,)
        Sample times [s] from the first sample, strictly increasing: the header stamps (log
        time where a stamp is zero) when clean, else their robust fit
        (:func:`stable_ds_ros.demos.timebase.time_base`). Samples keep the bag's order.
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

    def __call__(self, names: tuple, position: np.ndarray) -> np.ndarray:
        index = self._index.get(names)
        if index is None:
            lookup = {name: i for i, name in enumerate(names)}
            missing = [j for j in self.joints if j not in lookup]
            if missing:
                raise ValueError(f"{self.where}: JointState lacks joint(s) {missing}; the "
                                 f"message has {list(names)}")
            index = self._index[names] = np.array([lookup[j] for j in self.joints])
        if position.shape[0] != len(names):
            raise ValueError(f"{self.where}: JointState has {len(names)} names but "
                             f"{position.shape[0]} positions")
        return position[index]


def read_stream(bag, topic: str, source: str = "auto", joints: Sequence[str] | None = None,
                marker_topic: str | None = None) -> Stream:
    """Read the demonstration samples of ``topic`` (and markers of ``marker_topic``) from ``bag``.

    Samples keep the order of the bag (the order they were published in); messages recorded
    twice are dropped, then the times come from :func:`~stable_ds_ros.demos.timebase.time_base`
    (header stamps that jitter, repeat or run backwards are refitted), then samples with NaN or
    inf are dropped; each repair is counted in the report. Positions stay in joint space for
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
    if type_name == JOINT_STATE and not joints:
        raise ValueError("joints must name the joints to read from JointState messages")
    topics = [topic]
    if marker_topic is not None and marker_topic in reader.topics:
        reader.check_topic(marker_topic, MARKER)
        topics.append(marker_topic)
    stamps, logs, rows = [], [], []
    for name, stamp, row, log_time, frame in _samples(reader, topics, type_name, joints):
        if name != topic:
            report.markers.append((log_time * 1e-9, row))
            continue
        report.n_messages += 1
        if report.n_messages == 1:
            report.frame = frame
        if stamp == 0:
            stamp = log_time
            report.log_time_fallbacks += 1
        if rows and stamp == stamps[-1] and np.array_equal(row, rows[-1], equal_nan=True):
            report.duplicates_dropped += 1
            continue
        stamps.append(stamp)
        logs.append(log_time)
        rows.append(row)
    rows = np.asarray(rows, dtype=float)
    finite = np.all(np.isfinite(rows), axis=1) if rows.size else np.zeros(0, dtype=bool)
    report.nan_dropped = int(np.count_nonzero(~finite))
    if np.count_nonzero(finite) < 2:
        raise ValueError(f"{reader.path}: no usable samples on {topic} ({report.n_messages} "
                         f"messages, {report.nan_dropped} with NaN)")
    stamps_ns = np.asarray(stamps, dtype=np.int64)
    times, report.time_base = time_base((stamps_ns - stamps_ns[0]) * 1e-9)
    report.out_of_order = report.time_base.backwards
    report.repeated = report.time_base.repeated
    times = times[finite] - times[finite][0]
    log_times = np.asarray(logs, dtype=np.int64)[finite] * 1e-9
    return Stream(times=times, log_times=log_times, positions=rows[finite], report=report)


def _samples(reader: BagReader, topics: list, type_name: str, joints):
    """``(topic, stamp_ns, row, log_time_ns, frame_id)`` of the demonstration topic
    ``topics[0]`` (frame "" for joint states), and ``(topic, None, text, log_time_ns, "")`` of
    a marker topic. JointState and the markers are decoded from their CDR bytes
    (:mod:`stable_ds_ros.bags.fastcdr`, no rclpy message objects), poses and points through
    rclpy."""
    topic = topics[0]
    if type_name == JOINT_STATE:
        pick = _JointPicker(joints, str(reader.path), topic)
        for name, data, log_time in reader.raw_messages(topics):
            try:
                if name != topic:
                    yield name, None, decode_string(data), log_time, ""
                    continue
                stamp, names, position = decode_joint_state(data)
            except BagError as exc:
                raise BagError(f"{reader.path}: a message on {name} at log time {log_time} ns: "
                               f"{exc}") from exc
            yield name, stamp, pick(names, position), log_time, ""
        return
    for name, message, log_time in reader.messages(topics):
        if name != topic:
            yield name, None, str(message.data), log_time, ""
            continue
        p = message.pose.position if type_name == POSE else message.point
        yield (name, to_ns(message.header.stamp), np.array((p.x, p.y, p.z)), log_time,
               str(message.header.frame_id))


def check_bag_paths(bags) -> list:
    """``bags`` (one path or several) as a non-empty list."""
    if isinstance(bags, (str, bytes)) or hasattr(bags, "__fspath__") or isinstance(bags, BagReader):
        bags = [bags]
    bags = list(bags)
    if not bags:
        raise ValueError("bags is empty: give at least one bag path")
    return bags


__all__ = ["Stream", "StreamReport", "check_bag_paths", "read_stream", "source_types"]
