"""rosbag2 bags: reading (MCAP and sqlite3, split, compressed) and writing (MCAP, metadata v9).

This layer uses ``rclpy.serialization`` for CDR and so needs rclpy, but never a running node.
The names below are imported on first use (PEP 562): a reader does not load the writer.
"""
from __future__ import annotations

from .. import lazy_exports

_HOME = {
    "BagError": "errors", "message_class": "msgtypes", "message_definition": "msgtypes",
    "type_name_of": "msgtypes", "BagReader": "reader", "to_ns": "stamps", "to_time": "stamps",
    "BagWriter": "writer",
}

__all__ = sorted(_HOME)


__getattr__, __dir__ = lazy_exports(__name__, _HOME, globals())
