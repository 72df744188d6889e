"""``--help`` for the nodes that take only ROS arguments (controller, sim arm)."""
from __future__ import annotations

import sys


def answer_help(argv: list[str] | None, executable: str, node_name: str, summary: str,
                config: str) -> bool:
    """Print usage and return True when ``-h``/``--help`` comes before any ``--ros-args``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    user = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    if not ({"-h", "--help"} & set(user)):
        return False
    print(f"usage: {executable} [--ros-args -p NAME:=VALUE ... --params-file FILE ...]\n\n"
          f"{summary}\n\nNode name: {node_name}. Parameters (with descriptions and ranges, see "
          f"`ros2 param describe /{node_name} <name>`) default to the values in {config} of "
          "the package's share folder.")
    return True
