"""The layers of docs/architecture.md: imports only run downward.

Read with ast, so the test sees every import of every module, also those inside functions.
"""
import ast
import graphlib
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "stable_ds_ros"

#: What each layer may import of this package (besides itself and the package's __init__).
#: ``param_table`` (the row form of the parameter tables) imports nothing: every layer may.
ALLOWED = {
    "learning": set(),
    "robot": {"param_table"},
    "bags": {"param_table"},
    "demos": {"bags", "learning", "param_table", "robot"},
    "param_table": set(),
    "robot_params": {"param_table"},
    "controller_params": {"param_table", "robot", "robot_params"},
    "sim_arm_params": {"param_table", "robot", "robot_params"},
    "learn_params": {"demos", "learning", "param_table", "robot_params"},
    "learn_job": {"bags", "demos", "learn_params", "learning", "param_table", "robot",
                  "robot_params"},
    # The ROS nodes: thin shells over the layers below (their tables, the learning job, the
    # bags, the robot); never the experiment or the cli.
    "nodes": {"bags", "controller_params", "demos", "learn_job", "learn_params", "learning",
              "param_table", "robot", "robot_params", "sim_arm_params"},
    # The experiment of stable-ds-demo: it learns (learn_job), starts nodes as processes and
    # claims a DDS domain (nodes.domain), reads the bag's posture; no layer imports it but cli.
    "experiment": {"bags", "demos", "learn_job", "learning", "nodes", "robot"},
    # Entry points only (main, build_parser and their glue), on top of everything.
    "cli": {"bags", "demos", "experiment", "learn_job", "learn_params", "learning", "nodes",
            "param_table", "robot", "robot_params"},
}
#: Outside packages a layer must not import.
FORBIDDEN = {layer: {"rclpy"} for layer in (
    "learning", "robot", "demos", "param_table", "robot_params", "learn_params",
    "controller_params", "sim_arm_params")}


def _imports(path: Path) -> set[str]:
    """Absolute names of the modules ``path`` imports."""
    module = path.relative_to(PACKAGE.parent).with_suffix("").parts
    package = module if path.name == "__init__.py" else module[:-1]
    package = package[:-1] if package[-1] == "__init__" else package
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(package[: len(package) - (node.level - 1)])
                names.add(".".join(base + ([node.module] if node.module else [])))
            elif node.module:
                names.add(node.module)
    return names


def _layer(name: str) -> str | None:
    parts = name.split(".")
    return parts[1] if parts[0] == "stable_ds_ros" and len(parts) > 1 else None


def test_every_module_of_the_package_is_a_layer_with_a_rule():
    layers = {p.stem for p in PACKAGE.glob("*.py") if p.name != "__init__.py"} | \
        {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert layers == set(ALLOWED), \
        f"without a rule: {sorted(layers - set(ALLOWED))}; stale: {sorted(set(ALLOWED) - layers)}"


def test_the_layers_have_no_circle():
    order = graphlib.TopologicalSorter({layer: ALLOWED[layer] for layer in ALLOWED})
    assert list(order.static_order())  # raises CycleError on a circle


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_a_layer_imports_only_the_layers_below_it(layer):
    root = PACKAGE / layer
    files = sorted(root.rglob("*.py")) if root.is_dir() else [PACKAGE / f"{layer}.py"]
    assert files
    for path in files:
        for name in _imports(path):
            target = _layer(name)
            assert target in (None, layer) or target in ALLOWED[layer], \
                f"{path.relative_to(PACKAGE)} imports {name} ({layer} may import {ALLOWED[layer]})"
            top = name.split(".")[0]
            assert top not in FORBIDDEN.get(layer, set()), \
                f"{path.relative_to(PACKAGE)} imports {name}"


#: What a test may take from the console programs of ``stable_ds_ros.cli``: their entry points.
CLI_ENTRY_POINTS = {"main", "build_parser"}


def _absolute_imports(path: Path) -> list[tuple[str, list[str]]]:
    """``(module, names)`` of each absolute import in ``path`` (names empty for ``import x``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            found.append((node.module, [a.name for a in node.names]))
    return found


def _is_cli(name: str) -> bool:
    return name == "stable_ds_ros.cli" or name.startswith("stable_ds_ros.cli.")


def test_the_package_and_the_benchmarks_never_import_the_cli():
    outside = [p for p in PACKAGE.rglob("*.py") if "cli" not in p.relative_to(PACKAGE).parts]
    benchmarks = sorted((PACKAGE.parent / "benchmarks").glob("*.py"))
    assert outside and benchmarks
    for path in outside:
        cli = sorted(n for n in _imports(path) if _is_cli(n))
        assert not cli, f"{path.relative_to(PACKAGE)} imports {cli}: cli/ holds entry points only"
    for path in benchmarks:
        cli = sorted(n for n, _ in _absolute_imports(path) if _is_cli(n))
        assert not cli, f"benchmarks/{path.name} imports {cli}: import the library instead"


def test_tests_take_only_entry_points_from_the_cli():
    tests = sorted(PACKAGE.parent.joinpath("test").rglob("*.py"))
    assert len(tests) > 10
    for path in tests:
        for module, names in _absolute_imports(path):
            if not _is_cli(module):
                continue
            where = path.relative_to(PACKAGE.parent)
            assert module != "stable_ds_ros.cli" and names, \
                f"{where} imports the module(s) {names or module}: take main or build_parser"
            assert set(names) <= CLI_ENTRY_POINTS, \
                f"{where} takes {sorted(set(names) - CLI_ENTRY_POINTS)} from {module}: only " \
                f"{sorted(CLI_ENTRY_POINTS)}"


def test_the_check_sees_relative_imports():
    # robot/control.py imports ArmKinematics relatively: the parser must resolve it.
    assert "stable_ds_ros.robot.kinematics" in _imports(PACKAGE / "robot" / "control.py")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _lazy_homes(path: Path) -> dict[str, str]:
    """A lazy package's ``_HOME`` (name -> submodule), read from its ``__init__.py``."""
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "_HOME"
                                                for t in node.targets):
            return ast.literal_eval(node.value)
    return {}


def _import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (anywhere in it, type-only imports too).

    ``from pkg import name`` counts as an import of ``pkg.name`` when that is a module, or of
    the module a lazy package's ``_HOME`` loads ``name`` from; else of ``pkg`` itself.
    """
    paths = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    homes = {name: _lazy_homes(p) for name, p in paths.items() if p.name == "__init__.py"}
    graph = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                edges |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(base + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    lazy = homes.get(base, {}).get(alias.name)
                    edges.add(sub if sub in paths else f"{base}.{lazy}" if lazy else base)
        graph[name] = {e for e in edges if e in paths and e != name}
    return graph


def test_the_import_graph_has_no_cycle():
    graph = _import_graph()
    assert "stable_ds_ros.robot.kinematics" in graph["stable_ds_ros.robot.control"]
    assert "stable_ds_ros.demos.extract" in graph["stable_ds_ros.learn_job"]  # via the lazy name
    try:
        order = list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        pytest.fail(f"import cycle: {' -> '.join(exc.args[1])}")
    assert len(order) == len(graph)



#: The benchmark scripts every benchmark may import: where results go, what the machine is.
SHARED_BENCHMARK_HELPERS = {"results_log", "machine"}


def test_benchmarks_import_the_library_and_the_shared_helpers_only():
    benchmarks = PACKAGE.parent / "benchmarks"
    scripts = {p.stem for p in benchmarks.glob("*.py")}
    assert SHARED_BENCHMARK_HELPERS <= scripts and len(scripts) > 2
    for path in sorted(benchmarks.glob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        names = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                names.add(node.module.split(".")[0])
        other = (names & scripts) - SHARED_BENCHMARK_HELPERS - {path.stem}
        assert not other, f"benchmarks/{path.name} imports the benchmark script(s) {other}"
        assert "sys.path" not in path.read_text(), f"benchmarks/{path.name} edits sys.path"
