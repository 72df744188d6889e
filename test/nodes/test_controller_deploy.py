"""Controller node in-process, deployment: enable, model hand-off, diagnostics, sim time."""

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rclpy.clock import ClockType
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from stable_ds_ros.nodes.controller import LATCHED, ControllerNode
from stable_ds_ros.nodes.diagnostics import ERROR, Diagnostics, Report
from stable_ds_ros.nodes.sim_arm import SimArmNode
from stable_ds_ros.robot.control import State, ramp_gain

from support.reaching import TARGET_POSTURE
from support.rostools import in_process_ros

pytestmark = pytest.mark.timeout(90)
NS = "/n1"
POSTURE = [float(v) for v in TARGET_POSTURE]


@pytest.fixture()
def ros():
    with in_process_ros() as (context, add, spin_until):
        yield context, add, spin_until, add(rclpy.create_node("probe", context=context))


def _controller(context, model_path="", **overrides):
    params = [Parameter("model_path", value=str(model_path)),
              Parameter("rest_positions", value=POSTURE),
              Parameter("trajectory_topic", value="joint_trajectory_controller/joint_trajectory")]
    params += [Parameter(k, value=v) for k, v in overrides.items()]
    return ControllerNode(context=context, namespace=NS, parameter_overrides=params)


def _sim(context, posture=POSTURE, **overrides):
    params = [Parameter("initial_positions", value=list(posture))]
    params += [Parameter(k, value=v) for k, v in overrides.items()]
    return SimArmNode(context=context, namespace=NS, parameter_overrides=params)


class Watch:
    """Every command topic of the namespace, the diagnostics by name."""

    def __init__(self, probe):
        self.commands, self.twists, self.other = [], [], []
        self.diagnostics = {}
        probe.create_subscription(JointState, f"{NS}/stable_ds_controller/joint_command",
                                  self.commands.append, 100)
        probe.create_subscription(TwistStamped, f"{NS}/stable_ds_controller/velocity_command",
                                  self.twists.append, 100)
        probe.create_subscription(Float64MultiArray, f"{NS}/forward_position_controller/commands",
                                  self.other.append, 100)
        probe.create_subscription(JointTrajectory,
                                  f"{NS}/joint_trajectory_controller/joint_trajectory",
                                  self.other.append, 100)
        probe.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.reports = 0

    def _on_diag(self, msg):
        for status in msg.status:
            self.diagnostics[status.name] = status
            self.reports += 1

    def diag(self, node="stable_ds_controller"):
        status = self.diagnostics.get(f"{NS}/{node}")
        if status is None:
            return None, {}
        return status.level[0], {kv.key: kv.value for kv in status.values}

    def total(self):
        return len(self.commands) + len(self.twists) + len(self.other)


def _call(probe, spin_until, data):
    client = probe.create_client(SetBool, f"{NS}/stable_ds_controller/enable")
    assert spin_until(client.service_is_ready)
    future = client.call_async(SetBool.Request(data=data))
    assert spin_until(future.done)
    return future.result()


def test_disabled_commands_nothing_enable_ramps_in_disable_holds(ros, model_files):
    context, add, spin_until, probe = ros
    watch = Watch(probe)
    ctrl = add(_controller(context, model_files["b"][0]))  # target 1 cm off: it must move
    sim = add(_sim(context))
    assert spin_until(lambda: watch.diag()[1].get("state") == "DISABLED"
                      and ctrl.controller.q_meas is not None, 30.0)
    seen = watch.reports
    assert spin_until(lambda: watch.reports >= seen + 3, 10.0)  # a while of being disabled
    assert watch.total() == 0
    chain = ctrl.kinematics.select(sim.arm.names, sim.arm.positions)
    np.testing.assert_allclose(chain, POSTURE, atol=1e-12)  # nothing moved the arm

    answer = _call(probe, spin_until, True)
    assert answer.success and "ramp" in answer.message
    assert spin_until(lambda: len(watch.commands) >= 40, 5.0)
    first = watch.commands[0]
    np.testing.assert_allclose(first.position, chain, atol=1e-12)  # starts where the arm is
    assert not np.any(first.velocity)
    # The ramp follows the loop's clock (header stamps), whatever the executor's timing here:
    # every joint speed stays under ramp_gain(t) x joint_velocity_limit.
    t = np.array([c.header.stamp.sec + 1e-9 * c.header.stamp.nanosec for c in watch.commands])
    speeds = np.array([np.abs(np.asarray(c.velocity)).max() for c in watch.commands])
    limit = ctrl.get_parameter("joint_velocity_limit").value
    envelope = np.array([ramp_gain(dt, 0.2) for dt in t - t[0]]) * limit
    assert np.all(speeds <= envelope + 0.02 * limit), np.c_[t - t[0], speeds, envelope][:25]
    assert speeds.max() > 0.3 * limit  # the field does move the arm
    assert len(watch.other) >= 2  # forward and trajectory topics carry commands too

    answer = _call(probe, spin_until, False)
    assert answer.success and "holding" in answer.message
    seen = watch.reports
    assert spin_until(lambda: watch.reports >= seen + 3, 10.0)
    n = len(watch.commands)
    hold = watch.commands[-1]  # the last command: the measured joints, zero velocity
    assert not np.any(hold.velocity)
    assert spin_until(lambda: np.abs(ctrl.kinematics.select(sim.arm.names, sim.arm.positions)
                                     - hold.position).max() < 1e-6, 5.0)  # the arm stops there
    assert np.abs(np.asarray(hold.position) - watch.commands[-2].position).max() < 0.05
    seen = watch.reports
    assert spin_until(lambda: watch.reports >= seen + 2, 10.0)
    assert len(watch.commands) == n and watch.diag()[1]["state"] == "DISABLED"
    assert _call(probe, spin_until, False).success  # already disabled: still the asked state


def test_enable_without_a_model_is_refused(ros):
    context, add, spin_until, probe = ros
    watch = Watch(probe)
    add(_controller(context, ""))
    answer = _call(probe, spin_until, True)
    assert not answer.success and "no model" in answer.message
    assert spin_until(lambda: watch.diag()[1].get("state") == "NO_MODEL")
    level, values = watch.diag()
    assert level == 1 and values["code"] == str(int(State.NO_MODEL)) and values["model_path"] == ""


def test_announced_models_are_loaded_refused_and_swapped_without_a_jump(ros, model_files):
    context, add, spin_until, probe = ros
    watch = Watch(probe)
    announce = probe.create_publisher(String, f"{NS}/stable_ds_learner/model", LATCHED)
    announce.publish(String(data=str(model_files["a"][0])))
    # Started after the announcement: transient local hands it the latest model.
    ctrl = add(_controller(context, "", autostart=True))
    add(_sim(context))
    assert spin_until(lambda: watch.diag()[1].get("model_path") == str(model_files["a"][0]),
                      30.0)
    assert ctrl.get_parameter("model_path").value == str(model_files["a"][0])
    assert spin_until(lambda: watch.diag()[1].get("state") == "CONVERGED", 10.0), watch.diag()
    running = ctrl.controller.model

    announce.publish(String(data=str(model_files["corrupt"][0])))
    assert spin_until(lambda: "refused" in watch.diag()[1].get("model_refused", ""), 5.0)
    assert ctrl.controller.model is running
    # WARN for the refusal (a loaded machine may halt the loop on a late state for a moment:
    # STALE then, so the level is waited for).
    assert spin_until(lambda: watch.diag()[0] == 1, 5.0), watch.diag()
    level, values = watch.diag()
    assert level == 1 and values["model_path"] == str(model_files["a"][0])
    assert "refused" in watch.diagnostics[f"{NS}/stable_ds_controller"].message

    # Swap to a field whose target is 1 cm away while enabled: the velocity blends in.
    start = len(watch.twists)
    announce.publish(String(data=str(model_files["b"][0])))
    # Checked off the loop: the swap comes a proof later, somewhere after ``start``.
    assert spin_until(lambda: ctrl.model_path == str(model_files["b"][0]), 30.0)
    swapped = len(watch.twists)
    assert spin_until(lambda: watch.diag()[1].get("model_path") == str(model_files["b"][0]), 5.0)
    assert watch.diag()[1]["model_refused"] == ""
    assert spin_until(lambda: len(watch.twists) >= swapped + 60, 5.0)
    v = np.array([[t.twist.linear.x, t.twist.linear.y, t.twist.linear.z]
                  for t in watch.twists[start:swapped + 60]])
    steps = np.linalg.norm(np.diff(v, axis=0), axis=1)
    peak = np.linalg.norm(v, axis=1).max()
    assert peak > 1e-3, "the new field does not move the hand; the test would test nothing"
    # The blend follows the loop's clock, whatever the executor's timing here (ticks 20-60 ms
    # apart on this loaded machine): per step at most the smoothstep's steepest slope
    # (1.5 / enable_ramp) times the time between the stamps (+ 40 ms: a stamp is taken at
    # publication, the blend's time at the start of the tick, and the two drift apart by tens of
    # ms under load) times the change; a jump would be the whole change in one step.
    stamps = np.array([t.header.stamp.sec + 1e-9 * t.header.stamp.nanosec
                       for t in watch.twists[start:swapped + 60]])
    bound = 1.5 * (np.diff(stamps) + 0.04) / 0.2 * peak
    assert np.all(steps <= bound), np.c_[steps, bound][steps > bound]


def test_diagnostics_follow_the_diagnostic_updater_conventions(ros, model_files):
    context, add, spin_until, probe = ros
    watch = Watch(probe)
    ctrl = add(_controller(context, model_files["a"][0]))
    sim = add(_sim(context))
    # The model is checked off the loop: once it runs and a joint state came, a report later
    # the disabled controller is OK.
    assert spin_until(lambda: watch.diag()[1].get("state") == "DISABLED"
                      and ctrl.controller.q_meas is not None
                      and watch.diag("stable_ds_sim_arm")[0] is not None, 30.0), watch.diag()
    seen = watch.reports
    assert spin_until(lambda: watch.reports >= seen + 2, 10.0)
    assert ctrl.diagnostics.name == "/n1/stable_ds_controller"
    assert ctrl.diagnostics.publisher.topic_name == "/diagnostics"
    for node in (ctrl, sim):  # >= 1 Hz on a steady clock (it runs on when /clock stops)
        assert node.diagnostics.timer.timer_period_ns <= 1_000_000_000
        assert node.diagnostics.timer.clock.clock_type == ClockType.STEADY_TIME
    # OK while the joint state is fresh. The simulated arm is spun by this test's executor:
    # when the process starves (a loaded machine) a report can find the newest state older
    # than state_timeout, and then it must say WARN and how old the state is. Reports are
    # taken until an OK one (each judged as it comes).
    warned = []

    def ok_report():
        level, values = watch.diag()
        message = watch.diagnostics[f"{NS}/stable_ds_controller"].message
        assert values["state"] == "DISABLED" and level in (0, 1), (level, message)
        if level == 1:
            assert "joint state" in message and "s old" in message, message
            warned.append(message)
        return level == 0

    assert spin_until(ok_report, 10.0), warned
    level, values = watch.diag()
    assert {"state", "code", "model_path", "certificate", "loop_rate", "state_age",
            "invalid_states", "commands", "models_loaded", "models_refused"} <= set(values)
    assert 0.0 <= float(values["state_age"]) < 1.0
    assert spin_until(lambda: watch.diag("stable_ds_sim_arm")[0] == 0, 10.0), \
        watch.diagnostics[f"{NS}/stable_ds_sim_arm"].message
    level, values = watch.diag("stable_ds_sim_arm")
    assert values["state"] == "SIMULATING" and int(values["steps"]) > 0


def test_diagnostics_helper_rejects_bad_levels_and_survives_a_failing_task(ros):
    context, add, _, probe = ros
    with pytest.raises(ValueError, match="Report.level"):
        Report(7, "seven")
    with pytest.raises(ValueError, match="period"):
        Diagnostics(probe, lambda: Report(0, "ok"), period=0.0)

    def broken():
        raise RuntimeError("sensor unplugged")

    status = Diagnostics(probe, broken).update()
    assert isinstance(status, DiagnosticStatus) and status.level[0] == ERROR
    assert "sensor unplugged" in status.message and status.name == "/probe"


def test_a_stopped_clock_halts_under_sim_time_and_shows_in_the_diagnostics(ros, model_files):
    context, add, spin_until, probe = ros
    watch = Watch(probe)
    clock = probe.create_publisher(ClockMsg, "/clock", 10)
    ticks = {"ns": 1_000_000_000, "running": True}

    def advance():
        if ticks["running"]:
            ticks["ns"] += 10_000_000
            msg = ClockMsg()
            msg.clock.sec, msg.clock.nanosec = divmod(ticks["ns"], 1_000_000_000)
            clock.publish(msg)

    probe.create_timer(0.01, advance)
    ctrl = add(_controller(context, model_files["b"][0], use_sim_time=True, autostart=True))
    add(_sim(context, use_sim_time=True))
    assert spin_until(lambda: watch.diag()[1].get("state") in ("MOVING", "CONVERGED"), 30.0), \
        watch.diag()
    assert watch.diag()[0] == 0
    ticks["running"] = False  # /clock stops: the nodes' timers and stamps stand still
    assert spin_until(lambda: watch.diag()[1].get("state") == "HALT_STALE_STATE", 5.0), \
        watch.diag()
    assert watch.diag()[0] == 3  # STALE
    assert spin_until(lambda: watch.diag("stable_ds_sim_arm")[0] == 3, 3.0)
    assert ctrl.counters["watchdog_ticks"] > 0
    ticks["running"] = True
    assert spin_until(lambda: watch.diag()[1].get("state") in ("MOVING", "CONVERGED"), 10.0)
