"""rosbag2 ``metadata.yaml``: the version 9 layout that ``ros2 bag record`` writes on Jazzy."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .errors import BagError

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
#: rosbag2 spells an infinite QoS duration (RMW_DURATION_INFINITE) as this pair.
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


def default_qos() -> dict:
    """The QoS a default rclpy publisher offers (reliable, volatile, keep last 10), v9 layout."""
    return {
        "history": "keep_last",
        "depth": 10,
        "reliability": "reliable",
        "durability": "volatile",
        "deadline": dict(_INFINITE),
        "lifespan": dict(_INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(_INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


@dataclass
class TopicInfo:
    """One topic of a bag: its type, serialization, offered QoS, type hash and message count."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: list = field(default_factory=lambda: [default_qos()])
    type_description_hash: str = ""
    message_count: int = 0


@dataclass
class FileInfo:
    """One storage file of a bag, relative to the bag folder."""

    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


def yaml_text(value) -> str:
    """``value`` as block YAML, the way MCAP channel metadata and sqlite3 rows hold QoS."""
    return yaml.safe_dump(value, default_flow_style=False, sort_keys=False).rstrip("\n")


def bag_information(topics: list[TopicInfo], files: list[FileInfo], storage: str = "mcap",
                    compression_format: str = "", compression_mode: str = "") -> dict:
    """The ``rosbag2_bagfile_information`` mapping of a bag (without the top-level key)."""
    timed = [f for f in files if f.message_count]
    start = min((f.starting_time_ns for f in timed), default=0)
    end = max((f.starting_time_ns + f.duration_ns for f in timed), default=0)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": storage,
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": [
            {"topic_metadata": {
                "name": t.name,
                "type": t.type,
                "serialization_format": t.serialization_format,
                "offered_qos_profiles": t.offered_qos_profiles,
                "type_description_hash": t.type_description_hash,
            }, "message_count": t.message_count}
            for t in topics],
        "compression_format": compression_format,
        "compression_mode": compression_mode,
        "relative_file_paths": [f.path for f in files],
        "files": [{
            "path": f.path,
            "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
            "duration": {"nanoseconds": f.duration_ns},
            "message_count": f.message_count,
        } for f in files],
        "custom_data": {},  # an empty map decodes in yaml-cpp, rosbags and PyYAML alike
        "ros_distro": ROS_DISTRO,
    }


def write_metadata(folder: Path, information: dict) -> None:
    """Write ``folder/metadata.yaml`` atomically (a reader never sees half a file)."""
    target = Path(folder) / METADATA_FILE
    tmp = target.with_name(f".{METADATA_FILE}.tmp")
    text = yaml.safe_dump({"rosbag2_bagfile_information": information},
                          default_flow_style=False, sort_keys=False)
    with open(tmp, "w", encoding="utf-8") as stream:
        stream.write(text)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(tmp, target)


def read_metadata(folder: Path) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of ``folder/metadata.yaml``, checked.

    Raises
    ------
    BagError
        Unparsable YAML, a missing section or field, or a version we do not know.
    """
    path = Path(folder) / METADATA_FILE
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BagError(f"{path}: not a readable rosbag2 metadata file ({exc})") from exc
    info = document.get("rosbag2_bagfile_information") if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{path}: no 'rosbag2_bagfile_information' section; not a rosbag2 bag")
    version = info.get("version")
    if not isinstance(version, int) or not 1 <= version <= METADATA_VERSION:
        raise BagError(f"{path}: metadata version must be 1..{METADATA_VERSION}, got {version!r}")
    for key in ("storage_identifier", "relative_file_paths", "topics_with_message_count"):
        if key not in info:
            raise BagError(f"{path}: metadata lacks the field {key!r}")
    return info


def topics_from_information(info: dict) -> dict[str, str]:
    """``{topic: type}`` of a ``rosbag2_bagfile_information`` mapping."""
    return {entry["topic_metadata"]["name"]: entry["topic_metadata"]["type"]
            for entry in info.get("topics_with_message_count") or []}
