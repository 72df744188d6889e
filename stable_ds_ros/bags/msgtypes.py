"""ROS 2 message types by name: the Python class, the ``.msg`` definition and the type hash.

A bag stores each topic's type as ``pkg/msg/Name``. Reading needs the rclpy message class of that
name; writing an MCAP file with the ``ros2`` profile needs the ``ros2msg`` schema text (the
``.msg`` file followed by every message it depends on, each behind a line of 80 ``=`` and
``MSG: pkg/Name``) and, on Jazzy, the ``RIHS01_...`` type description hash that rosidl writes
next to the ``.msg`` file as ``Name.json``.
"""
from __future__ import annotations

import functools
import importlib
import json
import os
import re
import sys
from pathlib import Path

from .errors import BagError

_SEPARATOR = "=" * 80
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring", "time", "duration"})
_CONSTANT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*\s*=")
_TYPE_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/msg/[A-Za-z][A-Za-z0-9_]*$")


def type_name_of(message) -> str:
    """The ``pkg/msg/Name`` of an rclpy message instance or class."""
    cls = message if isinstance(message, type) else type(message)
    module = cls.__module__.split(".")
    if len(module) < 2 or module[1] != "msg" or not hasattr(cls, "get_fields_and_field_types"):
        raise TypeError(f"expected an rclpy message, got {cls.__module__}.{cls.__name__}")
    return f"{module[0]}/msg/{cls.__name__}"


@functools.cache
def message_class(type_name: str) -> type:
    """The rclpy message class named ``pkg/msg/Name``.

    Raises
    ------
    BagError
        The name is malformed or no installed package provides the type.
    """
    if not isinstance(type_name, str) or not _TYPE_NAME.match(type_name):
        raise BagError(f"message type must look like 'pkg/msg/Name', got {type_name!r}")
    package, _, name = type_name.split("/")
    try:
        module = importlib.import_module(f"{package}.msg")
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"unknown message type {type_name!r}: no installed Python package "
                       f"provides {package}.msg.{name}") from exc


def _share_prefixes() -> list[Path]:
    """Install prefixes whose ``share/`` may hold message definitions, most specific first."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def _definition_file(type_name: str, suffix: str) -> Path | None:
    package, _, name = type_name.split("/")
    for prefix in _share_prefixes():
        candidate = prefix / "share" / package / "msg" / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def _dependencies(text: str, package: str) -> list[str]:
    """Message types (``pkg/msg/Name``) that the fields of one ``.msg`` text refer to, in order."""
    found = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type, _, rest = line.partition(" ")
        if _CONSTANT.match(rest.strip()):
            continue  # constants are always of primitive type
        base = re.sub(r"\[.*\]$", "", field_type)
        base = re.sub(r"<=\d+$", "", base)
        if base in _PRIMITIVES:
            continue
        if base == "Header":
            dep = "std_msgs/msg/Header"
        elif "/" in base:
            pkg, _, name = base.rpartition("/")
            dep = f"{pkg.split('/')[0]}/msg/{name}"
        else:
            dep = f"{package}/msg/{base}"
        if dep not in found:
            found.append(dep)
    return found


@functools.cache
def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of ``type_name`` with all its dependencies appended.

    Raises
    ------
    BagError
        A ``.msg`` file (of the type or one of its dependencies) is not installed.
    """
    message_class(type_name)
    ordered: list[str] = []
    texts: dict[str, str] = {}

    def visit(name: str) -> None:
        if name in texts:
            return
        path = _definition_file(name, ".msg")
        if path is None:
            searched = ", ".join(str(p / "share") for p in _share_prefixes())
            raise BagError(f"no .msg definition of {name!r} (needed by {type_name!r}) under "
                           f"{searched}; set AMENT_PREFIX_PATH to the ROS install")
        texts[name] = path.read_text(encoding="utf-8").rstrip("\n")
        ordered.append(name)
        for dep in _dependencies(texts[name], name.split("/")[0]):
            visit(dep)

    visit(type_name)
    parts = [texts[type_name]]
    for name in ordered[1:]:
        package, _, short = name.split("/")
        parts.append(f"{_SEPARATOR}\nMSG: {package}/{short}\n{texts[name]}")
    return "\n".join(parts) + "\n"


@functools.cache
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type description hash of ``type_name``, or ``""`` when not installed."""
    path = _definition_file(type_name, ".json")
    if path is None:
        return ""
    try:
        hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    except (OSError, ValueError):
        return ""
    for entry in hashes:
        if entry.get("type_name") == type_name:
            return str(entry.get("hash_string", ""))
    return ""
