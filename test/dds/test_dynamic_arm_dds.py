"""Rigid-body sim arms over DDS from config/sim_arm.yaml in namespaces: an unsupported arm
falls, a compensated one holds, a controlled one recovers from a push.

Separate processes in this test run's domain (conftest). ``/fall``: ``joint_stiffness:=0.0`` and
``gravity_compensation:=false`` from the command line; ``/hold``: the defaults, no command;
``/push``: a controller (config/controller.yaml, the model learned from the bundled bag, enabled
through ``~/enable``) and a 40 N +x push for 0.2 s on ``~/push_force``. Times are the arms' own
``joint_states`` stamps.
"""
import json
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from stable_ds_ros.robot import ArmKinematics

from support.rostools import Probe

pytestmark = pytest.mark.timeout(180)

ROOT = Path(__file__).resolve().parents[2]
KIN = ArmKinematics()  # the yaml's chain


@pytest.fixture(scope="module")
def model_path(icub_model_path):
    return icub_model_path


class ArmsProbe(Probe):
    """Joint states (stamp, hand, efforts) and controller status per namespace."""

    def __init__(self, log_dir, namespaces):
        super().__init__("dyn_probe", log_dir, period=0.01)
        self.states = {ns: [] for ns in namespaces}
        self.status = {ns: {} for ns in namespaces}
        for ns in namespaces:
            self.node.create_subscription(JointState, f"{ns}/joint_states",
                                          lambda m, ns=ns: self._on_state(ns, m), 100)
            self.node.create_subscription(String, f"{ns}/stable_ds_controller/status",
                                          lambda m, ns=ns: self.status[ns].update(
                                              json.loads(m.data)), 10)

    def _on_state(self, ns, msg):
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        chain = [list(msg.name).index(j) for j in KIN.joints]
        hand = KIN.forward(np.asarray(msg.position)[chain])
        efforts = np.asarray(msg.effort)[chain] if len(msg.effort) else None
        self.states[ns].append((stamp, hand, efforts))

    def span(self, ns, since=0):
        """Stamp time [s] covered by the states of ``ns`` from index ``since`` on."""
        states = self.states[ns][since:]
        return states[-1][0] - states[0][0] if len(states) > 1 else 0.0

    def still(self, ns, seconds=0.5, tol=5e-4) -> bool:
        """The hand of ``ns`` moved less than ``tol`` [m] over the last ``seconds`` of stamps."""
        states = self.states[ns]
        if not states or states[-1][0] - states[0][0] < seconds:
            return False
        recent = np.array([h for t, h, _ in states[-400:] if t >= states[-1][0] - seconds])
        return float(np.linalg.norm(recent - recent[-1], axis=1).max()) < tol

    def hands(self, ns, since=0, seconds=None):
        states = self.states[ns][since:]
        t0 = states[0][0]
        return np.array([h for t, h, _ in states if seconds is None or t - t0 <= seconds])


@pytest.fixture(scope="module")
def arms(model_path, tmp_path_factory):
    logs_dir = tmp_path_factory.mktemp("logs")
    probe = ArmsProbe(logs_dir, ("/fall", "/hold", "/push"))
    start = probe.processes.start

    sim_yaml = str(ROOT / "config" / "sim_arm.yaml")
    try:
        start("fall", "sim_arm", "/fall", "--params-file", sim_yaml,
              "-p", "joint_stiffness:=0.0", "-p", "gravity_compensation:=false")
        start("hold", "sim_arm", "/hold", "--params-file", sim_yaml)
        start("push", "sim_arm", "/push", "--params-file", sim_yaml)
        start("controller", "controller", "/push", "--params-file",
              str(ROOT / "config" / "controller.yaml"), "-p", f"model_path:={model_path}")
        yield probe
    finally:
        probe.close()


def test_unsupported_arm_drops_its_hand_5cm_within_2s(arms):
    assert arms.spin_until(lambda: arms.span("/fall") >= 2.0, 30.0), \
        "waited 30.0 s for arms.span('/fall') >= 2.0"
    hands = arms.hands("/fall", seconds=2.0)
    drop = hands[0, 2] - hands[:, 2]
    assert drop.max() >= 0.05, f"dropped {drop.max() * 1000:.1f} mm in 2 s"
    print(f"unsupported arm: dropped {drop.max() * 1000:.1f} mm in 2 s")


def test_compensated_arm_holds_within_2mm_for_3s_with_efforts(arms):
    assert arms.spin_until(lambda: arms.span("/hold") >= 3.0, 30.0), \
        "waited 30.0 s for arms.span('/hold') >= 3.0"
    hands = arms.hands("/hold", seconds=3.0)
    worst = np.linalg.norm(hands - hands[0], axis=1).max()
    assert worst <= 0.002
    print(f"compensated arm: moved at most {worst * 1000:.4f} mm in 3 s")
    efforts = np.array([e for _, _, e in arms.states["/hold"]])
    assert efforts.ndim == 2 and efforts.shape[1] == len(KIN.joints)
    # The motors carry the arm against gravity: the shoulder torques are far from zero.
    assert np.isfinite(efforts).all() and np.abs(efforts[-1]).max() > 0.5


def test_controller_recovers_from_a_40N_push_along_x(arms, model_path):
    from geometry_msgs.msg import WrenchStamped

    from stable_ds_ros.learning import StableDS

    target = StableDS.load(model_path).target
    enable = arms.node.create_client(SetBool, "/push/stable_ds_controller/enable")
    assert arms.spin_until(enable.service_is_ready, 40.0), \
        "waited 40.0 s for the service of client enable to be ready"
    answer = enable.call_async(SetBool.Request(data=True))
    assert arms.spin_until(answer.done, 10.0) and answer.result().success, answer.result()

    def distance():
        return float(np.linalg.norm(arms.states["/push"][-1][1] - target))
    # Converged and still: within 5 mm the controller may still be closing in, and under load
    # the push takes effect late, so residual motion would pass for the push's first millimetre.
    assert arms.spin_until(lambda: arms.status["/push"].get("state") == "CONVERGED"
                           and distance() < 0.005 and arms.still("/push"), 60.0), \
        ("not converged and still within 60 s", arms.status["/push"], distance())
    pub = arms.node.create_publisher(WrenchStamped, "/push/stable_ds_sim_arm/push_force", 10)
    assert arms.spin_until(lambda: pub.get_subscription_count() > 0, 10.0), \
        "waited 10.0 s for pub.get_subscription_count() > 0"
    since = len(arms.states["/push"])
    before = arms.states["/push"][-1][1]
    msg = WrenchStamped()
    msg.header.frame_id = "root_link"
    msg.wrench.force.x = 40.0
    pub.publish(msg)
    assert arms.spin_until(lambda: np.linalg.norm(arms.states["/push"][-1][1] - before) > 0.01,
                           5.0), "the push did not move the converged hand by 1 cm"
    moving = next(h for _, h, _ in arms.states["/push"][since:]
                  if np.linalg.norm(h - before) > 3e-3)
    assert moving[0] - before[0] > 0, "the hand did not start along +x"
    start = next(k for k in range(since, len(arms.states["/push"]))
                 if np.linalg.norm(arms.states["/push"][k][1] - before) > 1e-4) - 1
    assert arms.spin_until(lambda: arms.span("/push", start) > 1.0 and distance() < 0.005,
                           30.0), f"not back: {distance() * 1000:.1f} mm"
    states = arms.states["/push"][start:]
    away = [np.linalg.norm(h - before) for _, h, _ in states]
    peak_at = int(np.argmax(away))
    back = next(t for t, h, _ in states[peak_at:] if np.linalg.norm(h - target) < 0.005)
    t_back = back - states[0][0]
    assert max(away) >= 0.01
    assert t_back <= 15.0, f"back within 5 mm after {t_back:.1f} s"
    print(f"40 N +x push: peak {max(away) * 1000:.1f} mm at {states[peak_at][0] - states[0][0]:.2f}"
          f" s, back within 5 mm of x* {t_back:.2f} s after the onset")
