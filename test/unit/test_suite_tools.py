"""The suite's own machinery: modules handed out longest first, fixtures built once a run."""
import json
import multiprocessing
import types
from pathlib import Path

from support.suite_tools import MODULE_COSTS, longest_first, module_costs, once_a_run, run_folder


def _items(*names):
    return [types.SimpleNamespace(path=Path("/t") / name, nodeid=f"{name}::{i}")
            for i, name in enumerate(names)]


def test_modules_go_longest_first_and_keep_their_own_order():
    items = _items("a.py", "a.py", "b.py", "c.py", "c.py", "d.py")
    ordered = longest_first(items, {"a.py": 1.0, "b.py": 9.0, "c.py": 5.0})
    # d.py is unknown: it counts as the median of the known (5.0) and stays behind c.py, which
    # came first in collection order.
    assert [i.nodeid for i in ordered] == ["b.py::2", "c.py::3", "c.py::4", "d.py::5",
                                           "a.py::0", "a.py::1"]
    assert longest_first(items, {}) == items


def test_the_shipped_costs_name_existing_test_modules():
    costs = module_costs()
    assert costs, f"{MODULE_COSTS} is missing or empty"
    modules = {p.name for p in MODULE_COSTS.parents[1].rglob("test_*.py")}
    assert set(costs) <= modules, f"stale entries: {sorted(set(costs) - modules)}"
    assert all(v >= 0 for v in costs.values())
    assert json.loads(MODULE_COSTS.read_text()) == costs


def _build(folder):
    (folder / "data.txt").write_text("built")
    with open(folder.parent / "builds.log", "a") as log:  # one line per build
        log.write("x\n")
    return {"file": folder / "data.txt", "names": [str(folder / "data.txt"), "other"]}


def _use(base, queue):
    result = once_a_run(Path(base), "thing", _build)
    queue.put((str(result["file"]), result["names"], Path(result["file"]).read_text()))


def test_a_fixture_is_built_once_for_every_process_of_a_run(tmp_path):
    queue = multiprocessing.get_context("spawn").Queue()
    procs = [multiprocessing.get_context("spawn").Process(target=_use, args=(tmp_path, queue))
             for _ in range(3)]
    for p in procs:
        p.start()
    results = [queue.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    assert (tmp_path / "builds.log").read_text() == "x\n", "built more than once"
    final = str(tmp_path / "thing" / "data.txt")
    # Every process gets the paths where the files ended up, not the build's folder.
    assert results == [(final, [final, "other"], "built")] * 3
    assert not (tmp_path / "thing.partial").exists()


def test_a_failed_build_leaves_nothing_and_the_next_caller_builds(tmp_path):
    def failing(folder):
        (folder / "half").write_text("")
        raise RuntimeError("broken build")

    try:
        once_a_run(tmp_path, "thing", failing)
    except RuntimeError:
        pass
    else:
        raise AssertionError("the build's error was swallowed")
    assert not (tmp_path / "thing").exists()
    assert once_a_run(tmp_path, "thing", lambda f: 7) == 7


def test_the_run_folder_is_shared_by_the_workers_of_a_run(tmp_path, monkeypatch):
    factory = types.SimpleNamespace(getbasetemp=lambda: tmp_path / "popen-gw1")
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw1")
    assert run_folder(factory) == tmp_path
    monkeypatch.delenv("PYTEST_XDIST_WORKER")
    assert run_folder(factory) == tmp_path / "popen-gw1"
