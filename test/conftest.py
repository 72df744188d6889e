"""Shared test setup: an isolated DDS domain for this run, headless plotting, shared fixtures,
and the order in which pytest-xdist hands out the test modules (longest first).

The tests lie in ``unit/`` (ROS-free), ``nodes/`` (in-process rclpy) and ``dds/`` (node
processes over DDS); their helpers in the package ``support`` (pytest.ini puts test/ on the path).
"""
import os
import types
from pathlib import Path

import pytest

from stable_ds_ros.nodes.domain import isolate

from support.suite_tools import longest_first, module_costs, once_a_run, run_folder

os.environ.setdefault("MPLBACKEND", "Agg")
# A DDS domain of this process's own (each pytest-xdist worker claims one), discovery on this
# machine only: parallel workers and runs never see each other. Node processes inherit it.
isolate()


@pytest.fixture(scope="session")
def model_files(tmp_path_factory):
    """Two learned and proven reaching fields, at TARGET and 1 cm away, and a corrupt file,
    made once a run (read them, do not change them).

    ``{name: (path, x*)}`` with names ``"a"``, ``"b"`` and ``"corrupt"`` (x* None).
    """
    return once_a_run(run_folder(tmp_path_factory), "model_files", _model_files)


def _model_files(folder: Path) -> dict:
    # Imported here, not at the top: the environment above is set before the package loads.
    from stable_ds_ros.learning import LearnerConfig
    from stable_ds_ros.learning.repair import certify_and_repair

    from support.reaching import TARGET, reaching_demos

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
    return once_a_run(run_folder(tmp_path_factory), "icub_model", _icub_model)


def _icub_model(folder: Path) -> str:
    from stable_ds_ros.learn_job import LearnOptions, learn_model, load_demonstrations, save_model

    bag = Path(__file__).resolve().parents[1] / "bags" / "icub_kinesthetic"
    options = LearnOptions(candidate="elm", seed=0)
    demos, figures = load_demonstrations(bag, options)
    result = learn_model(demos, options, figures=figures, evaluate=False)
    return str(save_model(result, folder / "icub_elm.npz").resolve())


@pytest.fixture(scope="session")
def arm_models(tmp_path_factory):
    """Panda and UR5 models learned from their teaching bags (every URDF joint, shuffled), once
    a run: ``{name: (model path, bag, hand at the bag's end posture)}``."""
    return once_a_run(run_folder(tmp_path_factory), "arm_models", _arm_models)


def _arm_models(folder: Path) -> dict:
    from support.arms import learn, teach

    models = {}
    for name in ("panda", "ur5"):
        bag, end, _ = teach(name, folder)
        models[name] = (str(learn(name, bag, folder / f"{name}.npz")), bag, end)
    return models


@pytest.fixture(scope="session")
def teaching_session(tmp_path_factory):
    """``teaching_session(seed, cfg) -> (bags, truth)``: ``demos.session_teaching``'s session,
    written once a test run and shared by every test that asks for it, also by the other
    pytest-xdist workers of the run (their base temporary folders share a parent)."""
    from support.sessions import shared_session

    root = run_folder(tmp_path_factory) / "teaching_sessions"
    root.mkdir(exist_ok=True)
    return lambda seed, cfg: shared_session(root, seed, cfg)


#: The folders whose tests talk over DDS: in-process rclpy nodes, node processes.
DDS_FOLDERS = ("nodes", "dds")


def _uses_dds(module) -> bool:
    """True for a test module that talks over DDS: it lies in ``nodes/`` or ``dds/``, or holds
    something of rclpy or of the node-process helpers (``support.rostools``)."""
    if Path(module.__file__).parent.name in DDS_FOLDERS:
        return True
    for value in vars(module).values():
        name = value.__name__ if isinstance(value, types.ModuleType) else \
            getattr(value, "__module__", None)
        if isinstance(name, str) and (name.split(".")[0] == "rclpy"
                                      or name.startswith("support.rostools")):
            return True
    return False


def pytest_collection_modifyitems(config, items):
    """Mark every test of a DDS module ``dds`` (``-m dds``: benchmarks/flake_hunt.py) and
    order the modules longest first (:func:`longest_first`)."""
    for item in items:
        if item.module is not None and _uses_dds(item.module):
            item.add_marker(pytest.mark.dds)
    items[:] = longest_first(items, module_costs())
