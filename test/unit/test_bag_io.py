"""Bags written here are read by rosbags; bags written by rosbags are read here; splits, codecs."""
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from stable_ds_ros.bags import BagError, BagReader, BagWriter

from support.bagtools import T0_NS, joint_state

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _sample_messages(n=300, seed=0):
    rng = np.random.default_rng(seed)
    names = ["torso_yaw", "r_elbow", "r_wrist_yaw"]
    out = []
    for k in range(n):
        ns = T0_NS + k * 10_000_000 + int(rng.integers(0, 1000))
        msg = joint_state(names, rng.normal(size=3), ns)
        msg.header.frame_id = "base" if k % 2 else ""
        msg.velocity = rng.normal(size=3).tolist()
        out.append(("/joint_states", msg, ns))
        if k % 100 == 0:
            out.append(("/demonstration", String(data=f"marker {k}"), ns + 1))
    return out


def _write(path, messages, **options):
    with BagWriter(path, **options) as bag:
        for topic, msg, ns in messages:
            bag.write(topic, msg, ns)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_rosbags_reads_our_bag_identically(tmp_path, compression):
    messages = _sample_messages()
    _write(tmp_path / "bag", messages, compression=compression, chunk_size=4096)
    with AnyReader([tmp_path / "bag"], default_typestore=TYPESTORE) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        got = [(c.topic, reader.deserialize(raw, c.msgtype), t) for c, t, raw in reader.messages()]
    assert types == {"/joint_states": "sensor_msgs/msg/JointState",
                     "/demonstration": "std_msgs/msg/String"}
    assert len(got) == len(messages)
    for (topic, ours, ns), (their_topic, theirs, their_ns) in zip(messages, got):
        assert (topic, ns) == (their_topic, their_ns)
        if topic == "/joint_states":
            assert theirs.header.stamp.sec == ours.header.stamp.sec
            assert theirs.header.stamp.nanosec == ours.header.stamp.nanosec
            assert theirs.header.frame_id == ours.header.frame_id
            assert list(theirs.name) == list(ours.name)
            # CDR stores float64 as its 8 bytes: nothing is computed, so exact on any machine.
            np.testing.assert_array_equal(theirs.position, ours.position)
            np.testing.assert_array_equal(theirs.velocity, ours.velocity)
        else:
            assert theirs.data == ours.data


def test_metadata_matches_what_rosbags_reads(tmp_path):
    messages = _sample_messages(120)
    _write(tmp_path / "bag", messages)
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    stamps = [ns for _, _, ns in messages]
    with RosbagsReader(tmp_path / "bag") as reader:
        assert reader.message_count == info["message_count"] == len(messages)
        assert reader.start_time == info["starting_time"]["nanoseconds_since_epoch"] == min(stamps)
        span = max(stamps) - min(stamps)
        assert reader.duration == info["duration"]["nanoseconds"] + 1 == span + 1
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {"/joint_states": 120, "/demonstration": 2}
    topic = info["topics_with_message_count"][0]["topic_metadata"]
    assert topic["type_description_hash"].startswith("RIHS01_")
    assert topic["offered_qos_profiles"][0]["reliability"] == "reliable"


@pytest.mark.parametrize("plugin", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_we_read_rosbags_bags_identically(tmp_path, plugin):
    JS = TYPESTORE.types["sensor_msgs/msg/JointState"]
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Stamp = TYPESTORE.types["builtin_interfaces/msg/Time"]
    rng = np.random.default_rng(1)
    written = []
    with RosbagsWriter(tmp_path / "bag", version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection("/joint_states", JS.__msgtype__, typestore=TYPESTORE)
        for k in range(50):
            position = rng.normal(size=2)
            msg = JS(header=Header(stamp=Stamp(sec=k, nanosec=7), frame_id="f"), name=["a", "b"],
                     position=position, velocity=np.zeros(0), effort=np.zeros(0))
            writer.write(conn, 1000 + k, TYPESTORE.serialize_cdr(msg, JS.__msgtype__))
            written.append((1000 + k, k, position))
    reader = BagReader(tmp_path / "bag")
    assert reader.storage == ("mcap" if plugin == StoragePlugin.MCAP else "sqlite3")
    assert reader.topics == {"/joint_states": "sensor_msgs/msg/JointState"}
    assert reader.message_count == 50
    got = list(reader)
    assert len(got) == 50
    for (topic, msg, ns), (log_ns, sec, position) in zip(got, written):
        assert isinstance(msg, JointState) and topic == "/joint_states" and ns == log_ns
        assert msg.header.stamp.sec == sec and msg.header.stamp.nanosec == 7
        assert list(msg.name) == ["a", "b"]
        np.testing.assert_array_equal(msg.position, position)  # float64 bytes, stored as given


def test_split_bag_reads_in_order_and_single_file_reads_alone(tmp_path):
    messages = [m for m in _sample_messages(250) if m[0] == "/joint_states"]
    _write(tmp_path / "bag", messages, max_messages_per_file=100)
    reader = BagReader(tmp_path / "bag")
    assert [f.name for f in reader.files] == ["bag_0.mcap", "bag_1.mcap", "bag_2.mcap"]
    assert [ns for _, _, ns in reader] == [ns for _, _, ns in messages]
    single = BagReader(tmp_path / "bag" / "bag_1.mcap")
    assert single.message_count == 100
    assert [ns for _, _, ns in single] == [ns for _, _, ns in messages[100:200]]
    with AnyReader([tmp_path / "bag"], default_typestore=TYPESTORE) as other:
        assert sum(1 for _ in other.messages()) == 250


def test_topic_filter_and_raw_bytes(tmp_path):
    messages = _sample_messages(200)
    _write(tmp_path / "bag", messages)
    reader = BagReader(tmp_path / "bag")
    markers = list(reader.messages(["/demonstration"]))
    assert [m.data for _, m, _ in markers] == ["marker 0", "marker 100"]
    raw = list(reader.raw_messages("/joint_states"))
    assert len(raw) == 200 and all(isinstance(data, bytes) for _, data, _ in raw)


def test_messages_are_canonical_cdr(tmp_path):
    """The stray bytes rclpy appends to a JointState never reach the bag."""
    _write(tmp_path / "bag", _sample_messages(20))
    with AnyReader([tmp_path / "bag"], default_typestore=TYPESTORE) as reader:
        for conn, _, raw in reader.messages():
            # rosbags refuses a message whose length differs from its CDR layout
            reader.deserialize(raw, conn.msgtype)


def test_crash_mid_write_leaves_the_written_part_readable(tmp_path):
    bag = tmp_path / "crashed"
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {os.path.dirname(os.path.dirname(__file__))!r})
        from support.bagtools import joint_state
        from stable_ds_ros.bags import BagWriter
        bag = BagWriter({str(bag)!r}, chunk_size=2000)
        for k in range(2000):
            bag.write("/joint_states", joint_state(["a"], [k], k + 1), k + 1)
            if k == 1500:
                os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL
    with pytest.raises(BagError, match=r"crashed_0\.mcap: truncated at byte \d+"):
        BagReader(bag)
    with pytest.warns(UserWarning, match="truncated"):
        reader = BagReader(bag, recover=True)
    assert reader.problems and "truncated" in reader.problems[0]
    positions = [m.position[0] for _, m, _ in reader]
    # every complete chunk is there, in order, and nothing after the kill
    assert 1000 < len(positions) <= 1501
    assert positions == [float(k) for k in range(len(positions))]


def test_mcap_files_follow_the_ros2_profile(tmp_path):
    """The mcap package (its own parser, CRC checks on) sees what rosbag2's MCAP plugin expects."""
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    _write(tmp_path / "bag", _sample_messages(150), chunk_size=2048)
    path = tmp_path / "bag" / "bag_0.mcap"
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        schemas = {s.id: s for s in summary.schemas.values()}
        for channel in summary.channels.values():
            schema = schemas[channel.schema_id]
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["depth"] == 10
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        assert {s.name for s in schemas.values()} == {"sensor_msgs/msg/JointState",
                                                      "std_msgs/msg/String"}
        assert summary.statistics.message_count == 152
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        info = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
        assert info["message_count"] == 152 and metadata["rosbag2"]["ROS_DISTRO"] == "jazzy"
    with open(path, "rb") as stream:
        assert sum(1 for _ in StreamReader(stream, validate_crcs=True).records) > 152
