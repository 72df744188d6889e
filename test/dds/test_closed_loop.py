"""Closed loop over DDS: controller and simulated arm as separate processes, a learned model.

The model is fitted by ``learn()`` to synthetic 3-D reaching demonstrations around a hand target
in the iCub's right-arm workspace. A probe node in this process pushes the arm, injects NaN
states, watches every command and reads the hand position from ``/joint_states`` through its own
kinematics.
"""
import json
import math
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from stable_ds_ros.learning import LearnerConfig, learn

from support.reaching import KIN, TARGET, TARGET_POSTURE, reaching_demos
from support.rostools import Probe

pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    model = learn(reaching_demos(TARGET), candidate="quadratic",
                  config=LearnerConfig(n_hidden=30, n_candidates=5000), seed=1)
    path = tmp_path_factory.mktemp("model") / "reach.npz"
    model.save(path)
    return path, model


def _floats(values) -> str:
    return "[" + ", ".join(f"{float(v):.6f}" for v in values) + "]"


class LoopProbe(Probe):
    """Watches the controller and the arm; pushes and injects bad states."""

    def __init__(self, log_dir):
        super().__init__("closed_loop_probe", log_dir)
        self.hand = None
        self.hand_time = -math.inf
        self.hand_stamp = -math.inf  # the sim arm's stamp of that state (system clock)
        self.hand_speed = math.inf
        self.status = {}
        self.statuses = []
        self.twists = []
        self.joint_commands = 0
        self.bad_commands = []
        node = self.node
        node.create_subscription(JointState, "/joint_states", self._on_state, 500)
        node.create_subscription(String, "/stable_ds_controller/status", self._on_status, 50)
        node.create_subscription(TwistStamped, "/stable_ds_controller/velocity_command",
                                 self._on_twist, 50)
        node.create_subscription(JointState, "/stable_ds_controller/joint_command",
                                 self._on_command, 50)
        self.push_pub = node.create_publisher(Vector3Stamped, "/stable_ds_sim_arm/push", 10)
        self.state_pub = node.create_publisher(JointState, "/joint_states", 10)

    def _on_state(self, msg):
        if "r_elbow" not in msg.name or not np.isfinite(msg.position).all():
            return  # our own injected NaN states
        q = KIN.select(msg.name, msg.position)
        self.hand = KIN.forward(q)
        self.hand_time = time.monotonic()
        self.hand_stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        qd = KIN.select(msg.name, msg.velocity)
        self.hand_speed = float(np.linalg.norm(KIN.jacobian(q) @ qd))

    def _on_status(self, msg):
        self.status = json.loads(msg.data)
        self.statuses.append(self.status)

    def _on_twist(self, msg):
        v = np.array([msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z])
        # By the controller's stamp: topics are delivered (and processed here) in no common
        # order, so a twist published before a status may be taken after it.
        self.twists.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, v))
        if not np.isfinite(v).all():
            self.bad_commands.append(("twist", v))

    def _on_command(self, msg):
        self.joint_commands += 1
        q = np.asarray(msg.position)
        qd = np.asarray(msg.velocity)
        if not (np.isfinite(q).all() and np.isfinite(qd).all() and KIN.within_limits(q, tol=1e-9)):
            self.bad_commands.append(("joint", q, qd))

    def distance(self) -> float:
        return math.inf if self.hand is None else float(np.linalg.norm(self.hand - TARGET))

    def push(self, displacement):
        msg = Vector3Stamped()
        msg.header.frame_id = "root_link"
        msg.vector.x, msg.vector.y, msg.vector.z = (float(c) for c in displacement)
        self.push_pub.publish(msg)

    def settle(self, timeout: float = 6.0) -> bool:
        """Wait until the hand is within 1 cm of the target and has stopped (< 2 mm/s)."""
        return self.spin_until(lambda: self.distance() < 0.01 and self.hand_speed < 0.002,
                               timeout)

    def place_hand(self, x0, min_distance=0.015) -> float | None:
        """Push the hand toward ``x0``; return the start distance reached, None if unreachable."""
        self.settle()
        self.push(np.asarray(x0) - self.hand)
        if not self.spin_until(lambda: self.distance() > min_distance, 1.5):
            return None
        return self.distance()


@pytest.fixture(scope="module")
def system(model_file, tmp_path_factory):
    path, _ = model_file
    params = tmp_path_factory.mktemp("params") / "params.yaml"
    params.write_text(
        "stable_ds_controller:\n  ros__parameters:\n"
        f"    model_path: '{path}'\n"
        f"    rest_positions: {_floats(TARGET_POSTURE)}\n"
        "    state_timeout: 0.1\n"
        "    allow_uncertified: true\n"  # a small L_q fit, not proven stable
        "stable_ds_sim_arm:\n  ros__parameters:\n"
        f"    initial_positions: {_floats(TARGET_POSTURE)}\n"
    )
    probe = LoopProbe(tmp_path_factory.mktemp("logs"))
    try:
        for name in ("sim_arm", "controller"):
            probe.processes.start(name, name, "/", "--params-file", str(params))
        # The controller starts disabled: enable it explicitly, as a user would.
        enable = probe.node.create_client(SetBool, "/stable_ds_controller/enable")
        assert probe.spin_until(enable.service_is_ready, 90.0), "no ~/enable service within 90 s"
        answer = enable.call_async(SetBool.Request(data=True))
        assert probe.spin_until(answer.done, 10.0) and answer.result().success, answer.result()

        def moving():
            return probe.status.get("state") in ("CONVERGED", "MOVING")

        assert probe.spin_until(moving, 30.0), \
            f"controller never reported a moving/converged state: {probe.status}"
        yield probe
    finally:
        probe.close()  # SIGCONT first: a test may leave the arm stopped


def test_hand_reaches_target_from_ten_random_starts(system, model_file):
    _, model = model_file
    rng = np.random.default_rng(7)
    lo, hi = model.region
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    starts, attempts = [], 0
    while len(starts) < 10:
        attempts += 1
        assert attempts <= 25, f"only {len(starts)} reachable starts in {attempts - 1} tries"
        x0 = rng.uniform(centre - 0.8 * half, centre + 0.8 * half)
        if np.linalg.norm(x0 - TARGET) < 0.025:
            continue
        start = system.place_hand(x0)
        if start is None:
            continue  # outside the arm's reach from this posture; draw another start
        assert system.settle(), (
            f"hand stuck {system.distance():.4f} m from the target after a start "
            f"{start:.3f} m away; status {system.status}"
        )
        starts.append(start)
    assert min(starts) > 0.015
    assert not system.bad_commands


def test_push_mid_motion_is_recovered(system):
    p = system
    start = system.place_hand(TARGET + np.array([0.03, 0.02, -0.02]), min_distance=0.03)
    assert start is not None
    assert system.spin_until(lambda: p.distance() < 0.6 * start, 3.0), \
        "waited 3.0 s for p.distance() < 0.6 * start"
    # Caught up: the state judged is at most 30 ms old by its stamp, so ``before`` is where the
    # hand is (a probe behind under load would read an old, farther state).
    assert system.spin_until(lambda: time.time() - p.hand_stamp < 0.03, 10.0), \
        "waited 10 s for a joint state less than 30 ms old"
    before = p.distance()
    assert before > 0.01, "the hand arrived before the push; the test would not test a push"
    # Back toward where it came from (a reachable direction), 4 cm: the hand travels on at
    # most max_speed until the push arrives, so it still ends 1 cm farther out than ``before``.
    away = (p.hand - TARGET) / np.linalg.norm(p.hand - TARGET)
    p.push(0.04 * away)
    # The push is seen when any joint state after it puts the hand 1 cm farther out: every
    # state is taken (depth 500) and judged as it comes, so a probe that falls behind under
    # load sees the displacement late, not never, even if the arm has recovered meanwhile.
    peak = [0.0]

    def pushed_away() -> bool:
        peak[0] = max(peak[0], p.distance())
        return peak[0] > before + 0.01

    assert system.spin_until(pushed_away, 10.0), \
        f"waited 10 s for a joint state 1 cm farther out than {before:.4f} m after the push"
    assert system.settle(), f"not recovered: {p.distance():.4f} m from target, status {p.status}"


def test_stale_joint_states_halt_with_zero_velocity(system):
    """Once the arm's joint states stop, every status the controller stamps later than
    ``state_timeout`` plus one period says HALT_STALE_STATE and every twist it stamps then is
    zero; it resumes when they come back.

    Judged by the controller's own stamps (status ``stamp``, twist header), against the moment
    the arm was stopped (its last state was measured before): under load, delivery and this
    process lag by seconds (seen with both cores busy: a status arrived 1.0 s after its stamp),
    and a halt may come and go while queued states still arrive. test_stale_state.py proves
    the step on random schedules."""
    p = system
    system.place_hand(TARGET + np.array([-0.03, 0.03, 0.02]))
    sim = system.processes["sim_arm"]
    sim.send_signal(signal.SIGSTOP)  # the "driver" freezes: /joint_states stops
    stopped = time.time()  # the system clock, which the controller stamps with
    bound = stopped + 0.1 + 0.01 + 0.01  # state_timeout, a period, transport lag and clocks
    try:
        assert system.spin_until(lambda: p.status.get("stamp", 0.0) > bound + 0.1
                                 and sum(t > bound for t, _ in p.twists) >= 5, 20.0), \
            f"no status 0.1 s and 5 twists past the bound within 20 s; last {p.status}"
        late = [s for s in p.statuses if s["stamp"] > bound]
        assert late and all(s["state"] == "HALT_STALE_STATE" for s in late), \
            [(s["stamp"] - stopped, s["state"]) for s in late]
        after = [v for t, v in p.twists if t > bound]
        assert len(after) >= 5 and all(not v.any() for v in after), \
            "non-zero velocity stamped past the bound"
    finally:
        sim.send_signal(signal.SIGCONT)
    assert system.spin_until(lambda: p.status.get("state") != "HALT_STALE_STATE", 20.0), \
        f"still halted 20 s after the arm resumed: {p.status}"
    assert system.settle(20.0), f"not settled after the arm resumed: {p.status}"


def test_nan_state_is_never_propagated(system):
    p = system
    system.place_hand(TARGET + np.array([0.02, -0.03, 0.03]))
    commands_before = p.joint_commands
    bad = JointState()
    bad.name = list(KIN.joints)
    for value in (math.nan, math.inf, -math.inf):
        bad.position = [value] + [0.0] * (KIN.n - 1)
        # Until counted: the controller keeps the newest joint state only (depth 1), so the
        # arm's next state may replace a bad one before the controller takes it.
        wanted = p.status.get("invalid_states", 0) + 1
        deadline = time.monotonic() + 20.0
        while p.status.get("invalid_states", 0) < wanted:
            assert time.monotonic() < deadline, f"bad state {value} not counted in 20 s"
            p.state_pub.publish(bad)
            system.spin_until(lambda w=wanted: p.status.get("invalid_states", 0) >= w, 0.2)
    assert system.spin_until(lambda: any(s.get("state") == "INVALID_STATE"
                                         for s in p.statuses), 20.0), \
        "waited 20 s for an INVALID_STATE status"
    assert system.settle(20.0), f"not settled after the bad states: {p.status}"
    assert p.joint_commands > commands_before
    assert not p.bad_commands, p.bad_commands[:3]
