"""The direct CDR decoder of JointState and String against rclpy's deserialisation."""
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from stable_ds_ros.bags import BagError, BagReader
from stable_ds_ros.bags.fastcdr import decode_joint_state, decode_string

ICUB = Path(__file__).resolve().parents[2] / "bags" / "icub_kinesthetic"


def _expected(data: bytes):
    msg = deserialize_message(data, JointState)
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return stamp, tuple(msg.name), np.asarray(msg.position, dtype=float)


def test_bundled_session_decodes_as_rclpy_does():
    checked = {"joints": 0, "markers": 0}
    for topic, data, _ in BagReader(ICUB).raw_messages():
        if topic.endswith("joint_states"):
            stamp, names, positions = decode_joint_state(data)
            want = _expected(data)
            assert (stamp, names) == want[:2]
            np.testing.assert_array_equal(positions, want[2])
            checked["joints"] += 1
        else:
            assert decode_string(data) == deserialize_message(data, String).data
            checked["markers"] += 1
    assert checked["joints"] > 3000 and checked["markers"] == 6


@pytest.mark.parametrize("seed", range(6))
def test_any_name_lengths_and_sizes_decode_as_rclpy_does(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 6))
    msg = JointState()
    msg.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
    msg.header.frame_id = "f" * int(rng.integers(0, 7))
    msg.name = ["j" * int(rng.integers(1, 9)) + str(i) for i in range(n)]
    msg.position = rng.normal(size=n).tolist()
    msg.velocity = rng.normal(size=int(rng.integers(0, 3))).tolist()
    data = serialize_message(msg)
    stamp, names, positions = decode_joint_state(data)
    want = _expected(data)
    assert (stamp, names) == want[:2]
    np.testing.assert_array_equal(positions, want[2])
    text = "é-marker " * int(rng.integers(0, 4))
    assert decode_string(serialize_message(String(data=text))) == text


def test_a_stream_whose_names_change_decodes_every_message_as_rclpy_does():
    # the decoder remembers the last names block: a stream that repeats, changes, shifts
    # (frame ids of other lengths move the block's alignment) and returns to its names
    rng = np.random.default_rng(3)
    sets = [["a", "b"], ["a", "b"], ["a", "bb"], ["a"], ["a", "b", "c"], [], ["a", "b"]]
    for k in range(60):
        msg = JointState()
        msg.header.stamp.sec = k
        msg.header.frame_id = "x" * int(rng.integers(0, 6))
        msg.name = sets[int(rng.integers(0, len(sets)))]
        msg.position = rng.normal(size=len(msg.name)).tolist()
        data = serialize_message(msg)
        stamp, names, positions = decode_joint_state(data)
        want = _expected(data)
        assert (stamp, names) == want[:2], k
        np.testing.assert_array_equal(positions, want[2])


def test_truncated_or_foreign_bytes_are_refused():
    msg = JointState(name=["a", "b"], position=[1.0, 2.0])
    data = serialize_message(msg)
    with pytest.raises(BagError, match="past the message end|too short"):
        decode_joint_state(data[:52])  # inside the positions (they end at byte 60)
    with pytest.raises(BagError, match="not a plain CDR message"):
        decode_joint_state(b"\x07\x07" + data[2:])
    with pytest.raises(BagError, match="too short|not a plain CDR"):
        decode_string(b"\x00\x01\x00\x00\x09")
