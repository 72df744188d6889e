"""How the suite runs: fixtures built once a run for every worker, modules longest first."""
from __future__ import annotations

import fcntl
import json
import os
import pickle
import shutil
from pathlib import Path


def run_folder(tmp_path_factory) -> Path:
    """A folder shared by every process of this test run: the base temporary folder, or with
    pytest-xdist the parent of the workers' base folders."""
    root = tmp_path_factory.getbasetemp()
    return root.parent if os.environ.get("PYTEST_XDIST_WORKER") else root


def once_a_run(root: Path, name: str, build):
    """``build(folder)`` once for every process that shares ``root`` (:func:`run_folder`: once
    a test run, the result shared by every worker process).

    The first caller builds in a folder of its own (a lock file: the others wait) and pickles
    the result; every caller, the first included, returns the unpickled result. ``build``
    writes its files into ``folder`` and returns what the tests need (paths, arrays). A build
    that raises leaves no result: the next caller builds again.
    """
    folder = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not (folder / "result.pickle").exists():
            partial = root / f"{name}.partial"
            shutil.rmtree(partial, ignore_errors=True)
            partial.mkdir()
            result = build(partial)
            with open(partial / "result.pickle", "wb") as f:
                pickle.dump(_relocate(result, partial, folder), f)
            os.replace(partial, folder)
        with open(folder / "result.pickle", "rb") as f:
            return pickle.load(f)


def _relocate(value, old: Path, new: Path):
    """``value`` with every path (str or Path) under ``old`` moved under ``new``, in tuples,
    lists and dicts."""
    if isinstance(value, (str, Path)) and Path(value).is_relative_to(old):
        moved = new / Path(value).relative_to(old)
        return moved if isinstance(value, Path) else str(moved)
    if isinstance(value, dict):
        return {k: _relocate(v, old, new) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return type(value)(_relocate(v, old, new) for v in value)
    return value


#: Seconds each test module took in a recent run (``benchmarks/test_costs.py`` writes it).
MODULE_COSTS = Path(__file__).with_name("module_costs.json")


def module_costs() -> dict[str, float]:
    """``{module file name: seconds}`` of :data:`MODULE_COSTS`; empty if it is missing."""
    try:
        return {str(k): float(v) for k, v in json.loads(MODULE_COSTS.read_text()).items()}
    except (OSError, ValueError):
        return {}


def longest_first(items, costs: dict[str, float]) -> list:
    """``items`` with whole modules ordered by their cost, the longest first (a module not in
    ``costs`` counts as the median module); the order inside a module is kept.

    pytest-xdist's ``loadfile`` hands out modules in collection order (with
    ``--no-loadscope-reorder``), so the longest start first and the run does not end with one
    worker on a long module while the other is idle.
    """
    default = sorted(costs.values())[len(costs) // 2] if costs else 0.0
    rank = {}
    for item in items:
        name = item.path.name
        rank.setdefault(name, costs.get(name, default))
    return sorted(items, key=lambda item: -rank[item.path.name])
