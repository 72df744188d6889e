"""Write rosbag2 bags: a folder with ``metadata.yaml`` (v9) and MCAP files (``ros2`` profile)."""
from __future__ import annotations

from pathlib import Path

from mcap.writer import CompressionType, Writer
from rclpy.serialization import serialize_message

from .. import __version__ as _package_version
from .cdr import canonical_cdr
from .errors import BagError
from .metadata import FileInfo, TopicInfo, bag_information, write_metadata, yaml_text
from .msgtypes import message_definition, type_hash, type_name_of

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE,
                "none": CompressionType.NONE}


class _UnbufferedFile:
    """A write-through file: every chunk the MCAP writer finishes is handed to the OS at once.

    ``mcap.writer.Writer`` puts a ``BufferedWriter`` in front of raw files; this object is not
    one, so nothing waits in a Python buffer when the process dies.
    """

    def __init__(self, path: Path):
        self._file = open(path, "wb", buffering=0)

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            view = view[self._file.write(view):]
        return len(data)

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        """Nothing is buffered here."""

    def close(self) -> None:
        self._file.close()


class _OpenFile:
    """One MCAP file of the bag being written, with its topics registered as channels."""

    def __init__(self, path: Path, compression: CompressionType, chunk_size: int):
        self.path = path
        self.stream = _UnbufferedFile(path)
        self.writer = Writer(self.stream, chunk_size=chunk_size, compression=compression)
        self.writer.start(profile="ros2", library=f"stable_ds_ros {_package_version}")
        self.channels: dict[str, int] = {}
        self.info = FileInfo(path=path.name)
        self.end_ns = 0


def serialize(message) -> bytes:
    """The CDR bytes :meth:`BagWriter.write` stores for ``message`` (an rclpy message)."""
    return canonical_cdr(serialize_message(message), type(message))


class BagWriter:
    """Write a rosbag2 bag folder that ``ros2 bag info`` / ``ros2 bag play`` accept on Jazzy.

    Parameters
    ----------
    path : str or Path
        Bag folder to create; it must not exist yet (as with ``ros2 bag record -o``).
    compression : {"zstd", "lz4", "none"}
        MCAP chunk compression.
    chunk_size : int
        Bytes of messages per chunk. A finished chunk goes to the OS at once, so a crash loses
        at most the chunk being filled; the reader recovers the rest (``recover=True``).
    max_messages_per_file : int, optional
        Split the bag into several MCAP files of at most this many messages.

    Notes
    -----
    ``metadata.yaml`` is written when the bag is opened (so a crashed recording is still a bag
    folder) and again, atomically, with the final counts on :meth:`close`.
    """

    def __init__(self, path, compression: str = "zstd", chunk_size: int = 256 * 1024,
                 max_messages_per_file: int | None = None):
        self.path = Path(path)
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of 'zstd', 'lz4', 'none', got "
                             f"{compression!r}")
        if not isinstance(chunk_size, int) or chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
        if max_messages_per_file is not None and (
                not isinstance(max_messages_per_file, int) or max_messages_per_file < 1):
            raise ValueError(f"max_messages_per_file must be a positive int or None, got "
                             f"{max_messages_per_file!r}")
        if self.path.exists():
            raise BagError(f"{self.path}: already exists; a bag is written into a new folder")
        self.path.mkdir(parents=True)
        self._compression = _COMPRESSION[compression]
        self._chunk_size = chunk_size
        self._max_per_file = max_messages_per_file
        self._topics: dict[str, TopicInfo] = {}
        self._files: list[FileInfo] = []
        self._file: _OpenFile | None = None
        self._closed = False
        self._open_next_file()

    # -- public ------------------------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, qos_profiles: list | None = None) -> None:
        """Declare ``topic`` of ``type_name`` (``pkg/msg/Name``) before, or without, messages."""
        self._check_open()
        if not isinstance(topic, str) or not topic.startswith("/"):
            raise ValueError(f"topic must be an absolute name like '/joint_states', got {topic!r}")
        known = self._topics.get(topic)
        if known is not None:
            if known.type != type_name:
                raise BagError(f"{self.path}: topic {topic} already carries {known.type}, "
                               f"cannot add it as {type_name}")
            return
        definition = message_definition(type_name)
        info = TopicInfo(name=topic, type=type_name, type_description_hash=type_hash(type_name))
        if qos_profiles is not None:
            info.offered_qos_profiles = list(qos_profiles)
        self._topics[topic] = info
        self._register(self._file, info, definition)

    def write(self, topic: str, message, stamp_ns: int) -> None:
        """Append ``message`` (an rclpy message) on ``topic`` with log time ``stamp_ns``."""
        self.write_serialized(topic, type_name_of(message), serialize(message), stamp_ns)

    def write_serialized(self, topic: str, type_name: str, data: bytes, stamp_ns: int,
                         publish_ns: int | None = None) -> None:
        """Append already CDR-serialized ``data`` of ``type_name`` on ``topic``.

        ``stamp_ns`` is the log (receive) time; ``publish_ns``, when known, the time the
        publisher sent it (MCAP ``publish_time``, rosbag2's ``send_timestamp``), else the same.
        """
        self._check_open()
        if not isinstance(stamp_ns, int) or isinstance(stamp_ns, bool) or stamp_ns < 0:
            raise ValueError(f"stamp_ns must be a non-negative int (nanoseconds), got "
                             f"{stamp_ns!r}")
        if publish_ns is None:
            publish_ns = stamp_ns
        elif not isinstance(publish_ns, int) or isinstance(publish_ns, bool) or publish_ns < 0:
            raise ValueError(f"publish_ns must be a non-negative int (nanoseconds) or None, "
                             f"got {publish_ns!r}")
        info = self._topics.get(topic)
        if info is None or info.type != type_name:
            self.add_topic(topic, type_name)
            info = self._topics[topic]
        if self._max_per_file is not None and self._file.info.message_count >= self._max_per_file:
            self._finish_file()
            self._open_next_file()
        current = self._file
        channel = current.channels[topic]
        current.writer.add_message(channel, log_time=stamp_ns, data=data,
                                   publish_time=publish_ns, sequence=info.message_count)
        file_info = current.info
        if file_info.message_count == 0:
            file_info.starting_time_ns = current.end_ns = stamp_ns
        file_info.starting_time_ns = min(file_info.starting_time_ns, stamp_ns)
        current.end_ns = max(current.end_ns, stamp_ns)
        file_info.duration_ns = current.end_ns - file_info.starting_time_ns
        file_info.message_count += 1
        info.message_count += 1

    def close(self) -> None:
        """Finish the MCAP file and write the final ``metadata.yaml``. Idempotent."""
        if self._closed:
            return
        self._finish_file()
        self._write_metadata()
        self._closed = True

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals ---------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: the bag is closed")

    def _register(self, file: _OpenFile, info: TopicInfo, definition: str) -> None:
        schema = file.writer.register_schema(info.type, "ros2msg", definition.encode("utf-8"))
        metadata = {"offered_qos_profiles": yaml_text(info.offered_qos_profiles)}
        if info.type_description_hash:
            metadata["topic_type_hash"] = info.type_description_hash
        file.channels[info.name] = file.writer.register_channel(
            info.name, "cdr", schema, metadata)

    def _open_next_file(self) -> None:
        path = self.path / f"{self.path.name}_{len(self._files)}.mcap"
        self._file = _OpenFile(path, self._compression, self._chunk_size)
        self._files.append(self._file.info)
        for info in self._topics.values():
            self._register(self._file, info, message_definition(info.type))
        self._write_metadata()

    def _finish_file(self) -> None:
        file = self._file
        information = bag_information(list(self._topics.values()), [file.info])
        file.writer.add_metadata("rosbag2", {
            "serialized_metadata": yaml_text(information), "ROS_DISTRO": information["ros_distro"]})
        file.writer.finish()
        file.stream.close()

    def _write_metadata(self) -> None:
        write_metadata(self.path, bag_information(list(self._topics.values()), self._files))

    def __del__(self):
        # A writer dropped without close() still leaves a complete, readable bag.
        try:
            if not getattr(self, "_closed", True):
                self.close()
        except Exception:  # never raise from a finaliser
            pass

