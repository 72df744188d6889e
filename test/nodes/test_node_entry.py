"""The one entry point of the nodes: --ros-args splitting, --help, run_node, real-time priority."""
import os

from stable_ds_ros.nodes._cli import answer_help, run_node, split_ros_args
from stable_ds_ros.robot.realtime import set_realtime_priority


def test_split_ros_args_keeps_own_words_and_remaps_outside_ros_args():
    argv = ["bag", "--remap", "/a:=/b", "--ros-args", "-p", "x:=1", "-r", "c:=d", "--", "--loop",
            "--ros-args", "--log-level", "warn"]
    own, ros = split_ros_args(argv)
    assert own == ["bag", "--remap", "/a:=/b", "--loop"]
    assert ros == ["--ros-args", "-p", "x:=1", "-r", "c:=d", "--ros-args", "--log-level", "warn"]
    assert split_ros_args([]) == ([], [])


def test_help_is_answered_only_outside_ros_args(capsys):
    assert answer_help(["--help"], "exe", "node", "What it does.", "config/x.yaml")
    assert "usage: exe" in capsys.readouterr().out
    assert not answer_help(["--ros-args", "-p", "a:=1"], "exe", "node", "", "config/x.yaml")
    assert not answer_help(["--ros-args", "--help"], "exe", "node", "", "config/x.yaml")


def test_run_node_turns_a_construction_error_into_one_line_and_status_1(capsys):
    def factory():
        raise ValueError("joints: 'elbow' is not a joint")

    assert run_node(factory, ["prog"], prog="some_node") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["some_node: error: joints: 'elbow' is not a joint"]


def test_run_node_returns_what_the_work_returns():
    class Fake:
        destroyed = False

        def destroy_node(self):
            Fake.destroyed = True

    assert run_node(Fake, ["prog"], prog="p", work=lambda node: 7) == 7
    assert Fake.destroyed


def test_realtime_priority_reports_refusals_and_restores_the_default():
    assert set_realtime_priority(1000) != ""  # outside 1..99: refused with the reason
    assert set_realtime_priority(0) == ""
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_run_node_without_signal_handlers_leaves_the_context_up_after_sigint():
    """The recorder's case: its own SIGINT handler notes the signal, the context stays usable."""
    import signal

    import rclpy

    class Fake:
        def destroy_node(self):
            pass

    noted = []
    previous = signal.signal(signal.SIGINT, lambda number, _frame: noted.append(number))

    def work(_node):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):  # Python runs the handler between bytecodes, at once in practice
            if noted:
                break
        return 0 if noted and rclpy.ok() else 3

    try:
        assert run_node(Fake, ["prog"], prog="p", work=work, signal_handlers=False) == 0
    finally:
        signal.signal(signal.SIGINT, previous)
    assert noted == [signal.SIGINT]
