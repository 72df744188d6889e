"""Controller node in-process: parameters, model hot-reload, every output topic, no early
commands."""
import json
import os
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from stable_ds_ros.learning import LearnerConfig, StableDS
from stable_ds_ros.nodes.controller import ControllerNode
from stable_ds_ros.nodes.sim_arm import SimArmNode

from support.reaching import TARGET, TARGET_POSTURE
from support.rostools import in_process_ros

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.timeout(60)


@pytest.fixture()
def ros():
    with in_process_ros() as ros:
        yield ros


def _controller(context, model_path="", autostart=True, **overrides):
    # The models of these tests are small L_q fits that are not proven stable (refuted by the
    # certificate): the node is told to use them anyway unless a test says otherwise.
    overrides.setdefault("allow_uncertified", True)
    params = [Parameter("model_path", value=str(model_path)),
              Parameter("autostart", value=autostart),
              Parameter("rest_positions", value=[float(v) for v in TARGET_POSTURE])]
    params += [Parameter(k, value=v) for k, v in overrides.items()]
    return ControllerNode(context=context, parameter_overrides=params)


def _settled(node, spin_until, timeout=30.0):
    """Spin until every model asked of ``node`` has been taken or refused (the worker's check
    and the loop's swap)."""
    return spin_until(lambda: node.handoff.idle, timeout)


def _sim(context):
    return SimArmNode(context=context, parameter_overrides=[
        Parameter("initial_positions", value=[float(v) for v in TARGET_POSTURE])])


class Recorder:
    def __init__(self, node, topics):
        self.msgs = {name: [] for name, _ in topics}
        for name, kind in topics:
            node.create_subscription(kind, name, self.msgs[name].append, 20)


def test_parameters_are_described_with_ranges(ros, model_files):
    context, add, _ = ros
    node = add(_controller(context, model_files["a"][0]))
    for name in node._parameters:
        if name == "use_sim_time":
            continue
        assert node.describe_parameter(name).description, f"{name} has no description"
    rate, speed, path = node.describe_parameters(["rate", "max_speed", "model_path"])
    assert rate.read_only and rate.floating_point_range[0].to_value == 1000.0
    assert not speed.read_only and speed.floating_point_range[0].from_value > 0
    assert not path.read_only


def test_parameter_changes_are_validated(ros, model_files):
    context, add, spin_until = ros
    node = add(_controller(context, model_files["a"][0]))
    assert _settled(node, spin_until) and node.controller is not None
    assert not node.set_parameters([Parameter("rate", value=50.0)])[0].successful
    assert not node.set_parameters([Parameter("max_speed", value=50.0)])[0].successful
    assert not node.set_parameters([Parameter("state_timeout", value=-1.0)])[0].successful
    assert node.controller.config.max_speed == 0.15
    assert node.set_parameters([Parameter("max_speed", value=0.05)])[0].successful
    assert node.controller.config.max_speed == 0.05
    assert node.set_parameters([Parameter("joint_velocity_limit", value=0.3)])[0].successful
    np.testing.assert_allclose(node.kinematics.velocity_limit, 0.3)


def test_model_path_hot_reload_refuses_bad_files(ros, model_files, tmp_path):
    context, add, spin_until = ros
    (path_a, target_a), (path_b, target_b) = model_files["a"], model_files["b"]
    node = add(_controller(context, path_a))
    assert _settled(node, spin_until)
    np.testing.assert_allclose(node.controller.target, target_a)
    assert node.set_parameters([Parameter("model_path", value=str(path_b))])[0].successful
    assert _settled(node, spin_until)
    np.testing.assert_allclose(node.controller.target, target_b)
    running = node.controller.model
    fifo = tmp_path / "fifo.npz"
    os.mkfifo(fifo)  # nobody writes: reading it would block forever
    big = tmp_path / "big.npz"
    big.write_bytes(b"PK\x03\x04" + bytes(4096))
    node.set_parameters([Parameter("max_model_bytes", value=2048)])
    # Refused by the set itself, with what the file is: nothing is read of any of them.
    for bad, reason in ((model_files["corrupt"][0], "not a model"),
                        (path_a.with_name("missing.npz"), "does not exist"),
                        ("", "non-empty path"), ("/dev/zero", "character device"),
                        (tmp_path, "a directory"), (fifo, "a FIFO"),
                        (big, "larger than max_model_bytes (2048)")):
        result = node.set_parameters([Parameter("model_path", value=str(bad))])[0]
        assert not result.successful and reason in result.reason, (bad, result.reason)
        assert node.controller.model is running and node.model_refused == result.reason
    assert node.counters["models_refused"] == 7
    # A model file of another format version passes the set's checks; the worker names both.
    arrays = dict(np.load(path_a))
    meta = json.loads(str(arrays["__meta__"]))
    meta["format_version"] = 2
    arrays["__meta__"] = np.array(json.dumps(meta))
    other = tmp_path / "v2.npz"
    np.savez(other, **arrays)
    node.set_parameters([Parameter("max_model_bytes", value=1 << 20)])
    assert node.set_parameters([Parameter("model_path", value=str(other))])[0].successful
    assert _settled(node, spin_until)
    assert f"model_path {str(other)!r} refused" in node.model_refused
    assert "model format version 2; this stable_ds_ros reads version 1" in node.model_refused
    assert node.counters["models_refused"] == 8 and node.controller.model is running
    assert node.get_parameter("model_path").value == str(path_b)
    assert node.model_path == str(path_b)


def test_all_outputs_are_published(ros, model_files):
    context, add, spin_until = ros
    ctrl = add(_controller(context, model_files["a"][0], trajectory_topic="/jtc/joint_trajectory",
                           marker_rate=20.0))
    add(_sim(context))
    probe = add(rclpy.create_node("probe", context=context))
    rec = Recorder(probe, [
        ("/stable_ds_controller/joint_command", JointState),
        ("/forward_position_controller/commands", Float64MultiArray),
        ("/jtc/joint_trajectory", JointTrajectory),
        ("/stable_ds_controller/velocity_command", TwistStamped),
        ("/stable_ds_controller/markers", MarkerArray),
        ("/stable_ds_controller/status", String),
    ])
    assert _settled(ctrl, spin_until)
    assert spin_until(lambda: all(len(m) >= 2 for m in rec.msgs.values()), 10.0), \
        {k: len(v) for k, v in rec.msgs.items()}
    joints = list(ctrl.kinematics.joints)
    cmd = rec.msgs["/stable_ds_controller/joint_command"][-1]
    assert list(cmd.name) == joints and len(cmd.position) == len(cmd.velocity) == len(joints)
    fwd = rec.msgs["/forward_position_controller/commands"][-1]
    assert len(fwd.data) == len(joints)
    traj = rec.msgs["/jtc/joint_trajectory"][-1]
    assert list(traj.joint_names) == joints and len(traj.points) == 1
    assert traj.points[0].time_from_start.nanosec == 50_000_000
    markers = rec.msgs["/stable_ds_controller/markers"][-1].markers
    # goal, hand, path, learned x*, Omega
    assert [m.id for m in markers] == [0, 1, 2, 3, 4]
    assert markers[0].pose.position.x == pytest.approx(TARGET[0])
    assert len(markers[2].points) >= 1 and markers[2].header.frame_id == "root_link"
    region = ctrl.controller.model.region
    assert markers[4].scale.x == pytest.approx(region[1, 0] - region[0, 0])
    assert markers[4].pose.position.y == pytest.approx(region[:, 1].mean())
    status = json.loads(rec.msgs["/stable_ds_controller/status"][-1].data)
    assert {"state", "position", "distance", "lyapunov", "manipulability", "goal",
            "learned_target", "region", "goal_refused"} <= set(status)
    assert status["state"] in ("MOVING", "CONVERGED") and status["lyapunov"] is not None
    assert status["goal"] == pytest.approx(list(ctrl.controller.learned.target), abs=1e-12)
    assert status["region"] in ("INSIDE_CERTIFIED", "INSIDE_OMEGA")


def test_no_command_without_state_or_model(ros, model_files):
    context, add, spin_until = ros
    probe = add(rclpy.create_node("probe", context=context))
    rec = Recorder(probe, [("/stable_ds_controller/joint_command", JointState),
                           ("/stable_ds_controller/status", String)])
    ctrl = add(_controller(context, ""))
    states = lambda: [json.loads(m.data)["state"] for m in rec.msgs["/stable_ds_controller/status"]]  # noqa: E731
    assert spin_until(lambda: "NO_MODEL" in states())
    result = ctrl.set_parameters([Parameter("model_path", value=str(model_files["a"][0]))])[0]
    assert result.successful
    assert spin_until(lambda: "WAITING_FOR_STATE" in states(), 30.0)
    assert "LOADING" in states()  # while the worker checked it, said so
    assert not rec.msgs["/stable_ds_controller/joint_command"]
    add(_sim(context))
    assert spin_until(lambda: len(rec.msgs["/stable_ds_controller/joint_command"]) > 0)


def test_status_reports_the_models_certificate(ros, model_files, tmp_path):
    from stable_ds_ros.learning import learn

    from support.reaching import reaching_demos

    context, add, spin_until = ros
    # A plain fit without certificate: the node proves it on loading, finds it is not proven,
    # and uses it only because allow_uncertified is set (by _controller).
    plain = learn(reaching_demos(TARGET), candidate="quadratic",
                  config=LearnerConfig(n_hidden=30, n_candidates=5000), seed=1)
    node = add(_controller(context, plain.save(tmp_path / "plain.npz")))
    assert _settled(node, spin_until)
    assert node.model_certificate["stored_status"] is None  # that file carries none
    assert node.model_certificate["verified"] and not node.model_certificate["proven"]
    assert node.model_certificate["result"].startswith("UNCERTIFIED (allowed)")
    # The shared models went through certify_and_repair: stored and re-verified proofs agree.
    stored = StableDS.load(model_files["a"][0]).report.certificate
    assert node.set_parameters([Parameter("model_path", value=str(model_files["a"][0]))])[0] \
        .successful
    assert _settled(node, spin_until)
    assert node.model_certificate["stored_status"] == stored.status == "proven"
    assert node.model_certificate["certified_fraction"] == stored.certified_fraction
    assert node.model_certificate["proven"] and node.model_certificate["status"] == "proven"


@pytest.fixture(scope="module")
def proven_files(tmp_path_factory):
    """A proven iCub model (L_q, eps_RR = 1e-5, certified) and the same file with
    ``ds_readout`` negated and saved again: the field runs away from x*, the file still says
    proven."""
    from stable_ds_ros.demos import extract_demonstrations
    from stable_ds_ros.learning.modelfile import load_model_file, save_model_file
    from stable_ds_ros.learning.repair import certify_and_repair

    demos = extract_demonstrations(ROOT / "bags" / "icub_kinesthetic")
    # The learner's path: learn, certify, repair while refuted.
    model, cert = certify_and_repair(demos, candidate="quadratic",
                                     config=LearnerConfig(ridge=1e-5), seed=0, max_seconds=30.0)
    assert cert.proven, cert.summary()
    folder = tmp_path_factory.mktemp("proven")
    good = model.save(folder / "good.npz")
    arrays, meta = load_model_file(good)
    arrays["ds_readout"] = -arrays["ds_readout"]
    kind = meta.pop("kind")
    for key in ("format", "format_version", "shapes"):
        meta.pop(key)
    altered = save_model_file(folder / "altered.npz", kind, arrays, meta)
    return good, altered


class _Log:
    """Stands in for the node's logger and keeps every message."""

    def __init__(self):
        self.lines = []

    def __getattr__(self, level):
        return lambda msg, *a, **k: self.lines.append((level, str(msg)))


def test_an_altered_model_file_is_refused_with_the_reason_logged(ros, proven_files,
                                                                 monkeypatch):
    context, add, spin_until = ros
    good, altered = proven_files
    node = add(_controller(context, good, allow_uncertified=False))
    assert _settled(node, spin_until) and node.controller is not None
    assert node.model_certificate["proven"] and node.model_certificate["verified"]
    assert node.model_certificate["stored_status"] == "proven"
    assert "witness checked" in node.model_certificate["result"]  # its proof, no search
    log = _Log()
    monkeypatch.setattr(node, "get_logger", lambda: log)
    running = node.controller.model
    with pytest.warns(UserWarning, match="differs from the one proven: ds_readout"):
        # The file passes the set's cheap checks; the worker's proof refuses it afterwards.
        assert node.set_parameters([Parameter("model_path", value=str(altered))])[0].successful
        assert _settled(node, spin_until)
    assert "not proven stable" in node.model_refused and "mismatch" in node.model_refused
    assert any(level == "error" and "not proven stable" in line and str(altered) in line
               for level, line in log.lines), log.lines
    assert node.controller.model is running and node.model_path == str(good)
    assert node.get_parameter("model_path").value == str(good)  # it names what runs


def test_an_altered_model_file_at_start_leaves_the_node_without_a_model(ros, proven_files):
    context, add, spin_until = ros
    _, altered = proven_files
    with pytest.warns(UserWarning, match="ds_readout"):
        node = add(_controller(context, altered, allow_uncertified=False))
        assert _settled(node, spin_until)
    assert node.controller is None and node.model_certificate is None
    assert "not proven stable" in node.model_refused and node.counters["models_refused"] == 1
    # Without re-verification the stored certificate decides: marked mismatch on loading.
    with pytest.warns(UserWarning):
        node = add(_controller(context, altered, allow_uncertified=False,
                               verify_certificate=False))
        assert _settled(node, spin_until)
    assert node.controller is None and "not proven stable" in node.model_refused


def test_a_model_far_from_the_goal_is_taken_only_while_disabled(ros, model_files):
    from std_srvs.srv import SetBool

    context, add, spin_until = ros
    (path_a, _), (path_b, target_b) = model_files["a"], model_files["b"]  # x* 1 cm apart
    node = add(_controller(context, path_a, autostart=True, max_model_shift=0.005))
    assert not node.enabled  # autostart: enabled only once its model is accepted
    assert _settled(node, spin_until) and node.enabled and node.model_path == str(path_a)
    assert node.set_parameters([Parameter("model_path", value=str(path_b))])[0].successful
    assert _settled(node, spin_until)
    assert "max_model_shift is 0.005 m while enabled" in node.model_refused
    assert node.model_path == node.get_parameter("model_path").value == str(path_a)
    assert node._srv_enable(SetBool.Request(data=False), SetBool.Response()).success
    loaded = node.counters["models_loaded"]
    # Two in a row: the second supersedes the first while it is checked.
    for path in (path_a, path_b):
        assert node.set_parameters([Parameter("model_path", value=str(path))])[0].successful
    assert _settled(node, spin_until)
    assert node.model_path == str(path_b) and node.counters["models_loaded"] == loaded + 1
    assert not node.enabled and node.model_refused == ""
    np.testing.assert_allclose(node.controller.target, target_b)
