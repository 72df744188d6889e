"""Learning other arms from JointState bags that carry every joint of the URDF, shuffled.

Panda and UR5 (the session fixture ``arm_models``) and the iCub: the model's x* is the hand at
the bag's end posture (forward kinematics of the generator's joints, an independent path from
the learner's) within 5 mm, and the model records the chain it was learned on. The one-shot CLI
takes the robot from the shared table's flags.
"""
import numpy as np
import pytest

from stable_ds_ros.bags import BagReader
from stable_ds_ros.learning import StableDS
from stable_ds_ros.robot.identity import chain_digest

from support.arms import ARMS, description, learn, teach

pytestmark = pytest.mark.timeout(600)


def _orders(bag):
    orders = set()
    for _, msg, _ in BagReader(bag).messages(["/joint_states"]):
        orders.add(tuple(msg.name))
        if len(orders) > 3:
            break
    return orders


@pytest.fixture(scope="module")
def icub_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("icub_arm")
    bag, end, _ = teach("icub", folder, seed=1)
    return str(learn("icub", bag, folder / "icub.npz")), bag, end


@pytest.mark.parametrize("name", ["panda", "ur5", "icub"])
def test_x_star_is_the_hand_at_the_end_posture_and_the_model_knows_its_chain(
        name, arm_models, icub_model):
    path, bag, end = icub_model if name == "icub" else arm_models[name]
    kin = description(name).kinematics()
    orders = _orders(bag)
    assert len(orders) > 1, "the joint order should change from message to message"
    assert all(set(o) == set(kin.model_joint_names) for o in orders)
    model = StableDS.load(path)
    error = np.linalg.norm(model.target - end)
    print(f"{name}: x* {np.round(model.target, 4)} is {error * 1000:.2f} mm from the hand at the "
          f"end posture")
    assert error < 0.005
    robot = StableDS.load_meta(path)["robot"]
    assert robot["kind"] == "chain" and robot["joints"] == list(kin.joints)
    assert (robot["ee_frame"], robot["base_frame"]) == (kin.ee_frame, kin.base_frame)
    assert robot["digest"] == chain_digest(kin)


def test_cli_learns_a_panda_bag_from_the_robot_flags(arm_models, tmp_path):
    from stable_ds_ros.cli.learn import main

    _, bag, end = arm_models["panda"]
    arm = ARMS["panda"]
    joints = description("panda").kinematics().joints
    out = tmp_path / "cli.npz"
    with pytest.raises(SystemExit) as done:
        main(["--bag", str(bag), "--robot-description", arm["urdf_path"], "--joints", *joints,
              "--ee-frame", arm["ee_frame"], "--base-frame", arm["base_frame"],
              "--out", str(out), "--quiet"])
    assert done.value.code == 0
    assert np.linalg.norm(StableDS.load(out).target - end) < 0.005
    assert StableDS.load_meta(out)["robot"]["robot"] == "panda"


def test_cli_refuses_another_arms_hand_frame_in_one_line(arm_models, tmp_path, capsys):
    from stable_ds_ros.cli.learn import main

    _, bag, _ = arm_models["ur5"]
    with pytest.raises(SystemExit) as done:
        main(["--bag", str(bag), "--urdf-path", ARMS["ur5"]["urdf_path"],
              "--ee-frame", "r_hand", "--out", str(tmp_path / "x.npz"), "--quiet"])
    assert done.value.code == 1
    err = capsys.readouterr().err
    assert "ee_frame" in err and "r_hand" in err and len(err.strip().splitlines()) == 1
