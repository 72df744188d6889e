"""``stable-ds-record`` in its own process, fed over DDS from here; bags read back by rosbags."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from stable_ds_ros.bags import BagReader
from stable_ds_ros.bags.recording import RecordOptions, adapt_to_offers, offered_qos_entry
from stable_ds_ros.learning import StableDS
from stable_ds_ros.learning.metrics import rollout
from stable_ds_ros.nodes.record import main

from support.bagtools import T0_NS, joint_state
from support.rostools import probe_node, spin_until

pytestmark = pytest.mark.timeout(180)

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = ROOT / "bags" / "icub_kinesthetic"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: What a stream that must lose nothing publishes with: the writer waits for the reader.
KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE)
MARKERS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
NAMES = [f"joint_{i}" for i in range(32)]
DISCOVERY = 30.0  # seconds allowed for discovery on a loaded machine


@pytest.fixture
def ros():
    with probe_node("record_probe") as pair:
        yield pair


class Recorder:
    """``python -m stable_ds_ros.nodes.record ARGS`` with its stderr in a file."""

    def __init__(self, tmp_path, *args):
        self.log = tmp_path / "recorder.log"
        self._stream = open(self.log, "w")
        self.proc = subprocess.Popen([sys.executable, "-m", "stable_ds_ros.nodes.record",
                                      *map(str, args)], stdout=subprocess.DEVNULL,
                                     stderr=self._stream)

    def stop(self, sig=signal.SIGINT, timeout=60.0):
        """Send ``sig``, wait for the exit; return (exit status, stderr text)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            code = self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self._stream.close()
        return code, self.log.read_text()

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._stream.close()


def matched(node, executor, publisher, timeout=DISCOVERY):
    assert spin_until(executor, lambda: publisher.get_subscription_count() >= 1, timeout), \
        f"the recorder never subscribed to {publisher.topic_name}"


def call(node, executor, client, timeout=DISCOVERY):
    assert client.wait_for_service(timeout_sec=timeout), f"no service {client.srv_name}"
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done, timeout), \
        "waited timeout s for the answer of future"
    assert future.result().success, future.result().message
    return future.result().message


def acked(publisher):
    assert publisher.wait_for_all_acked(Duration(seconds=DISCOVERY))


def read_back(bag):
    """``[(topic, log_ns, message)]`` in log-time order, read by rosbags."""
    with RosbagsReader(bag) as reader:
        out = [(c.topic, t, TYPESTORE.deserialize_cdr(raw, c.msgtype))
               for c, t, raw in reader.messages()]
    return sorted(out, key=lambda m: m[1])


def metadata(bag):
    return yaml.safe_load((Path(bag) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def test_round_trip_records_every_message_and_the_markers(ros, tmp_path):
    node, executor = ros
    n = 400
    bag = tmp_path / "session"
    recorder = Recorder(tmp_path, "--topics", "/joint_states", "/demonstration", "--out", bag)
    try:
        states = node.create_publisher(JointState, "/joint_states", KEEP_ALL)
        markers = node.create_publisher(String, "/demonstration", MARKERS)
        start = node.create_client(Trigger, "/stable_ds_recorder/mark_start")
        stop = node.create_client(Trigger, "/stable_ds_recorder/mark_stop")
        matched(node, executor, states)
        matched(node, executor, markers)
        assert "published 'start' on /demonstration" in call(node, executor, start)
        for k in range(n):
            if k == n // 2:  # a plain publish cuts like the service does
                acked(states)
                markers.publish(String(data="stop"))
                markers.publish(String(data="start"))
                acked(markers)
            states.publish(joint_state(NAMES, np.full(32, k * 1e-3), T0_NS + k * 1_000_000))
        acked(states)
        call(node, executor, stop)
        code, log = recorder.stop(signal.SIGINT)
    finally:
        recorder.kill()
    assert code == 0, log
    got = read_back(bag)
    marks = [(t, m.data) for topic, t, m in got if topic == "/demonstration"]
    samples = [(t, m) for topic, t, m in got if topic == "/joint_states"]
    assert [text for _, text in marks] == ["start", "stop", "start", "stop"]
    assert len(samples) == n
    assert [round(m.position[0] * 1e3) for _, m in samples] == list(range(n))
    assert all(list(m.name) == NAMES and len(m.position) == 32 for _, m in samples)
    windows = [(marks[0][0], marks[1][0]), (marks[2][0], marks[3][0])]
    for k, (t, _m) in enumerate(samples):
        lo, hi = windows[k >= n // 2]
        assert lo < t < hi, f"sample {k} recorded outside its marker window"
    info = metadata(bag)
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["message_count"] == n + 4
    counts = {e["topic_metadata"]["name"]: e["message_count"]
              for e in info["topics_with_message_count"]}
    assert counts == {"/joint_states": n, "/demonstration": 4}
    with open(next(bag.glob("*.mcap")), "rb") as stream:  # send time <= reception time
        times = [(m.publish_time, m.log_time) for _s, _c, m in make_reader(stream).iter_messages()]
    assert len(times) == n + 4 and all(0 < sent <= got for sent, got in times)
    assert any(sent < got for sent, got in times)
    assert "/joint_states 400 (" in log  # the progress line
    assert f"{n + 4} messages written to {bag}" in log


def test_sigterm_mid_stream_leaves_a_whole_readable_bag(ros, tmp_path):
    node, executor = ros
    bag = tmp_path / "cut"
    recorder = Recorder(tmp_path, "--topics", "/joint_states", "--out", bag,
                        "--compression", "zstd")
    sent = 0
    try:
        states = node.create_publisher(JointState, "/joint_states", KEEP_ALL)
        matched(node, executor, states)
        before_signal = None
        while recorder.proc.poll() is None and sent < 200_000:
            states.publish(joint_state(NAMES, np.full(32, sent * 1e-3), T0_NS + sent))
            sent += 1
            if sent == 300:
                acked(states)
                before_signal = sent
                recorder.proc.send_signal(signal.SIGTERM)
            if sent % 20 == 0:
                executor.spin_once(timeout_sec=0.001)
        code, log = recorder.stop(signal.SIGTERM)
    finally:
        recorder.kill()
    assert code == 0, log
    got = read_back(bag)
    values = [round(m.position[0] * 1e3) for _, _, m in got]
    assert len(values) >= before_signal  # everything received before the signal is there
    assert values == list(range(len(values)))  # in order, no gaps, nothing twice
    assert metadata(bag)["message_count"] == len(values)
    assert BagReader(bag).topics == {"/joint_states": "sensor_msgs/msg/JointState"}


def test_all_finds_late_topics_with_their_qos(ros, tmp_path):
    node, executor = ros
    bag = tmp_path / "all"
    counts = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: counts.extend(
        int({kv.key: kv.value for kv in s.values}.get("messages", 0))
        for s in m.status if s.name == "/stable_ds_recorder"), 10)
    recorder = Recorder(tmp_path, "--all", "--out", bag, "--poll-interval", "0.05")
    try:
        latched_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
        latched = node.create_publisher(String, "/late/latched", latched_qos)
        latched.publish(String(data="before the recorder knew of me"))
        fast = node.create_publisher(JointState, "/late/best_effort", QoSProfile(
            depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        matched(node, executor, latched)
        matched(node, executor, fast)
        # Matching is not delivery: the latched sample reaches the late reader a moment later,
        # and a stop before it arrives has nothing of it to drain. Wait until it is counted.
        assert spin_until(executor, lambda: counts and counts[-1] >= 1, DISCOVERY), counts
        start = node.create_client(Trigger, "/stable_ds_recorder/mark_start")
        call(node, executor, start)
        code, log = recorder.stop(signal.SIGINT)
    finally:
        recorder.kill()
    assert code == 0, log
    got = read_back(bag)
    assert ("/late/latched", "before the recorder knew of me") in [
        (topic, getattr(m, "data", None)) for topic, _, m in got]
    assert ("/demonstration", "start") in [(topic, getattr(m, "data", None))
                                           for topic, _, m in got]
    offered = {e["topic_metadata"]["name"]: e["topic_metadata"]["offered_qos_profiles"]
               for e in metadata(bag)["topics_with_message_count"]}
    assert [q["durability"] for q in offered["/late/latched"]] == ["transient_local"]
    assert [q["reliability"] for q in offered["/late/best_effort"]] == ["best_effort"]
    assert "recording /late/best_effort (sensor_msgs/msg/JointState, best effort)" in log
    assert "recording /late/latched (std_msgs/msg/String, reliable, transient local)" in log


def test_max_duration_ends_the_recording(tmp_path):
    bag = tmp_path / "short"
    proc = subprocess.run([sys.executable, "-m", "stable_ds_ros.nodes.record", "--topics",
                           "/nothing_here", "--out", str(bag), "--max-duration", "0.3", "--quiet"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert metadata(bag)["message_count"] == 0
    assert "0 messages written to" in proc.stderr


@pytest.mark.parametrize("args, message", [
    (["--out", "x"], "no topics to record: name them with --topics or pass --all"),
    (["--all", "--topics", "/a", "--out", "x"], "--topics and --all exclude each other"),
    (["--all", "--out", "x", "--compression", "gzip"],
     "--compression must be one of none, zstd, lz4, got 'gzip'"),
    (["--all", "--out", "x", "--max-duration", "-1"], "--max-duration must be >= 0.0, got -1.0"),
    (["--all", "--out", "full"], "exists and is not empty; name a new folder"),
])
def test_bad_options_give_one_line_and_exit_2(args, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "file").write_text("x")
    assert main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stable-ds-record: error:"), lines
    assert message in lines[0]
    assert not (tmp_path / "x").exists()


def test_an_empty_out_folder_is_accepted(tmp_path):
    (tmp_path / "empty").mkdir()
    assert RecordOptions(out=tmp_path / "empty", all_topics=True).out == tmp_path / "empty"


def test_qos_is_adapted_as_rosbag2_does():
    reliable = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    best = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    assert adapt_to_offers("/t", [reliable, latched]).reliable
    assert not adapt_to_offers("/t", [reliable, latched]).transient_local
    assert adapt_to_offers("/t", [latched, latched]).transient_local
    mixed = adapt_to_offers("/t", [reliable, best])
    assert not mixed.reliable and "best effort" in mixed.warnings[0]
    entry = offered_qos_entry(latched)
    assert entry["history"] == "keep_last" and entry["depth"] == 1
    assert entry["durability"] == "transient_local" and entry["reliability"] == "reliable"


def test_a_recorded_teaching_session_is_learned(ros, tmp_path):
    """The bundled session's joint states over DDS, cut by ~/mark_start and ~/mark_stop where
    its markers are, recorded, then learned from by ``stable-ds-learn`` as a user runs it."""
    node, executor = ros
    bag = tmp_path / "teaching"
    recorder = Recorder(tmp_path, "--topics", "/joint_states", "/demonstration", "--out", bag)
    source = list(BagReader(BUNDLED).raw_messages(["/joint_states", "/demonstration"]))
    marks = [m.data for _, m, _ in BagReader(BUNDLED).messages(["/demonstration"])]
    try:
        states = node.create_publisher(JointState, "/joint_states", KEEP_ALL)
        clients = {text: node.create_client(Trigger, f"/stable_ds_recorder/mark_{text}")
                   for text in ("start", "stop")}
        matched(node, executor, states)
        texts = iter(marks)
        for topic, data, _log in source:
            if topic == "/joint_states":
                states.publish(data)
            else:  # every sample before the marker is in the recorder before it cuts
                acked(states)
                call(node, executor, clients[next(texts)])
        acked(states)
        code, log = recorder.stop(signal.SIGINT)
    finally:
        recorder.kill()
    assert code == 0, log
    got = read_back(bag)
    assert sum(topic == "/joint_states" for topic, _, _ in got) == len(source) - len(marks)
    assert [m.data for topic, _, m in got if topic == "/demonstration"] == marks
    out = tmp_path / "model.npz"
    exe = Path(sys.executable).with_name("stable-ds-learn")
    learn = subprocess.run([str(exe), "--bag", str(bag), "--candidate", "quadratic",
                            "--n-hidden", "40", "--n-candidates", "5000", "--seed", "3",
                            "--no-certify", "--out", str(out)],
                           capture_output=True, text=True, timeout=150,
                           env=dict(os.environ, MPLBACKEND="Agg"))
    assert learn.returncode == 0, learn.stderr
    assert "3 demonstrations" in learn.stdout
    model = StableDS.load(out)
    from stable_ds_ros.learn_job import LearnOptions, load_demonstrations
    demos, _ = load_demonstrations([bag], LearnOptions())
    assert len(demos) == 3
    starts = np.array([d.positions[0] for d in demos])
    final = rollout(model.velocity, starts, 0.02, 2000)[-1]
    assert np.all(np.linalg.norm(final - model.target, axis=1) < 0.01)


def test_drain_takes_every_message_waiting_in_the_reader(ros, tmp_path):
    """What the executor has not handled yet when the signal comes is written by drain()."""
    from stable_ds_ros.bags.recording import RecordingSession
    from stable_ds_ros.nodes.record import RecorderNode

    node, executor = ros
    states = node.create_publisher(JointState, "/drain_test", KEEP_ALL)
    session = RecordingSession(RecordOptions(out=tmp_path / "drained", topics=("/drain_test",)))
    recorder = RecorderNode(session, node_name="drain_test_recorder")
    try:
        recorder_executor = SingleThreadedExecutor()
        recorder_executor.add_node(recorder)
        assert spin_until(recorder_executor, lambda: states.get_subscription_count() >= 1, 10), \
            "waited 10 s for states.get_subscription_count() >= 1"
        n = 250
        for k in range(n):
            states.publish(joint_state(NAMES, np.full(32, k * 1e-3), T0_NS + k))
        acked(states)  # all in the recorder's reader; its executor has not run since
        assert session.total == 0
        assert recorder.drain() == n
        recorder_executor.shutdown()
    finally:
        session.close()
        recorder.destroy_node()
    values = [round(m.position[0] * 1e3) for _, _, m in read_back(tmp_path / "drained")]
    assert values == list(range(n))


def test_relative_names_follow_the_namespace(ros, tmp_path):
    node, executor = ros
    bag = tmp_path / "ns"
    recorder = Recorder(tmp_path, "--topics", "joint_states", "--marker-topic", "markers",
                        "--out", bag, "--ros-args", "-r", "__ns:=/arm")
    try:
        states = node.create_publisher(JointState, "/arm/joint_states", KEEP_ALL)
        matched(node, executor, states)
        message = call(node, executor, node.create_client(
            Trigger, "/arm/stable_ds_recorder/mark_start"))
        assert message == "published 'start' on /arm/markers (not recorded: the topic is not " \
                          "among the recorded ones)"
        states.publish(joint_state(NAMES, np.zeros(32), T0_NS))
        acked(states)
        code, log = recorder.stop(signal.SIGINT)
    finally:
        recorder.kill()
    assert code == 0, log
    assert [topic for topic, _, _ in read_back(bag)] == ["/arm/joint_states"]


def test_diagnostics_name_the_node_and_count_each_topic(ros, tmp_path):
    node, executor = ros
    bag = tmp_path / "diag"
    got = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got.extend(
        (s.level[0], s.message, {kv.key: kv.value for kv in s.values})
        for s in m.status if s.name == "/arm/stable_ds_recorder"), 10)
    recorder = Recorder(tmp_path, "--topics", "joint_states", "demonstration", "--out", bag,
                        "--quiet", "--ros-args", "-r", "__ns:=/arm")
    try:
        assert spin_until(executor, lambda: got, DISCOVERY), "no /diagnostics from the recorder"
        level, _, values = got[-1]
        assert level == 1 and values["state"] == "WAITING", got[-1]
        assert values["bag"] == str(bag) and values["messages"] == "0"
        states = node.create_publisher(JointState, "/arm/joint_states", KEEP_ALL)
        matched(node, executor, states)
        for k in range(7):
            states.publish(joint_state(NAMES, np.full(32, 0.01 * k), T0_NS + k))
        acked(states)
        assert spin_until(executor, lambda: got[-1][2].get("/arm/joint_states messages") == "7",
                          DISCOVERY), got[-1]
        level, message, values = got[-1]
        assert level == 0 and values["state"] == "RECORDING", got[-1]
        assert values["/arm/demonstration messages"] == "0"
        assert float(values["/arm/joint_states rate"]) >= 0 and values["refused"] == ""
        assert float(values["elapsed_s"]) > 0 and "7 messages" in message
        code, log = recorder.stop(signal.SIGINT)
    finally:
        recorder.kill()
    assert code == 0, log
    assert sum(topic == "/arm/joint_states" for topic, _, _ in read_back(bag)) == 7


def test_status_rates_count_since_the_previous_call(tmp_path):
    from stable_ds_ros.bags.recording import RecordingSession

    session = RecordingSession(RecordOptions(out=tmp_path / "bag", topics=("/a",)))
    try:
        session.add_topic("/a", "std_msgs/msg/String")
        t0 = session.started
        assert session.status(t0 + 1.0)["/a rate"] == "0.0"
        for k in range(10):
            session.write("/a", b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00",
                          10 + k)
        status = session.status(t0 + 3.0)
        assert status["/a messages"] == "10" and status["/a rate"] == "5.0"
        session.progress_line(t0 + 3.5)  # its own intervals do not move the status's
        assert session.status(t0 + 4.0)["/a rate"] == "0.0"
        assert status["bag"] == str(tmp_path / "bag") and status["topics"] == "1"
    finally:
        session.close()
