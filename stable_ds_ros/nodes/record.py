"""``stable-ds-record`` / ``ros2 run stable_ds_ros record``: record topics into a rosbag2 bag.

The recorder (node ``stable_ds_recorder``) subscribes to every named topic (or, with ``--all``,
every visible one) once a publisher of it shows up -- the ROS graph is polled, so topics that
appear later are recorded too -- with the reliability and durability its publishers offer, and
writes the CDR bytes as received (``raw=True``: nothing is deserialized) into an MCAP bag with
metadata v9. Reliable topics are received with KEEP_ALL history, so a reliable publisher is held
back rather than a message dropped when the recorder falls behind.

``~/mark_start`` and ``~/mark_stop`` (std_srvs/Trigger) publish ``"start"`` / ``"stop"``
(std_msgs/String, reliable, volatile, as the learner's marker subscription expects) on the
marker topic; the recorder subscribes to that topic before the services exist, so its own
markers are in the bag like anyone's. SIGINT or SIGTERM ends the recording: every message the
middleware received before the signal is taken and written, then the bag is closed.

``/diagnostics``: a status named after the node's fully qualified name every 0.5 s (steady
clock), ``state`` WAITING (WARN: no recorded topic has a publisher yet), RECORDING (OK) or
STOPPING, ERROR when a topic is refused (several types), with the bag path, elapsed time and
messages and rate per topic (:meth:`~stable_ds_ros.bags.recording.RecordingSession.status`).
"""
from __future__ import annotations

import argparse
import signal
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ..bags import BagError, message_class
from ..bags.options import RECORD_PARAMS
from ..bags.recording import (
    MARKER_TYPE,
    RecordingSession,
    RecordOptions,
    adapt_to_offers,
    default_bag_name,
    is_hidden,
)
from ..param_table import add_arguments
from ._cli import run_node, split_ros_args
from .diagnostics import ERROR, OK, WARN, Diagnostics, Report

NODE_NAME = "stable_ds_recorder"
PROG = "stable-ds-record"
#: The markers' QoS: what ``stable_ds_learner`` subscribes with (reliable, volatile; a late
#: subscriber must not see an old "start").
MARKER_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: Messages taken from one subscription per callback before the executor looks at the others.
_BATCH = 256
#: After a wake-up that recorded messages the loop lets this long pass before the next one, so
#: that one wake-up takes several messages: rclpy's cost per executor wake-up (a few hundred
#: microseconds) otherwise dominates the recorder's CPU time on a 1 kHz stream. Messages wait
#: in the reader meanwhile (reliable topics keep all).
_COALESCE = 0.005
#: History depth of best-effort subscriptions (reliable ones keep all).
_BEST_EFFORT_DEPTH = 1000


def subscription_qos(requested) -> QoSProfile:
    """The rclpy profile for a :class:`~stable_ds_ros.bags.recording.RequestedQos`."""
    durability = (DurabilityPolicy.TRANSIENT_LOCAL if requested.transient_local
                  else DurabilityPolicy.VOLATILE)
    if requested.reliable:
        return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=_BEST_EFFORT_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE, durability=durability)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=_BEST_EFFORT_DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=durability)


class RecorderNode(Node):
    """Subscriptions found by graph polling, the marker services, the progress line.

    Parameters
    ----------
    session : RecordingSession
        The open bag; the node writes into it, the caller closes it.
    progress : callable, optional
        Called with the progress line about once a second (``None``: no progress).
    """

    def __init__(self, session: RecordingSession, progress=None, node_name: str = NODE_NAME):
        super().__init__(node_name, start_parameter_services=False)
        self.session = session
        options = session.options
        self._wanted = {self.resolve_topic_name(t) for t in options.topics}
        self.marker_topic = self.resolve_topic_name(options.marker_topic)
        self._recorded: dict[str, object] = {}
        self._publisher_counts: dict[str, int] = {}
        self._refused: set[str] = set()
        self._stopping_ns: int | None = None
        self._marker_pub = self.create_publisher(String, self.marker_topic, MARKER_QOS)
        if self.records(self.marker_topic):
            # Subscribed before any marker can be published: our own markers are recorded
            # however late the graph would have shown the topic.
            offers = [e.qos_profile for e in self.get_publishers_info_by_topic(self.marker_topic)]
            self._subscribe(self.marker_topic, MARKER_TYPE, offers or [MARKER_QOS])
        else:
            self.get_logger().warning(f"markers go to {self.marker_topic}, which is not among "
                                      "the recorded topics: they will not be in the bag")
        self.create_service(Trigger, "~/mark_start", lambda _q, r: self._mark("start", r))
        self.create_service(Trigger, "~/mark_stop", lambda _q, r: self._mark("stop", r))
        self._poll_timer = self.create_timer(options.poll_interval, self.discover)
        self._progress = progress
        self._progress_timer = (self.create_timer(1.0, self._print_progress)
                                if progress is not None else None)
        self.diagnostics = Diagnostics(self, self._diagnose)
        self.discover()

    # -- which topics ----------------------------------------------------------------------
    def records(self, topic: str) -> bool:
        """True if ``topic`` (a resolved name) is one this recorder is asked to record."""
        if self.session.options.all_topics:
            return not is_hidden(topic)
        return topic in self._wanted

    def discover(self) -> None:
        """Subscribe to wanted topics that gained a first publisher since the last look."""
        for topic, _types in self.get_topic_names_and_types():
            if not self.records(topic) or topic in self._refused:
                continue
            count = self.count_publishers(topic)
            if count == self._publisher_counts.get(topic):
                continue
            self._publisher_counts[topic] = count
            infos = self.get_publishers_info_by_topic(topic)
            if topic in self._recorded:
                self._check_late_publishers(topic, infos)
            elif infos:
                kinds = sorted({i.topic_type for i in infos})
                if len(kinds) > 1:
                    self._refuse(topic, f"publishers of several types {kinds}")
                    continue
                self._subscribe(topic, kinds[0], [i.qos_profile for i in infos])

    def _subscribe(self, topic: str, type_name: str, offers) -> None:
        try:
            cls = message_class(type_name)
            self.session.add_topic(topic, type_name, offers)
        except BagError as exc:
            self._refuse(topic, str(exc))
            return
        requested = adapt_to_offers(topic, offers)
        for warning in requested.warnings:
            self.get_logger().warning(warning)

        def on_message(data, info, topic=topic):
            self._write(topic, data, info)
            self._take_pending(topic, _BATCH)

        self._recorded[topic] = self.create_subscription(
            cls, topic, on_message, subscription_qos(requested), raw=True)
        self.get_logger().info(
            f"recording {topic} ({type_name}, {'reliable' if requested.reliable else 'best effort'}"
            f"{', transient local' if requested.transient_local else ''})")

    def _refuse(self, topic: str, why: str) -> None:
        self._refused.add(topic)
        self.get_logger().error(f"not recording {topic}: {why}")

    def _check_late_publishers(self, topic: str, infos) -> None:
        qos = self._recorded[topic].qos_profile
        if qos.reliability == ReliabilityPolicy.RELIABLE:
            late = [f"/{i.node_name}" for i in infos
                    if i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT]
            if late:
                self.get_logger().warning(
                    f"{topic}: best-effort publishers {late} joined after the recorder "
                    "subscribed reliable; their messages are not recorded")

    # -- messages --------------------------------------------------------------------------
    def _write(self, topic: str, data: bytes, info: dict) -> None:
        received = int(info.get("received_timestamp") or 0) or time.time_ns()
        sent = int(info.get("source_timestamp") or 0) or None
        self.session.write(topic, data, received, sent)

    def _take_pending(self, topic: str, limit: int | None) -> int:
        """Take and write up to ``limit`` (None: all) messages waiting on ``topic``'s reader.

        While stopping, a message received after the stop signal ends the drain of its topic.
        """
        sub = self._recorded[topic]
        taken = 0
        with sub.handle:
            while limit is None or taken < limit:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is None:
                    break
                self._write(topic, *got)
                taken += 1
                if (self._stopping_ns is not None
                        and int(got[1].get("received_timestamp") or 0) > self._stopping_ns):
                    break
        return taken

    def drain(self) -> int:
        """After the stop: write every message the middleware received before it; the count."""
        self._stopping_ns = time.time_ns()
        self._poll_timer.cancel()
        return sum(self._take_pending(topic, None) for topic in list(self._recorded))

    def _mark(self, text: str, response):
        self._marker_pub.publish(String(data=text))
        recorded = self.marker_topic in self._recorded
        response.success = True
        response.message = f"published {text!r} on {self.marker_topic}" + (
            "" if recorded else " (not recorded: the topic is not among the recorded ones)")
        return response

    def _diagnose(self) -> Report:
        """WAITING (WARN) before a recorded topic has a publisher, RECORDING (OK), STOPPING
        once drained; ERROR while a topic is refused."""
        values = self.session.status()
        own = {self.marker_topic: 1}  # our marker publisher does not make a recording
        heard = any(self._publisher_counts.get(t, 0) > own.get(t, 0) for t in self._recorded) \
            or any(c.messages for c in self.session.counts.values())
        state = "STOPPING" if self._stopping_ns is not None else (
            "RECORDING" if heard else "WAITING")
        values = {"state": state, **values, "refused": ", ".join(sorted(self._refused))}
        if self._refused:
            return Report(ERROR, f"not recording {sorted(self._refused)}", values)
        if state == "WAITING":
            return Report(WARN, "waiting for publishers of the recorded topics", values)
        return Report(OK, f"{state.lower()} {values['messages']} messages to {values['bag']}",
                      values)

    def _print_progress(self) -> None:
        self._progress(self.session.progress_line())


def _stderr_progress():
    """A progress writer: one overwritten line on a terminal, one line per second otherwise."""
    if sys.stderr.isatty():
        return lambda line: print(f"\r{line}\x1b[K", end="", file=sys.stderr, flush=True)
    return lambda line: print(line, file=sys.stderr, flush=True)


def build_parser() -> argparse.ArgumentParser:
    """The recorder's flags: one per row of its table
    (:data:`~stable_ds_ros.bags.options.RECORD_PARAMS`)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Record topics into a rosbag2 bag (MCAP, metadata v9) as ros2 bag record "
                    "does; ~/mark_start and ~/mark_stop publish demonstration markers.",
        epilog="Stop with Ctrl-C (SIGINT) or SIGTERM: the bag is closed with every message "
               "received. Exit status 2 with one line on bad options.")
    add_arguments(parser, RECORD_PARAMS)
    return parser


def main(argv: list[str] | None = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    try:
        options = RecordOptions(
            out=args.out or default_bag_name(), topics=tuple(args.topics),
            all_topics=args.all_topics, compression=args.compression,
            max_duration=args.max_duration, marker_topic=args.marker_topic,
            poll_interval=args.poll_interval)
        session = RecordingSession(options)
    except (BagError, ValueError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    stop = []
    previous = {sig: signal.signal(sig, lambda number, _frame: stop.append(number))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    progress = None if args.quiet else _stderr_progress()

    def record(node: RecorderNode) -> int:
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and not session.expired() and rclpy.ok():
            before = session.total
            executor.spin_once(timeout_sec=0.05)
            if session.total != before:
                time.sleep(_COALESCE)
        node.drain()
        return 0

    try:
        # Our handlers only note the signal; rclpy's would shut the context down before drain().
        return run_node(lambda: RecorderNode(session, progress), ["record", *ros_args], prog=PROG,
                        work=record, errors=(BagError, ValueError, OSError),
                        signal_handlers=False)
    finally:
        session.close()
        if progress is not None:
            print(("\n" if sys.stderr.isatty() else "") + session.progress_line(),
                  file=sys.stderr, flush=True)
        print(f"{PROG}: {session.total} messages written to {options.out}",
              file=sys.stderr, flush=True)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
