"""Each bad bag gives a BagError naming the file and what is wrong; no partial data as whole."""
import sqlite3

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg
from std_msgs.msg import String

from stable_ds_ros.bags import BagError, BagReader, BagWriter
from stable_ds_ros.bags.mcapfile import MAGIC

from support.bagtools import T0_NS, joint_state


@pytest.fixture
def good_bag(tmp_path):
    path = tmp_path / "good"
    with BagWriter(path, chunk_size=1500) as bag:
        for k in range(400):
            bag.write("/joint_states", joint_state(["a", "b"], [k, -k], T0_NS + k), T0_NS + k)
    return path


def test_missing_path(tmp_path):
    with pytest.raises(BagError, match=r"nothere: no such bag"):
        BagReader(tmp_path / "nothere")


def test_folder_without_bag_files(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match=r"not a bag: no metadata.yaml and no .mcap or .db3"):
        BagReader(tmp_path)


def test_file_of_another_kind(tmp_path):
    path = tmp_path / "data.csv"
    path.write_text("1,2,3")
    expected = r"data.csv: not a bag: expected a folder, a .mcap or a .db3"
    with pytest.raises(BagError, match=expected):
        BagReader(path)


def test_mcap_file_without_magic(tmp_path):
    path = tmp_path / "fake.mcap"
    path.write_bytes(b"this is not an mcap file at all, just text")
    with pytest.raises(BagError, match=r"fake.mcap: not an MCAP file \(no MCAP magic at byte 0\)"):
        BagReader(path)


def test_metadata_listing_a_missing_file(good_bag):
    (good_bag / "good_0.mcap").rename(good_bag / "moved.mcap")
    with pytest.raises(BagError, match=r"metadata.yaml lists good_0.mcap, which is missing"):
        BagReader(good_bag)


def test_broken_metadata_yaml(good_bag):
    (good_bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed")
    with pytest.raises(BagError, match=r"metadata.yaml: not a readable rosbag2 metadata file"):
        BagReader(good_bag)


@pytest.mark.parametrize("keep", [0.3, 0.7, 0.999])
def test_truncated_mcap_names_the_byte(good_bag, keep):
    path = good_bag / "good_0.mcap"
    data = path.read_bytes()
    cut = int(len(data) * keep)
    path.write_bytes(data[:cut])
    with pytest.raises(BagError, match=rf"good_0.mcap: truncated at byte {cut} "):
        BagReader(good_bag)
    # the explicit recovery reads only whole chunks, in order, and says what it dropped
    with pytest.warns(UserWarning):
        reader = BagReader(good_bag, recover=True)
    values = [m.position[0] for _, m, _ in reader]
    assert values == [float(k) for k in range(len(values))]
    # a cut in the data section loses the open chunk; one in the summary loses no message
    assert len(values) < 400 if keep < 0.9 else len(values) == 400
    assert f"truncated at byte {cut}" in reader.problems[0]


def test_flipped_bytes_inside_a_chunk(tmp_path):
    path = tmp_path / "bag"
    with BagWriter(path, compression="none", chunk_size=1500) as bag:
        for k in range(400):
            bag.write("/joint_states", joint_state(["a", "b"], [k, -k], T0_NS + k), T0_NS + k)
    file = path / "bag_0.mcap"
    data = bytearray(file.read_bytes())
    target = data.index(b"\x00\x00\x00\x00\x00\x00\x59\x40")  # the float64 100.0 (k = 100)
    data[target:target + 4] = bytes(b ^ 0xFF for b in data[target:target + 4])
    file.write_bytes(bytes(data))
    reader = BagReader(path)
    with pytest.raises(BagError, match=r"bag_0.mcap: chunk at byte \d+: CRC mismatch .* corrupted"):
        list(reader)


def test_flipped_bytes_inside_a_compressed_chunk(good_bag):
    file = good_bag / "good_0.mcap"
    data = bytearray(file.read_bytes())
    middle = len(data) // 3
    data[middle:middle + 8] = bytes(b ^ 0xA5 for b in data[middle:middle + 8])
    file.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r"good_0.mcap: .*(corrupted|cut off|truncated)"):
        list(BagReader(good_bag))


def test_empty_bag_has_topics_but_no_messages(tmp_path):
    with BagWriter(tmp_path / "empty") as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    reader = BagReader(tmp_path / "empty")
    assert reader.topics == {"/joint_states": "sensor_msgs/msg/JointState"}
    assert reader.message_count == 0 and list(reader) == []


def test_missing_topic_lists_the_topics_there(good_bag):
    reader = BagReader(good_bag)
    with pytest.raises(BagError, match=r"no topic /pose; the bag has: /joint_states "
                                       r"\(sensor_msgs/msg/JointState\)"):
        list(reader.messages(["/pose"]))


def test_topic_of_another_type(good_bag):
    with pytest.raises(BagError, match=r"topic /joint_states carries sensor_msgs/msg/JointState, "
                                       r"expected geometry_msgs/msg/PoseStamped"):
        BagReader(good_bag).check_topic("/joint_states", "geometry_msgs/msg/PoseStamped")


def test_writer_refuses_a_second_type_on_a_topic(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        bag.write("/x", String(data="a"), 1)
        with pytest.raises(BagError, match=r"topic /x already carries std_msgs/msg/String"):
            bag.write("/x", joint_state(["a"], [0.0], 2), 2)


def test_writer_refuses_an_existing_folder(tmp_path):
    with pytest.raises(BagError, match=r"already exists"):
        BagWriter(tmp_path)


def test_unknown_message_type(tmp_path):
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("int32 value", "nowhere_msgs/msg/Mystery"))
    Mystery = store.types["nowhere_msgs/msg/Mystery"]
    with RosbagsWriter(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/mystery", "nowhere_msgs/msg/Mystery", typestore=store)
        writer.write(conn, 5, store.serialize_cdr(Mystery(value=3), "nowhere_msgs/msg/Mystery"))
    reader = BagReader(tmp_path / "bag")
    assert reader.topics == {"/mystery": "nowhere_msgs/msg/Mystery"}
    assert len(list(reader.raw_messages())) == 1  # the bytes are there ...
    with pytest.raises(BagError, match=r"topic /mystery: unknown message type "
                                       r"'nowhere_msgs/msg/Mystery'"):
        list(reader)  # ... but they cannot become messages


def test_corrupted_sqlite_bag(tmp_path):
    db = tmp_path / "bag.db3"
    connection = sqlite3.connect(db)
    connection.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT, type TEXT)")
    connection.execute("CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, "
                       "timestamp INTEGER, data BLOB)")
    connection.execute("INSERT INTO topics VALUES (1, '/a', 'std_msgs/msg/String')")
    for k in range(2000):
        connection.execute("INSERT INTO messages VALUES (?, 1, ?, ?)", (k + 1, k, b"\0" * 64))
    connection.commit()
    connection.close()
    data = bytearray(db.read_bytes())
    data[100:4096] = np.random.default_rng(0).integers(0, 256, 3996, dtype=np.uint8).tobytes()
    db.write_bytes(bytes(data))
    expected = r"bag.db3: .*(not a readable sqlite3 bag|corrupted|no readable)"
    with pytest.raises(BagError, match=expected):
        list(BagReader(db))


def test_mcap_magic_constant():
    assert MAGIC == b"\x89MCAP0\r\n"
