"""ROS time stamps and integer nanoseconds."""
from __future__ import annotations

from builtin_interfaces.msg import Time

_NS = 1_000_000_000


def to_time(ns: int) -> Time:
    """``builtin_interfaces/Time`` of ``ns`` nanoseconds (non-negative)."""
    sec, nanosec = divmod(int(ns), _NS)
    return Time(sec=sec, nanosec=nanosec)


def to_ns(stamp) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * _NS + int(stamp.nanosec)
