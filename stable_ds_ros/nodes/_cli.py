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


def run_node(factory, args=None, before_spin=None) -> None:
    """The ros2/examples main: init, build the node, spin until Ctrl-C or shutdown, clean up.

    ``before_spin`` (optional) is called once the node exists, e.g. to freeze the collector.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        if before_spin is not None:
            before_spin()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
