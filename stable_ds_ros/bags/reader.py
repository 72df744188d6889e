"""Read rosbag2 bags: folders (``metadata.yaml`` + MCAP or sqlite3 files, split or not), files."""
from __future__ import annotations

import re
import sqlite3
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import BagError
from .mcapfile import McapFile
from .metadata import METADATA_FILE, read_metadata, topics_from_information
from .msgtypes import message_class

_STORAGE_SUFFIX = {".mcap": "mcap", ".db3": "sqlite3"}


class BagReader:
    """Lazy, checked reading of a rosbag2 bag.

    Parameters
    ----------
    path : str or Path
        A bag folder (``metadata.yaml`` and its ``.mcap`` or ``.db3`` files; a folder whose
        metadata is missing is read from its storage files), or a single ``.mcap`` / ``.db3``.
    recover : bool
        Read the complete part of MCAP files that were cut off (a crashed recording) instead of
        refusing them; :attr:`problems` then says what was dropped.

    Attributes
    ----------
    topics : dict of str to str
        ``{topic: "pkg/msg/Type"}``.
    files : list of Path
        Storage files, in reading order.
    storage : str
        ``"mcap"`` or ``"sqlite3"``.
    problems : list of str
        What :paramref:`recover` tolerated (empty for a whole bag).

    Notes
    -----
    Iterating yields ``(topic, message, log_time_ns)`` file by file in recorded order, with
    memory bounded by one MCAP chunk. Damage found while reading raises :class:`BagError`
    naming the file and byte offset; data after it is never passed off as a whole bag.
    """

    def __init__(self, path, recover: bool = False):
        self.path = Path(path)
        self.recover = recover
        self.problems: list[str] = []
        self.information: dict | None = None
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag (neither a folder nor a file)")
        if self.path.is_dir():
            self.files, self.storage = self._folder_files()
        else:
            storage = _STORAGE_SUFFIX.get(self.path.suffix)
            if storage is None:
                raise BagError(f"{self.path}: not a bag: expected a folder, a .mcap or a .db3 "
                               f"file, got a {self.path.suffix or 'suffix-less'} file")
            self.files, self.storage = [self.path], storage
        self._mcap: list[McapFile] = []
        self.topics: dict[str, str] = {}
        if self.storage == "mcap":
            self._open_mcap()
        else:
            self._open_sqlite()
        if self.information is not None:
            for name, type_name in topics_from_information(self.information).items():
                self.topics.setdefault(name, type_name)

    # -- opening -----------------------------------------------------------------------------
    def _folder_files(self) -> tuple[list[Path], str]:
        if (self.path / METADATA_FILE).is_file():
            info = read_metadata(self.path)
            self.information = info
            storage = info["storage_identifier"]
            if storage not in ("mcap", "sqlite3"):
                raise BagError(f"{self.path / METADATA_FILE}: storage {storage!r} is not "
                               "supported (expected 'mcap' or 'sqlite3')")
            if info.get("compression_mode") == "FILE":
                raise BagError(f"{self.path}: file-compressed bags are not supported; "
                               "re-record with chunk compression (MCAP) instead")
            files = [self.path / rel for rel in info["relative_file_paths"]]
            for file in files:
                if not file.is_file():
                    raise BagError(f"{self.path / METADATA_FILE} lists {file.name}, which is "
                                   "missing from the bag folder")
            return files, storage
        for suffix, storage in _STORAGE_SUFFIX.items():
            files = sorted(self.path.glob(f"*{suffix}"), key=_natural_key)
            if files:
                return files, storage
        raise BagError(f"{self.path}: not a bag: no {METADATA_FILE} and no .mcap or .db3 files")

    def _open_mcap(self) -> None:
        for file in self.files:
            mcap = McapFile(file, recover=self.recover)
            if mcap.summary.problem:
                self.problems.append(mcap.summary.problem)
                warnings.warn(f"reading what was complete of {mcap.summary.problem}",
                              stacklevel=3)
            for channel in mcap.summary.channels.values():
                if channel.message_encoding != "cdr":
                    raise BagError(f"{file}: topic {channel.topic} is encoded as "
                                   f"{channel.message_encoding!r}; only 'cdr' (ROS 2) is read")
                known = self.topics.setdefault(channel.topic, channel.schema_name)
                if known != channel.schema_name:
                    raise BagError(f"{file}: topic {channel.topic} carries {channel.schema_name}"
                                   f" here and {known} in another file of the bag")
            self._mcap.append(mcap)

    def _connect(self, file: Path) -> sqlite3.Connection:
        try:
            connection = sqlite3.connect(f"file:{file}?mode=ro", uri=True)
            connection.execute("SELECT name FROM sqlite_master").fetchall()
            return connection
        except sqlite3.DatabaseError as exc:
            raise BagError(f"{file}: not a readable sqlite3 bag ({exc})") from exc

    def _open_sqlite(self) -> None:
        for file in self.files:
            connection = self._connect(file)
            try:
                rows = connection.execute("SELECT name, type FROM topics").fetchall()
            except sqlite3.DatabaseError as exc:
                raise BagError(f"{file}: no readable rosbag2 'topics' table ({exc})") from exc
            finally:
                connection.close()
            for name, type_name in rows:
                self.topics.setdefault(name, type_name)

    # -- information -------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        """Messages in the bag (from the metadata or the MCAP statistics)."""
        if self.information is not None and "message_count" in self.information:
            return int(self.information["message_count"])
        if self.storage == "mcap":
            return sum(m.summary.message_count or 0 for m in self._mcap)
        return sum(1 for _ in self.raw_messages())

    def check_topic(self, topic: str, expected: str | Iterable[str] | None = None) -> str:
        """Return the type of ``topic``; raise if it is absent or not of an ``expected`` type."""
        if topic not in self.topics:
            listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(self.topics.items())) or "none"
            raise BagError(f"{self.path}: no topic {topic}; the bag has: {listing}")
        actual = self.topics[topic]
        if expected is not None:
            allowed = [expected] if isinstance(expected, str) else list(expected)
            if actual not in allowed:
                raise BagError(f"{self.path}: topic {topic} carries {actual}, expected "
                               f"{' or '.join(allowed)}")
        return actual

    # -- reading -----------------------------------------------------------------------------
    def raw_messages(self, topics: Iterable[str] | None = None
                     ) -> Iterator[tuple[str, bytes, int]]:
        """Yield ``(topic, cdr_bytes, log_time_ns)``, optionally only for ``topics``."""
        wanted = None
        if topics is not None:
            wanted = set([topics] if isinstance(topics, str) else topics)
            for topic in sorted(wanted):
                self.check_topic(topic)
        if self.storage == "mcap":
            for mcap in self._mcap:
                for topic, log_time, data in mcap.messages(wanted):
                    yield topic, data, log_time
        else:
            for file in self.files:
                yield from self._sqlite_messages(file, wanted)

    def _sqlite_messages(self, file: Path, wanted: set[str] | None
                         ) -> Iterator[tuple[str, bytes, int]]:
        connection = self._connect(file)
        try:
            names = dict(connection.execute("SELECT id, name FROM topics").fetchall())
            ids = [i for i, n in names.items() if wanted is None or n in wanted]
            marks = ",".join("?" * len(ids))
            cursor = connection.execute(
                f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
                "ORDER BY timestamp, id", ids)
            while True:
                rows = cursor.fetchmany(1024)
                if not rows:
                    return
                for topic_id, timestamp, data in rows:
                    yield names[topic_id], bytes(data), int(timestamp)
        except sqlite3.DatabaseError as exc:
            raise BagError(f"{file}: sqlite3 bag is corrupted ({exc})") from exc
        finally:
            connection.close()

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, object, int]]:
        """Yield ``(topic, message, log_time_ns)`` with rclpy message objects."""
        # imported here: a reader of raw bytes (the demonstrations, :mod:`.fastcdr`) needs
        # no rclpy
        from rclpy.serialization import deserialize_message

        classes: dict[str, type] = {}
        for topic, data, log_time in self.raw_messages(topics):
            cls = classes.get(topic)
            if cls is None:
                cls = classes[topic] = self._message_class(topic)
            try:
                message = deserialize_message(data, cls)
            except Exception as exc:  # rclpy raises a bare RuntimeError-like error on bad CDR
                raise BagError(f"{self.path}: a {self.topics[topic]} message on {topic} at "
                               f"log time {log_time} ns does not deserialize ({exc})") from exc
            yield topic, message, log_time

    def _message_class(self, topic: str) -> type:
        try:
            return message_class(self.topics[topic])
        except BagError as exc:
            raise BagError(f"{self.path}: topic {topic}: {exc}") from exc

    def __iter__(self) -> Iterator[tuple[str, object, int]]:
        return self.messages()

    def __repr__(self) -> str:
        return f"BagReader({str(self.path)!r}, storage={self.storage!r}, topics={self.topics})"


def _natural_key(path: Path) -> list:
    """Sort ``bag_2.mcap`` before ``bag_10.mcap``."""
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", path.name)]
