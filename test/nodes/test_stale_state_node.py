"""The controller node's loop and watchdog on a stale state: what it publishes, by its clocks.

No DDS traffic: the node is built in a private context and never spun. Its callbacks are called
as its executor would call them (``_on_joint_state``, the loop timer ``_on_timer``, the steady
watchdog ``_on_watchdog``) on a scripted schedule, with the node clock and the steady clock
replaced by the script's, and its publishers replaced by recorders. The property: nothing it
publishes at a time when the newest joint state was measured more than ``state_timeout`` plus
one period earlier moves the arm (zero twist, zero joint speeds) or reports CONVERGED/MOVING;
the node clock may stop meanwhile (the watchdog takes over the loop), and the loop may starve.
"""
import json

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

import stable_ds_ros.nodes.controller as controller_module
from stable_ds_ros.nodes.controller import ControllerNode
from stable_ds_ros.robot.sim import SimulatedArm

from support.reaching import KIN, TARGET_POSTURE
from support.rostools import in_process_ros
from support.stand_ins import LinearDS

pytestmark = pytest.mark.timeout(120)

TIMEOUT, RATE = 0.1, 100.0


class Clocks:
    """The script's node clock (``now``, may freeze) and steady clock (``monotonic``)."""

    def __init__(self):
        self.wall, self.frozen_at = 0.0, None

    def now(self):
        return self.wall if self.frozen_at is None else self.frozen_at

    def monotonic(self):
        return self.wall


@pytest.fixture(scope="module")
def node():
    with in_process_ros() as (context, _add, _spin):
        n = ControllerNode(context=context, parameter_overrides=[
            Parameter("autostart", value=True), Parameter("state_timeout", value=TIMEOUT),
            Parameter("rate", value=RATE),
            Parameter("rest_positions", value=[float(v) for v in TARGET_POSTURE])])
        try:
            yield n
        finally:
            n.destroy_node()


def _state(sim, measured):
    msg = JointState()
    msg.header.stamp = Time(sec=int(measured), nanosec=int(round((measured % 1.0) * 1e9)))
    msg.name, msg.position = list(sim.names), [float(v) for v in sim.positions]
    return msg


@pytest.mark.parametrize("seed", range(6))
def test_the_node_never_moves_the_arm_on_a_stale_state(node, monkeypatch, seed):
    rng = np.random.default_rng(seed)
    clocks = Clocks()
    monkeypatch.setattr(controller_module, "time", clocks)  # time.monotonic in the node
    monkeypatch.setattr(node, "_now", clocks.now)
    published = []  # (wall, kind, payload)
    monkeypatch.setattr(node.commands, "publish", lambda v, q, qd, stamp=None: published.append(
        (clocks.wall, "command", (np.array(v), np.array(qd)))))
    monkeypatch.setattr(node.pub_status, "publish", lambda msg: published.append(
        (clocks.wall, "status", json.loads(msg.data)["state"])))
    sim = SimulatedArm(KIN, initial=dict(zip(KIN.joints, TARGET_POSTURE)))
    node.controller = None
    node.set_model(LinearDS(KIN.forward(np.array(TARGET_POSTURE)) + rng.uniform(-0.02, 0.02, 3)),
                   {"status": "test", "proven": True}, "linear")
    node._last_tick_wall = 0.0

    stop = rng.uniform(0.5, 1.5)  # the arm's states stop here
    freeze = rng.uniform(0.3, 2.0) if seed % 2 else None  # and the node clock here
    late_from = rng.uniform(0.2, stop)  # a burst of queued states arrives 0.2-0.4 s late
    events = [(m, "state", m) for m in np.arange(0.0, stop, 1.0 / RATE)]
    events = [(m + (rng.uniform(0.2, 0.4) if late_from <= m < late_from + 0.08 else 0.001),
               kind, m) for m, kind, _ in events]
    t = 0.005
    while t < 2.5:
        events.append((t, "timer", None))
        t += 1.0 / RATE + (rng.exponential(0.25) if rng.random() < 0.05 else 0.0)
    events += [(w, "watchdog", None) for w in np.arange(0.0, 2.5, min(0.05, TIMEOUT / 2))]
    newest = -np.inf
    for wall, kind, measured in sorted(events, key=lambda e: e[0]):
        clocks.wall = wall
        if freeze is not None and wall >= freeze and clocks.frozen_at is None:
            clocks.frozen_at = wall
        before = len(published)
        if kind == "state":
            node._on_joint_state(_state(sim, measured))
            newest = max(newest, measured)
            continue
        if kind == "timer":
            if clocks.frozen_at is not None:
                continue  # a timer on a stopped node clock does not fire
            node._on_timer()
        else:
            node._on_watchdog()
        for _, what, payload in published[before:]:
            if what == "command":
                sim.command(KIN.joints, node._last_out.q_target)
            if wall - newest > TIMEOUT + 1.0 / RATE:
                if what == "command":
                    assert not payload[0].any() and not payload[1].any(), (wall, newest)
                else:
                    assert payload not in ("CONVERGED", "MOVING"), (wall, newest, payload)
        sim.step(1.0 / RATE)
    states = {p for _, what, p in published if what == "status"}
    assert "HALT_STALE_STATE" in states and states & {"CONVERGED", "MOVING"}, states
