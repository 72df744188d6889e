"""Other arms over DDS: the rigid-body sim arm and the controller of a Panda and a UR5.

Separate processes in this run's domain, each pair in a namespace of its own. ``/panda`` names
its URDF with ``urdf_path`` (the chain from its frames); ``/ur5`` gives the joints, and its
controller reads the URDF from the transient-local ``robot_description`` topic
(``robot_description_topic:=robot_description``), which this test publishes as
robot_state_publisher does, after checking that the controller says it waits for it. After
``~/enable`` the hand (forward kinematics of the published joint states) must come within 5 mm
of the model's x* within 25 s of the arm's own stamps.
"""
import json
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from stable_ds_ros.learning import StableDS
from stable_ds_ros.nodes.robot_source import DESCRIPTION_QOS

from support.arms import ARMS, description
from support.rostools import Probe

pytestmark = pytest.mark.timeout(300)

ROOT = Path(__file__).resolve().parents[2]
NAMES = ("panda", "ur5")


class ArmsProbe(Probe):
    """Hands (stamp, position) from each namespace's joint states, status and diagnostics."""

    def __init__(self, log_dir):
        super().__init__("any_arm_probe", log_dir, period=0.01)
        self.kin = {name: description(name).kinematics() for name in NAMES}
        self.hands = {name: [] for name in NAMES}
        self.status = {name: {} for name in NAMES}
        self.diagnostics = {}
        for name in NAMES:
            self.node.create_subscription(JointState, f"/{name}/joint_states",
                                          lambda m, name=name: self._on_state(name, m), 100)
            self.node.create_subscription(String, f"/{name}/stable_ds_controller/status",
                                          lambda m, name=name: self.status[name].update(
                                              json.loads(m.data)), 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)

    def _on_state(self, name, msg):
        kin = self.kin[name]
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.hands[name].append((stamp, kin.forward(kin.select(msg.name, msg.position))))

    def _on_diagnostics(self, msg):
        for status in msg.status:
            self.diagnostics[status.name] = status


def _robot_args(name, joints=False):
    arm = ARMS[name]
    args = ["-p", f"urdf_path:={arm['urdf_path']}", "-p", f"ee_frame:={arm['ee_frame']}",
            "-p", f"base_frame:={arm['base_frame']}"]
    if joints:
        chain = description(name).kinematics().joints
        args += ["-p", f"joints:=[{', '.join(chain)}]"]
    return args


@pytest.fixture(scope="module")
def arms(arm_models, tmp_path_factory):
    probe = ArmsProbe(tmp_path_factory.mktemp("logs"))
    start = probe.processes.start
    sim_yaml = str(ROOT / "config" / "sim_arm.yaml")
    # The controller proves each model again on loading; on a loaded machine that can take
    # longer than the default 10 s budget, which would refuse the model.
    ctl_yaml = [str(ROOT / "config" / "controller.yaml"), "-p", "certificate_max_seconds:=120.0"]
    try:
        start("panda_sim", "sim_arm", "/panda", "--params-file", sim_yaml, *_robot_args("panda"))
        start("panda_ctl", "controller", "/panda", "--params-file", *ctl_yaml,
              *_robot_args("panda"), "-p", f"model_path:={arm_models['panda'][0]}")
        start("ur5_sim", "sim_arm", "/ur5", "--params-file", sim_yaml,
              *_robot_args("ur5", joints=True))
        chain = description("ur5").kinematics().joints
        start("ur5_ctl", "controller", "/ur5", "--params-file", *ctl_yaml,
              "-p", "robot_description_topic:=robot_description",
              "-p", f"joints:=[{', '.join(chain)}]", "-p", "ee_frame:=tool0",
              "-p", "base_frame:=base_link", "-p", f"model_path:={arm_models['ur5'][0]}")
        yield probe
    finally:
        probe.close()


def _enable(arms, name):
    enable = arms.node.create_client(SetBool, f"/{name}/stable_ds_controller/enable")
    assert arms.spin_until(enable.service_is_ready, 60.0), f"/{name} controller not up"
    answer = enable.call_async(SetBool.Request(data=True))
    assert arms.spin_until(answer.done, 10.0) and answer.result().success, answer.result()


def _converges(arms, name, model_path):
    target = StableDS.load(model_path).target
    assert arms.spin_until(lambda: len(arms.hands[name]) > 0, 60.0), f"no /{name}/joint_states"
    since = len(arms.hands[name])
    _enable(arms, name)

    def close():
        return len(arms.hands[name]) > since and \
            np.linalg.norm(arms.hands[name][-1][1] - target) < 0.005
    assert arms.spin_until(close, 90.0), (arms.status[name], arms.hands[name][-1])
    t0 = arms.hands[name][since][0]
    t_in = next(t for t, h in arms.hands[name][since:] if np.linalg.norm(h - target) < 0.005)
    start = np.linalg.norm(arms.hands[name][since][1] - target)
    print(f"/{name}: hand from {start * 1000:.1f} mm to within 5 mm of x* in {t_in - t0:.2f} s")
    assert t_in - t0 <= 25.0


def test_panda_from_its_urdf_path_reaches_x_star(arms, arm_models):
    _converges(arms, "panda", arm_models["panda"][0])


def test_ur5_controller_waits_for_robot_description_then_reaches_x_star(arms, arm_models):
    waiting = "/ur5/stable_ds_controller"

    def says_it_waits():
        status = arms.diagnostics.get(waiting)
        return status is not None and "waiting for robot_description" in status.message
    assert arms.spin_until(says_it_waits, 60.0), arms.diagnostics.get(waiting)
    assert "/ur5/robot_description" in arms.diagnostics[waiting].message
    pub = arms.node.create_publisher(String, "/ur5/robot_description", DESCRIPTION_QOS)
    pub.publish(String(data=Path(ARMS["ur5"]["urdf_path"]).read_text()))
    _converges(arms, "ur5", arm_models["ur5"][0])
    assert "waiting" not in arms.diagnostics[waiting].message
