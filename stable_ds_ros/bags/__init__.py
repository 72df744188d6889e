"""rosbag2 bags: reading (MCAP and sqlite3, split, compressed) and writing (MCAP, metadata v9).

This layer uses ``rclpy.serialization`` for CDR and so needs rclpy, but never a running node.
"""
from .errors import BagError
from .msgtypes import message_class, message_definition, type_name_of
from .reader import BagReader
from .stamps import to_ns, to_time
from .writer import BagWriter

__all__ = ["BagError", "BagReader", "BagWriter", "message_class", "message_definition",
           "to_ns", "to_time", "type_name_of"]
