"""The one entry point of every node: ``--ros-args`` splitting, ``--help``, init/spin/shutdown."""
from __future__ import annotations

import sys
from collections.abc import Callable, Sequence


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """``(own, ros)``: the program's own words, and the ``--ros-args ... [--]`` sections.

    ``rclpy.utilities.remove_ros_args`` would also take every ``a:=b`` word outside
    ``--ros-args`` as a (deprecated) global remap rule, which is the syntax of bag_play's
    ``--remap``.
    """
    own, ros, inside = [], [], False
    for word in argv:
        if word == "--ros-args":
            inside = True
            ros.append(word)
        elif inside and word == "--":
            inside = False
        elif inside:
            ros.append(word)
        else:
            own.append(word)
    return own, ros


def answer_help(argv: Sequence[str] | None, executable: str, node_name: str, summary: str,
                config: str) -> bool:
    """Print usage and return True when ``-h``/``--help`` comes outside ``--ros-args``."""
    own, _ = split_ros_args(sys.argv[1:] if argv is None else argv)
    if not ({"-h", "--help"} & set(own)):
        return False
    print(f"usage: {executable} [--ros-args -p NAME:=VALUE ... --params-file FILE ...]\n\n"
          f"{summary}\n\nNode name: {node_name}. Parameters (with descriptions and ranges, see "
          f"`ros2 param describe /{node_name} <name>`) default to the values in {config} of "
          "the package's share folder.")
    return True


def run_node(factory: Callable, args: Sequence[str] | None = None, *, prog: str,
             threads: int = 1, before_spin: Callable[[], None] | None = None,
             work: Callable | None = None, errors: tuple = (ValueError,),
             signal_handlers: bool = True) -> int:
    """The ros2/examples main: init, build the node, spin until Ctrl-C or shutdown, clean up.

    Parameters
    ----------
    factory : callable
        Builds the node (after ``rclpy.init``).
    args : sequence of str, optional
        Passed to ``rclpy.init`` (program name first); None: ``sys.argv``.
    prog : str
        Names the program in the one error line.
    threads : int
        1: ``rclpy.spin``; more: a MultiThreadedExecutor with that many threads.
    before_spin : callable, optional
        Called once the node exists, e.g. to freeze the garbage collector.
    work : callable, optional
        ``work(node) -> int`` runs instead of spinning; its value is the exit status.
    errors : tuple of exception types
        Turned into ``prog: error: ...`` on stderr and exit status 1.
    signal_handlers : bool
        False: ``rclpy.init`` installs no SIGINT/SIGTERM handlers (rclpy's would shut the
        context down, so a ``work`` that handles the signals itself, e.g. draining a recording,
        could no longer take messages).

    Returns
    -------
    int
        Exit status: 0, or 1 after one of ``errors``.
    """
    # rclpy is imported here: ``stable-ds-learn --bag`` uses this module's argument splitting
    # and never starts a node
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=None if args is None else list(args),
               signal_handler_options=(SignalHandlerOptions.ALL if signal_handlers
                                       else SignalHandlerOptions.NO))
    node = None
    try:
        node = factory()
        if before_spin is not None:
            before_spin()
        if work is not None:
            return work(node)
        if threads == 1:
            rclpy.spin(node)
        else:
            executor = MultiThreadedExecutor(num_threads=threads)
            executor.add_node(node)
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except errors as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
