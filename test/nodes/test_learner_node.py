"""Learner node in-process: described parameters, refused changes, recording by services and
markers, /diagnostics, relative names in a namespace; config/learner.yaml against the declared
defaults."""
import json
from pathlib import Path

import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from stable_ds_ros.learn_params import DEFAULTS, PARAMS
from stable_ds_ros.nodes.learner import NODE_NAME, LearnerNode

from support.rostools import in_process_ros

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.timeout(60)


@pytest.fixture()
def ros(tmp_path):
    with in_process_ros() as (context, add, spin_until):
        learner = add(LearnerNode(context=context, parameter_overrides=[
            Parameter("record_dir", value=str(tmp_path / "rec")),
            Parameter("controller_node", value=""),
            Parameter("topic", value="/learner_test/joint_states"),
            Parameter("marker_topic", value="/learner_test/demonstration")]))
        probe = add(rclpy.create_node("learner_probe", context=context))

        def call(name):
            client = probe.create_client(Trigger, f"/{NODE_NAME}/{name}")
            assert spin_until(client.service_is_ready)
            future = client.call_async(Trigger.Request())
            assert spin_until(future.done)
            return future.result()

        yield learner, probe, spin_until, call


def test_every_parameter_is_described_with_ranges(ros):
    learner, *_ = ros
    for name in DEFAULTS:
        descriptor = learner.describe_parameter(name)
        assert descriptor.description == PARAMS[name].description, name
        assert descriptor.read_only == PARAMS[name].read_only, name
        if descriptor.type == ParameterType.PARAMETER_DOUBLE:
            (declared,) = descriptor.floating_point_range
            assert (declared.from_value, declared.to_value) == PARAMS[name].range, name
        if descriptor.type == ParameterType.PARAMETER_INTEGER:
            (declared,) = descriptor.integer_range
            assert (declared.from_value, declared.to_value) == PARAMS[name].range, name
    assert learner.describe_parameter("topic").read_only
    assert not learner.describe_parameter("candidate").read_only


@pytest.mark.parametrize("name, value, reason", [
    ("candidate", "cubic", "candidate must be one of"),
    ("out", "model.pkl", "must end with .npz"),
    ("n_hidden", 0, ""),
    ("satisfaction", 1.0, "satisfaction must be in (0, 1)"),
    ("ridge", 0.0, "ridge must be > 0"),
    ("n_candidates", 0, ""),
    ("topic", "/other", ""),
])
def test_bad_changes_are_refused(ros, name, value, reason):
    learner, *_ = ros
    before = learner.get_parameter(name).value
    result = learner.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert reason in result.reason
    assert learner.get_parameter(name).value == before


def test_good_change_is_taken(ros):
    learner, *_ = ros
    assert learner.set_parameters([Parameter("candidate", value="matrix")])[0].successful
    assert learner._values["candidate"] == "matrix"


def test_recording_by_services_and_markers(ros):
    learner, probe, spin_until, call = ros
    statuses = []
    probe.create_subscription(String, f"/{NODE_NAME}/status",
                              lambda m: statuses.append(json.loads(m.data)), 10)
    states = probe.create_publisher(JointState, "/learner_test/joint_states", 10)
    markers = probe.create_publisher(String, "/learner_test/demonstration", 10)
    assert not call("stop_recording").success
    learn = call("learn")
    assert not learn.success and "no demonstrations" in learn.message
    # A service-started demonstration without samples is dropped, not kept.
    assert call("start_recording").success
    assert not call("start_recording").success  # already recording
    assert not call("stop_recording").success   # nothing arrived
    # A marker-started one with samples is kept.
    assert spin_until(lambda: markers.get_subscription_count() and states.get_subscription_count())
    markers.publish(String(data="start"))
    assert spin_until(lambda: learner.state == "RECORDING")
    msg = JointState(name=["r_elbow"], position=[0.5])
    for _ in range(5):
        states.publish(msg)
    assert spin_until(lambda: learner._current and len(learner._current["samples"]) == 5)
    markers.publish(String(data="bogus"))
    markers.publish(String(data="stop"))
    assert spin_until(lambda: statuses and statuses[-1]["demonstrations"] == 1), statuses[-1:]
    assert statuses[-1]["state"] == "IDLE"
    cleared = call("clear")
    assert cleared.success and "cleared 1" in cleared.message


def test_config_yaml_keys_are_declared_with_the_yaml_values_as_defaults():
    """Every key of config/learner.yaml is a parameter LearnerNode() declares, with that default."""
    params = yaml.safe_load((ROOT / "config" / "learner.yaml").read_text())
    params = params[f"/**/{NODE_NAME}"]["ros__parameters"]
    with in_process_ros() as (context, add, _):
        learner = add(LearnerNode(context=context))
        declared = {name: learner.get_parameter(name).value for name in params
                    if learner.has_parameter(name)}
    assert sorted(set(params) - set(declared)) == []
    for name, value in params.items():
        assert declared[name] == value and type(declared[name]) is type(value), name


def _statuses(probe, name):
    got = []
    probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got.extend(
        {"level": s.level[0] if isinstance(s.level, bytes) else int(s.level),
         "message": s.message, **{kv.key: kv.value for kv in s.values}}
        for s in m.status if s.name == name), 10)
    return got


def test_diagnostics_follow_the_state(ros):
    learner, probe, spin_until, call = ros
    got = _statuses(probe, f"/{NODE_NAME}")
    assert spin_until(lambda: got)
    first = got[-1]
    assert first["level"] == 0 and first["state"] == "IDLE" and first["learn_count"] == "0"
    assert first["model_path"] == "" and first["last_error"] == ""
    assert first["topic"] == "/learner_test/joint_states"
    assert {"samples_received", "markers_received", "models_written", "learn_failures",
            "demonstrations"} <= set(first)
    assert call("start_recording").success
    assert spin_until(lambda: got[-1]["state"] == "RECORDING")
    # A learning job that fails (a bag that does not exist) turns the level to ERROR.
    assert call("stop_recording").success is False
    learner._start_learning(lambda: ["/nonexistent/bag"], "learning from a missing bag",
                            recorded=False)
    assert spin_until(lambda: got[-1]["state"] == "ERROR", timeout=30.0), got[-1]
    last = got[-1]
    assert last["level"] == 2 and "no such bag" in last["last_error"]
    assert last["learn_count"] == "1" and last["learn_failures"] == "1"


def test_relative_names_resolve_in_the_namespace(tmp_path):
    """In /r1 the defaults are /r1/joint_states, /r1/demonstration, /r1/stable_ds_learner/model
    and the controller /r1/stable_ds_controller; the status is named /r1/stable_ds_learner."""
    with in_process_ros() as (context, add, spin_until):
        learner = add(LearnerNode(context=context, namespace="/r1", parameter_overrides=[
            Parameter("record_dir", value=str(tmp_path / "rec"))]))
        probe = add(rclpy.create_node("learner_ns_probe", context=context))
        assert learner._sample_sub.topic_name == "/r1/joint_states"
        assert learner._marker_sub.topic_name == "/r1/demonstration"
        assert learner.pub_model.topic_name == "/r1/stable_ds_learner/model"
        got = _statuses(probe, "/r1/stable_ds_learner")
        assert spin_until(lambda: got)
        assert got[-1]["topic"] == "/r1/joint_states"
        learner._tell_controller("/tmp/none.npz")  # no controller there: only announced
        assert learner._controller._client.service_name == "/r1/stable_ds_controller/set_parameters"
        markers = probe.create_publisher(String, "/r1/demonstration", 10)
        assert spin_until(lambda: markers.get_subscription_count())
        markers.publish(String(data="start"))
        assert spin_until(lambda: learner.state == "RECORDING")
