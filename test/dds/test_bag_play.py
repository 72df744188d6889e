"""``stable-ds-bag-play`` in its own process; a subscriber here receives what the bag holds."""
import contextlib
import subprocess
import sys

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger

from stable_ds_ros.bags import BagReader, BagWriter
from stable_ds_ros.nodes.bag_play import parse_remaps

from support.bagtools import T0_NS, joint_state
from support.rostools import probe_node, spin_until

N = 60
JointState = type(joint_state([], [], 0))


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
    with probe_node("bag_play_probe") as pair:
        yield pair


def _play(args, node, executor, subscriptions, expected):
    """Run the player; spin until it exits and ``expected`` messages arrived (or a timeout)."""
    player = subprocess.Popen([sys.executable, "-m", "stable_ds_ros.nodes.bag_play", *args],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: player.poll() is not None
                   and sum(map(len, subscriptions)) >= expected, 30.0, period=0.05)
        out, err = player.communicate(timeout=30)
    finally:
        if player.poll() is None:
            player.kill()
    return player.returncode, err


def test_replays_every_message_in_order_with_remap_and_clock(small_bag, ros):
    node, executor = ros
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    received, clocks = [], []
    node.create_subscription(JointState, "/replayed", lambda raw: received.append(raw),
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


def test_loop_replays_the_bag_again(small_bag, ros, tmp_path):
    node, executor = ros
    received = []
    node.create_subscription(JointState, "/joint_states", lambda raw: received.append(raw),
                             QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL,
                                        reliability=ReliabilityPolicy.RELIABLE), raw=True)
    # Two loops are more messages than the player's default queue (reliable, depth 100) holds
    # unacknowledged: a probe starved for a moment would lose some. keep_all loses none.
    overrides = tmp_path / "qos.yaml"
    overrides.write_text("/joint_states:\n  history: keep_all\n  reliability: reliable\n")
    player = subprocess.Popen([sys.executable, "-m", "stable_ds_ros.nodes.bag_play",
                               str(small_bag), "--topics", "/joint_states", "--rate", "20",
                               "--loop", "--wait-for-subscribers", "1",
                               "--qos-profile-overrides-path", str(overrides)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: len(received) >= 2 * N + 5 or player.poll() is not None,
                   30.0, period=0.05)
        assert player.poll() is None, player.stderr.read()  # --loop never ends by itself
    finally:
        player.terminate()
        player.communicate(timeout=30)
    recorded = [data for _, data, _ in BagReader(small_bag).raw_messages(["/joint_states"])]
    assert received[:N] == recorded and received[N:2 * N] == recorded


# -- ros2 bag play parity: window, several bags, pause, QoS overrides ---------------------------
RELIABLE = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
def _recorded(path, topic="/joint_states"):
    return [data for _, data, _ in BagReader(path).raw_messages([topic])]


def _clock_ns(msg):
    return msg.clock.sec * 1_000_000_000 + msg.clock.nanosec


@contextlib.contextmanager
def _player(args):
    player = subprocess.Popen([sys.executable, "-m", "stable_ds_ros.nodes.bag_play", *args],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield player
    finally:
        if player.poll() is None:
            player.terminate()
        player.communicate(timeout=30)


def _call(node, executor, service):
    client = node.create_client(Trigger, f"/stable_ds_bag_play/{service}")
    assert spin_until(executor, client.service_is_ready, 30), f"no service {service}"
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done, 30), f"{service} did not answer"
    node.destroy_client(client)
    return future.result()


def test_start_offset_and_duration_pick_the_messages_of_the_window(small_bag, ros):
    node, executor = ros
    received = []
    node.create_subscription(JointState, "/joint_states", received.append, RELIABLE, raw=True)
    # messages every 20 ms: [0.3 s, 0.3 s + 0.4 s] holds numbers 15..35
    code, err = _play([str(small_bag), "--topics", "/joint_states", "--rate", "4",
                       "--start-offset", "0.3", "--playback-duration", "0.4",
                       "--wait-for-subscribers", "1"], node, executor, [received], 21)
    assert code == 0, err
    assert received == _recorded(small_bag)[15:36]


def test_two_bags_play_as_one_timeline_in_log_time_order(tmp_path, ros):
    node, executor = ros
    first, second = tmp_path / "first", tmp_path / "second"
    with BagWriter(first) as bag:  # 0, 20, 40 ... ms
        for k in range(30):
            ns = T0_NS + k * 20_000_000
            bag.write("/joint_states", joint_state(["a"], [k], ns), ns)
    with BagWriter(second) as bag:  # 10, 30, 50 ... ms, and a marker topic of its own
        for k in range(30):
            ns = T0_NS + 10_000_000 + k * 20_000_000
            bag.write("/joint_states", joint_state(["a"], [100 + k], ns), ns)
        bag.write("/demonstration", String(data="start"), T0_NS + 5_000_000)
    received, markers = [], []
    node.create_subscription(JointState, "/joint_states", received.append, RELIABLE, raw=True)
    node.create_subscription(String, "/demonstration", markers.append, RELIABLE)
    code, err = _play([str(first), str(second), "--rate", "4", "--wait-for-subscribers", "1"],
                      node, executor, [received, markers], 61)
    assert code == 0, err
    timeline = sorted([(t, d) for _, d, t in BagReader(first).raw_messages()]
                      + [(t, d) for _, d, t in BagReader(second).raw_messages(["/joint_states"])])
    assert received == [d for _, d in timeline]  # interleaved 0, 10, 20 ... ms
    assert [m.data for m in markers] == ["start"]


def test_start_paused_publishes_nothing_until_resume_then_everything(small_bag, ros):
    node, executor = ros
    received, clocks = [], []
    node.create_subscription(JointState, "/joint_states", received.append, RELIABLE, raw=True)
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(_clock_ns(m)), RELIABLE)
    with _player([str(small_bag), "--topics", "/joint_states", "--rate", "4", "--clock", "50",
                  "--start-paused", "--start-offset", "0.1", "--wait-for-subscribers", "1"]
                 ) as player:
        # the paused player ticks /clock with the frozen time: ten ticks seen, nothing played
        assert spin_until(executor, lambda: len(clocks) >= 10, 30), player.poll()
        assert received == [] and set(clocks) == {T0_NS + 100_000_000}
        answer = _call(node, executor, "resume")
        assert answer.success and answer.message.startswith("playing at bag time")
        assert spin_until(executor, lambda: len(received) >= N - 5 and player.poll() is not None,
                          30), \
            "waited 30 s for len(received) >= N - 5 and player.poll() is not None"
        assert player.returncode == 0
    assert received == _recorded(small_bag)[5:]
    assert clocks == sorted(clocks) and clocks[-1] > T0_NS + 100_000_000


def test_pause_resume_and_toggle_by_service_freeze_and_continue_the_timeline(small_bag, ros):
    node, executor = ros
    received, clocks = [], []
    node.create_subscription(JointState, "/joint_states", received.append, RELIABLE, raw=True)
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(_clock_ns(m)), RELIABLE)
    with _player([str(small_bag), "--topics", "/joint_states", "--clock", "50",
                  "--start-paused", "--wait-for-subscribers", "1"]) as player:
        assert _call(node, executor, "pause").message.startswith("already paused")
        assert _call(node, executor, "toggle_paused").message.startswith("playing")
        assert spin_until(executor, lambda: len(received) >= 10, 30), \
            "waited 30 s for len(received) >= 10"
        answer = _call(node, executor, "pause")
        assert answer.success and answer.message.startswith("paused at bag time")
        # once ticks published after the pause arrive, nothing more is played while paused
        ticks = len(clocks)
        assert spin_until(executor, lambda: len(clocks) >= ticks + 5, 30), \
            "waited 30 s for len(clocks) >= ticks + 5"
        held, frozen = len(received), clocks[-1]
        ticks = len(clocks)
        assert spin_until(executor, lambda: len(clocks) >= ticks + 10, 30), \
            "waited 30 s for len(clocks) >= ticks + 10"
        assert len(received) == held < N and clocks[-10:] == [frozen] * 10
        assert _call(node, executor, "resume").message.startswith("playing")
        assert spin_until(executor, lambda: len(received) >= held + 10, 30), \
            "waited 30 s for len(received) >= held + 10"
        assert _call(node, executor, "toggle_paused").message.startswith("paused")
        assert _call(node, executor, "toggle_paused").message.startswith("playing")
        assert spin_until(executor, lambda: len(received) >= N and player.poll() is not None, 30), \
            "waited 30 s for len(received) >= N and player.poll() is not None"
        assert player.returncode == 0
    assert received == _recorded(small_bag)  # resumed where it stopped: nothing skipped
    assert clocks == sorted(clocks)


def test_qos_override_makes_a_topic_transient_local_for_a_late_subscriber(tmp_path, ros):
    node, executor = ros
    path = tmp_path / "bag"
    with BagWriter(path) as bag:
        bag.write("/demonstration", String(data="start"), T0_NS)
        for k, ns in enumerate((T0_NS + 1_000_000_000, T0_NS + 120_000_000_000)):
            bag.write("/joint_states", joint_state(["a"], [k], ns), ns)
    overrides = tmp_path / "qos.yaml"
    overrides.write_text("/demonstration:\n  durability: transient_local\n"
                         "  history: keep_last\n  depth: 10\n")
    clocks, late = [], []
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(_clock_ns(m)), RELIABLE)
    with _player([str(path), "--clock", "50", "--qos-profile-overrides-path",
                  str(overrides)]) as player:
        # bag time past the marker: it was published before anyone subscribed to it
        assert spin_until(executor, lambda: clocks and clocks[-1] > T0_NS + 500_000_000, 30), \
            player.poll()
        offers = node.get_publishers_info_by_topic("/demonstration")
        assert [o.qos_profile.durability for o in offers] == [DurabilityPolicy.TRANSIENT_LOCAL]
        node.create_subscription(String, "/demonstration", late.append, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        assert spin_until(executor, lambda: late, 30), \
            "waited 30 s for late"
        assert player.poll() is None
        state = node.get_publishers_info_by_topic("/joint_states")
        assert [o.qos_profile.durability for o in state] == [DurabilityPolicy.VOLATILE]
    assert [m.data for m in late] == ["start"]


@pytest.mark.parametrize("text, status, message", [
    ("/joint_states:\n  durabilty: transient_local\n", 2,
     "/joint_states: unknown QoS policy 'durabilty'"),
    ("/joint_states:\n  reliability: mostly\n", 2,
     "/joint_states: reliability: 'mostly' is not a reliability policy"),
    ("/pose:\n  durability: volatile\n", 1, "no replayed topic /pose; replayed are"),
])
def test_bad_qos_override_files_are_refused_with_one_line(small_bag, tmp_path, text, status,
                                                          message):
    overrides = tmp_path / "qos.yaml"
    overrides.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "stable_ds_ros.nodes.bag_play", str(small_bag),
                           "--qos-profile-overrides-path", str(overrides)],
                          capture_output=True, text=True, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == status and len(lines) == 1, proc.stderr
    assert "qos.yaml" in lines[0] and message in lines[0]


def test_negative_start_offset_is_a_usage_error(small_bag):
    proc = subprocess.run([sys.executable, "-m", "stable_ds_ros.nodes.bag_play", str(small_bag),
                           "--start-offset", "-1"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "start offset must be >= 0 s, got -1.0" in proc.stderr
