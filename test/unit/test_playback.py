"""Replay logic without ROS: merged timelines, play windows, the pausable clock, QoS overrides."""
import threading

import numpy as np
import pytest
import yaml

from stable_ds_ros.bags.playback import (
    PausableClock,
    PlayWindow,
    QosOverride,
    check_override_topics,
    load_qos_overrides,
    merge_timelines,
    merge_topic_types,
    parse_qos_overrides,
    timeline_start,
)


def _stream(name, times):
    return [(name, f"{name}{k}".encode(), int(t)) for k, t in enumerate(times)]


def test_merged_timeline_is_ordered_by_log_time_and_keeps_every_message():
    rng = np.random.default_rng(3)
    streams = [_stream(f"/t{i}", np.sort(rng.integers(0, 10_000, size=50))) for i in range(3)]
    merged = list(merge_timelines(streams))
    times = [t for _, _, t in merged]
    assert times == sorted(times)
    assert sorted(merged) == sorted(r for s in streams for r in s)
    # equal times: the first bag's message first
    tied = list(merge_timelines([_stream("/b", [5]), _stream("/a", [5])]))
    assert [topic for topic, _, _ in tied] == ["/b", "/a"]


def test_topic_types_merge_and_conflicts_are_named():
    merged = merge_topic_types([("one", {"/a": "std_msgs/msg/String"}),
                                ("two", {"/a": "std_msgs/msg/String", "/b": "x/msg/Y"})])
    assert merged == {"/a": "std_msgs/msg/String", "/b": "x/msg/Y"}
    with pytest.raises(ValueError, match=r"topic /a is std_msgs/msg/String in one but x/msg/Y in "
                                         r"two"):
        merge_topic_types([("one", {"/a": "std_msgs/msg/String"}), ("two", {"/a": "x/msg/Y"})])
    assert timeline_start([None, 30, 20]) == 20 and timeline_start([None]) is None


@pytest.mark.parametrize("offset, duration", [(0.0, None), (0.25, None), (0.3, 0.2), (0.0, 0.0),
                                              (2.0, None)])
def test_window_keeps_exactly_the_messages_inside_it(offset, duration):
    origin = 1_000_000_000
    times = origin + np.arange(0, 1_000_000_000, 50_000_000)  # 20 messages, 50 ms apart
    records = _stream("/x", times)
    got = [t for _, _, t in PlayWindow(offset, duration).select(records, origin)]
    begin = origin + offset * 1e9
    end = np.inf if duration is None else begin + duration * 1e9
    assert got == [t for t in times if begin <= t <= end]


def test_window_stops_reading_past_its_end():
    read = []

    def records():
        for k in range(1000):
            read.append(k)
            yield ("/x", b"", k * 1_000_000)

    assert len(list(PlayWindow(0.0, 0.01).select(records(), 0))) == 11
    assert len(read) == 12


def test_window_refuses_negative_times():
    with pytest.raises(ValueError, match="start offset must be >= 0 s, got -1"):
        PlayWindow(-1.0)
    with pytest.raises(ValueError, match="playback duration must be >= 0 s"):
        PlayWindow(0.0, -0.5)


class FakeWall:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_clock_runs_at_its_rate_and_freezes_while_paused():
    wall = FakeWall()
    clock = PausableClock(5_000_000_000, rate=2.0, monotonic=wall)
    wall.t += 1.0
    assert clock.now() == 7_000_000_000
    assert clock.pause() and not clock.pause()
    wall.t += 10.0
    assert clock.now() == 7_000_000_000 and clock.wall_time_of(8_000_000_000) is None
    assert clock.resume() and not clock.resume()
    assert clock.now() == 7_000_000_000  # resumes where it stopped
    assert clock.wall_time_of(8_000_000_000) == pytest.approx(wall.t + 0.5)
    wall.t += 0.25
    assert clock.now() == 7_500_000_000
    assert clock.toggle() is True and clock.paused
    assert clock.toggle() is False and not clock.paused


def test_clock_started_paused_and_restarted_stays_paused():
    wall = FakeWall()
    clock = PausableClock(0, monotonic=wall, paused=True)
    wall.t += 3.0
    assert clock.now() == 0
    clock.restart(1_000, wall.t + 1.0)
    assert clock.paused and clock.now() == 1_000
    clock.resume()
    wall.t += 1e-6
    assert clock.now() == 2_000
    clock.restart(0, wall.t + 1.0)  # a start in the future: bag time waits there
    assert clock.now() == 0


def test_clock_wait_for_change_wakes_on_resume():
    clock = PausableClock(0, paused=True)
    woke = threading.Event()

    def waiter():
        while clock.paused:
            clock.wait_for_change(30.0)
        woke.set()

    thread = threading.Thread(target=waiter)
    thread.start()
    clock.resume()
    assert woke.wait(10.0)  # far sooner than the 30 s nap: the resume woke it
    thread.join(10.0)


def test_qos_override_file_of_ros2_bag_play_is_read(tmp_path):
    path = tmp_path / "qos.yaml"
    path.write_text(yaml.safe_dump({
        "/talker": {"durability": "transient_local", "history": "keep_all"},
        "/fast": {"reliability": "BEST_EFFORT", "history": "keep_last", "depth": 5,
                  "deadline": {"sec": 1, "nsec": 500}, "liveliness": "automatic",
                  "avoid_ros_namespace_conventions": False}}))
    overrides = load_qos_overrides(path)
    assert overrides["/talker"] == QosOverride(durability="transient_local", history="keep_all")
    assert overrides["/fast"].given() == {
        "history": "keep_last", "depth": 5, "reliability": "best_effort",
        "deadline": 1_000_000_500, "liveliness": "automatic",
        "avoid_ros_namespace_conventions": False}
    assert parse_qos_overrides(None) == {}


@pytest.mark.parametrize("document, message", [
    ({"/a": {"durabilty": "volatile"}}, r"/a: unknown QoS policy 'durabilty'; expected one of"),
    ({"/a": {"reliability": "sometimes"}},
     r"/a: reliability: 'sometimes' is not a reliability policy; expected one of system_default, "
     r"reliable, best_effort"),
    ({"/a": {"durability": "unknown"}}, r"/a: durability: 'unknown' is not a durability policy"),
    ({"/a": {"depth": -1}}, r"/a: depth: expected an integer >= 0, got -1"),
    ({"/a": {"depth": "ten"}}, r"/a: depth: expected an integer >= 0, got 'ten'"),
    ({"/a": {"depth": 0}}, r"/a: depth: 0 keeps nothing with keep_last history"),
    ({"/a": {"deadline": {"sec": 1}}}, r"/a: deadline: expected a mapping with sec and nsec"),
    ({"/a": {"lifespan": {"sec": 1, "nsec": -3}}}, r"/a: lifespan.nsec: expected an integer >= 0"),
    ({"/a": {"avoid_ros_namespace_conventions": "yes"}},
     r"/a: avoid_ros_namespace_conventions: expected true or false"),
    ({"/a": "reliable"}, r"/a: expected a mapping of QoS policies, got 'reliable'"),
    (["/a"], r"expected a mapping of topic names to QoS policies, got list"),
])
def test_bad_override_entries_are_refused_naming_topic_and_key(document, message):
    with pytest.raises(ValueError, match=message):
        parse_qos_overrides(document, "qos.yaml")


def test_unreadable_or_invalid_override_files_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"missing.yaml: cannot read the QoS override file"):
        load_qos_overrides(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("/a: {durability: [\n")
    with pytest.raises(ValueError, match=r"bad.yaml: not valid YAML"):
        load_qos_overrides(tmp_path / "bad.yaml")


def test_overrides_must_name_replayed_topics():
    check_override_topics({"/a": QosOverride()}, ["/a", "/b"])
    with pytest.raises(ValueError, match=r"qos.yaml: no replayed topic /c; replayed are /a, /b"):
        check_override_topics({"/c": QosOverride()}, ["/a", "/b"], "qos.yaml")


def test_a_due_action_runs_only_while_playing_and_a_pause_waits_for_it():
    t = [10.0]
    clock = PausableClock(0, monotonic=lambda: t[0], wall_start=10.0)
    ran = []
    assert not clock.run_when_due(1_000_000, lambda: ran.append("early"))  # not due yet
    t[0] = 10.002
    assert clock.run_when_due(1_000_000, lambda: ran.append("due")) and ran == ["due"]
    pauser = threading.Thread(target=clock.pause)

    def publish():
        pauser.start()
        pauser.join(timeout=0.2)
        ran.append("paused meanwhile" if not pauser.is_alive() else "pause waited")

    assert clock.run_when_due(1_500_000, publish)
    pauser.join(timeout=10.0)
    assert ran[-1] == "pause waited" and clock.paused  # the pause came after the publish
    assert not clock.run_when_due(1_500_000, lambda: ran.append("after the pause"))
    assert ran[-1] == "pause waited"
