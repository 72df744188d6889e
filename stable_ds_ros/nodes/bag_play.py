"""``stable-ds-bag-play`` / ``ros2 run stable_ds_ros bag_play``: replay a bag with its timing.

Messages are republished as recorded CDR bytes (no deserialization) on their topics, each at its
recorded log-time offset divided by ``--rate``. Waiting uses a coarse sleep and a short spin on
``time.monotonic`` so that late wake-ups of the OS timer do not pile up as timing error.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ..bags import BagError, BagReader, message_class, to_time
from ..robot.realtime import set_realtime_priority
from ._cli import run_node, split_ros_args

PROG = "stable-ds-bag-play"

#: Sleep until this long before a deadline, then spin; covers the OS timer's lateness.
_SPIN_MARGIN = 0.0005


@dataclass
class PlayOptions:
    """How to replay: speed factor, repetition, topic selection and renaming, /clock, delay."""

    rate: float = 1.0
    loop: bool = False
    topics: Sequence[str] | None = None
    remap: dict[str, str] = field(default_factory=dict)
    clock_hz: float = 0.0
    delay: float = 0.0
    wait_for_subscribers: int = 0
    wait_timeout: float = 10.0

    def __post_init__(self):
        if not self.rate > 0:
            raise ValueError(f"rate must be > 0, got {self.rate!r}")
        if self.delay < 0:
            raise ValueError(f"delay must be >= 0 s, got {self.delay!r}")
        if self.clock_hz < 0:
            raise ValueError(f"clock frequency must be >= 0 Hz, got {self.clock_hz!r}")
        if self.wait_for_subscribers < 0:
            raise ValueError(f"wait_for_subscribers must be >= 0, got {self.wait_for_subscribers}")


def parse_remaps(pairs: Sequence[str]) -> dict[str, str]:
    """``["/a:=/b", ...]`` as ``{"/a": "/b"}``; raise naming a malformed pair."""
    remap = {}
    for pair in pairs:
        old, sep, new = pair.partition(":=")
        if not sep or not old.startswith("/") or not new.startswith("/"):
            raise ValueError(f"--remap expects /old_topic:=/new_topic, got {pair!r}")
        remap[old] = new
    return remap


def _qos(reader: BagReader, topic: str) -> QoSProfile:
    """Reliable volatile depth 100, made transient-local if the recording offered that."""
    profile = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
    info = reader.information or {}
    for entry in info.get("topics_with_message_count") or []:
        meta = entry.get("topic_metadata", {})
        offered = meta.get("offered_qos_profiles")
        if meta.get("name") == topic and isinstance(offered, list) and offered:
            if str(offered[0].get("durability", "")).lower() == "transient_local":
                profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return profile


def _wait_until(deadline: float) -> None:
    remaining = deadline - time.monotonic()
    if remaining > _SPIN_MARGIN:
        time.sleep(remaining - _SPIN_MARGIN)
    while time.monotonic() < deadline:
        pass


class BagPlayer(Node):
    """Publishers for every replayed topic (and ``/clock``), and the timed replay loop.

    Parameters
    ----------
    reader : BagReader
    options : PlayOptions
    """

    def __init__(self, reader: BagReader, options: PlayOptions,
                 node_name: str = "stable_ds_bag_play"):
        super().__init__(node_name)
        self.reader = reader
        self.options = options
        topics = list(options.topics) if options.topics else sorted(reader.topics)
        for topic in topics:
            reader.check_topic(topic)
        for old in options.remap:
            reader.check_topic(old)
        self._topics = topics
        self._outputs = {}
        for topic in topics:
            cls = message_class(reader.topics[topic])
            self._outputs[topic] = self.create_publisher(
                cls, options.remap.get(topic, topic), _qos(reader, topic))
        self._clock_pub = None
        if options.clock_hz > 0:
            self._clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.published = 0
        self._last_clock = 0

    def wait_for_subscribers(self) -> None:
        """Block until every publisher has ``options.wait_for_subscribers`` subscriptions."""
        wanted = self.options.wait_for_subscribers
        if wanted <= 0:
            return
        deadline = time.monotonic() + self.options.wait_timeout
        while True:
            counts = {t: p.get_subscription_count() for t, p in self._outputs.items()}
            if all(c >= wanted for c in counts.values()):
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"after {self.options.wait_timeout} s the topics still lack "
                                   f"subscribers: {counts} (wanted {wanted} each)")
            time.sleep(0.01)  # polling the graph; discovery runs in the middleware's threads

    def _publish_clock(self, bag_ns: int) -> None:
        # ticks are computed from wall time in floating point; never let /clock step back
        self._last_clock = max(self._last_clock, int(bag_ns))
        self._clock_pub.publish(Clock(clock=to_time(self._last_clock)))

    def play_once(self, start: float) -> float:
        """Replay the bag once from wall time ``start`` (monotonic); return when it ended."""
        rate = self.options.rate
        period = 1.0 / self.options.clock_hz if self._clock_pub is not None else None
        first = None
        next_clock = start
        wall = start
        for topic, data, log_ns in self.reader.raw_messages(self._topics):
            if first is None:
                first = log_ns
            wall = start + (log_ns - first) * 1e-9 / rate
            while period is not None and next_clock < wall:
                _wait_until(next_clock)
                self._publish_clock(first + round((next_clock - start) * rate * 1e9))
                next_clock += period
            _wait_until(wall)
            if self._clock_pub is not None:
                self._publish_clock(log_ns)
            self._outputs[topic].publish(data)
            self.published += 1
        return wall

    def play(self) -> int:
        """Wait for subscribers and the delay, replay (repeatedly with ``loop``); messages sent."""
        self.wait_for_subscribers()
        start = time.monotonic() + self.options.delay
        while True:
            end = self.play_once(start)
            if not self.options.loop or not rclpy.ok():
                return self.published
            start = end + 1.0 / max(self.options.clock_hz, 100.0)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Replay a rosbag2 bag (folder, .mcap or .db3) with its recorded timing.")
    parser.add_argument("bag", help="bag folder or file")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1.0)")
    parser.add_argument("--loop", action="store_true", help="replay until interrupted")
    parser.add_argument("--topics", nargs="+", default=None, help="replay only these topics")
    parser.add_argument("--remap", nargs="+", default=[], metavar="OLD:=NEW",
                        help="publish topic OLD on NEW")
    parser.add_argument("--clock", nargs="?", type=float, const=100.0, default=0.0,
                        metavar="HZ", help="publish /clock with the bag time (default 100 Hz)")
    parser.add_argument("--delay", type=float, default=0.0, help="seconds to wait before playing")
    parser.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                        help="start once every topic has N subscribers")
    parser.add_argument("--priority", type=int, default=0, metavar="P",
                        help="SCHED_FIFO priority 1-99 for steadier timing on a loaded machine "
                             "(needs CAP_SYS_NICE; default 0: normal scheduling)")
    parser.add_argument("--wait-timeout", type=float, default=10.0,
                        help="give up waiting for subscribers after this many seconds")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``bag_play`` / ``stable-ds-bag-play``: 0, 1 (replay failed) or 2 (usage)."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    try:
        options = PlayOptions(rate=args.rate, loop=args.loop, topics=args.topics,
                              remap=parse_remaps(args.remap), clock_hz=args.clock,
                              delay=args.delay, wait_for_subscribers=args.wait_for_subscribers,
                              wait_timeout=args.wait_timeout)
        reader = BagReader(args.bag)
    except (BagError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    refused = set_realtime_priority(args.priority) if args.priority > 0 else ""

    def play(node: BagPlayer) -> int:
        if refused:
            node.get_logger().warning(f"--priority {args.priority} refused ({refused}); "
                                      "replaying with normal scheduling")
        sent = node.play()
        node.get_logger().info(f"replayed {sent} messages from {reader.path}")
        return 0

    return run_node(lambda: BagPlayer(reader, options), ["bag_play", *ros_args], prog=PROG,
                    work=play, errors=(BagError, ValueError, TimeoutError))


if __name__ == "__main__":
    sys.exit(main())
