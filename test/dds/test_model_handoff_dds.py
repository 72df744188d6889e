"""Model hand-off over DDS: it never stalls the loop, never sends the arm where a goal could
not go.

The simulated arm and the controller (config/*.yaml, the model learned from the bundled bag) run
in ``/h1`` as separate processes; once the enabled controller has converged, models are
announced on ``/h1/stable_ds_learner/model`` (transient local), as a learner does: the bundled
model moved 0.6 m (out of reach; ``translated`` carries its certificate over) is refused and the
hand stays; ``/dev/zero`` and a missing path are refused with what they are; the model moved
3 cm is taken and the hand reaches its x*. Throughout, the joint commands' stamps (the
controller's clock at publication) show no stall: never more than MAX_GAP apart, where a check on
the loop (a proof, 0.8-4.4 s before) would leave a gap of seconds. A 50 ms bound on the gaps
is a timing figure, measured by this test's printout on a quiet machine (docs/robot.md), not
asserted: a loaded machine (the other xdist worker) delays single periods without any stall.
"""
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from stable_ds_ros.learning import StableDS
from stable_ds_ros.nodes.controller import LATCHED
from stable_ds_ros.robot import ArmKinematics

from support.rostools import Probe

pytestmark = pytest.mark.timeout(300)

ROOT = Path(__file__).resolve().parents[2]
NS = "/h1"
MAX_GAP = 0.5  # [s] between two joint commands: no stall for a check (see the docstring)


class HandoffProbe(Probe):
    """Hand from joint_states, command stamps, controller status and diagnostics, announcer."""

    def __init__(self, log_dir):
        super().__init__("handoff_bar_probe", log_dir)
        self.kin = ArmKinematics()
        self.hand = None
        self.stamps = []
        self.status, self.diagnostics, self.loading_seen = {}, {}, set()
        self.node.create_subscription(JointState, f"{NS}/joint_states", self._on_state, 50)
        self.node.create_subscription(JointState, f"{NS}/stable_ds_controller/joint_command",
                                      self._on_command, 200)
        self.node.create_subscription(String, f"{NS}/stable_ds_controller/status",
                                      self._on_status, 50)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.announce = self.node.create_publisher(String, f"{NS}/stable_ds_learner/model",
                                                   LATCHED)

    def _on_state(self, msg):
        self.hand = self.kin.forward(self.kin.select(msg.name, msg.position))

    def _on_command(self, msg):
        self.stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)

    def _on_status(self, msg):
        self.status.update(json.loads(msg.data))
        if self.status.get("loading"):
            self.loading_seen.add(self.status["loading"])

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name == f"{NS}/stable_ds_controller":
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.diagnostics["message"] = status.message

    def farthest(self, origin, seconds, until=None, what=""):
        """Largest hand distance from ``origin`` over ``seconds`` of joint states; with
        ``until``, over the states until ``until()`` holds (a wait for ``what`` that fails
        after ``seconds``)."""
        worst = 0.0

        def track():
            nonlocal worst
            worst = max(worst, float(np.linalg.norm(self.hand - origin)))
            return until is not None and until()

        if until is None:
            self.watch(seconds, track)
        else:
            self.wait_for(track, seconds, what)
        return worst

    def distance(self, point):
        return math.inf if self.hand is None else float(np.linalg.norm(self.hand - point))

    def refused(self):
        return int(self.status.get("models_refused") or 0)

    def largest_gap(self):
        return float(np.diff(self.stamps).max()) if len(self.stamps) > 1 else 0.0


@pytest.fixture(scope="module")
def models(icub_model_path, tmp_path_factory):
    """The bundled model and two proven copies moved 0.6 m and 3 cm: ``{name: (path, x*)}``."""
    model = StableDS.load(icub_model_path)
    folder = tmp_path_factory.mktemp("handoff")
    paths = {"bundled": (icub_model_path, model.target)}
    for name, shift in (("far", [0.6, 0.0, 0.0]), ("near", [0.03, 0.0, 0.0])):
        moved = model.translated(model.target + np.array(shift))
        assert moved.report.certificate.proven  # carried over: only the goal checks refuse it
        paths[name] = (str(moved.save(folder / f"{name}.npz")), moved.target)
    return paths


@pytest.fixture()
def system(models, tmp_path):
    probe = HandoffProbe(tmp_path)
    start = probe.processes.start
    try:
        start("sim_arm", "sim_arm", NS, "--params-file", str(ROOT / "config" / "sim_arm.yaml"))
        start("controller", "controller", NS, "--params-file",
              str(ROOT / "config" / "controller.yaml"), "-p",
              f"model_path:={models['bundled'][0]}",
              # The proof's budget is wall-clock time; on a loaded 2-core machine the bundled
              # model's proof ran out of the default 10 s (once 8 s into it).
              "-p", "certificate_max_seconds:=60.0")
        yield probe
    finally:
        probe.close()


def test_announced_models_are_checked_off_the_loop_like_goals(system, models):
    p = system
    bundled, far, near = (models[k] for k in ("bundled", "far", "near"))
    client = p.node.create_client(SetBool, f"{NS}/stable_ds_controller/enable")
    p.wait_for(client.service_is_ready, 60.0, f"the service {client.srv_name}")
    # The start-up check runs on the worker: until the model is accepted, enabling is refused.
    assert p.spin_until(lambda: p.status.get("model_path") == bundled[0], 60.0), p.status
    future = client.call_async(SetBool.Request(data=True))
    assert p.spin_until(future.done, 10.0) and future.result().success, future.result()
    assert p.spin_until(lambda: p.status.get("state") == "CONVERGED"
                        and p.distance(bundled[1]) < 0.005, 60.0), p.status
    # Still, too: CONVERGED is within 5 mm, and the field may still be closing in on x*.
    for _ in range(30):
        if p.farthest(p.hand.copy(), 1.0) < 0.0005:
            break
    else:
        raise AssertionError("the hand did not come to rest within 30 s of converging")
    p.stamps.clear()  # from here on the loop is enabled: every period sends a command

    # Out of reach (0.6 m): refused by the reach check, the hand does not move.
    held = p.hand.copy()
    p.announce.publish(String(data=far[0]))
    # still while it is checked, and after its refusal
    assert p.farthest(held, 30.0, until=lambda: p.refused() == 1,
                      what="the refusal of the far model") < 0.005, p.status
    assert p.farthest(held, 2.0) < 0.005
    assert "outside the arm's reach" in p.status["model_refused"], p.status
    # (Its check may end within one loop period, before any status shows it as loading; the
    # proven model's below takes longer and is seen.)
    assert p.status["model_path"] == bundled[0]
    assert p.spin_until(lambda: "outside the arm's reach" in p.diagnostics.get("message", ""),
                        5.0), p.diagnostics

    # Not a file that could be a model: refused with what it is, nothing read.
    for k, (path, reason) in enumerate([("/dev/zero", "a character device"),
                                        (str(Path(far[0]).with_name("missing.npz")),
                                         "does not exist")], start=2):
        p.announce.publish(String(data=path))
        assert p.spin_until(lambda k=k: p.refused() == k, 10.0), p.status
        assert reason in p.status["model_refused"], p.status
        assert p.farthest(held, 1.0) < 0.005
    assert p.status["model_path"] == bundled[0]

    # 3 cm away, proven: taken, and the hand goes to its x*.
    p.announce.publish(String(data=near[0]))
    start = time.monotonic()
    assert p.spin_until(lambda: p.status.get("model_path") == near[0], 20.0), p.status
    taken = time.monotonic() - start
    assert p.spin_until(lambda: p.distance(near[1]) < 0.005, 20.0 - taken), \
        (p.distance(near[1]), p.status)
    print(f"3 cm model taken {taken:.1f} s after its announcement, hand within 5 mm of its x* "
          f"after {time.monotonic() - start:.1f} s")
    assert p.refused() == 3 and near[0] in p.loading_seen
    assert p.status["goal"] == pytest.approx(list(near[1]), abs=1e-9)

    assert len(p.stamps) > 500, len(p.stamps)  # a command every period, over > 5 s
    gaps = np.diff(p.stamps)
    print(f"{len(p.stamps)} joint commands, gaps: median {1e3 * np.median(gaps):.1f} ms, "
          f"largest {1e3 * gaps.max():.1f} ms")
    assert gaps.max() <= MAX_GAP, np.sort(gaps)[-5:]
