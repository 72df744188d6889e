"""``stable-ds-bag-play`` in its own process; a subscriber here receives what the bag holds."""
import subprocess
import sys

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from bagtools import T0_NS, joint_state
from stable_ds_ros.bags import BagReader, BagWriter
from stable_ds_ros.nodes.bag_play import parse_remaps

N = 60


@pytest.fixture
def small_bag(tmp_path):
    path = tmp_path / "bag"
    with BagWriter(path) as bag:
        for k in range(N):
            ns = T0_NS + k * 20_000_000
            bag.write("/joint_states", joint_state(["a", "b"], [k, 2 * k], ns), ns)
            if k % 20 == 0:
                bag.write("/demonstration", String(data=f"m{k}"), ns + 1)
    return path


@pytest.fixture
def ros():
    rclpy.init()
    node = rclpy.create_node("bag_play_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown()


def _play(args, node, executor, subscriptions, expected):
    """Run the player; spin until it exits and ``expected`` messages arrived (or a timeout)."""
    player = subprocess.Popen([sys.executable, "-m", "stable_ds_ros.nodes.bag_play", *args],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(600):  # at most 30 s of 0.05 s spins
            executor.spin_once(timeout_sec=0.05)
            if player.poll() is not None and sum(map(len, subscriptions)) >= expected:
                break
        out, err = player.communicate(timeout=30)
    finally:
        if player.poll() is None:
            player.kill()
    return player.returncode, err


def test_replays_every_message_in_order_with_remap_and_clock(small_bag, ros):
    node, executor = ros
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    received, clocks = [], []
    node.create_subscription(type(joint_state([], [], 0)), "/replayed", lambda raw: received.append(raw),
                             qos, raw=True)
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(
        m.clock.sec * 1_000_000_000 + m.clock.nanosec), qos)
    code, err = _play([str(small_bag), "--rate", "5", "--topics", "/joint_states", "--remap",
                       "/joint_states:=/replayed", "--clock", "50", "--wait-for-subscribers", "1"],
                      node, executor, [received], N)
    assert code == 0, err
    recorded = [data for _, data, _ in BagReader(small_bag).raw_messages(["/joint_states"])]
    assert received == recorded  # same bytes, same order, nothing lost
    assert clocks and clocks == sorted(clocks)
    assert T0_NS <= clocks[0] and clocks[-1] <= T0_NS + (N - 1) * 20_000_000


def test_bad_bag_exits_non_zero_with_one_line(tmp_path):
    (tmp_path / "junk.mcap").write_bytes(b"junk")
    proc = subprocess.run([sys.executable, "-m", "stable_ds_ros.nodes.bag_play",
                           str(tmp_path / "junk.mcap")], capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "junk.mcap: not an MCAP file" in lines[0]


def test_absent_topic_exits_non_zero_naming_the_topics(small_bag):
    proc = subprocess.run([sys.executable, "-m", "stable_ds_ros.nodes.bag_play", str(small_bag),
                           "--topics", "/pose"], capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "no topic /pose; the bag has: /demonstration" in proc.stderr


def test_remap_syntax_is_checked():
    assert parse_remaps(["/a:=/b"]) == {"/a": "/b"}
    with pytest.raises(ValueError, match=r"--remap expects /old_topic:=/new_topic, got 'a=b'"):
        parse_remaps(["a=b"])


def test_loop_replays_the_bag_again(small_bag, ros):
    node, executor = ros
    received = []
    node.create_subscription(type(joint_state([], [], 0)), "/joint_states",
                             lambda raw: received.append(raw),
                             QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE), raw=True)
    player = subprocess.Popen([sys.executable, "-m", "stable_ds_ros.nodes.bag_play", str(small_bag),
                               "--topics", "/joint_states", "--rate", "20", "--loop",
                               "--wait-for-subscribers", "1"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(600):
            executor.spin_once(timeout_sec=0.05)
            if len(received) >= 2 * N + 5 or player.poll() is not None:
                break
        assert player.poll() is None, player.stderr.read()  # --loop never ends by itself
    finally:
        player.terminate()
        player.communicate(timeout=30)
    recorded = [data for _, data, _ in BagReader(small_bag).raw_messages(["/joint_states"])]
    assert received[:N] == recorded and received[N:2 * N] == recorded
