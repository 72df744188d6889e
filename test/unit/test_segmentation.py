"""Continuous teaching sessions: the demonstrations found are the ones generated (whole, also
when they first go away from the target to a via point), and every decision is reported; the
time base survives publish-time stamps; bad sessions are errors."""
from dataclasses import replace

import numpy as np
import pytest
from std_msgs.msg import String

from stable_ds_ros.bags import BagWriter
from stable_ds_ros.demos import extract_demonstrations_with_report, plot_segmentation, report_lines
from stable_ds_ros.demos.session_teaching import SessionConfig
from stable_ds_ros.demos.timebase import time_base
from stable_ds_ros.robot.kinematics import ArmKinematics

from support.bagtools import T0_NS, ToyKinematics, joint_state, smooth_move, write_joint_bag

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
#: Via points off the tower path (the arm reaches them on the smaller path), rests of 1-3 s,
#: return motions past the via point; the angle from the direction away from the target.
VIA = replace(BASE, path_scale=0.7, via_distance=(0.04, 0.07), rest=(1.0, 3.0), return_via=True)
VARIANTS |= {
    "via away from the target, 0.5 s pauses, 2+1": (
        21, replace(VIA, split=(2, 1), via_angle=(0.0, 60.0), pause=(0.4, 0.6))),
    "via behind the start, 2+1": (22, replace(VIA, split=(2, 1), via_angle=(0.0, 30.0))),
    "via sideways, four demos": (23, replace(VIA, n_demos=4, via_angle=(80.0, 100.0))),
    "via toward the target, short pauses": (
        24, replace(VIA, via_angle=(150.0, 180.0), pause=(0.2, 0.4))),
    "via anywhere, 150 Hz, 3+2": (
        25, replace(VIA, n_demos=5, split=(3, 2), via_angle=(0.0, 180.0), rate=150.0)),
    "via anywhere, long pauses, an aborted attempt": (
        26, replace(VIA, n_demos=4, split=(2, 2), via_angle=(0.0, 180.0), aborted=(2,),
                    pause=(0.7, 1.0))),
}


@pytest.fixture(scope="module")
def kinematics():
    return ArmKinematics(null_space_gain=0.2, velocity_limit=2.0)


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def session(request, teaching_session, kinematics):
    seed, cfg = VARIANTS[request.param]
    bags, truth = teaching_session(seed, cfg)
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
    ends = [e for t in truth for e in t.demo_ends]
    for demo, (start, end) in zip(demos, ends):  # whole: from its start (end before alignment)
        assert np.linalg.norm(demo.positions[0] - start) < 0.005
        assert np.linalg.norm(demo.positions[-1] - end) < 0.01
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
    _, cfg, bags, truth, demos, report = session
    pauses = sum(t.pauses for t in truth)
    assert report.joined_pauses == sum(d.pauses for d in report.demonstrations)
    assert 1 <= report.joined_pauses <= pauses + len(demos)
    if cfg.pause[0] >= 0.8:  # long pauses creep slower than rest_speed: each one is a stop
        assert report.joined_pauses >= pauses
    for info in report.demonstrations:
        assert len(info.pause_times) == info.pauses
        for time, duration in info.pause_times:  # inside its demonstration
            assert info.start < time and time + duration < info.start + info.duration
    for bag, t in zip(bags, truth):  # a true pause of 0.5 s or more is a stop: joined there
        joined = [p for d in report.demonstrations if d.bag == str(bag) for p in d.pause_times]
        for window in t.pause_windows:
            if window[1] - window[0] >= 0.5:
                assert any(_overlap(window, (a, a + d)) > 0 for a, d in joined), (window, joined)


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


#: The variant whose figure also draws a field panel (streamlines of a sink at x*): the
#: segmentation panels differ by variant, the field panel does not, and it costs most.
FIELD_PANEL = VARIANTS["via anywhere, 150 Hz, 3+2"][0]


def test_report_lines_and_figure(tmp_path, session):
    seed, _, _, _, demos, report = session
    lines = report_lines(report)
    assert sum(line.startswith("demonstration ") for line in lines) == len(demos)
    assert sum(line.startswith("dropped: ") for line in lines) == len(report.dropped)
    assert sum(line.startswith("undecided stop: ") for line in lines) == len(report.undecided)
    assert any(line.startswith("pause threshold") for line in lines)
    assert any("target" in line for line in lines)

    class Sink:
        def velocity(self, X):
            return -(np.atleast_2d(X) - report.target)

    field = seed == FIELD_PANEL
    out = plot_segmentation(report, tmp_path / "seg.png", model=Sink() if field else None,
                            demos=demos)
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


def _toy_session(path, parts, rate=100.0):
    """A toy-arm bag from ``parts``: ``(point, seconds)`` holds there, ``(point,)`` moves there
    (1.5 s, minimum jerk); returns the times [s] at which each part begins."""
    rows, begins = [np.asarray(parts[0][0], dtype=float)[None]], []
    for part in parts:
        begins.append(sum(len(r) for r in rows) / rate)
        here = rows[-1][-1]
        if len(part) == 2:
            rows.append(np.repeat(here[None], int(round(part[1] * rate)), axis=0))
        else:
            rows.append(smooth_move(here, part[0], int(1.5 * rate))[1:])
    write_joint_bag(path, [np.vstack(rows)], rate=rate, names=("jx", "jy", "jz"), rest=0)
    return begins


# A behind the start S (away from the target X), a second start S2, the via point V2 sideways.
S, X, S2 = np.array([0.0, 0.2, 0.0]), np.array([0.0, 0.0, 0.0]), np.array([0.05, 0.2, 0.0])
V, V2 = np.array([0.0, 0.3, 0.05]), np.array([0.1, 0.2, 0.05])


@pytest.mark.parametrize("pause", [0.3, 0.6])
def test_a_via_point_away_from_the_target_stays_in_its_demonstration(tmp_path, pause):
    begins = _toy_session(tmp_path / "bag", [(S, 2.0), (V,), (V, pause), (X,), (X, 2.0), (S2,),
                                             (S2, 2.0), (V2,), (V2, pause), (X,), (X, 2.0)])
    demos, report = extract_demonstrations_with_report(tmp_path / "bag",
                                                       kinematics=ToyKinematics(), align=False)
    assert len(demos) == 2, report_lines(report)
    for demo, info, start, via_at in zip(demos, report.demonstrations, (S, S2), (2, 8)):
        np.testing.assert_allclose(demo.positions[[0, -1]], [start, X], atol=2e-3)
        via = V if start is S else V2
        whole = np.linalg.norm(via - start) + np.linalg.norm(X - via)
        assert info.arc_length == pytest.approx(whole, rel=0.03)
        ((time, duration),) = info.pause_times  # the via point's pause, where it was
        assert _overlap((time, time + duration), (begins[via_at], begins[via_at] + pause)) > 0
    ((drop),) = report.dropped
    assert "a return motion" in drop.reason and drop.start == pytest.approx(begins[5], abs=0.1)
    assert report.undecided == []
    lines = report_lines(report)
    assert any(f"1 pauses joined: at {report.demonstrations[0].pause_times[0][0]:.2f} s for "
               in line for line in lines)


def test_a_stop_as_long_as_the_rests_is_undecided_and_max_pause_decides(tmp_path):
    # the pause at V (1.6 s) is as long as the rests (1.6-2 s): the start rule takes it as a
    # pause (the movement before it began where the bag begins) and the report says so
    _toy_session(tmp_path / "bag", [(S, 1.6), (V,), (V, 1.6), (X,), (X, 2.0), (S2,), (S2, 1.8),
                                    (X,), (X, 1.6)])
    demos, report = extract_demonstrations_with_report(tmp_path / "bag",
                                                       kinematics=ToyKinematics(), align=False)
    assert len(demos) == 2 and report.demonstrations[0].pauses == 1
    np.testing.assert_allclose(demos[0].positions[0], S, atol=2e-3)
    (undecided,) = report.undecided
    assert undecided.taken == "pause" and undecided.duration > undecided.threshold
    line = next(ln for ln in report_lines(report) if ln.startswith("undecided stop: "))
    assert "taken as a pause: the demonstration from" in line
    assert "the other reading: a rest at a start" in line
    out = plot_segmentation(report, tmp_path / "seg.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # max_pause over the stop: a clear pause, nothing undecided
    _, given = extract_demonstrations_with_report(tmp_path / "bag", kinematics=ToyKinematics(),
                                                  align=False, max_pause=3.0)
    assert given.undecided == [] and given.joined_pauses == 1
    assert any("pause threshold 3.00 s (max_pause given)" in n for n in given.notes)
    with pytest.raises(ValueError, match=r"max_pause must be a positive number .* got -1"):
        extract_demonstrations_with_report(tmp_path / "bag", kinematics=ToyKinematics(),
                                           max_pause=-1)


def test_a_long_stop_after_a_movement_from_elsewhere_is_a_rest(tmp_path):
    # an attempt given up at A (rest 2 s), the move on to a new start S2 (rest 2 s) and the
    # demonstration from there: the move to the new start began where no return brought the
    # hand, so the rest at S2 is no pause, as long as it is
    A = np.array([0.0, 0.1, 0.05])
    _toy_session(tmp_path / "bag", [(X, 2.0), (S,), (S, 2.0), (A,), (A, 2.0), (S2,), (S2, 2.0),
                                    (V2,), (V2, 0.4), (X,), (X, 2.0)])
    demos, report = extract_demonstrations_with_report(
        tmp_path / "bag", kinematics=ToyKinematics(), align=False, target=X)  # one arrival
    assert len(demos) == 1, report_lines(report)
    np.testing.assert_allclose(demos[0].positions[[0, -1]], [S2, X], atol=2e-3)
    reasons = [d.reason for d in report.dropped]
    assert len(reasons) == 3 and "a return motion" in reasons[0]
    assert all("an aborted attempt or a move to a new start" in r for r in reasons[1:])
