"""Deployment in namespaces, over DDS with separate processes started from config/*.yaml.

Two simulated arms in ``/r1`` and ``/r2``; a controller in ``/r1`` with ``model_path``, one in
``/r2`` without, after a model path was announced on ``/r2/stable_ds_learner/model``
(transient local, as the learner does). Nothing moves until ``~/enable``; the pairs never cross;
``/diagnostics`` carries one status per node with ``state`` and ``model_path``; a stopped arm
takes its controller's level off OK.
"""
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool

from stable_ds_ros.nodes.controller import LATCHED

from support.rostools import Probe

pytestmark = pytest.mark.timeout(180)

ROOT = Path(__file__).resolve().parents[2]
NAMESPACES = ("/r1", "/r2")


@pytest.fixture(scope="module")
def model_path(icub_model_path):
    return icub_model_path


class DeployProbe(Probe):
    """Counts every command of both namespaces, keeps the latest diagnostics per status name."""

    def __init__(self, log_dir):
        super().__init__("deploy_probe", log_dir)
        self.commands = {ns: 0 for ns in NAMESPACES}
        self.diagnostics = {}
        for ns in NAMESPACES:
            self.node.create_subscription(JointState, f"{ns}/stable_ds_controller/joint_command",
                                          lambda _m, ns=ns: self._count(ns), 50)
            self.node.create_subscription(Float64MultiArray,
                                          f"{ns}/forward_position_controller/commands",
                                          lambda _m, ns=ns: self._count(ns), 50)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)

    def _count(self, ns):
        self.commands[ns] += 1

    def _on_diagnostics(self, msg):
        for status in msg.status:
            self.diagnostics[status.name] = (status.level[0] if isinstance(status.level, bytes)
                                             else int(status.level),
                                             {kv.key: kv.value for kv in status.values})

    def diag(self, ns, node="stable_ds_controller"):
        return self.diagnostics.get(f"{ns}/{node}", (None, {}))

    def enable(self, ns):
        client = self.node.create_client(SetBool, f"{ns}/stable_ds_controller/enable")
        assert self.spin_until(client.service_is_ready, 20.0), \
            "waited 20.0 s for the service of client client to be ready"
        future = client.call_async(SetBool.Request(data=True))
        assert self.spin_until(future.done, 10.0), \
            "waited 10.0 s for the answer of future"
        return future.result()


@pytest.fixture()
def system(model_path, tmp_path):
    probe = DeployProbe(tmp_path)
    announce = probe.node.create_publisher(String, "/r2/stable_ds_learner/model", LATCHED)
    announce.publish(String(data=model_path))
    start = probe.processes.start

    sim_yaml, ctrl_yaml = str(ROOT / "config" / "sim_arm.yaml"), str(ROOT / "config" /
                                                                     "controller.yaml")
    try:
        for ns in NAMESPACES:
            start(f"{ns[1:]}_sim_arm", "sim_arm", ns, "--params-file", sim_yaml)
        start("r1_controller", "controller", "/r1", "--params-file", ctrl_yaml,
              "-p", f"model_path:={model_path}")
        start("r2_controller", "controller", "/r2", "--params-file", ctrl_yaml)
        yield probe
    finally:
        probe.close()


def _named_endpoints(p, info_by_topic, topic: str, timeout: float = 5.0) -> list[tuple]:
    """(namespace, node) of each endpoint of ``topic``. DDS discovery can announce an endpoint
    before the name of its node (``_NODE_NAME_UNKNOWN_`` for a moment): wait for the names."""
    def pairs():
        return [(i.node_namespace, i.node_name) for i in info_by_topic(topic)]

    p.spin_until(lambda: not any("_UNKNOWN_" in name for pair in pairs() for name in pair),
                 timeout)
    return pairs()


def test_two_namespaces_enable_diagnostics_and_stale_arm(system, model_path):
    p = system
    # Both controllers up with a model: /r1 from model_path, /r2 from the announcement.
    assert p.spin_until(lambda: all(p.diag(ns)[1].get("state") == "DISABLED"
                                    for ns in NAMESPACES), 60.0), p.diagnostics
    assert p.diag("/r1")[1]["model_path"] == model_path
    assert p.diag("/r2")[1]["model_path"] == model_path
    assert p.spin_until(lambda: all(p.diag(ns, "stable_ds_sim_arm")[0] == 0
                                    for ns in NAMESPACES), 20.0), p.diagnostics
    # The pairs do not cross: each topic has its own namespace's endpoints and nothing is left
    # on the un-namespaced names.
    for ns in NAMESPACES:
        for topic, node in (("joint_states", "stable_ds_sim_arm"),
                            ("stable_ds_controller/joint_command", "stable_ds_controller")):
            pubs = _named_endpoints(p, p.node.get_publishers_info_by_topic, f"{ns}/{topic}")
            assert pubs == [(ns, node)], topic
        subs = _named_endpoints(p, p.node.get_subscriptions_info_by_topic,
                                f"{ns}/stable_ds_controller/joint_command")
        assert set(subs) >= {(ns, "stable_ds_sim_arm")}
    for topic in ("/joint_states", "/stable_ds_controller/joint_command",
                  "/forward_position_controller/commands"):
        assert not p.node.get_publishers_info_by_topic(topic), topic
    # Three seconds of observation: no joint command from either controller.
    p.watch(3.0)
    assert p.commands == {"/r1": 0, "/r2": 0}
    assert all(p.diag(ns)[1]["state"] == "DISABLED" and p.diag(ns)[1]["code"] == "2"
               for ns in NAMESPACES)

    answer = p.enable("/r1")
    assert answer.success, answer.message
    assert p.spin_until(lambda: p.diag("/r1")[1].get("state") == "CONVERGED", 60.0), \
        p.diag("/r1")
    assert p.commands["/r1"] > 0 and p.commands["/r2"] == 0
    assert p.diag("/r2")[1]["state"] == "DISABLED"

    answer = p.enable("/r2")
    assert answer.success, answer.message
    assert p.spin_until(lambda: p.diag("/r2")[1].get("state") == "CONVERGED", 60.0), \
        p.diag("/r2")
    assert p.spin_until(lambda: p.diag("/r1")[0] == 0 and p.diag("/r2")[0] == 0, 5.0), \
        p.diagnostics

    # /r1's arm stops: its controller's level leaves OK within a few seconds, /r2 stays OK.
    p.processes.interrupt("r1_sim_arm", timeout=10)
    assert p.spin_until(lambda: p.diag("/r1")[0] not in (None, 0), 5.0), p.diag("/r1")
    assert p.diag("/r1")[1]["state"] == "HALT_STALE_STATE"
    assert p.spin_until(lambda: p.diag("/r2")[0] == 0 and float(p.diag("/r2")[1]["state_age"])
                        < 0.1, 2.0), p.diag("/r2")
    assert np.isfinite(float(p.diag("/r2")[1]["loop_rate"]))
