"""What a recorder decides without a running node: options, QoS, the bag session, progress.

``stable_ds_ros.nodes.record`` subscribes and spins; this module checks its options, chooses the
QoS a subscription requests from the publishers it found (as ``ros2 bag record`` does), writes
the received CDR bytes into a :class:`~stable_ds_ros.bags.BagWriter` and keeps the per-topic
counts behind the progress line.
"""
from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..param_table import check_values
from .options import FLAGS, RECORD_DEFAULTS, RECORD_PARAMS
from .writer import BagWriter

#: The marker messages a teaching session is cut at (``stable_ds_ros.demos`` reads them).
MARKER_TYPE = "std_msgs/msg/String"


@dataclass(frozen=True)
class RecordOptions:
    """What to record, where, and for how long; defaults and ranges are the recorder's table
    (:data:`~stable_ds_ros.bags.options.RECORD_PARAMS`).

    Parameters
    ----------
    out : Path
        Bag folder to create; it may exist only if it is empty.
    topics : tuple of str
        Topics to record (absolute or relative names); empty with ``all_topics``.
    all_topics : bool
        Record every topic that is or becomes visible (hidden ``_``-topics excepted).
    compression : {"none", "zstd", "lz4"}
        MCAP chunk compression.
    max_duration : float
        Stop after this many seconds; 0 records until SIGINT/SIGTERM.
    marker_topic : str
        Where ``~/mark_start`` / ``~/mark_stop`` publish ``"start"`` / ``"stop"`` (default
        ``demonstration``: relative, ``/demonstration`` in the root namespace).
    poll_interval : float
        Seconds between two looks at the ROS graph for new publishers.
    """

    out: Path
    topics: tuple = ()
    all_topics: bool = RECORD_DEFAULTS["all_topics"]
    compression: str = RECORD_DEFAULTS["compression"]
    max_duration: float = RECORD_DEFAULTS["max_duration"]
    marker_topic: str = RECORD_DEFAULTS["marker_topic"]
    poll_interval: float = RECORD_DEFAULTS["poll_interval"]

    def __post_init__(self):
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "topics", tuple(self.topics))
        if not self.topics and not self.all_topics:
            raise ValueError("no topics to record: name them with --topics or pass --all")
        if self.topics and self.all_topics:
            raise ValueError("--topics and --all exclude each other: --all records every topic")
        for topic in self.topics:
            if not isinstance(topic, str) or not topic or " " in topic:
                raise ValueError(f"topic names must be non-empty words, got {topic!r}")
        check_values(RECORD_PARAMS, {name: getattr(self, name) for name in (
            "all_topics", "compression", "max_duration", "marker_topic", "poll_interval")},
            labels=FLAGS)
        if not self.marker_topic:
            raise ValueError("--marker-topic must be a topic name, got ''")
        check_output_folder(self.out)


def check_output_folder(out: Path) -> None:
    """Refuse an output path that is a file or a folder with something in it."""
    out = Path(out)
    if out.is_dir() and any(out.iterdir()):
        raise ValueError(f"--out {str(out)!r} exists and is not empty; name a new folder")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} exists and is not a folder; name a new folder")


def default_bag_name(now: float | None = None) -> str:
    """``stable_ds_YYYY_MM_DD-HH_MM_SS``, the bag name when no ``--out`` is given."""
    return time.strftime("stable_ds_%Y_%m_%d-%H_%M_%S", time.localtime(now))


def is_hidden(topic: str) -> bool:
    """True for a topic one of whose name tokens starts with ``_`` (ROS hidden-topic rule)."""
    return any(part.startswith("_") for part in topic.split("/"))


@dataclass(frozen=True)
class RequestedQos:
    """The reliability and durability a recorder requests, and why it fell back, if it did."""

    reliable: bool
    transient_local: bool
    warnings: tuple = ()


def adapt_to_offers(topic: str, offers: Sequence) -> RequestedQos:
    """The QoS that receives from every publisher of ``topic`` (rosbag2's rule).

    Reliable if every publisher is reliable, else best effort (which matches all of them);
    transient local if every publisher is, so that their latched messages are recorded.

    Parameters
    ----------
    topic : str
        For the warnings.
    offers : sequence of QoS profiles
        Objects with ``reliability`` and ``durability`` enum members (rclpy ``QoSProfile``), or
        their rosbag2 names as strings.
    """
    reliability = [_policy_name(p.reliability) for p in offers]
    durability = [_policy_name(p.durability) for p in offers]
    reliable = all(r == "reliable" for r in reliability)
    transient = bool(durability) and all(d == "transient_local" for d in durability)
    warnings = []
    if not reliable and "reliable" in reliability:
        warnings.append(f"{topic}: some publishers are reliable, some best effort; recording "
                        "best effort so that all of them are heard (reliable ones may lose "
                        "messages)")
    if not transient and "transient_local" in durability:
        warnings.append(f"{topic}: not every publisher is transient local; recording volatile "
                        "(messages latched before the recorder joined are not recorded)")
    return RequestedQos(reliable=reliable, transient_local=transient, warnings=tuple(warnings))


def _policy_name(policy) -> str:
    name = policy if isinstance(policy, str) else getattr(policy, "name", str(policy))
    return name.lower()


def _duration(value) -> dict:
    ns = int(getattr(value, "nanoseconds", value))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def offered_qos_entry(profile) -> dict:
    """One publisher's QoS in the ``offered_qos_profiles`` layout of metadata v9 (rosbag2 names).

    ``profile`` is an rclpy ``QoSProfile`` as ``get_publishers_info_by_topic`` reports it; the
    middleware reports history ``unknown`` and depth 0 for remote publishers, written as such.
    """
    return {
        "history": _policy_name(profile.history),
        "depth": int(profile.depth),
        "reliability": _policy_name(profile.reliability),
        "durability": _policy_name(profile.durability),
        "deadline": _duration(profile.deadline),
        "lifespan": _duration(profile.lifespan),
        "liveliness": _policy_name(profile.liveliness),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


@dataclass
class TopicCount:
    """Messages and bytes recorded on one topic, and the count at the last progress line."""

    type_name: str
    messages: int = 0
    bytes: int = 0
    at_last_line: int = 0


@dataclass
class RecordingSession:
    """The bag being recorded and what went into it.

    Parameters
    ----------
    options : RecordOptions
    writer : BagWriter, optional
        Made from ``options`` (an empty ``out`` folder is replaced by the bag) when not given.
    """

    options: RecordOptions
    writer: BagWriter | None = None
    counts: dict = field(default_factory=dict)
    started: float = field(default_factory=time.monotonic)
    _last_line: float = field(default=0.0, init=False)
    _last_status: tuple = field(default=(0.0, {}), init=False)

    def __post_init__(self):
        if self.writer is None:
            out = self.options.out
            if out.is_dir():
                out.rmdir()  # empty (checked by RecordOptions); BagWriter creates it anew
            self.writer = BagWriter(out, compression=self.options.compression)
        self._last_line = self.started
        self._last_status = (self.started, {})

    def add_topic(self, topic: str, type_name: str, offers: Iterable = ()) -> None:
        """Declare ``topic`` in the bag with its publishers' offered QoS (before any message)."""
        profiles = [offered_qos_entry(p) for p in offers]
        self.writer.add_topic(topic, type_name, profiles or None)
        self.counts.setdefault(topic, TopicCount(type_name))

    def write(self, topic: str, data: bytes, received_ns: int, sent_ns: int | None = None
              ) -> None:
        """Append the CDR bytes of one received message; log time is the reception time."""
        count = self.counts[topic]
        self.writer.write_serialized(topic, count.type_name, data, received_ns,
                                     publish_ns=sent_ns)
        count.messages += 1
        count.bytes += len(data)

    @property
    def total(self) -> int:
        """Messages recorded so far, all topics."""
        return sum(c.messages for c in self.counts.values())

    def elapsed(self, now: float | None = None) -> float:
        return (time.monotonic() if now is None else now) - self.started

    def expired(self, now: float | None = None) -> bool:
        """True once ``max_duration`` (when set) has passed."""
        limit = self.options.max_duration
        return limit > 0 and self.elapsed(now) >= limit

    def progress_line(self, now: float | None = None) -> str:
        """``12.0 s  /joint_states 12000 (1000.0/s)  /demonstration 2 (0.0/s)  | 12002 msgs``.

        Rates are over the time since the previous line; each call starts a new interval.
        """
        now = time.monotonic() if now is None else now
        interval = max(now - self._last_line, 1e-9)
        parts = []
        for topic, count in sorted(self.counts.items()):
            rate = (count.messages - count.at_last_line) / interval
            parts.append(f"{topic} {count.messages} ({rate:.1f}/s)")
            count.at_last_line = count.messages
        self._last_line = now
        size = sum(c.bytes for c in self.counts.values())
        topics = "  ".join(parts) if parts else "waiting for publishers"
        return (f"recording {self.elapsed(now):.1f} s  {topics}  | {self.total} msgs, "
                f"{size / 1e6:.2f} MB")

    def status(self, now: float | None = None) -> dict:
        """Key-value figures of the session (for a /diagnostics status or a summary line).

        ``bag``, ``elapsed_s``, ``messages``, ``topics`` and, per topic, ``<topic> messages``
        and ``<topic> rate`` (messages per second since the previous call; independent of
        :meth:`progress_line`'s intervals).
        """
        now = time.monotonic() if now is None else now
        since, before = self._last_status
        interval = max(now - since, 1e-9)
        out = {"bag": str(self.options.out), "elapsed_s": f"{self.elapsed(now):.1f}",
               "messages": str(self.total), "topics": str(len(self.counts))}
        for topic, count in sorted(self.counts.items()):
            out[f"{topic} messages"] = str(count.messages)
            out[f"{topic} rate"] = f"{(count.messages - before.get(topic, 0)) / interval:.1f}"
        self._last_status = (now, {t: c.messages for t, c in self.counts.items()})
        return out

    def close(self) -> None:
        """Finish the MCAP file and write the final ``metadata.yaml``. Idempotent."""
        self.writer.close()
