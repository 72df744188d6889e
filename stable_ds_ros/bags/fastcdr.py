"""Direct CDR decoding of the two message types a demonstration is read from.

``rclpy.serialization.deserialize_message`` builds a Python message object field by field,
most of the time of reading a session. Demonstrations need the stamp, the joint names and the
positions, which this module reads with ``struct`` and ``numpy`` from the CDR bytes (XCDR1,
as rosbag2 stores them: a 4-byte encapsulation header, then every primitive aligned to its
size from the header's end), and ``std_msgs/String`` markers. ``test/nodes/test_fastcdr.py`` checks
them against rclpy.
"""
from __future__ import annotations

import struct

import numpy as np

from .errors import BagError

_HEADER = 4  # encapsulation header; alignment counts from its end


def _order(data: bytes) -> str:
    if len(data) < _HEADER + 4 or data[0] != 0 or data[1] not in (0, 1):
        raise BagError(f"not a plain CDR message (header {bytes(data[:4])!r})")
    return "<" if data[1] == 1 else ">"


def _string(data: bytes, offset: int, order: str) -> tuple[str, int]:
    """The CDR string at ``offset`` (payload coordinates, aligned to 4) and the next offset."""
    offset += -offset % 4
    (length,) = struct.unpack_from(order + "I", data, _HEADER + offset)
    start = _HEADER + offset + 4
    if length == 0 or start + length > len(data):
        raise BagError(f"CDR string of length {length} runs past the message end")
    return bytes(data[start:start + length - 1]).decode("utf-8"), offset + 4 + length


def decode_joint_state(data: bytes) -> tuple[int, tuple[str, ...], np.ndarray]:
    """``(stamp_ns, names, positions)`` of a serialised ``sensor_msgs/JointState``.

    Raises
    ------
    BagError
        Bytes that are not a JointState's CDR (too short, a length past the end).
    """
    order = _order(data)
    try:
        sec, nanosec = struct.unpack_from(order + "iI", data, _HEADER)
        _, offset = _string(data, 8, order)                     # header.frame_id
        offset += -offset % 4
        (count,) = struct.unpack_from(order + "I", data, _HEADER + offset)
        offset += 4
        names = []
        for _ in range(count):
            name, offset = _string(data, offset, order)
            names.append(name)
        offset += -offset % 4
        (n,) = struct.unpack_from(order + "I", data, _HEADER + offset)
        offset += 4
        if n:
            offset += -offset % 8
        if _HEADER + offset + 8 * n > len(data):
            raise BagError(f"JointState positions ({n}) run past the message end")
        positions = np.frombuffer(data, dtype=np.dtype(order + "f8"), count=n,
                                  offset=_HEADER + offset).astype(float)
    except struct.error as exc:
        raise BagError(f"JointState CDR too short ({len(data)} bytes): {exc}") from exc
    return int(sec) * 1_000_000_000 + int(nanosec), tuple(names), positions


def decode_string(data: bytes) -> str:
    """The ``data`` of a serialised ``std_msgs/String``."""
    try:
        return _string(data, 0, _order(data))[0]
    except struct.error as exc:
        raise BagError(f"String CDR too short ({len(data)} bytes): {exc}") from exc
