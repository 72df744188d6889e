"""``stable-ds-demo`` (``make demo``): the entry point of the experiment.

The experiment itself is :func:`stable_ds_ros.experiment.run_experiment` (learn L_q, L_P,
L_ELM from the bundled iCub bag, push the simulated arms 75 times by force over DDS, move the
goal, write ``report/``); this module turns the flags into its
:class:`~stable_ds_ros.experiment.ExperimentOptions` and the summary into the exit status.
"""
from __future__ import annotations

import argparse
import sys

from ..experiment.lanes import ROBOTS
from ..experiment.options import ExperimentOptions
from ..learn_job import LearnError
from ..learning.lyapunov import CANDIDATES

DEFAULTS = ExperimentOptions()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stable-ds-demo",
        description="Learn L_q, L_P, L_ELM from the bundled iCub bag, push the rigid-body "
                    "simulated arms 75 times by force over DDS, move the goal, write a report.")
    parser.add_argument("--out", default=DEFAULTS.out, help="report folder (default report)")
    parser.add_argument("--robot", default=DEFAULTS.robot, choices=ROBOTS,
                        help="the arm (default icub: the bundled bag; another arm's teaching "
                             "bag is generated into OUT/teaching_bag)")
    parser.add_argument("--bag", default=None, help="teaching bag (default: the bundled one, "
                                                    "or the generated one of --robot)")
    parser.add_argument("--pushes", type=int, default=DEFAULTS.pushes,
                        help="pushes by force (default %(default)s)")
    parser.add_argument("--force-range", type=float, nargs=2, default=DEFAULTS.force_range,
                        metavar=("LOW", "HIGH"), help="push force magnitudes [N] (10 60)")
    parser.add_argument("--push-duration", type=float, default=DEFAULTS.push_duration,
                        help="how long each push acts [s] (default %(default)s)")
    parser.add_argument("--goals", type=int, default=DEFAULTS.goals,
                        help="goal moves (default %(default)s)")
    parser.add_argument("--max-goal-shift", type=float, default=DEFAULTS.max_goal_shift,
                        help="goals within this distance of x* [m]; also the controllers' "
                             "max_goal_shift (default %(default)s)")
    parser.add_argument("--starts", type=int, default=DEFAULTS.starts,
                        help="Sec. V random starts in Omega reached by ~/push "
                             "(default %(default)s)")
    parser.add_argument("--lanes", type=int, default=DEFAULTS.lanes,
                        help="controller + simulated arm pairs run side by side "
                             "(default %(default)s)")
    parser.add_argument("--seed", type=int, default=DEFAULTS.seed,
                        help="learning and start seed")
    parser.add_argument("--candidates", nargs="+", default=list(DEFAULTS.candidates),
                        choices=CANDIDATES, help="candidates to learn (default all three)")
    parser.add_argument("--arm-candidate", default=DEFAULTS.arm_candidate, choices=CANDIDATES,
                        help="model that drives the arm (default elm)")
    parser.add_argument("--tolerance", type=float, default=DEFAULTS.tolerance,
                        help="converged within this distance of x* [m] (default %(default)s)")
    parser.add_argument("--timeout", type=float, default=DEFAULTS.timeout,
                        help="a push not recovered (a start, a goal not reached) after this "
                             "many seconds fails (default 15; goals and starts get 20)")
    parser.add_argument("--certify-seconds", type=float, default=DEFAULTS.certify_seconds,
                        help="certificate budget per model; 0 skips it (default %(default)s)")
    parser.add_argument("--n-candidates", type=int, default=None,
                        help="N_C of the learning (default the learner's, 1e5)")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID (default: a free one, claimed for the run)")
    return parser


def main(args: list[str] | None = None) -> None:
    """Entry point of ``stable-ds-demo``: exit 0 when every push recovered, every accepted goal
    was reached and every start converged; 1 otherwise or with one line on bad input."""
    from ..experiment.job import run_experiment
    from ..experiment.summary import passed, summary_markdown

    ns = build_parser().parse_args(args)
    try:
        options = ExperimentOptions(**vars(ns))
        summary = run_experiment(options)
    except (LearnError, FileNotFoundError, RuntimeError, ValueError) as exc:
        sys.exit(f"stable-ds-demo: error: {' '.join(str(exc).split())}")
    print(summary_markdown(summary), flush=True)
    sys.exit(0 if passed(summary) else 1)


if __name__ == "__main__":
    main()
