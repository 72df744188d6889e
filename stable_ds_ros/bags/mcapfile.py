"""Record-level MCAP reading with precise errors (https://mcap.dev/spec).

The ``mcap`` package reads files that are whole; a demonstration bag we are handed may be
truncated (a recording that crashed) or damaged, and the user must learn where. So this module
frames the records itself: every record is read in full or reported as cut off at its byte
offset; every chunk is decompressed, its size and CRC checked, and its records bounded by the
chunk. Memory is bounded by one chunk.
"""
from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import lz4.frame
import zstandard

from .errors import BagError

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
OP_STATISTICS, OP_DATA_END = 0x0B, 0x0F
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
_RECORD_LIMIT = 1 << 31
_OPCODE_LENGTH = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQI")


@dataclass
class Channel:
    """An MCAP channel: topic, message encoding, schema name and encoding, channel metadata."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    metadata: dict = field(default_factory=dict)


@dataclass
class Summary:
    """What the summary section (or a full scan) tells about one MCAP file.

    ``problem`` is empty for a whole file and says where it was cut off otherwise.
    """

    channels: dict[int, Channel]
    message_count: int | None = None
    start_ns: int | None = None
    end_ns: int | None = None
    problem: str = ""


class _Cursor:
    """Little-endian field reader over one record body, raising BagError past its end."""

    __slots__ = ("data", "pos", "where")

    def __init__(self, data: bytes, where: str):
        self.data, self.pos, self.where = data, 0, where

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise BagError(f"{self.where}: a field runs past the end of its record (corrupted)")
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        raw = self.take(self.u32())
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise BagError(f"{self.where}: a string is not UTF-8 (corrupted)") from exc

    def bytes32(self) -> bytes:
        return self.take(self.u32())

    def string_map(self) -> dict[str, str]:
        end = self.u32() + self.pos
        out = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        if self.pos != end:
            raise BagError(f"{self.where}: a key-value map overruns its length (corrupted)")
        return out


def _decompress(compression: str, data: bytes, size: int, where: str) -> bytes:
    try:
        if compression == "":
            return data
        if compression == "zstd":
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        if compression == "lz4":
            return lz4.frame.decompress(data)
    except Exception as exc:  # the codecs raise their own error types for damaged input
        raise BagError(f"{where}: chunk data cannot be decompressed ({compression}: {exc}); "
                       "the file is corrupted") from exc
    raise BagError(f"{where}: unsupported chunk compression {compression!r} (expected '', "
                   "'zstd' or 'lz4')")


class McapFile:
    """Sequential, checked access to one ``.mcap`` file.

    Parameters
    ----------
    path : Path
        The file.
    recover : bool
        Accept a file that was cut off (no footer: a recording that crashed) and read the
        complete records before the cut. Damage inside a complete record is an error anyway.
    """

    def __init__(self, path: Path, recover: bool = False):
        self.path = Path(path)
        self.recover = recover
        if not self.path.is_file():
            raise BagError(f"{self.path}: no such file")
        self.size = self.path.stat().st_size
        with open(self.path, "rb") as stream:
            if stream.read(len(MAGIC)) != MAGIC:
                raise BagError(f"{self.path}: not an MCAP file (no MCAP magic at byte 0)")
            self.summary = self._read_summary(stream)

    # -- summary ---------------------------------------------------------------------------
    def _cut(self, detail: str) -> str:
        return (f"{self.path}: truncated at byte {self.size} ({detail}); the recording was cut "
                "off or the file is incomplete")

    def _read_summary(self, stream: BinaryIO) -> Summary:
        if self.size < 2 * len(MAGIC) + _FOOTER_SIZE:
            return self._scan(self._cut("too short for an MCAP footer"))
        stream.seek(self.size - len(MAGIC) - _FOOTER_SIZE)
        tail = stream.read(_FOOTER_SIZE + len(MAGIC))
        if tail[-len(MAGIC):] != MAGIC or tail[0] != OP_FOOTER:
            return self._scan(self._cut("no footer and closing magic at the end"))
        summary_start = struct.unpack("<Q", tail[9:17])[0]
        footer_at = self.size - len(MAGIC) - _FOOTER_SIZE
        if summary_start == 0:
            return self._scan("")
        if not len(MAGIC) <= summary_start <= footer_at:
            raise BagError(f"{self.path}: footer points to a summary at byte {summary_start}, "
                           f"outside the file's {self.size} bytes (corrupted)")
        schemas: dict[int, tuple[str, str]] = {}
        channels: dict[int, Channel] = {}
        summary = Summary(channels=channels)
        stream.seek(summary_start)
        for offset, opcode, body in self._records(stream, summary_start, footer_at):
            where = f"{self.path}: record at byte {offset}"
            if opcode == OP_SCHEMA:
                self._add_schema(_Cursor(body, where), schemas)
            elif opcode == OP_CHANNEL:
                self._add_channel(_Cursor(body, where), schemas, channels)
            elif opcode == OP_STATISTICS:
                cursor = _Cursor(body, where)
                summary.message_count = cursor.u64()
                cursor.take(2 + 4 + 4 + 4 + 4)
                summary.start_ns, summary.end_ns = cursor.u64(), cursor.u64()
        return summary

    def _scan(self, problem: str) -> Summary:
        """Collect channels and counts by reading the whole file (no usable summary)."""
        if problem and not self.recover:
            raise BagError(problem + "; open with recover=True to read the complete part")
        summary = Summary(channels={}, problem=problem)
        count, start, end = 0, None, None
        for _channel, log_time, _data in self._messages(summary):
            count += 1
            start = log_time if start is None else min(start, log_time)
            end = log_time if end is None else max(end, log_time)
        summary.message_count, summary.start_ns, summary.end_ns = count, start, end
        return summary

    # -- records ---------------------------------------------------------------------------
    def _records(self, stream: BinaryIO, start: int, end: int, stop_at_cut: bool = False
                 ) -> Iterator[tuple[int, int, bytes]]:
        """Yield ``(offset, opcode, body)`` of the records in ``[start, end)``."""
        offset = start
        while offset < end:
            head = stream.read(9)
            if len(head) < 9:
                if stop_at_cut:
                    return
                raise BagError(f"{self.path}: truncated at byte {offset + len(head)}: a record "
                               f"header starting at byte {offset} is cut off")
            opcode, length = _OPCODE_LENGTH.unpack(head)
            if length > _RECORD_LIMIT:
                raise BagError(f"{self.path}: record at byte {offset} claims {length} bytes "
                               "(corrupted length field)")
            body = stream.read(length)
            if len(body) < length:
                if stop_at_cut:
                    return
                raise BagError(f"{self.path}: truncated at byte {offset + 9 + len(body)}: the "
                               f"record at byte {offset} needs {length} bytes, "
                               f"{len(body)} are there")
            yield offset, opcode, body
            offset += 9 + length

    @staticmethod
    def _add_schema(cursor: _Cursor, schemas: dict) -> None:
        schema_id = cursor.u16()
        schemas[schema_id] = (cursor.string(), cursor.string())

    def _add_channel(self, cursor: _Cursor, schemas: dict, channels: dict) -> None:
        channel_id, schema_id = cursor.u16(), cursor.u16()
        topic, encoding, metadata = cursor.string(), cursor.string(), cursor.string_map()
        if schema_id not in schemas and schema_id != 0:
            raise BagError(f"{cursor.where}: channel {topic!r} refers to schema {schema_id}, "
                           "which comes nowhere before it (corrupted)")
        name, schema_encoding = schemas.get(schema_id, ("", ""))
        channels[channel_id] = Channel(channel_id, topic, encoding, name, schema_encoding, metadata)

    def _chunk_records(self, body: bytes, offset: int) -> Iterator[tuple[int, bytes]]:
        where = f"{self.path}: chunk at byte {offset}"
        if len(body) < _CHUNK_HEAD.size:
            raise BagError(f"{where}: chunk header is shorter than 28 bytes (corrupted)")
        _start_ns, _end_ns, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
        cursor = _Cursor(body, where)
        cursor.pos = _CHUNK_HEAD.size
        compression = cursor.string()
        length = cursor.u64()
        data = _decompress(compression, cursor.take(length), size, where)
        if len(data) != size:
            raise BagError(f"{where}: chunk holds {len(data)} bytes, its header says {size} "
                           "(corrupted)")
        if crc and zlib.crc32(data) != crc:
            raise BagError(f"{where}: CRC mismatch (stored {crc:#010x}, computed "
                           f"{zlib.crc32(data):#010x}); the chunk is corrupted")
        pos, total = 0, len(data)
        while pos < total:
            if pos + 9 > total:
                raise BagError(f"{where}: a record header at chunk byte {pos} is cut off "
                               "(corrupted)")
            opcode, rec_len = _OPCODE_LENGTH.unpack_from(data, pos)
            if pos + 9 + rec_len > total:
                raise BagError(f"{where}: a record at chunk byte {pos} runs past the chunk "
                               "(corrupted)")
            yield opcode, data[pos + 9:pos + 9 + rec_len]
            pos += 9 + rec_len

    def _messages(self, summary: Summary, channel_ids: set[int] | None = None
                  ) -> Iterator[tuple[Channel, int, bytes]]:
        """Yield ``(channel, log_time_ns, data)`` in file order; channels found on the way."""
        schemas: dict[int, tuple[str, str]] = {}
        channels = summary.channels
        with open(self.path, "rb") as stream:
            stream.seek(len(MAGIC))
            for offset, opcode, body in self._records(stream, len(MAGIC), self.size,
                                                      stop_at_cut=self.recover):
                if opcode == OP_CHUNK:
                    inner = self._chunk_records(body, offset)
                elif opcode in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                    inner = iter(((opcode, body),))
                elif opcode in (OP_DATA_END, OP_FOOTER):
                    return
                else:
                    continue
                for inner_op, inner_body in inner:
                    if inner_op == OP_MESSAGE:
                        if len(inner_body) < 22:
                            raise BagError(f"{self.path}: message record near byte {offset} is "
                                           "shorter than its header (corrupted)")
                        channel_id, _seq, log_time, _pub = _MESSAGE_HEAD.unpack_from(inner_body)
                        if channel_ids is not None and channel_id not in channel_ids:
                            continue
                        channel = channels.get(channel_id)
                        if channel is None:
                            raise BagError(f"{self.path}: message near byte {offset} is on "
                                           f"channel {channel_id}, never declared (corrupted)")
                        yield channel, log_time, inner_body[22:]
                    elif inner_op == OP_SCHEMA:
                        self._add_schema(_Cursor(inner_body, f"{self.path}: byte {offset}"),
                                         schemas)
                    elif inner_op == OP_CHANNEL:
                        cursor = _Cursor(inner_body, f"{self.path}: byte {offset}")
                        self._add_channel(cursor, schemas, channels)

    def messages(self, topics: set[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """Yield ``(topic, log_time_ns, cdr_bytes)`` in file order, optionally for ``topics``."""
        ids = None
        if topics is not None:
            ids = {cid for cid, ch in self.summary.channels.items() if ch.topic in topics}
        for channel, log_time, data in self._messages(self.summary, ids):
            yield channel.topic, log_time, data
