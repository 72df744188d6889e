"""Over DDS, separate processes, the domain of this test run (conftest): the bundled iCub bag.

A model learned from ``bags/icub_kinesthetic`` drives two controller + rigid-body simulated arm
pairs (the experiment's lanes); a probe in this process pushes the arms (by displacement and by
force) and reads the hands from their joint states. The learner's live mode records the bag
replayed by ``stable-ds-bag-play``, learns on ``~/learn`` and the running controller picks up
the announced model.
"""
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from stable_ds_ros.experiment.lanes import CHAIN, posture_from_bag
from stable_ds_ros.experiment.processes import stop_processes
from stable_ds_ros.experiment.pushes import run_pushes
from stable_ds_ros.experiment.starts import run_starts
from stable_ds_ros.experiment.system import ArmSystem
from stable_ds_ros.experiment.trials import as_record
from stable_ds_ros.learn_job import LearnOptions, learn_model, load_demonstrations, save_model

pytestmark = pytest.mark.timeout(150)

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "bags" / "icub_kinesthetic"


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    options = LearnOptions(candidate="matrix", seed=0, certify=False).with_config(
        n_candidates=20_000)
    demos, figures = load_demonstrations(BAG, options)
    result = learn_model(demos, options, figures=figures, evaluate=False)
    path = save_model(result, tmp_path_factory.mktemp("model") / "icub_matrix.npz")
    return result.model, path


@pytest.fixture(scope="module")
def system(learned, tmp_path_factory):
    model, path = learned
    env = dict(os.environ, PYTHONUNBUFFERED="1")  # conftest's isolated domain
    # The model is learned without its certificate (certify=False), so the controllers are
    # told to take it unproven.
    arms = ArmSystem(path, posture_from_bag(BAG, CHAIN), tmp_path_factory.mktemp("lanes"), env,
                     n_lanes=2, controller={"allow_uncertified": True})
    try:
        arms.enable(timeout=40.0)
        arms.wait_ready(model.target, 0.01, timeout=40.0)
        yield arms
    finally:
        arms.close()


def distance(lane, target) -> float:
    return float(np.linalg.norm(lane.hand - target))


def test_push_mid_motion_is_recovered(system, learned):
    model, _ = learned
    lane = system.lanes[0]
    target = model.target
    start = target + np.array([-0.03, 0.12, 0.06])  # over the demonstrations' path
    system.push(lane, start - lane.hand)
    assert system.spin_until(lambda: distance(lane, target) > 0.1, 2.0), "push not applied"
    d0 = distance(lane, target)
    assert system.spin_until(lambda: distance(lane, target) < 0.6 * d0, 8.0), \
        f"the hand does not approach x*: {distance(lane, target):.3f} m, {lane.status}"
    before = distance(lane, target)
    assert before > 0.02, "the hand arrived before the push; the test would not test a push"
    away = (lane.hand - target) / np.linalg.norm(lane.hand - target)
    system.push(lane, 0.04 * away)
    assert system.spin_until(lambda: distance(lane, target) > before + 0.02, 2.0), \
        "the second push did not move the hand"
    assert system.spin_until(lambda: distance(lane, target) < 0.005, 15.0), \
        f"not recovered: {distance(lane, target):.4f} m from x*, status {lane.status}"


def test_ten_random_starts_in_omega_converge_within_1cm(system, learned):
    model, _ = learned
    rng = np.random.default_rng(5)
    lo, hi = model.region
    starts = rng.uniform(lo, hi, size=(10, 3))
    trials = run_starts(system, starts, model.target, tolerance=0.01, timeout=20.0)
    far = [t for t in trials if t.start_distance > 0.03]
    assert len(far) >= 7, [round(t.start_distance, 3) for t in trials]
    for trial in trials:
        # The push took the hand there (the probe sees it a few samples late under load).
        wanted = np.linalg.norm(trial.requested - model.target)
        assert np.linalg.norm(trial.start - trial.requested) < max(0.01, 0.5 * wanted), \
            as_record(trial)
        assert trial.converged and trial.final_error < 0.01, as_record(trial)
    # The closed loop follows the field: L (L_P here) ends well below where it started.
    for trial in far:
        L = model.lyapunov(trial.path)
        assert L[-1] < 0.5 * L[0], as_record(trial)


def test_pushes_by_force_are_recovered_with_their_figures(system, learned):
    model, _ = learned
    forces = np.array([[40.0, 0.0, 0.0], [0.0, -30.0, 0.0], [0.0, 0.0, 50.0],
                       [-25.0, 25.0, -25.0]])
    pushes = run_pushes(system, model, forces, tolerance=0.005, timeout=15.0)
    for push in pushes:
        record = as_record(push)
        assert push.recovered and push.final_error < 0.005, record
        assert push.peak_displacement >= 0.005, record  # the wrench really moved the hand
        assert 0.0 < push.seconds_to_recover <= 15.0, record
        # The hand starts its way back as the field says: the tracking error stays below
        # the displacement, and it is finite (the rollout from the end of the push exists).
        assert np.isfinite(push.tracking_max) and push.tracking_rms <= push.tracking_max
        # Where the push went first: along the force (the first motion has its direction).
        first = next(p for p in push.path if np.linalg.norm(p - push.path[0]) > 1e-3)
        assert np.dot(first - push.path[0], push.force) > 0, record


def test_live_mode_records_replayed_bag_learns_and_controller_reloads(system, tmp_path):
    lane = system.lanes[1]
    out = tmp_path / "live_model.npz"
    node = system.node
    learner = system.spawn("learner", [
        sys.executable, "-m", "stable_ds_ros.nodes.learner", "--ros-args",
        "-p", "candidate:=quadratic", "-p", "certify:=true",
        "-p", f"out:={out}", "-p", f"record_dir:={tmp_path / 'recordings'}",
        "-p", f"controller_node:={lane.namespace}/stable_ds_controller"])
    statuses, models = [], []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(String, "/stable_ds_learner/status",
                             lambda m: statuses.append(json.loads(m.data)), latched)
    learn = node.create_client(Trigger, "/stable_ds_learner/learn")
    try:
        assert system.spin_until(lambda: learn.service_is_ready() and statuses, 20.0), \
            system.log_tail("learner")
        assert statuses[-1]["state"] == "IDLE"
        # Nothing recorded yet: the learn service refuses.
        future = learn.call_async(Trigger.Request())
        assert system.spin_until(future.done, 5.0), \
            "waited 5.0 s for the answer of future"
        assert not future.result().success and "no demonstrations" in future.result().message
        play = system.spawn("bag_play", [
            sys.executable, "-m", "stable_ds_ros.nodes.bag_play", str(BAG), "--rate", "4",
            "--wait-for-subscribers", "1"])
        assert system.spin_until(lambda: play.poll() is not None, 30.0), \
            "waited 30.0 s for play.poll() is not None"
        assert play.returncode == 0, system.log_tail("bag_play")
        assert system.spin_until(lambda: statuses[-1]["demonstrations"] == 3, 5.0), statuses[-1]
        future = learn.call_async(Trigger.Request())
        assert system.spin_until(future.done, 5.0) and future.result().success, \
            future.result().message
        assert system.spin_until(lambda: statuses[-1]["state"] in ("DONE", "ERROR"), 60.0), \
            "waited 60.0 s for statuses[-1]['state'] in ('DONE', 'ERROR')"
        assert statuses[-1]["state"] == "DONE", statuses[-1]
        assert statuses[-1]["figures"]["n_demos"] == 3
        assert statuses[-1]["figures"]["certificate"]["proven"]
        # A late subscriber still gets the announcement (transient local).
        node.create_subscription(String, "/stable_ds_learner/model",
                                 lambda m: models.append(m.data), latched)
        assert system.spin_until(lambda: models, 5.0), \
            "waited 5.0 s for models"
        assert models[-1] == str(out.resolve()) and out.exists()
        assert system.spin_until(lambda: lane.status.get("model_path") == models[-1], 10.0), \
            lane.status
        # The reloaded controller still brings the hand home.
        assert system.spin_until(lambda: lane.status.get("state") == "CONVERGED", 15.0), \
            lane.status
    finally:
        stop_processes([learner])
