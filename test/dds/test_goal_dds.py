"""Moving the goal over DDS, with separate processes started from config/*.yaml.

The bundled iCub model is learned; the simulated arm and the controller run in ``/m1``; once the
enabled controller has converged, goals 3.6 cm from x* published on
``/m1/stable_ds_controller/goal`` are reached within 5 mm in at most 20 s (one keeps the hand in
the moved Omega, one starts it outside); a goal 1 m away and a NaN goal are refused and the hand
stays within 1 cm of the last accepted goal. The probe reads the hand from ``/m1/joint_states``
through its own kinematics.
"""
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from stable_ds_ros.learning import StableDS
from stable_ds_ros.robot import ArmKinematics

from support.rostools import Probe

pytestmark = pytest.mark.timeout(240)

ROOT = Path(__file__).resolve().parents[2]
NS = "/m1"
SHIFT = 0.036


@pytest.fixture(scope="module")
def model_path(icub_model_path):
    return icub_model_path


class GoalProbe(Probe):
    """Hand position from joint_states, controller status and diagnostics, goal publisher."""

    def __init__(self, log_dir):
        super().__init__("goal_bar_probe", log_dir)
        self.kin = ArmKinematics()
        self.hand = None
        self.status, self.diagnostics = {}, {}
        self.node.create_subscription(JointState, f"{NS}/joint_states", self._on_state, 50)
        self.node.create_subscription(String, f"{NS}/stable_ds_controller/status",
                                      lambda m: self.status.update(json.loads(m.data)), 50)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.goal_pub = self.node.create_publisher(PointStamped,
                                                   f"{NS}/stable_ds_controller/goal", 10)

    def _on_state(self, msg):
        q = self.kin.select(msg.name, msg.position)
        self.hand = self.kin.forward(q)

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name == f"{NS}/stable_ds_controller":
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def worst_error(self, goal, seconds):
        """Largest hand distance to ``goal`` over ``seconds`` of joint states."""
        worst = 0.0

        def track():
            nonlocal worst
            worst = max(worst, float(np.linalg.norm(self.hand - goal)))

        self.watch(seconds, track)
        return worst

    def publish_goal(self, point):
        msg = PointStamped()
        msg.header.frame_id = "root_link"
        msg.point.x, msg.point.y, msg.point.z = (float(c) for c in point)
        self.goal_pub.publish(msg)

    def distance(self, goal):
        return math.inf if self.hand is None else float(np.linalg.norm(self.hand - goal))


@pytest.fixture()
def system(model_path, tmp_path):
    probe = GoalProbe(tmp_path)
    start = probe.processes.start

    try:
        start("sim_arm", "sim_arm", NS, "--params-file", str(ROOT / "config" / "sim_arm.yaml"))
        start("controller", "controller", NS, "--params-file", str(ROOT / "config" /
                                                                 "controller.yaml"),
              "-p", f"model_path:={model_path}")
        yield probe
    finally:
        probe.close()


def test_goals_are_reached_and_bad_goals_refused(system, model_path):
    p = system
    model = StableDS.load(model_path)
    learned = model.target
    client = p.node.create_client(SetBool, f"{NS}/stable_ds_controller/enable")
    assert p.spin_until(client.service_is_ready, 60.0), \
        "waited 60.0 s for the service of client client to be ready"
    future = client.call_async(SetBool.Request(data=True))
    assert p.spin_until(future.done, 10.0) and future.result().success, \
        "waited 10.0 s for the answer of future"
    assert p.spin_until(lambda: p.status.get("state") == "CONVERGED"
                        and p.distance(learned) < 0.005, 60.0), p.status
    assert p.status["goal"] == pytest.approx(list(learned), abs=1e-12)
    assert p.spin_until(lambda: p.node.count_subscribers(p.goal_pub.topic_name) > 0, 10.0), \
        "waited 10.0 s for p.node.count_subscribers(p.goal_pub.topic_name) > 0"

    # +x keeps the hand (at x*) inside the moved Omega; -x starts it outside (x* is 6 mm from
    # Omega's upper x face), where the controller approaches in a straight line.
    region = model.region
    goals = [learned + SHIFT * np.array([1.0, 0.0, 0.0]),
             learned + SHIFT * np.array([-1.0, 0.0, 0.0])]
    assert learned[0] + SHIFT > region[1, 0]  # the second goal does leave the hand outside
    seen_regions = set()
    for goal in goals:
        p.publish_goal(goal)
        assert p.spin_until(lambda g=goal: p.status.get("goal") == pytest.approx(list(g),
                                                                               abs=1e-12), 5.0), \
            "waited 5.0 s for p.status.get('goal') == pytest.approx(list(g), abs=1e-12)"
        start = time.monotonic()
        reached = p.spin_until(lambda g=goal: (seen_regions.add(p.status.get("region"))
                                               or p.distance(g) < 0.005), 20.0)
        assert reached, (p.distance(goal), p.status)
        print(f"goal {np.round(goal, 4).tolist()} reached within 5 mm in "
              f"{time.monotonic() - start:.2f} s")
        assert p.spin_until(lambda g=goal: p.diagnostics.get("goal") == "[" + ", ".join(
            f"{c:.6g}" for c in g) + "]", 5.0), p.diagnostics
    assert "OUTSIDE" in seen_regions and "INSIDE_CERTIFIED" in seen_regions, seen_regions
    last = goals[-1]

    # Refused: 1 m away, NaN. The goal stays, the hand stays within 1 cm of it.
    for k, (point, reason) in enumerate([(learned + np.array([0.0, 1.0, 0.0]),
                                          "max_goal_shift"),
                                         ((math.nan, 0.0, 0.0), "goal must be finite")]):
        p.publish_goal(point)
        assert p.spin_until(lambda r=reason: r in p.status.get("goal_refused", ""), 5.0), \
            p.status
        assert p.spin_until(lambda k=k: p.diagnostics.get("goals_refused") == str(k + 1), 5.0), \
            "waited 5.0 s for p.diagnostics.get('goals_refused') == str(k + 1)"
        assert p.status["goal"] == pytest.approx(list(last), abs=1e-12)
        assert p.worst_error(last, 2.0) < 0.01
