"""``colcon build`` of a copy of the package: the layout ``ros2 run`` relies on, executables
answer --help."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(150)

ROOT = Path(__file__).resolve().parents[2]
EXECUTABLES = ("learner", "controller", "sim_arm", "bag_play", "record")
#: What the package build reads; the copy leaves out the venv, .git, egg-info and caches.
SOURCES = ("package.xml", "setup.py", "setup.cfg", "resource", "stable_ds_ros", "config", "bags",
           "launch")


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = Path(sys.executable).with_name("colcon")
    assert colcon.exists(), \
        f"colcon not in the venv ({colcon}); pip install colcon-common-extensions"
    work = tmp_path_factory.mktemp("colcon")
    src = work / "src" / "stable_ds_ros"
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc", "*.so")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    proc = subprocess.run(
        [str(colcon), "--log-base", str(work / "log"), "build", "--base-paths", str(work / "src"),
         "--build-base", str(work / "build"), "--install-base", str(work / "install")],
        cwd=work, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return work / "install"


def test_layout(install):
    prefix = install / "stable_ds_ros"
    index = prefix / "share" / "ament_index" / "resource_index"
    assert (index / "packages" / "stable_ds_ros").is_file()
    share = prefix / "share" / "stable_ds_ros"
    assert (share / "package.xml").read_text() == (ROOT / "package.xml").read_text()
    for name in ("controller.yaml", "sim_arm.yaml", "learner.yaml"):
        assert (share / "config" / name).is_file(), name
    bag = share / "bags" / "icub_kinesthetic"
    assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.mcap"))
    for name in ("arm.launch.py", "teach.launch.py"):
        assert (share / "launch" / name).read_text() == (ROOT / "launch" / name).read_text()
    for exe in EXECUTABLES + ("stable-ds-controller", "stable-ds-sim-arm"):
        path = prefix / "lib" / "stable_ds_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    # colcon built the compiled extensions (the copy has only their sources)
    site = next((prefix / "lib").glob("python3*/site-packages"))
    for name in ("_activations", "_rollout"):
        assert list((site / "stable_ds_ros" / "learning").glob(f"{name}*.so")), name
    # Nothing lands on a bin/ of the prefix (that would be on PATH after sourcing).
    assert not (prefix / "bin").exists() or not any((prefix / "bin").iterdir())


def test_pip_venv_gets_only_the_prefixed_console_scripts():
    """This venv was made by ``pip install -e .``: the short names are not on its PATH."""
    from importlib.metadata import distribution

    scripts = {ep.name for ep in distribution("stable_ds_ros").entry_points
               if ep.group == "console_scripts"}
    assert scripts and all(name.startswith("stable-ds-") for name in scripts), scripts
    bin_dir = Path(sys.executable).parent
    assert (bin_dir / "stable-ds-controller").is_file()
    for exe in EXECUTABLES:
        assert not (bin_dir / exe).exists(), f"{exe} is on the venv's PATH ({bin_dir})"


def _installed_env(install: Path) -> dict:
    """What ``source install/setup.sh`` puts first: the installed package, its prefix."""
    site = next((install / "stable_ds_ros" / "lib").glob("python3*/site-packages"))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [str(install / "stable_ds_ros"), env.get("AMENT_PREFIX_PATH", "")]).rstrip(os.pathsep)
    return env, site


def test_installed_package_is_the_one_imported(install):
    env, site = _installed_env(install)
    proc = subprocess.run(
        [sys.executable, "-c", "import stable_ds_ros, ament_index_python.packages as a; "
         "print(stable_ds_ros.__file__); print(a.get_package_share_directory('stable_ds_ros'))"],
        env=env, cwd=install, capture_output=True, text=True, timeout=30)  # not the source tree
    assert proc.returncode == 0, proc.stderr
    module, share = proc.stdout.split()
    assert Path(module).is_relative_to(site)
    assert Path(share) == install / "stable_ds_ros" / "share" / "stable_ds_ros"


@pytest.mark.parametrize("exe", EXECUTABLES)
def test_executable_answers_help(install, exe):
    env, _ = _installed_env(install)
    program = install / "stable_ds_ros" / "lib" / "stable_ds_ros" / exe
    proc = subprocess.run([str(program), "--help"],
                          env=env, cwd=install, capture_output=True, text=True, timeout=10)
    assert proc.returncode == 0, proc.stdout[-1500:] + proc.stderr[-1500:]
    assert "usage" in proc.stdout.lower(), proc.stdout[:500]
