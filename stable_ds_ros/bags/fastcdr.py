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


#: The last names block decoded: ``(bytes, byte order, names)``, its bytes the count and the
#: strings from a 4-aligned offset. The block is self-delimiting and its internal alignment is
#: relative to its 4-aligned start, so a block whose bytes equal the last one decodes to the
#: same names and ends at the same distance: a stream of one arm's states (the same names in
#: every message) decodes its names once, not once a message (with 30 joints, 3/4 of the time
#: of reading a session). One tuple, replaced whole, so threads never see a mixed entry.
_last_names: tuple[bytes, str, tuple[str, ...]] = (b"", "", ())


def _names(data: bytes, offset: int, order: str) -> tuple[tuple[str, ...], int]:
    """The sequence of strings at the 4-aligned ``offset`` and the offset after it."""
    global _last_names
    start = _HEADER + offset
    block, last_order, last = _last_names
    if block and last_order == order and data[start:start + len(block)] == block:
        return last, offset + len(block)
    (count,) = struct.unpack_from(order + "I", data, start)
    end = offset + 4
    names = []
    for _ in range(count):
        name, end = _string(data, end, order)
        names.append(name)
    _last_names = (bytes(data[start:_HEADER + end]), order, tuple(names))
    return _last_names[2], end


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
        names, offset = _names(data, offset, order)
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
    return int(sec) * 1_000_000_000 + int(nanosec), names, positions


def decode_string(data: bytes) -> str:
    """The ``data`` of a serialised ``std_msgs/String``."""
    try:
        return _string(data, 0, _order(data))[0]
    except struct.error as exc:
        raise BagError(f"String CDR too short ({len(data)} bytes): {exc}") from exc
