"""``stable-ds-bag-play`` / ``ros2 run stable_ds_ros bag_play``: replay bags with their timing.

Messages are republished as recorded CDR bytes (no deserialization) on their topics, those of
several bags merged into one timeline by log time, each when the pausable bag clock
(:mod:`stable_ds_ros.bags.playback`) reaches its log time; the clock runs at ``--rate`` from the
start of the play window. Waiting naps on the clock's condition (so ``~/pause`` and ``~/resume``
cut it short) and spins the last fraction of a millisecond on ``time.monotonic``, so that late
wake-ups of the OS timer do not pile up as timing error.
"""
from __future__ import annotations

import argparse
import functools
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from ..bags import BagError, BagReader, message_class, to_time
from ..bags.options import FLAGS, PLAY_DEFAULTS, PLAY_PARAMS
from ..bags.playback import (
    PausableClock,
    PlayWindow,
    QosOverride,
    check_override_topics,
    load_qos_overrides,
    merge_timelines,
    merge_topic_types,
    timeline_start,
)
from ..param_table import add_arguments, check_values
from ..robot.realtime import set_realtime_priority
from ._cli import run_node, split_ros_args

PROG = "stable-ds-bag-play"

#: Sleep until this long before a deadline, then spin; covers the OS timer's lateness.
_SPIN_MARGIN = 0.0005
#: Longest wait at the end for reliable subscribers to acknowledge what was sent [s].
ACK_TIMEOUT = 5.0
#: Longest nap while paused without /clock: how soon a shutdown is noticed.
_PAUSED_NAP = 0.1
_POLICIES = {"history": HistoryPolicy, "reliability": ReliabilityPolicy,
             "durability": DurabilityPolicy, "liveliness": LivelinessPolicy}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


@dataclass
class PlayOptions:
    """How to replay: speed, repetition, topics and renaming, /clock, delay, window, pause, QoS.

    Defaults and ranges are the player's table (:data:`~stable_ds_ros.bags.options.PLAY_PARAMS`);
    a value outside is refused naming its flag, the range and the value.
    """

    rate: float = PLAY_DEFAULTS["rate"]
    loop: bool = PLAY_DEFAULTS["loop"]
    topics: Sequence[str] | None = None
    remap: dict[str, str] = field(default_factory=dict)
    clock_hz: float = PLAY_DEFAULTS["clock_hz"]
    delay: float = PLAY_DEFAULTS["delay"]
    wait_for_subscribers: int = PLAY_DEFAULTS["wait_for_subscribers"]
    wait_timeout: float = PLAY_DEFAULTS["wait_timeout"]
    window: PlayWindow = field(default_factory=PlayWindow)
    start_paused: bool = PLAY_DEFAULTS["start_paused"]
    qos_overrides: Mapping[str, QosOverride] = field(default_factory=dict)
    qos_source: str = "QoS overrides"

    def __post_init__(self):
        check_values(PLAY_PARAMS, {name: getattr(self, name) for name in (
            "rate", "loop", "clock_hz", "delay", "wait_for_subscribers", "wait_timeout",
            "start_paused")}, labels=FLAGS)


def parse_remaps(pairs: Sequence[str]) -> dict[str, str]:
    """``["/a:=/b", ...]`` as ``{"/a": "/b"}``; raise naming a malformed pair."""
    remap = {}
    for pair in pairs:
        old, sep, new = pair.partition(":=")
        if not sep or not old.startswith("/") or not new.startswith("/"):
            raise ValueError(f"--remap expects /old_topic:=/new_topic, got {pair!r}")
        remap[old] = new
    return remap


def _offered_transient_local(reader: BagReader, topic: str) -> bool:
    info = reader.information or {}
    for entry in info.get("topics_with_message_count") or []:
        meta = entry.get("topic_metadata", {})
        offered = meta.get("offered_qos_profiles")
        if meta.get("name") == topic and isinstance(offered, list) and offered:
            if str(offered[0].get("durability", "")).lower() == "transient_local":
                return True
    return False


def publisher_qos(readers: Sequence[BagReader], topic: str,
                  override: QosOverride | None = None) -> QoSProfile:
    """Reliable volatile depth 100 (transient-local if a recording offered that), overridden."""
    profile = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
    if any(_offered_transient_local(reader, topic) for reader in readers):
        profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
    for key, value in (override.given() if override is not None else {}).items():
        if key in _POLICIES:
            value = _POLICIES[key][value.upper()]
        elif key in _DURATIONS:
            value = Duration(nanoseconds=value)
        setattr(profile, key, value)
    return profile


class BagPlayer(Node):
    """Publishers for every replayed topic (and ``/clock``), the pause services, the replay loop.

    Parameters
    ----------
    readers : BagReader or sequence of BagReader
        The input bags, merged into one timeline.
    options : PlayOptions
    """

    def __init__(self, readers, options: PlayOptions, node_name: str = "stable_ds_bag_play"):
        super().__init__(node_name)
        self.readers = [readers] if isinstance(readers, BagReader) else list(readers)
        self.options = options
        types = merge_topic_types([(str(r.path), r.topics) for r in self.readers])
        topics = list(options.topics) if options.topics else sorted(types)
        for topic in [*topics, *options.remap]:
            if topic not in types:
                listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(types.items())) or "none"
                raise BagError(f"{', '.join(str(r.path) for r in self.readers)}: no topic "
                               f"{topic}; the bag{'s' if len(self.readers) > 1 else ''} "
                               f"ha{'ve' if len(self.readers) > 1 else 's'}: {listing}")
        check_override_topics(options.qos_overrides, topics, options.qos_source)
        self._topics = topics
        self._outputs = {}
        for topic in topics:
            self._outputs[topic] = self.create_publisher(
                message_class(types[topic]), options.remap.get(topic, topic),
                publisher_qos(self.readers, topic, options.qos_overrides.get(topic)))
        self._clock_pub = None
        if options.clock_hz > 0:
            self._clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.published = 0
        self._last_clock = 0
        self.origin_ns = timeline_start(
            next((t for _, _, t in r.raw_messages()), None) for r in self.readers)
        begin, _ = options.window.bounds(self.origin_ns or 0)
        self.clock = PausableClock(begin, options.rate, paused=options.start_paused)
        self._next_tick = time.monotonic()
        self.create_service(Trigger, "~/pause", self._on_pause)
        self.create_service(Trigger, "~/resume", self._on_resume)
        self.create_service(Trigger, "~/toggle_paused", self._on_toggle)

    # -- services ------------------------------------------------------------------------------
    def _answer(self, response, changed: bool, what: str):
        state = "paused" if self.clock.paused else "playing"
        response.success = True
        response.message = (f"{state if changed else 'already ' + state} at bag time "
                            f"{self.clock.now() * 1e-9:.3f} s")
        if changed:
            self.get_logger().info(f"{what}: {response.message}")
        return response

    def _on_pause(self, _request, response):
        return self._answer(response, self.clock.pause(), "~/pause")

    def _on_resume(self, _request, response):
        return self._answer(response, self.clock.resume(), "~/resume")

    def _on_toggle(self, _request, response):
        self.clock.toggle()
        return self._answer(response, True, "~/toggle_paused")

    # -- replay --------------------------------------------------------------------------------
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

    def _wait_for(self, bag_ns: int) -> None:
        """Return once the bag clock reaches ``bag_ns``, ticking /clock meanwhile (also paused)."""
        period = 1.0 / self.options.clock_hz if self._clock_pub is not None else None
        while True:
            due = self.clock.wall_time_of(bag_ns)  # None while paused
            now = time.monotonic()
            if period is not None and self._next_tick <= now:
                # Never ahead of the message that is due next: a late wake-up on a loaded
                # machine must not stamp /clock past data that has not been published yet.
                self._publish_clock(min(self.clock.now(), bag_ns))
                self._next_tick += period
                if self._next_tick <= now:  # fell behind: no burst of stale ticks
                    self._next_tick = now + period
                continue
            if due is not None and now >= due:
                return
            wake = min(t for t in (due, self._next_tick if period else None,
                                   now + _PAUSED_NAP) if t is not None)
            if wake - now > _SPIN_MARGIN:
                if not rclpy.ok():
                    raise ExternalShutdownException()
                self.clock.wait_for_change(wake - now - _SPIN_MARGIN)

    def _timeline(self):
        streams = []
        for reader in self.readers:
            mine = [t for t in self._topics if t in reader.topics]
            if mine:
                streams.append(reader.raw_messages(mine))
        return self.options.window.select(merge_timelines(streams), self.origin_ns or 0)

    def play_once(self, start: float) -> float:
        """Replay the window once, bag clock at its beginning at ``start`` (monotonic)."""
        begin, _ = self.options.window.bounds(self.origin_ns or 0)
        self.clock.restart(begin, start)
        self._next_tick = max(self._next_tick, start)
        for topic, data, log_ns in self._timeline():
            emit = functools.partial(self._emit, topic, data, log_ns)
            while True:  # a pause between the wait and the publish sends it waiting again
                self._wait_for(log_ns)
                if self.clock.run_when_due(log_ns, emit):
                    break
        return time.monotonic()

    def _emit(self, topic: str, data: bytes, log_ns: int) -> None:
        if self._clock_pub is not None:
            self._publish_clock(log_ns)
        self._outputs[topic].publish(data)
        self.published += 1

    def play(self) -> int:
        """Wait for subscribers and the delay, replay (repeatedly with ``loop``); messages sent."""
        self.wait_for_subscribers()
        start = time.monotonic() + self.options.delay
        while True:
            end = self.play_once(start)
            if not self.options.loop or not rclpy.ok():
                self.wait_for_acknowledgements()
                return self.published
            start = end + 1.0 / max(self.options.clock_hz, 100.0)

    def wait_for_acknowledgements(self, timeout: float = ACK_TIMEOUT) -> bool:
        """Before the process exits: wait until the subscribers of every reliable topic have
        acknowledged what was sent (a writer destroyed with samples in flight loses them)."""
        deadline = time.monotonic() + timeout
        acked = True
        for publisher in self._outputs.values():
            left = max(0.0, deadline - time.monotonic())
            acked &= publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        if not acked:
            self.get_logger().warning(f"not every message was acknowledged within {timeout} s")
        return acked


def serve_and_play(node: BagPlayer) -> int:
    """Answer the pause services from a background executor while the calling thread plays."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, name="bag_play_services", daemon=True)
    spinner.start()
    try:
        return node.play()
    finally:
        executor.shutdown()
        spinner.join(timeout=5.0)


def build_parser() -> argparse.ArgumentParser:
    """The player's flags: one per row of its table
    (:data:`~stable_ds_ros.bags.options.PLAY_PARAMS`)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Replay rosbag2 bags (folders, .mcap or .db3) with their recorded timing; "
                    "several bags play as one timeline ordered by log time.",
        epilog="Services (std_srvs/Trigger): ~/pause, ~/resume, ~/toggle_paused.")
    add_arguments(parser, PLAY_PARAMS)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``bag_play`` / ``stable-ds-bag-play``: 0, 1 (replay failed) or 2 (usage)."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    try:
        check_values(PLAY_PARAMS, {"priority": args.priority}, labels=FLAGS)
        overrides_path = args.qos_profile_overrides_path
        duration = None if args.playback_duration < 0 else args.playback_duration
        options = PlayOptions(
            rate=args.rate, loop=args.loop, topics=args.topics, remap=parse_remaps(args.remap),
            clock_hz=args.clock_hz, delay=args.delay,
            wait_for_subscribers=args.wait_for_subscribers, wait_timeout=args.wait_timeout,
            window=PlayWindow(args.start_offset, duration),
            start_paused=args.start_paused,
            qos_overrides=load_qos_overrides(overrides_path) if overrides_path else {},
            qos_source=overrides_path or "QoS overrides")
        readers = [BagReader(path) for path in args.bags]
    except (BagError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    refused = set_realtime_priority(args.priority) if args.priority > 0 else ""

    def play(node: BagPlayer) -> int:
        if refused:
            node.get_logger().warning(f"--priority {args.priority} refused ({refused}); "
                                      "replaying with normal scheduling")
        if options.start_paused:
            node.get_logger().info("paused; call ~/resume or ~/toggle_paused to play")
        sent = serve_and_play(node)
        node.get_logger().info(f"replayed {sent} messages from "
                               f"{', '.join(str(r.path) for r in readers)}")
        return 0

    return run_node(lambda: BagPlayer(readers, options), ["bag_play", *ros_args], prog=PROG,
                    work=play, errors=(BagError, ValueError, TimeoutError))


if __name__ == "__main__":
    sys.exit(main())
