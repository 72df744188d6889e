"""rosbag2 bags: reading (MCAP and sqlite3, split, compressed) and writing (MCAP, metadata v9).

This layer uses ``rclpy.serialization`` for CDR and so needs rclpy, but never a running node.
The names below are imported on first use (PEP 562): a reader does not load the writer.
"""
from __future__ import annotations

import importlib

_HOME = {
    "BagError": "errors", "message_class": "msgtypes", "message_definition": "msgtypes",
    "type_name_of": "msgtypes", "BagReader": "reader", "to_ns": "stamps", "to_time": "stamps",
    "BagWriter": "writer",
}

__all__ = sorted(_HOME)


def __getattr__(name: str):
    module = _HOME.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
