"""Controller node in-process: ~/goal accepted and refused, goal and region in status and
diagnostics, max_goal_shift at run time, a model reload resetting the goal."""
import json
import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from std_msgs.msg import String

from stable_ds_ros.nodes.controller import ControllerNode
from stable_ds_ros.nodes.sim_arm import SimArmNode

from support.reaching import TARGET_POSTURE
from support.rostools import in_process_ros

pytestmark = pytest.mark.timeout(90)
NS = "/g1"
POSTURE = [float(v) for v in TARGET_POSTURE]


@pytest.fixture()
def ros():
    with in_process_ros() as (context, add, spin_until):
        yield context, add, spin_until, add(rclpy.create_node("goal_probe", context=context))


class Watch:
    """The controller's status and diagnostics; publishes goals."""

    def __init__(self, probe):
        self.status, self.diagnostics = {}, {}
        probe.create_subscription(String, f"{NS}/stable_ds_controller/status", self._on_status,
                                  50)
        probe.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.goal_pub = probe.create_publisher(PointStamped, f"{NS}/stable_ds_controller/goal",
                                               10)

    def _on_status(self, msg):
        self.status = json.loads(msg.data)

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name == f"{NS}/stable_ds_controller":
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def goal(self, point, frame=""):
        msg = PointStamped()
        msg.header.frame_id = frame
        msg.point.x, msg.point.y, msg.point.z = (float(c) for c in point)
        self.goal_pub.publish(msg)


def _nodes(context, add, model_path):
    ctrl = add(ControllerNode(context=context, namespace=NS, parameter_overrides=[
        Parameter("model_path", value=str(model_path)), Parameter("autostart", value=True),
        # The shared test models are small fits that are not proven stable.
        Parameter("allow_uncertified", value=True), Parameter("rest_positions", value=POSTURE)]))
    sim = add(SimArmNode(context=context, namespace=NS, parameter_overrides=[
        Parameter("initial_positions", value=POSTURE)]))
    return ctrl, sim


def _hand(ctrl, sim):
    return ctrl.kinematics.forward(ctrl.kinematics.select(sim.arm.names, sim.arm.positions))


def test_goal_topic_moves_the_hand_and_shows_in_status_and_diagnostics(ros, model_files):
    context, add, spin_until, probe = ros
    watch = Watch(probe)
    ctrl, sim = _nodes(context, add, model_files["a"][0])
    learned = model_files["a"][1]
    assert spin_until(lambda: watch.status.get("state") == "CONVERGED", 30.0), watch.status
    assert watch.status["goal"] == pytest.approx(list(learned), abs=1e-12)
    assert watch.status["region"] in ("INSIDE_CERTIFIED", "INSIDE_OMEGA")
    goal = learned + np.array([0.02, -0.01, 0.02])
    assert spin_until(lambda: probe.count_subscribers(watch.goal_pub.topic_name) > 0, 5.0)
    watch.goal(goal, frame="root_link")
    assert spin_until(lambda: watch.status.get("goal") == pytest.approx(list(goal), abs=1e-12),
                      5.0), watch.status
    assert spin_until(lambda: np.linalg.norm(_hand(ctrl, sim) - goal) < 0.005
                      and watch.status.get("state") == "CONVERGED", 15.0), watch.status
    assert watch.status["learned_target"] == pytest.approx(list(learned), abs=1e-12)
    assert ctrl.counters["goals_accepted"] == 1
    assert spin_until(lambda: watch.diagnostics.get("goal") == "[" + ", ".join(
        f"{c:.6g}" for c in goal) + "]", 5.0), watch.diagnostics
    assert watch.diagnostics["region"] in ("INSIDE_CERTIFIED", "INSIDE_OMEGA")
    assert watch.diagnostics["goals_accepted"] == "1"

    # Refused: unknown frame, NaN, too far; each keeps the goal and says why.
    refusals = [((goal + 0.01), "world", "unknown frame 'world'"),
                ((math.nan, 0.0, 0.0), "", "goal must be finite"),
                ((learned + [0.0, 0.0, 0.5]), "", "max_goal_shift")]
    for k, (point, frame, reason) in enumerate(refusals, start=1):
        watch.goal(point, frame)
        assert spin_until(lambda k=k: ctrl.counters["goals_refused"] == k, 5.0)
        assert reason in ctrl.goal_refused
        assert spin_until(lambda r=reason: r in watch.status.get("goal_refused", ""), 5.0)
        assert watch.status["goal"] == pytest.approx(list(goal), abs=1e-12)
    assert spin_until(lambda: "max_goal_shift" in watch.diagnostics.get("goal_refused", ""),
                      5.0)
    assert np.linalg.norm(_hand(ctrl, sim) - goal) < 0.01

    # The learned x* restores the learned field itself.
    watch.goal(learned)
    assert spin_until(lambda: ctrl.controller.model is ctrl.controller.learned, 5.0)
    assert spin_until(lambda: np.linalg.norm(_hand(ctrl, sim) - learned) < 0.005, 15.0)
    assert watch.status.get("goal_refused") == ""


def test_max_goal_shift_changes_at_run_time_and_a_reload_resets_the_goal(ros, model_files):
    context, add, spin_until, probe = ros
    watch = Watch(probe)
    ctrl, _ = _nodes(context, add, model_files["a"][0])
    learned = model_files["a"][1]
    assert spin_until(lambda: watch.status.get("state") == "CONVERGED", 30.0)
    assert spin_until(lambda: probe.count_subscribers(watch.goal_pub.topic_name) > 0, 5.0)
    result = ctrl.set_parameters([Parameter("max_goal_shift", value=0.01)])[0]
    assert result.successful and ctrl.controller.config.max_goal_shift == 0.01
    assert not ctrl.set_parameters([Parameter("max_goal_shift", value=-1.0)])[0].successful
    watch.goal(learned + [0.0, 0.02, 0.0])
    assert spin_until(lambda: ctrl.counters["goals_refused"] == 1, 5.0)
    assert "max_goal_shift is 0.01 m" in ctrl.goal_refused
    goal = learned + [0.0, 0.008, 0.0]
    watch.goal(goal)
    assert spin_until(lambda: ctrl.counters["goals_accepted"] == 1, 5.0)
    np.testing.assert_array_equal(ctrl.controller.target, goal)
    # A new model starts at its own x* (docs/robot.md).
    assert ctrl.set_parameters([Parameter("model_path", value=str(model_files["b"][0]))])[0] \
        .successful
    assert spin_until(lambda: ctrl.model_path == str(model_files["b"][0]), 30.0)
    np.testing.assert_array_equal(ctrl.controller.target, model_files["b"][1])
    assert spin_until(lambda: watch.status.get("goal") == pytest.approx(
        list(model_files["b"][1]), abs=1e-12), 5.0), watch.status


def test_a_goal_without_a_model_is_refused(ros):
    context, add, spin_until, probe = ros
    watch = Watch(probe)
    ctrl = add(ControllerNode(context=context, namespace=NS))
    assert spin_until(lambda: probe.count_subscribers(watch.goal_pub.topic_name) > 0, 5.0)
    watch.goal([0.0, 0.0, 0.0])
    assert spin_until(lambda: ctrl.counters["goals_refused"] == 1, 5.0)
    assert "no model loaded" in ctrl.goal_refused
    assert spin_until(lambda: watch.status.get("state") == "NO_MODEL", 5.0)
    assert watch.status["goal"] is None and watch.status["region"] is None
