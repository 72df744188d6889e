"""The bundled iCub teaching bag and LASA bags are what their generators make, and usable."""
import itertools
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from stable_ds_ros.bags import BagReader
from stable_ds_ros.cli.lasa_to_bag import main as lasa_to_bag_main
from stable_ds_ros.demos import extract_demonstrations, extract_demonstrations_with_report
from stable_ds_ros.demos.icub_teaching import write_teaching_bag
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.robot.kinematics import ArmKinematics

BAGS = Path(__file__).resolve().parents[2] / "bags"
ICUB = BAGS / "icub_kinesthetic"


@pytest.fixture(scope="module")
def icub_demos():
    return extract_demonstrations_with_report(ICUB, align=False)


def test_three_demonstrations_of_paper_length(icub_demos):
    demos, report = icub_demos
    assert len(demos) == 3
    assert all(542 <= d.n_samples <= 644 for d in demos), report.samples
    assert all(d.n_dims == 3 for d in demos)


def test_end_points_within_a_centimetre(icub_demos):
    demos, _ = icub_demos
    for a, b in itertools.combinations(demos, 2):
        assert np.linalg.norm(a.positions[-1] - b.positions[-1]) < 0.01
    # ... while the starts vary like a human tutor's
    starts = np.array([d.positions[0] for d in demos])
    assert np.ptp(starts, axis=0).max() > 0.002


def test_joint_positions_inside_the_urdf_limits():
    kin = ArmKinematics()
    lower = dict(zip(kin.model_joint_names, kin.model_lower))
    upper = dict(zip(kin.model_joint_names, kin.model_upper))
    reader = BagReader(ICUB)
    names = None
    low, high = None, None
    for _, msg, _ in reader.messages(["/joint_states"]):
        names = list(msg.name)
        position = np.asarray(msg.position)
        low = position if low is None else np.minimum(low, position)
        high = position if high is None else np.maximum(high, position)
    assert {"torso_pitch", "torso_roll", "torso_yaw", *kin.joints} <= set(names)
    for name, lo, hi in zip(names, low, high):
        assert lower[name] <= lo and hi <= upper[name], name


def test_markers_delimit_the_demonstrations_and_rosbags_reads_it(icub_demos):
    _, report = icub_demos
    assert [text for _, text in report.streams[0].markers] == ["start", "stop"] * 3
    with AnyReader([ICUB], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {"/joint_states": report.streams[0].n_messages, "/demonstration": 6}


#: A regenerated bag's joint positions [rad] and velocities [rad/s] match the bundled ones to
#: these. The generator integrates the differential IK over ~3800 steps, and Pinocchio and BLAS
#: kernels differ between CPUs in the last bits: bytes differ across machines (measured on one
#: machine against the bundled bag: 1.0e-10 rad, and 7.1e-9 rad/s for the velocities, which are
#: finite differences over 10 ms). The tolerances are 1000 times that, and still 1000 times
#: below the generator's own encoder noise (1.5e-4 rad), so any real change of it fails.
POSITION_TOLERANCE = 1e-7
VELOCITY_TOLERANCE = 1e-5


def _decoded(bag):
    """Every message of ``bag`` as ``(topic, log time, stamp ns, names, text, floats)``."""
    rows = []
    for topic, msg, log_time in BagReader(bag).messages():
        if topic == "/joint_states":
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            rows.append((topic, log_time, stamp, tuple(msg.name), None,
                         np.array([msg.position, msg.velocity])))
        else:
            rows.append((topic, log_time, None, (), msg.data, None))
    return rows


def test_the_generator_reproduces_the_bundled_bag(tmp_path):
    """The same messages in the same order: topics, log times, stamps, joint names and markers
    exactly (integers and strings of the seeded generator), joint values within the tolerances."""
    out = write_teaching_bag(tmp_path / "icub_kinesthetic", seed=0)
    # metadata.yaml holds counts and integer times only, no float computed by the IK.
    assert (out / "metadata.yaml").read_text() == (ICUB / "metadata.yaml").read_text()
    new, bundled = _decoded(out), _decoded(ICUB)
    assert len(new) == len(bundled) == 3788
    assert [r[:5] for r in new] == [r[:5] for r in bundled]
    values = np.array([r[5] for r in new if r[5] is not None])
    reference = np.array([r[5] for r in bundled if r[5] is not None])
    assert values.shape == reference.shape == (3782, 2, 10)
    np.testing.assert_allclose(values[:, 0], reference[:, 0], rtol=0.0, atol=POSITION_TOLERANCE)
    np.testing.assert_allclose(values[:, 1], reference[:, 1], rtol=0.0, atol=VELOCITY_TOLERANCE)


def test_lasa_bags_hold_the_lasa_demonstrations(tmp_path):
    assert lasa_to_bag_main(["--out", str(tmp_path), "--shapes", "Sshape", "--n-demos", "2"]) == 0
    demos = extract_demonstrations(tmp_path / "Sshape", source="pose", topic="/pose",
                                   rest_speed=1e-4, align=False)
    reference = load_lasa("Sshape", n_demos=2)
    assert len(demos) == 2
    for demo, ref in zip(demos, reference):
        np.testing.assert_allclose(demo.positions[[0, -1], :2] * 1e3, ref.positions[[0, -1]],
                                   atol=0.01)
        np.testing.assert_allclose(demo.positions[:, 2], 0.0)
    bundled = BagReader(BAGS / "lasa" / "Sshape")
    assert bundled.topics == {"/pose": "geometry_msgs/msg/PoseStamped",
                              "/demonstration": "std_msgs/msg/String"}


def test_lasa_to_bag_reports_an_unknown_shape(tmp_path, capsys):
    assert lasa_to_bag_main(["--out", str(tmp_path), "--shapes", "NoSuchShape"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown LASA shape 'NoSuchShape'" in err[0]
