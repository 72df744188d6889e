"""Demonstrations from bags: joint selection, repairs that are reported, splitting, velocities."""
import numpy as np
import pytest

from stable_ds_ros.bags import BagError, BagWriter
from stable_ds_ros.demos import extract_demonstrations, extract_demonstrations_with_report
from stable_ds_ros.learning import Demonstration

from support.bagtools import (
    T0_NS,
    ToyKinematics,
    joint_state,
    smooth_move,
    write_joint_bag,
    write_pose_bag,
)

A, B, C = np.array([0.3, 0.2, 0.1]), np.array([0.0, 0.0, 0.0]), np.array([0.1, -0.2, 0.05])


def _moving(move, rate=100.0, rest_speed=0.01):
    """Samples of ``move`` faster than the rest speed, plus the rest sample kept at each end."""
    speed = np.linalg.norm(np.gradient(move, 1.0 / rate, axis=0), axis=1)
    return int(np.count_nonzero(speed > rest_speed)) + 2


def _extract(path, **options):
    options.setdefault("kinematics", ToyKinematics())
    return extract_demonstrations_with_report(path, **options)


def test_joints_in_any_order_extra_ignored_and_velocities_match(tmp_path):
    move = smooth_move(A, B, 300)
    write_joint_bag(tmp_path / "bag", [move], names=("jz", "extra", "jx", "jy"))
    demos, report = _extract(tmp_path / "bag", align=False)
    assert len(demos) == 1 and isinstance(demos[0], Demonstration)
    demo = demos[0]
    # the rests are trimmed down to one sample at each end of the movement
    assert abs(demo.n_samples - _moving(move)) <= 3
    np.testing.assert_allclose(demo.positions[0], A, atol=1e-3)
    np.testing.assert_allclose(demo.positions[-1], B, atol=1e-3)
    # Savitzky-Golay velocities follow the analytic minimum-jerk speed
    speed = np.linalg.norm(demo.velocities, axis=1)
    distance = np.linalg.norm(A - B)
    assert speed.max() == pytest.approx(1.875 * distance / 2.99, rel=0.02)
    np.testing.assert_allclose(np.diff(demo.times), 0.01, atol=1e-9)
    assert report.streams[0].nan_dropped == 0


def test_a_joint_missing_from_the_message(tmp_path):
    write_joint_bag(tmp_path / "bag", [smooth_move(A, B, 50)], names=("jx", "jy", "other"))
    with pytest.raises(ValueError, match=r"JointState lacks joint\(s\) \['jz'\]; the message has "
                                         r"\['jx', 'jy', 'other'\]"):
        _extract(tmp_path / "bag")


def test_nan_positions_are_dropped_counted_and_never_learned(tmp_path):
    move = smooth_move(A, B, 200)
    move[[40, 41, 120]] = np.nan
    write_joint_bag(tmp_path / "bag", [move], names=("jx", "jy", "jz"))
    demos, report = _extract(tmp_path / "bag", align=False)
    assert report.streams[0].nan_dropped == 3
    assert np.all(np.isfinite(demos[0].positions)) and np.all(np.isfinite(demos[0].velocities))
    # the gap is bridged by the neighbours, not by a jump
    assert np.max(np.linalg.norm(np.diff(demos[0].positions, axis=0), axis=1)) < 0.01


def test_non_monotonic_and_duplicate_stamps_are_repaired_and_reported(tmp_path):
    move = smooth_move(A, B, 200)

    def stamps(k, ns):
        if k in (100, 150):
            return ns - 25_000_000  # arrives late: its stamp lies 2.5 samples back
        if k == 120:
            return T0_NS + 119 * 10_000_000  # the same stamp as the sample before
        return ns

    write_joint_bag(tmp_path / "bag", [move], names=("jx", "jy", "jz"), stamp_of=stamps)
    demos, report = _extract(tmp_path / "bag", align=False)
    stream = report.streams[0]
    # the samples keep the bag's order; their times come from the fitted time base
    assert stream.out_of_order == 2 and stream.repeated == 1 and stream.duplicates_dropped == 0
    assert stream.time_base.fitted
    assert np.all(np.diff(demos[0].times) > 0)
    assert "2 out of order, 1 repeated stamps, 0 recorded twice" in report.summary()
    # no velocity spike where the stamps were wrong: the speed follows the minimum-jerk profile
    speed = np.linalg.norm(demos[0].velocities, axis=1)
    assert speed.max() == pytest.approx(1.875 * np.linalg.norm(A - B) / 1.99, rel=0.02)


def test_log_time_replaces_a_zero_header_stamp(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        for k, p in enumerate(np.vstack([np.repeat(A[None], 20, 0), smooth_move(A, B, 150),
                                         np.repeat(B[None], 20, 0)])):
            ns = T0_NS + k * 10_000_000
            bag.write("/joint_states", joint_state(("jx", "jy", "jz"), p, 0), ns)
    demos, report = _extract(tmp_path / "bag", align=False)
    assert report.streams[0].log_time_fallbacks == 190
    np.testing.assert_allclose(np.diff(demos[0].times), 0.01, atol=1e-9)


def test_split_at_rests_and_at_markers(tmp_path):
    moves = [smooth_move(A, B, 150), smooth_move(C, B, 180), smooth_move(A + 0.05, B, 160)]
    write_joint_bag(tmp_path / "rests", moves, names=("jx", "jy", "jz"))
    demos, report = _extract(tmp_path / "rests", align=False)
    assert len(demos) == 3 and report.streams[0].markers == []
    for demo, move in zip(demos, moves):
        np.testing.assert_allclose(demo.positions[0], move[0], atol=1e-3)
        assert abs(demo.n_samples - _moving(move)) <= 3

    write_joint_bag(tmp_path / "marked", moves, names=("jx", "jy", "jz"), markers=True, rest=10)
    demos, report = _extract(tmp_path / "marked", align=False)
    assert len(demos) == 3 and len(report.streams[0].markers) == 6
    with pytest.raises(ValueError, match=r"split='markers' but the bag has no messages on "
                                         r"/demonstration"):
        _extract(tmp_path / "rests", split="markers")


def test_ends_are_aligned_to_a_common_target_starts_kept(tmp_path):
    moves = [smooth_move(A, B + [0.004, 0, 0], 150), smooth_move(C, B - [0.004, 0, 0], 150)]
    write_joint_bag(tmp_path / "bag", moves, names=("jx", "jy", "jz"))
    demos, report = _extract(tmp_path / "bag")
    assert report.end_spread == pytest.approx(0.008, abs=5e-4)
    np.testing.assert_allclose(report.target, B, atol=1e-3)
    for demo, move in zip(demos, moves):
        np.testing.assert_allclose(demo.positions[-1], report.target, atol=1e-12)
        np.testing.assert_allclose(demo.positions[0], move[0], atol=1e-3)
        # velocities stay consistent with the shifted positions
        np.testing.assert_allclose(np.gradient(demo.positions, demo.times, axis=0)[5:-5],
                                   demo.velocities[5:-5], atol=2e-3)


@pytest.mark.parametrize("kind, source, topic", [("pose", "pose", "/pose"),
                                                  ("point", "point", "/point"),
                                                  ("pose", "auto", "/pose")])
def test_task_space_topics(tmp_path, kind, source, topic):
    path = np.vstack([np.repeat(A[None], 30, 0), smooth_move(A, B, 200), np.repeat(B[None], 30, 0)])
    write_pose_bag(tmp_path / "bag", path, kind=kind)
    demos = extract_demonstrations(tmp_path / "bag", source=source, topic=topic, align=False)
    assert len(demos) == 1 and demos[0].n_dims == 3
    np.testing.assert_allclose(demos[0].positions[0], A, atol=1e-3)


def test_wrong_type_for_the_source_and_absent_topic(tmp_path):
    write_pose_bag(tmp_path / "bag", smooth_move(A, B, 50))
    with pytest.raises(BagError, match=r"topic /pose carries geometry_msgs/msg/PoseStamped, "
                                       r"expected sensor_msgs/msg/JointState"):
        extract_demonstrations(tmp_path / "bag", source="joint_states", topic="/pose")
    with pytest.raises(BagError, match=r"no topic /joint_states; the bag has: /pose"):
        extract_demonstrations(tmp_path / "bag")
    with pytest.raises(ValueError, match=r"source must be one of"):
        extract_demonstrations(tmp_path / "bag", source="imu", topic="/pose")


def test_a_bag_without_movement(tmp_path):
    write_joint_bag(tmp_path / "bag", [np.repeat(A[None], 100, 0)], names=("jx", "jy", "jz"))
    with pytest.raises(ValueError, match=r"no demonstration of at least 20 samples"):
        _extract(tmp_path / "bag")


def test_an_empty_bag(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    with pytest.raises(ValueError, match=r"no usable samples on /joint_states \(0 messages"):
        _extract(tmp_path / "bag")


def test_one_demonstration_per_bag_over_several_bags(tmp_path):
    starts = [A, C, A + [0.0, 0.05, 0.0]]
    paths = []
    for i, start in enumerate(starts):
        paths.append(tmp_path / f"bag{i}")
        write_joint_bag(paths[-1], [smooth_move(start, B + 0.002 * i, 120)],
                        names=("jx", "jy", "jz"))
    demos, report = _extract(paths)
    assert len(demos) == 3 and [s.bag for s in report.streams] == [str(p) for p in paths]
    for demo, start in zip(demos, starts):
        np.testing.assert_allclose(demo.positions[0], start, atol=1e-3)
        np.testing.assert_allclose(demo.positions[-1], report.target, atol=1e-12)
    with pytest.raises(ValueError, match=r"bags is empty"):
        _extract([])
