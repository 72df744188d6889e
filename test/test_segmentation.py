"""Continuous teaching sessions: the demonstrations found are the ones generated, and every
decision is reported; the time base survives publish-time stamps; bad sessions are errors."""
from dataclasses import replace

import numpy as np
import pytest
from bagtools import T0_NS, ToyKinematics, joint_state, smooth_move, write_joint_bag
from sessions import SessionConfig, write_session
from std_msgs.msg import String

from stable_ds_ros.bags import BagWriter
from stable_ds_ros.demos import extract_demonstrations_with_report, plot_segmentation, report_lines
from stable_ds_ros.demos.timebase import time_base
from stable_ds_ros.robot.kinematics import ArmKinematics

BASE = SessionConfig()
VARIANTS = {
    "two bags 2+1": (1, replace(BASE, split=(2, 1))),
    "four demos, ends with a return": (2, replace(BASE, n_demos=4, end_with_return=True)),
    "long pauses, short rests": (3, replace(BASE, pause=(0.8, 1.0), rest=(0.8, 1.2))),
    "long rests everywhere": (4, replace(BASE, rest=(2.5, 4.0), pause=(0.2, 0.5))),
    "one bag per demo": (5, replace(BASE, split=(1, 1, 1), stamp_jitter=0.035)),
    "short path (0.2 m)": (8, replace(BASE, path_scale=0.6, start_spread=0.03)),
    "2+1 cut at the target, an aborted attempt": (
        7, replace(BASE, split=(2, 1), cut_at="target", aborted=(1,), path_scale=0.7)),
    "tight starts, ends with a return, aborted attempt": (
        45, replace(BASE, n_demos=4, split=(3, 1), start_spread=0.012, end_with_return=True,
                    aborted=(1,), rest=(0.6, 2.7), pause=(0.6, 1.0), stamp_jitter=0.04,
                    burst_period=0.08, path_scale=0.8)),
    "clean stamps": (6, replace(BASE, stamp_jitter=0.0, burst_period=0.0, backwards=0,
                                repeated=0, recorded_twice=0, nan_sample=False,
                                extra_topic=False, shuffle=False)),
}


@pytest.fixture(scope="module")
def kinematics():
    return ArmKinematics(null_space_gain=0.2, velocity_limit=2.0)


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def session(request, tmp_path_factory, kinematics):
    seed, cfg = VARIANTS[request.param]
    bags, truth = write_session(tmp_path_factory.mktemp("session"), seed, cfg, kinematics)
    demos, report = extract_demonstrations_with_report(bags, kinematics=kinematics)
    return seed, cfg, bags, truth, demos, report


def _overlap(a, b):
    return max(0.0, min(a[1], b[1]) - max(a[0], b[0]))


def test_exactly_the_generated_demonstrations(session):
    _, _, bags, truth, demos, report = session
    expected = [(str(bag), window, arc) for bag, t in zip(bags, truth)
                for window, arc in zip(t.demos, t.demo_arcs)]
    assert len(demos) == len(expected), report_lines(report)
    for info, (bag, window, arc) in zip(report.demonstrations, expected):
        assert info.bag == bag
        found = (info.start, info.start + info.duration)
        # inside the generated movement (the slow ends are trimmed as rest) and most of it
        assert window[0] - 0.1 <= found[0] and found[1] <= window[1] + 0.1, (found, window)
        assert _overlap(found, window) >= 0.75 * (window[1] - window[0])
        assert info.arc_length == pytest.approx(arc, rel=0.05)
    # they share the target: the learner's end-spread check passes
    assert report.end_spread < 0.01


def test_every_return_motion_and_aborted_attempt_is_reported_once(session):
    _, _, bags, truth, _, report = session
    moves = sorted([(str(bag), w, "a return motion") for bag, t in zip(bags, truth)
                    for w in t.returns]
                   + [(str(bag), w, "an aborted attempt") for bag, t in zip(bags, truth)
                      for w in t.aborted], key=lambda m: (bags.index(type(bags[0])(m[0])), m[1]))
    assert len(report.dropped) == len(moves), report_lines(report)
    for drop, (bag, window, what) in zip(report.dropped, moves):
        assert drop.bag == bag and what in drop.reason
        assert _overlap((drop.start, drop.stop), window) >= 0.5 * (window[1] - window[0])
        assert float(drop.reason.split()[1]) > 0.05  # "ends 0.2 m from the target"
    assert report.too_short == 0


def test_pauses_are_joined_and_counted(session):
    _, cfg, _, truth, demos, report = session
    pauses = sum(t.pauses for t in truth)
    assert report.joined_pauses == sum(d.pauses for d in report.demonstrations)
    assert 1 <= report.joined_pauses <= pauses + len(demos)
    if cfg.pause[0] >= 0.8:  # long pauses creep slower than rest_speed: each one is a stop
        assert report.joined_pauses >= pauses


def test_velocities_follow_the_hand_not_the_stamp_noise(session):
    _, cfg, _, truth, demos, report = session
    peaks = [peak for t in truth for peak in t.demo_peaks]
    for demo, peak in zip(demos, peaks):
        # the hand's own peak speed (the smoothing takes a little off), no stamp-noise spikes
        assert np.linalg.norm(demo.velocities, axis=1).max() == pytest.approx(peak, rel=0.05)
        np.testing.assert_allclose(np.diff(demo.times), 1.0 / cfg.rate, rtol=0.01)
    fitted = [s.time_base.fitted for s in report.streams]
    assert all(fitted) == (cfg.stamp_jitter > 0)
    assert any("time base" in line for line in report_lines(report))


def test_time_base_fit_recovers_the_sample_clock():
    rng = np.random.default_rng(0)
    true = np.arange(4000) / 200.0
    stamps = np.ceil(true / 0.05) * 0.05 + np.abs(rng.normal(0, 0.03, true.size))
    stamps[[500, 1500]] = stamps[[499, 1499]] - 0.02
    stamps[2000:2003] = stamps[1999]
    times, info = time_base(stamps)
    assert info.fitted and info.backwards >= 2 and info.repeated >= 3
    assert np.all(np.diff(times) > 0)
    offset = np.median(times - true)
    assert np.max(np.abs(times - true - offset)) < 0.004
    clean = true + rng.normal(0, 1e-4, true.size)
    same, info = time_base(clean)
    assert not info.fitted and np.array_equal(same, clean)
    assert "used as they are" in info.describe()


def test_report_lines_and_figure(tmp_path, session):
    _, _, _, _, demos, report = session
    lines = report_lines(report)
    assert sum(line.startswith("demonstration ") for line in lines) == len(demos)
    assert sum(line.startswith("dropped: ") for line in lines) == len(report.dropped)
    assert any("target" in line for line in lines)

    class Sink:
        def velocity(self, X):
            return -(np.atleast_2d(X) - report.target)

    out = plot_segmentation(report, tmp_path / "seg.png", model=Sink(), demos=demos)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


A, B, C = np.array([0.3, 0.2, 0.1]), np.array([0.0, 0.0, 0.0]), np.array([0.1, -0.2, 0.05])


def test_no_common_target_names_the_end_points(tmp_path):
    moves = [smooth_move(A, B, 150), smooth_move(B, C, 150)]
    # each bag one movement, and the two end at rest at different points
    write_joint_bag(tmp_path / "wander", [moves[0]], names=("jx", "jy", "jz"), rest=150)
    write_joint_bag(tmp_path / "wander2", [moves[1]], names=("jx", "jy", "jz"), rest=150)
    with pytest.raises(ValueError, match=r"no movement ends at a common target: the 2 movements "
                                         r"that end at rest end at \(0\.000, 0\.000, 0\.000\)"
                                         r".*\(0\.100, -0\.200, 0\.050\)"):
        extract_demonstrations_with_report([tmp_path / "wander", tmp_path / "wander2"],
                                           kinematics=ToyKinematics())


def test_one_demonstration_with_a_long_pause_in_one_bag(tmp_path):
    M = 0.5 * (A + B) + [0.0, 0.0, 0.05]
    path = np.vstack([smooth_move(A, M, 150), np.repeat(M[None], 120, 0), smooth_move(M, B, 150)])
    write_joint_bag(tmp_path / "bag", [path], names=("jx", "jy", "jz"), rest=150)
    demos, report = extract_demonstrations_with_report(tmp_path / "bag",
                                                       kinematics=ToyKinematics(), align=False)
    assert len(demos) == 1 and report.joined_pauses == 1 and report.dropped == []
    np.testing.assert_allclose(demos[0].positions[[0, -1]], [A, B], atol=1e-3)


def test_only_rests(tmp_path):
    write_joint_bag(tmp_path / "bag", [np.repeat(A[None], 300, 0)], names=("jx", "jy", "jz"))
    with pytest.raises(ValueError, match=r"the hand only rests \(speed below rest_speed=0\.01"):
        extract_demonstrations_with_report(tmp_path / "bag", kinematics=ToyKinematics())


def test_a_marker_that_never_closes(tmp_path):
    path = np.vstack([np.repeat(A[None], 50, 0), smooth_move(A, B, 150),
                      np.repeat(B[None], 50, 0)])
    with BagWriter(tmp_path / "bag") as bag:
        bag.add_topic("/demonstration", "std_msgs/msg/String")
        for k, p in enumerate(path):
            ns = T0_NS + k * 10_000_000
            if k == 40:
                bag.write("/demonstration", String(data="start"), ns)
            bag.write("/joint_states", joint_state(("jx", "jy", "jz"), p, ns), ns)
    with pytest.raises(ValueError, match=r"never closed by 'stop'"):
        extract_demonstrations_with_report(tmp_path / "bag", kinematics=ToyKinematics())


def test_markers_still_decide(tmp_path):
    moves = [smooth_move(A, B, 150), smooth_move(B, C, 150)]  # the second ends elsewhere
    write_joint_bag(tmp_path / "bag", moves, names=("jx", "jy", "jz"), markers=True)
    demos, report = extract_demonstrations_with_report(tmp_path / "bag",
                                                       kinematics=ToyKinematics(), align=False)
    assert len(demos) == 2 and report.dropped == []
    np.testing.assert_allclose(demos[1].positions[-1], C, atol=1e-3)
