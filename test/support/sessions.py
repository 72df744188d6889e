"""Teaching sessions shared by the tests: each written once a test run, for every worker.

The session is :func:`stable_ds_ros.demos.session_teaching.write_session`'s;
:func:`shared_session` writes it once under a folder and hands the same bags and truth to every
later caller (the ``teaching_session`` fixture of conftest.py: once a test run, for all modules
and xdist workers).
"""
import fcntl
import hashlib
import os
import pickle
import shutil
from functools import cache
from pathlib import Path

from stable_ds_ros.demos.session_teaching import SessionConfig, write_session


@cache
def _kinematics():
    from stable_ds_ros.robot.kinematics import ArmKinematics
    return ArmKinematics(null_space_gain=0.2, velocity_limit=2.0)


def shared_session(root, seed: int, cfg: SessionConfig | None = None):
    """:func:`write_session` of ``(seed, cfg)`` (the default kinematics) under ``root``, written
    by the first caller and read back by the others, also by other processes (a lock file:
    one writes, the others wait). Returns the bags and the truth as ``write_session`` does."""
    cfg = SessionConfig() if cfg is None else cfg
    key = hashlib.sha256(repr((seed, cfg)).encode()).hexdigest()[:16]
    folder = Path(root) / f"session_{seed}_{key}"
    with open(Path(root) / f"session_{seed}_{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not (folder / "truth.pickle").exists():
            partial = folder.with_name(folder.name + ".partial")
            shutil.rmtree(partial, ignore_errors=True)
            bags, truth = write_session(partial, seed, cfg, _kinematics())
            with open(partial / "truth.pickle", "wb") as f:
                pickle.dump(([bag.name for bag in bags], truth), f)
            os.replace(partial, folder)
        with open(folder / "truth.pickle", "rb") as f:
            names, truth = pickle.load(f)
    return [folder / name for name in names], truth
