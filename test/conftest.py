"""Shared test setup: an isolated DDS domain for this run, headless plotting, shared fixtures."""
import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# One domain per test run, so parallel runs on this machine never see each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))


@pytest.fixture(scope="module")
def model_files(tmp_path_factory):
    """Two learned and proven reaching fields, at TARGET and 1 cm away, and a corrupt file.

    ``{name: (path, x*)}`` with names ``"a"``, ``"b"`` and ``"corrupt"`` (x* None).
    """
    # Imported here, not at the top: the environment above is set before the package loads.
    from reaching import TARGET, reaching_demos

    from stable_ds_ros.learning import LearnerConfig
    from stable_ds_ros.learning.repair import certify_and_repair

    folder = tmp_path_factory.mktemp("models")
    paths = {}
    for name, shift in (("a", 0.0), ("b", 0.01)):
        # The learner's path (learn, certify, repair): the controller refuses unproven models.
        model, cert = certify_and_repair(reaching_demos(TARGET + shift), candidate="quadratic",
                                         config=LearnerConfig(n_hidden=30, n_candidates=5000),
                                         seed=1, max_seconds=30.0)
        assert cert.proven, cert.summary()
        paths[name] = (folder / f"{name}.npz", model.target)
        model.save(paths[name][0])
    corrupt = folder / "corrupt.npz"
    corrupt.write_bytes(b"not a zip file")
    paths["corrupt"] = (corrupt, None)
    return paths


@pytest.fixture(scope="session")
def icub_model_path(tmp_path_factory):
    """The learner's default model of the bundled bag (L_ELM, certified), learned once a run."""
    from pathlib import Path

    from stable_ds_ros.learn_job import LearnOptions, learn_model, load_demonstrations, save_model

    bag = Path(__file__).resolve().parents[1] / "bags" / "icub_kinesthetic"
    options = LearnOptions(candidate="elm", seed=0)
    demos, figures = load_demonstrations(bag, options)
    result = learn_model(demos, options, figures=figures, evaluate=False)
    return str(save_model(result, tmp_path_factory.mktemp("icub") / "icub_elm.npz").resolve())


@pytest.fixture(scope="session")
def arm_models(tmp_path_factory):
    """Panda and UR5 models learned from their teaching bags (every URDF joint, shuffled), once
    a run: ``{name: (model path, bag, hand at the bag's end posture)}``."""
    from arms import learn, teach

    folder = tmp_path_factory.mktemp("arms")
    models = {}
    for name in ("panda", "ur5"):
        bag, end, _ = teach(name, folder)
        models[name] = (str(learn(name, bag, folder / f"{name}.npz")), bag, end)
    return models
