"""The parameter tables of the nodes: one per node, and what comes from it.

Each table's rows are well formed (description, a range for every number, a default of the
right type inside its range or choices); each node's shipped YAML holds exactly the declared
defaults; every robot file (panda.yaml, ur5.yaml) sets only declared parameters, inside their
ranges; the CLIs' flags default to the rows; a value outside a range is refused by the node's
validation, naming the parameter, the range and the value.
"""
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from stable_ds_ros.bags.options import PLAY_PARAMS, RECORD_PARAMS
from stable_ds_ros.controller_params import CONFIG_FIELDS, CONTROLLER_PARAMS
from stable_ds_ros.learn_params import LEARNER_PARAMS
from stable_ds_ros.param_table import check_value, defaults, flag_of, range_text
from stable_ds_ros.robot.control_config import CONFIG_PARAMS, ControllerConfig
from stable_ds_ros.robot_params import ROBOT_PARAMS
from stable_ds_ros.sim_arm_params import SIM_ARM_PARAMS

CONFIG = Path(__file__).resolve().parents[2] / "config"

#: Node name -> (its table, its base YAML); the recorder and the player are CLIs (no YAML).
NODES = {
    "stable_ds_controller": (CONTROLLER_PARAMS, "controller.yaml"),
    "stable_ds_sim_arm": (SIM_ARM_PARAMS, "sim_arm.yaml"),
    "stable_ds_learner": (LEARNER_PARAMS, "learner.yaml"),
}
TABLES = {"controller": CONTROLLER_PARAMS, "sim_arm": SIM_ARM_PARAMS, "learner": LEARNER_PARAMS,
          "record": RECORD_PARAMS, "bag_play": PLAY_PARAMS}
#: Numbers without a range: the play window, whose own check (PlayWindow) also takes None, and
#: whose duration < 0 means the whole bag.
NO_RANGE = {("bag_play", "start_offset"), ("bag_play", "playback_duration")}


def _sections(file_name: str) -> dict:
    """``{node name: ros__parameters}`` of a shipped parameter file (keys ``/**/<node>``)."""
    data = yaml.safe_load((CONFIG / file_name).read_text())
    sections = {}
    for key, body in data.items():
        assert key.startswith("/**/"), f"{file_name}: {key} does not apply in any namespace"
        sections[key[4:]] = body["ros__parameters"]
    return sections


@pytest.mark.parametrize("table", sorted(TABLES))
def test_every_row_is_described_typed_and_inside_its_own_range(table):
    rows = TABLES[table]
    names = [p.name for p in rows]
    assert len(set(names)) == len(names), f"{table}: a parameter declared twice"
    for p in rows:
        assert p.description.strip(), f"{table}.{p.name} has no description"
        assert isinstance(p.default, (bool, int, float, str, list)), p.name
        if isinstance(p.default, list):
            assert len({type(v) for v in p.default}) <= 1, f"{p.name}: mixed element types"
        number = isinstance(p.default, (int, float)) and not isinstance(p.default, bool)
        if number and (table, p.name) not in NO_RANGE:
            assert p.range is not None, f"{table}.{p.name}: a number without a range"
        if p.range is not None:
            low, high = p.range
            assert low < high, p.name
            values = p.default if isinstance(p.default, list) else [p.default]
            assert all(type(v) is type(low) for v in values), f"{p.name}: range of another type"
            assert all(low <= v <= high for v in values), f"{p.name}: default outside its range"
        if p.choices is not None:
            assert isinstance(p.default, str) and p.default in p.choices, p.name
        if not isinstance(p.default, list):
            check_value(p, p.default)  # type, finiteness, range and choices at once


def test_the_arm_nodes_share_the_robot_rows():
    for rows in (CONTROLLER_PARAMS, SIM_ARM_PARAMS, LEARNER_PARAMS):
        assert all(robot in rows for robot in ROBOT_PARAMS)  # the same rows, not copies


def test_the_controller_table_holds_the_control_step_rows_and_the_dataclass_its_defaults():
    assert set(CONFIG_FIELDS) == {f for f in ControllerConfig.__dataclass_fields__}
    assert all(row in CONTROLLER_PARAMS for row in CONFIG_PARAMS)
    config = ControllerConfig()
    assert {name: getattr(config, name) for name in CONFIG_FIELDS} == defaults(CONFIG_PARAMS)


@pytest.mark.parametrize("node", sorted(NODES))
def test_the_base_yaml_of_a_node_is_its_declared_defaults(node):
    rows, file_name = NODES[node]
    sections = _sections(file_name)
    assert set(sections) == {node}, f"{file_name} configures {set(sections)}"
    values = sections[node]
    declared = defaults(rows)
    assert values == declared
    for name, value in values.items():  # 100 is not 100.0 for a ROS parameter
        assert type(value) is type(declared[name]), f"{file_name}: {name} {value!r}"


def test_every_shipped_file_sets_declared_parameters_inside_their_ranges():
    files = sorted(p.name for p in CONFIG.glob("*.yaml"))
    assert {f for _, f in NODES.values()} < set(files)  # and robot files beside them
    for file_name in files:
        for node, values in _sections(file_name).items():
            assert node in NODES, f"{file_name}: unknown node {node}"
            table = {p.name: p for p in NODES[node][0]}
            for name, value in values.items():
                assert name in table, f"{file_name}: {node} declares no {name}"
                row = table[name]
                if isinstance(row.default, list):
                    assert isinstance(value, list) and all(
                        isinstance(v, type(row.default[0])) for v in value), (file_name, name)
                else:
                    check_value(row, value, f"{file_name}: {node}.{name}")


@pytest.mark.parametrize("row", [p for p in CONFIG_PARAMS if p.range is not None],
                         ids=lambda p: p.name)
def test_the_controller_config_refuses_a_value_outside_the_range_naming_it(row):
    low, high = row.range
    for bad in (low - 1.0, high * 2 + 1.0, math.nan):
        what = "finite" if math.isnan(bad) else re.escape(range_text(row.range))
        with pytest.raises(ValueError, match=rf"ControllerConfig\.{row.name} must be {what}, "
                                             rf"got {re.escape(repr(bad))}"):
            ControllerConfig(**{row.name: bad})
    with pytest.raises(TypeError, match=f"{row.name} must be a number, got 'fast'"):
        ControllerConfig(**{row.name: "fast"})


def test_the_recorder_and_the_player_refuse_a_value_outside_the_range_naming_the_flag(tmp_path):
    from stable_ds_ros.bags.recording import RecordOptions
    from stable_ds_ros.nodes.bag_play import PlayOptions

    with pytest.raises(ValueError, match=r"--poll-interval must be in \[0.001, 3600.0\], got 0.0"):
        RecordOptions(out=tmp_path / "bag", all_topics=True, poll_interval=0.0)
    with pytest.raises(ValueError, match=r"--rate must be in \[0.001, 1000.0\], got 0.0"):
        PlayOptions(rate=0.0)
    with pytest.raises(ValueError, match=r"--clock must be >= 0.0, got -5.0"):
        PlayOptions(clock_hz=-5.0)
    with pytest.raises(TypeError, match="--wait-for-subscribers must be an integer, got 1.5"):
        PlayOptions(wait_for_subscribers=1.5)
    proc = subprocess.run([sys.executable, "-m", "stable_ds_ros.nodes.bag_play", "x.mcap",
                           "--priority", "150"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("stable-ds-bag-play: error: --priority must be in [0, 99], "
                                   "got 150")


@pytest.mark.parametrize("program, rows, words", [
    ("stable_ds_ros.nodes.record", RECORD_PARAMS, []),
    ("stable_ds_ros.nodes.bag_play", PLAY_PARAMS, ["a.mcap"]),
])
def test_the_cli_flags_are_the_rows_with_their_defaults(program, rows, words):
    import importlib

    parser = importlib.import_module(program).build_parser()
    parsed = vars(parser.parse_args(words))
    assert set(parsed) == {p.name for p in rows}
    expected = {**defaults(rows), **({"bags": words} if words else {})}
    assert parsed == expected
    text = parser.format_help()
    for p in rows:
        assert flag_of(p) in text or p.metavar in text, p.name


def test_the_controller_node_refuses_out_of_range_parameters_by_their_range():
    import rclpy
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.parameter import Parameter

    from stable_ds_ros.nodes.controller import ControllerNode

    from support.rostools import in_process_ros

    with in_process_ros() as (context, add, _):
        with pytest.raises(InvalidParameterValueException, match=r"max_speed.*2\.0"):
            ControllerNode(context=context,
                           parameter_overrides=[Parameter("max_speed", value=5.0)])
        node = add(ControllerNode(context=context))
        result = node.set_parameters([Parameter("state_timeout", value=-1.0)])[0]
        assert not result.successful and "state_timeout" in result.reason
        assert "0.005" in result.reason and "10.0" in result.reason
        assert node.config.state_timeout == 0.1
        assert node.set_parameters([Parameter("state_timeout", value=0.2)])[0].successful
        assert node.config.state_timeout == 0.2
        assert rclpy.ok(context=context)


def test_the_table_modules_load_without_rclpy():
    code = ("import sys\n"
            "import stable_ds_ros.controller_params, stable_ds_ros.sim_arm_params\n"
            "import stable_ds_ros.learn_params, stable_ds_ros.bags.options\n"
            "assert 'rclpy' not in sys.modules, sorted(m for m in sys.modules if 'rcl' in m)\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
