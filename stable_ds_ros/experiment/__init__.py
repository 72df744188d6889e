"""The experiment of ``stable-ds-demo`` (``make demo``): lanes of controller + simulated arm
processes over DDS, pushes by force, goal moves and random starts, their figures and summary.

Not to be confused with :mod:`stable_ds_ros.demos` (demonstrations: what the learner learns
from). :mod:`.job` runs it all (:func:`run_experiment`); :mod:`.lanes` says what a lane is
started with, :mod:`.system` starts and watches the lanes; :mod:`.trials` is the one engine
that runs trials on them, of three kinds: :mod:`.pushes` (by force), :mod:`.goals` (goal
moves), :mod:`.starts` (Sec. V's random starts); :mod:`.tracking` compares the hand with the
field; :mod:`.figures` and :mod:`.summary` report. Names load on first use (PEP 562): the
ROS-free parts import no rclpy.
"""
from __future__ import annotations

from .. import lazy_exports

_HOME = {
    "ExperimentOptions": "options", "run_experiment": "job", "find_bag": "job",
    "CHAIN": "lanes", "ROBOTS": "lanes", "isolated_environment": "lanes",
    "lane_params": "lanes", "posture_from_bag": "lanes", "robot_description": "lanes",
    "ArmSystem": "system", "Lane": "system",
    "die_with_parent": "processes", "stop_processes": "processes",
    "Job": "trials", "Phase": "trials", "recent_speed": "trials", "run_trials": "trials",
    "SERIES": "trials", "as_record": "trials",
    "Push": "pushes", "measure_push": "pushes", "random_forces": "pushes", "run_pushes": "pushes",
    "GoalMove": "goals", "goal_support": "goals", "random_goals": "goals",
    "run_goal_moves": "goals", "StartTrial": "starts", "run_starts": "starts",
    "field_rollout": "tracking", "tracking_error": "tracking",
    "passed": "summary", "summarise": "summary", "summary_markdown": "summary",
    "write_summary": "summary",
}

__all__ = sorted(_HOME)


__getattr__, __dir__ = lazy_exports(__name__, _HOME, globals())
