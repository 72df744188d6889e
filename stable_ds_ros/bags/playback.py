"""What ``stable-ds-bag-play`` plays and when, without ROS: the merged timeline of several bags,
the start-offset / duration window, the pausable bag clock, and ``ros2 bag play``'s QoS
override files.

The semantics follow ``ros2 bag play``: the timeline of several input bags is one sequence ordered
by receive (log) time; ``--start-offset`` counts from the first message of the merged bags and
``--playback-duration`` from there, both in bag time; pausing freezes bag time, and resuming
continues from the frozen instant.
"""
from __future__ import annotations

import heapq
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import yaml

#: ``(topic, cdr_bytes, log_time_ns)``, as ``BagReader.raw_messages`` yields them.
Record = tuple[str, bytes, int]


# -- timeline ------------------------------------------------------------------------------------
def merge_topic_types(bags: Sequence[tuple[str, Mapping[str, str]]]) -> dict[str, str]:
    """``{topic: type}`` over all bags; raise if two bags carry one topic with different types.

    Parameters
    ----------
    bags : sequence of (name, {topic: type})
        One entry per input bag, ``name`` for the error message.
    """
    merged: dict[str, tuple[str, str]] = {}
    for name, topics in bags:
        for topic, type_name in topics.items():
            seen = merged.setdefault(topic, (type_name, name))
            if seen[0] != type_name:
                raise ValueError(f"topic {topic} is {seen[0]} in {seen[1]} but {type_name} in "
                                 f"{name}; one topic can be replayed with one type only")
    return {topic: type_name for topic, (type_name, _) in merged.items()}


def merge_timelines(streams: Iterable[Iterable[Record]]) -> Iterator[Record]:
    """One sequence of the messages of all ``streams`` by log time.

    Each stream must be in log-time order (as a bag is read); equal times keep the order of
    the streams, so the first bag's message goes first.
    """
    return heapq.merge(*streams, key=lambda record: record[2])


def timeline_start(first_times: Iterable[int | None]) -> int | None:
    """The first log time over the bags (``None`` entries: empty bags); None if all are empty."""
    present = [t for t in first_times if t is not None]
    return min(present) if present else None


@dataclass(frozen=True)
class PlayWindow:
    """The part of the timeline to play, in bag time.

    Parameters
    ----------
    start_offset : float
        Seconds after the first message of the merged bags where playback begins (>= 0).
    duration : float or None
        Seconds of bag time played from there (>= 0); None: to the end.
    """

    start_offset: float = 0.0
    duration: float | None = None

    def __post_init__(self):
        if not self.start_offset >= 0:
            raise ValueError(f"start offset must be >= 0 s, got {self.start_offset!r}")
        if self.duration is not None and not self.duration >= 0:
            raise ValueError(f"playback duration must be >= 0 s (or none), got {self.duration!r}")

    def bounds(self, origin_ns: int) -> tuple[int, int | None]:
        """``(begin_ns, end_ns)``: played are messages at ``begin <= t <= end`` (end None: all)."""
        begin = origin_ns + round(self.start_offset * 1e9)
        end = None if self.duration is None else begin + round(self.duration * 1e9)
        return begin, end

    def select(self, records: Iterable[Record], origin_ns: int) -> Iterator[Record]:
        """The records inside the window; stops reading at the first one past its end."""
        begin, end = self.bounds(origin_ns)
        for record in records:
            if end is not None and record[2] > end:
                return
            if record[2] >= begin:
                yield record


# -- clock ---------------------------------------------------------------------------------------
class PausableClock:
    """Bag time as a function of a monotonic wall clock, at a rate, with pause and resume.

    Thread-safe: service callbacks pause and resume while the replay loop waits in
    :meth:`wait_until`.

    Parameters
    ----------
    start_ns : int
        Bag time at ``wall_start``.
    rate : float
        Bag seconds per wall second (> 0).
    wall_start : float, optional
        Monotonic time at which bag time is ``start_ns`` (default: now).
    paused : bool
        Start frozen at ``start_ns``.
    monotonic : callable
        The wall clock (seconds); tests pass a fake one.
    """

    def __init__(self, start_ns: int, rate: float = 1.0, wall_start: float | None = None,
                 paused: bool = False, monotonic: Callable[[], float] = time.monotonic):
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate!r}")
        self.rate = rate
        self._monotonic = monotonic
        self._changed = threading.Condition()
        self._anchor_ns = int(start_ns)
        self._anchor_wall = monotonic() if wall_start is None else wall_start
        self._paused = bool(paused)

    @property
    def paused(self) -> bool:
        return self._paused

    def now(self) -> int:
        """Bag time (ns) now; the frozen time while paused, never before the start."""
        with self._changed:
            return self._now_locked(self._monotonic())

    def _now_locked(self, wall: float) -> int:
        if self._paused:
            return self._anchor_ns
        return self._anchor_ns + max(0, round((wall - self._anchor_wall) * self.rate * 1e9))

    def restart(self, start_ns: int, wall_start: float) -> None:
        """Bag time ``start_ns`` at ``wall_start`` (a new loop); a pause stays in force."""
        with self._changed:
            self._anchor_ns = int(start_ns)
            self._anchor_wall = wall_start  # while paused, resume() sets it anew
            self._changed.notify_all()

    def wall_time_of(self, bag_ns: int) -> float | None:
        """Monotonic time at which bag time reaches ``bag_ns`` if nobody pauses; None if paused."""
        with self._changed:
            if self._paused:
                return None
            return self._anchor_wall + (bag_ns - self._anchor_ns) * 1e-9 / self.rate

    def run_when_due(self, bag_ns: int, action: Callable[[], None]) -> bool:
        """Call ``action`` if bag time has reached ``bag_ns`` and runs; True if it was called.

        The clock is held meanwhile, so a :meth:`pause` waits for the action: once pause() has
        returned, nothing due later acts (a player checks and publishes in one step; checked
        and published apart, a thread preempted between the two published after the pause).
        """
        with self._changed:
            if self._paused or self._now_locked(self._monotonic()) < bag_ns:
                return False
            action()
            return True

    def pause(self) -> bool:
        """Freeze bag time; False if it already was."""
        with self._changed:
            if self._paused:
                return False
            self._anchor_ns = self._now_locked(self._monotonic())
            self._paused = True
            self._changed.notify_all()
            return True

    def resume(self) -> bool:
        """Let bag time run on from where it stopped; False if it was running."""
        with self._changed:
            if not self._paused:
                return False
            self._anchor_wall = self._monotonic()
            self._paused = False
            self._changed.notify_all()
            return True

    def toggle(self) -> bool:
        """Pause if running, resume if paused; the new state (True: paused)."""
        with self._changed:
            if self._paused:
                self.resume()
            else:
                self.pause()
            return self._paused

    def wait_for_change(self, timeout: float) -> None:
        """Block until a pause/resume or ``timeout`` seconds (a nap the services can cut short)."""
        with self._changed:
            self._changed.wait(max(0.0, timeout))


# -- QoS overrides -------------------------------------------------------------------------------
_CHOICES = {
    "history": ("keep_all", "keep_last", "system_default"),
    "reliability": ("system_default", "reliable", "best_effort"),
    "durability": ("system_default", "transient_local", "volatile"),
    "liveliness": ("system_default", "automatic", "manual_by_topic"),
}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


@dataclass(frozen=True)
class QosOverride:
    """One topic's entry of a QoS override file; ``None``: the player's default for it.

    Policies are the short names of ``ros2 bag play --qos-profile-overrides-path`` (lower case);
    durations are in nanoseconds.
    """

    history: str | None = None
    depth: int | None = None
    reliability: str | None = None
    durability: str | None = None
    deadline: int | None = None
    lifespan: int | None = None
    liveliness: str | None = None
    liveliness_lease_duration: int | None = None
    avoid_ros_namespace_conventions: bool | None = None

    def given(self) -> dict:
        """The policies this entry sets."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if getattr(self, f.name) is not None}


_KEYS = tuple(f.name for f in fields(QosOverride))


def _duration_ns(value, where: str) -> int:
    if not isinstance(value, Mapping) or set(value) != {"sec", "nsec"}:
        raise ValueError(f"{where}: expected a mapping with sec and nsec, got {value!r}")
    parts = []
    for key in ("sec", "nsec"):
        part = value[key]
        if isinstance(part, bool) or not isinstance(part, int) or part < 0:
            raise ValueError(f"{where}.{key}: expected an integer >= 0, got {part!r}")
        parts.append(part)
    return parts[0] * 1_000_000_000 + parts[1]


def _policy(topic: str, key: str, value, where: str):
    if key in _CHOICES:
        text = str(value).lower() if isinstance(value, str) else value
        if text not in _CHOICES[key]:
            raise ValueError(f"{where}: {value!r} is not a {key} policy; expected one of "
                             f"{', '.join(_CHOICES[key])}")
        return text
    if key == "depth":
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{where}: expected an integer >= 0, got {value!r}")
        return value
    if key == "avoid_ros_namespace_conventions":
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true or false, got {value!r}")
        return value
    return _duration_ns(value, where)


def parse_qos_overrides(document, source: str = "QoS overrides") -> dict[str, QosOverride]:
    """Check a parsed override file: ``{topic: {policy: value, ...}}`` as :class:`QosOverride`.

    Parameters
    ----------
    document : mapping
        The YAML document (``None``, an empty file, gives no overrides).
    source : str
        Names the file in error messages.

    Raises
    ------
    ValueError
        Naming the topic and the key for an unknown policy, a bad value, a duration without
        both ``sec`` and ``nsec``, or ``depth: 0`` with ``keep_last`` history.
    """
    if document is None:
        return {}
    if not isinstance(document, Mapping):
        raise ValueError(f"{source}: expected a mapping of topic names to QoS policies, got "
                         f"{type(document).__name__}")
    overrides = {}
    for topic, entry in document.items():
        if not isinstance(topic, str) or not topic:
            raise ValueError(f"{source}: topic names must be strings, got {topic!r}")
        if not isinstance(entry, Mapping):
            raise ValueError(f"{source}: {topic}: expected a mapping of QoS policies, got "
                             f"{entry!r}")
        values = {}
        for key, value in entry.items():
            if key not in _KEYS:
                raise ValueError(f"{source}: {topic}: unknown QoS policy {key!r}; expected "
                                 f"one of {', '.join(_KEYS)}")
            values[key] = _policy(topic, key, value, f"{source}: {topic}: {key}")
        if values.get("depth") == 0 and values.get("history", "keep_last") == "keep_last":
            raise ValueError(f"{source}: {topic}: depth: 0 keeps nothing with keep_last "
                             "history; give depth >= 1 or history: keep_all")
        overrides[topic] = QosOverride(**values)
    return overrides


def load_qos_overrides(path) -> dict[str, QosOverride]:
    """Read and check a ``--qos-profile-overrides-path`` YAML file."""
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the QoS override file ({exc.strerror})") from exc
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from exc
    return parse_qos_overrides(document, str(path))


def check_override_topics(overrides: Mapping[str, QosOverride], played: Iterable[str],
                          source: str = "QoS overrides") -> None:
    """Raise if an override names a topic that is not replayed (a typo would go unnoticed)."""
    played = set(played)
    unknown = sorted(set(overrides) - played)
    if unknown:
        raise ValueError(f"{source}: no replayed topic {', '.join(unknown)}; replayed are "
                         f"{', '.join(sorted(played)) or 'none'}")
