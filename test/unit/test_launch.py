"""Launch files, read without ``launch`` (not installable here): every name they use exists.

Each ``launch/*.launch.py`` is parsed (ast): every ``Node(executable=...)`` is a ``ros2 run``
name of setup.py's table, every parameter file is in ``config/``, every parameter set in a dict
is in the node's parameter file (or ``use_sim_time``), every ``LaunchConfiguration`` is declared
by a ``DeclareLaunchArgument``, and each file declares the arguments users pass
(``EXPECTED_ARGUMENTS``: namespace, model_path, use_sim_time, autostart; mode for teaching).
"""
import ast
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "launch"
EXPECTED_ARGUMENTS = {
    "arm.launch.py": {"namespace", "model_path", "use_sim_time", "autostart"},
    "teach.launch.py": {"mode", "namespace", "model_path", "use_sim_time", "autostart"},
}


def setup_table() -> dict:
    """``EXECUTABLES`` of setup.py, read as a literal (setup.py runs setup() when imported)."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and [t.id for t in node.targets
                                             if isinstance(t, ast.Name)] == ["EXECUTABLES"]:
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py has no EXECUTABLES table")


def _name(func) -> str:
    return func.id if isinstance(func, ast.Name) else getattr(func, "attr", "")


def _calls(tree, name):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and _name(n.func) == name]


def _first_str(call) -> str:
    arg = call.args[0]
    assert isinstance(arg, ast.Constant) and isinstance(arg.value, str), ast.dump(call)
    return arg.value


def _keyword(call, name):
    return next((k.value for k in call.keywords if k.arg == name), None)


def _yaml_parameters(file_name: str) -> set:
    data = yaml.safe_load((ROOT / "config" / file_name).read_text())
    (_key, body), = data.items()
    return set(body["ros__parameters"])


@pytest.mark.parametrize("file_name", sorted(EXPECTED_ARGUMENTS))
def test_launch_file_names_only_what_exists(file_name):
    path = LAUNCH / file_name
    tree = ast.parse(path.read_text(), filename=str(path))
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
               for n in tree.body)
    declared = {_first_str(c) for c in _calls(tree, "DeclareLaunchArgument")}
    used = {_first_str(c) for c in _calls(tree, "LaunchConfiguration")}
    assert used <= declared, f"undeclared arguments {used - declared}"
    assert EXPECTED_ARGUMENTS[file_name] <= declared, EXPECTED_ARGUMENTS[file_name] - declared
    table = setup_table()
    nodes = _calls(tree, "Node")
    assert nodes
    for call in nodes:
        package = _keyword(call, "package")
        assert isinstance(package, ast.Name) and package.id == "PACKAGE" or (
            isinstance(package, ast.Constant) and package.value == "stable_ds_ros")
        executable = _keyword(call, "executable").value
        assert executable in table, f"{executable} not in setup.py"
        params = _keyword(call, "parameters")
        files = [c for c in ast.walk(params) if isinstance(c, ast.Constant)
                 and isinstance(c.value, str) and c.value.endswith(".yaml")]
        allowed = {"use_sim_time"}
        for const in files:
            assert (ROOT / "config" / const.value).is_file(), const.value
            allowed |= _yaml_parameters(const.value)
        for mapping in (n for n in ast.walk(params) if isinstance(n, ast.Dict)):
            keys = {k.value for k in mapping.keys}
            assert keys <= allowed, f"{executable}: parameters {keys - allowed} unknown"


@pytest.mark.parametrize("file_name, module", [("controller.yaml", "controller_params"),
                                               ("sim_arm.yaml", "sim_arm_params")])
def test_shipped_yaml_applies_in_any_namespace_and_mirrors_the_table(file_name, module):
    import importlib

    data = yaml.safe_load((ROOT / "config" / file_name).read_text())
    (key, _), = data.items()
    node = {"controller_params": "stable_ds_controller",
            "sim_arm_params": "stable_ds_sim_arm"}[module]
    assert key == f"/**/{node}"
    defaults = importlib.import_module(f"stable_ds_ros.{module}").DEFAULTS
    assert _yaml_parameters(file_name) == set(defaults)
    values = data[key]["ros__parameters"]
    for name, default in defaults.items():
        assert values[name] == default, name


def test_learner_yaml_applies_in_any_namespace_and_mirrors_the_table():
    from stable_ds_ros.learn_params import DEFAULTS

    data = yaml.safe_load((ROOT / "config" / "learner.yaml").read_text())
    (key, body), = data.items()
    assert key == "/**/stable_ds_learner"
    assert body["ros__parameters"] == DEFAULTS
    relative = ("topic", "marker_topic", "controller_node")
    assert not any(DEFAULTS[name].startswith("/") for name in relative)
    assert DEFAULTS["model_topic"].startswith("~/")


def test_recorder_arguments_of_the_teach_launch_are_its_options():
    from stable_ds_ros.nodes.record import build_parser

    tree = ast.parse((LAUNCH / "teach.launch.py").read_text())
    (record,) = [c for c in _calls(tree, "Node") if _keyword(c, "executable").value == "record"]
    words = [e.value if isinstance(e, ast.Constant) else "VALUE"
             for e in _keyword(record, "arguments").elts]
    options = build_parser().parse_args(words)
    assert options.topics == ["joint_states", "demonstration"]  # relative: in the namespace
    assert options.marker_topic == "demonstration" and options.out == "VALUE"
