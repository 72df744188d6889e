"""The options of the two bag programs, one parameter table each: the recorder
(``stable-ds-record``, :data:`RECORD_PARAMS`) and the bag player (``stable-ds-bag-play``,
:data:`PLAY_PARAMS`).

One :class:`~stable_ds_ros.param_table.Param` per option (name, default, description, range,
choices, flag), in the learner's form. Both programs are CLIs (as ``ros2 bag`` is) and declare
no ROS parameters: their argparse flags come from the tables
(:func:`stable_ds_ros.param_table.add_arguments`), and their option dataclasses
(:class:`~stable_ds_ros.bags.recording.RecordOptions`, the player's ``PlayOptions`` and
:class:`~stable_ds_ros.bags.playback.PlayWindow`) take their defaults from the rows and check
their values with them, naming the flag; the play window (``start_offset``,
``playback_duration``: >= 0, a negative duration meaning all) is checked by
:class:`~stable_ds_ros.bags.playback.PlayWindow`, which also takes None. No rclpy.
"""
from __future__ import annotations

import math

from ..param_table import Param, defaults, flag_of

#: MCAP chunk compressions the writer knows.
COMPRESSIONS = ("none", "zstd", "lz4")

RECORD_PARAMS: tuple[Param, ...] = (
    Param("topics", [], "topics to record (they may appear later)", metavar="TOPIC"),
    Param("all_topics", False, "record every topic, also those that appear later",
          flags=("--all", "-a")),
    Param("out", "", "bag folder to create (new or empty; empty: stable_ds_<date>)",
          flags=("--out", "-o")),
    Param("compression", "none", "MCAP chunk compression", choices=COMPRESSIONS,
          metavar="|".join(COMPRESSIONS)),
    Param("max_duration", 0.0, "stop after S seconds (0: until stopped)",
          range=(0.0, math.inf), metavar="S"),
    Param("marker_topic", "demonstration", "where ~/mark_start and ~/mark_stop publish "
          "(relative: /demonstration in the root namespace)"),
    Param("poll_interval", 0.1, "seconds between looks for new topics",
          range=(0.001, 3600.0), metavar="S"),
    Param("quiet", False, "no progress line"),
)

PLAY_PARAMS: tuple[Param, ...] = (
    Param("bags", [], "bag folder or file", flags=("bags",), metavar="BAG"),
    Param("rate", 1.0, "speed factor", range=(0.001, 1000.0)),
    Param("loop", False, "replay until interrupted"),
    Param("topics", [], "replay only these topics ([]: all)"),
    Param("remap", [], "publish topic OLD on NEW", metavar="OLD:=NEW"),
    Param("clock_hz", 0.0, "publish /clock with the bag time at HZ (the flag alone: 100 Hz; "
          "0: no /clock)", range=(0.0, math.inf), flags=("--clock",), const=100.0,
          metavar="HZ"),
    Param("delay", 0.0, "seconds to wait before playing", range=(0.0, math.inf)),
    Param("start_offset", 0.0, "start S seconds (bag time) after the first message of the bags",
          metavar="S"),
    Param("playback_duration", -1.0, "play S seconds of bag time from the start (< 0: all)",
          metavar="S"),
    Param("start_paused", False, "start paused; ~/resume or ~/toggle_paused starts the replay"),
    Param("qos_profile_overrides_path", "", "YAML of ros2 bag play: {topic: {history, depth, "
          "reliability, durability, ...}} for the publishers", metavar="FILE"),
    Param("wait_for_subscribers", 0, "start once every topic has N subscribers",
          range=(0, 10_000), metavar="N"),
    Param("priority", 0, "SCHED_FIFO priority 1-99 for steadier timing on a loaded machine "
          "(needs CAP_SYS_NICE; 0: normal scheduling)", range=(0, 99), metavar="P"),
    Param("wait_timeout", 10.0, "give up waiting for subscribers after this many seconds",
          range=(0.0, math.inf)),
)

#: ``{name: default}`` of each table.
RECORD_DEFAULTS: dict = defaults(RECORD_PARAMS)
PLAY_DEFAULTS: dict = defaults(PLAY_PARAMS)

#: ``{name: flag}``: how the error messages name an option (``--max-duration``).
FLAGS: dict[str, str] = {p.name: flag_of(p) for p in (*RECORD_PARAMS, *PLAY_PARAMS)}

__all__ = ["COMPRESSIONS", "FLAGS", "PLAY_DEFAULTS", "PLAY_PARAMS", "RECORD_DEFAULTS",
           "RECORD_PARAMS"]
