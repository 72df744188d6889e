"""Canonical CDR bytes: the exact length, with every alignment padding byte zero.

``rclpy.serialization.serialize_message`` (rmw_fastrtps, Jazzy wheels) can return a buffer longer
than the message, for example 8 stray bytes after a ``sensor_msgs/JointState``, and leaves
padding bytes uninitialised. A strict reader such as ``rosbags`` then refuses the message, and two
runs of the same generator write different bytes. Walking the message's IDL layout over the
buffer finds where it really ends and which bytes are padding.
"""
from __future__ import annotations

import functools
import importlib
import struct

from rosidl_parser import definition as idl

_ENCAPSULATION = 4  # CDR_LE / CDR_BE header; alignment counts from after it
_SIZES = {
    "boolean": 1, "octet": 1, "char": 1, "int8": 1, "uint8": 1,
    "int16": 2, "uint16": 2, "wchar": 2,
    "float": 4, "int32": 4, "uint32": 4,
    "double": 8, "int64": 8, "uint64": 8,
}


class _Unsupported(Exception):
    """A layout this walker does not model (wide strings, long double)."""


@functools.cache
def _slots(namespaces: tuple, name: str) -> tuple:
    module = importlib.import_module(".".join(namespaces))
    return tuple(getattr(module, name).SLOT_TYPES)


class _Walker:
    def __init__(self, buffer: bytearray):
        self.buf = buffer
        self.pos = _ENCAPSULATION
        self.endian = "<" if buffer[1] & 1 else ">"

    def align(self, size: int) -> None:
        rel = self.pos - _ENCAPSULATION
        pad = (-rel) % size
        if self.pos + pad > len(self.buf):
            raise IndexError("CDR buffer ends inside padding")
        self.buf[self.pos:self.pos + pad] = bytes(pad)
        self.pos += pad

    def skip(self, n: int) -> None:
        if self.pos + n > len(self.buf):
            raise IndexError("CDR buffer ends inside a field")
        self.pos += n

    def count(self) -> int:
        self.align(4)
        self.skip(4)
        return struct.unpack_from(self.endian + "I", self.buf, self.pos - 4)[0]

    def value(self, kind) -> None:
        if isinstance(kind, idl.BasicType):
            size = _SIZES.get(kind.typename)
            if size is None:
                raise _Unsupported(kind.typename)
            self.align(size)
            self.skip(size)
        elif isinstance(kind, idl.AbstractWString):
            raise _Unsupported("wstring")
        elif isinstance(kind, idl.AbstractString):
            self.skip(self.count())
        elif isinstance(kind, idl.NamespacedType):
            for slot in _slots(tuple(kind.namespaces), kind.name):
                self.value(slot)
        elif isinstance(kind, idl.Array):
            self.repeat(kind.value_type, kind.size)
        elif isinstance(kind, idl.AbstractSequence):
            self.repeat(kind.value_type, self.count())
        else:
            raise _Unsupported(type(kind).__name__)

    def repeat(self, kind, n: int) -> None:
        if isinstance(kind, idl.BasicType) and kind.typename in _SIZES:
            size = _SIZES[kind.typename]
            if n:
                self.align(size)
            self.skip(size * n)
        else:
            for _ in range(n):
                self.value(kind)


def canonical_cdr(data: bytes, message_class: type) -> bytes:
    """``data`` cut to the end of the message and with zeroed padding.

    Parameters
    ----------
    data : bytes
        CDR of one ``message_class`` message, with its 4-byte encapsulation header.
    message_class : type
        The rclpy message class.

    Returns
    -------
    bytes
        The canonical bytes; ``data`` unchanged when the layout holds types not modelled here.
    """
    walker = _Walker(bytearray(data))
    try:
        for slot in message_class.SLOT_TYPES:
            walker.value(slot)
    except (_Unsupported, IndexError, struct.error):
        return bytes(data)
    return bytes(walker.buf[:walker.pos])
