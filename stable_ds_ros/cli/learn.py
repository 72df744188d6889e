"""``stable-ds-learn`` / ``ros2 run stable_ds_ros learner``: one-shot learning, or the node.

* **One-shot** (``--bag`` given): ``stable-ds-learn --bag BAG [BAG ...] --out model.npz
  [--plot seg.png]`` extracts the demonstrations and prints the extraction report (one line per
  bag, time-base and target note, demonstration and dropped movement), fits the Lyapunov
  candidate and the stabilised DS, prints progress and the figures, writes the model atomically
  (and with ``--plot`` the segmentation figure with the learned field) and exits (0; 1 with one
  line on stderr on bad input, nothing written). Bag topics: relative names (the table's
  defaults ``joint_states``, ``demonstration``) are looked up under ``/``.
* **Live node** (no ``--bag``): runs :class:`stable_ds_ros.nodes.learner.LearnerNode`; its
  options come from ``--ros-args -p NAME:=VALUE`` / ``--params-file``.

Both take their options and defaults from the learner parameter table
(:data:`stable_ds_ros.learn_params.LEARNER_PARAMS`; ``config/learner.yaml`` holds the same values).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..demos import plot_segmentation, report_lines
from ..learn_job import (
    LearnError,
    LearnOptions,
    format_figures,
    learn_model,
    load_demonstrations,
    save_model,
)
from ..learn_params import DEFAULTS, LEARNER_PARAMS, bag_topic, check_out, read_params_file
from ..nodes._cli import split_ros_args
from ..param_table import add_arguments

PROG = "stable-ds-learn"
#: The learner node's name (:data:`stable_ds_ros.nodes.learner.NODE_NAME`, checked by a test):
#: the one-shot mode does not import the node module and its ROS interfaces.
NODE_NAME = "stable_ds_learner"


def check_plot(path: str | Path) -> Path:
    """The figure file of ``--plot``; LearnError unless matplotlib writes its suffix."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(str(path)).expanduser()
    kinds = FigureCanvasAgg(Figure()).get_supported_filetypes()
    if out.suffix.lstrip(".").lower() not in kinds:
        raise LearnError(f"--plot must end with one of {sorted('.' + k for k in kinds)}, got "
                         f"{str(path)!r}")
    if not out.parent.is_dir():
        raise LearnError(f"--plot {str(path)!r}: no folder {str(out.parent)!r}")
    return out


def build_parser() -> argparse.ArgumentParser:
    """Flags of the one-shot mode: one per ``one_shot`` entry of the parameter table."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Learn a stable dynamical system from demonstration bags (one-shot, with "
                    "--bag) or run the learner node (without --bag: records demonstrations, "
                    "learns on ~/learn, announces the model; options then come from "
                    "--ros-args -p NAME:=VALUE / --params-file).",
        epilog="Defaults: config/learner.yaml. Exit status 1 with one line on bad input.")
    parser.add_argument("--bag", nargs="+", action="extend", default=[], metavar="BAG",
                        help="bag folders or files (--bag A B or --bag A --bag B)")
    parser.add_argument("--params-file", default=None,
                        help="ROS 2 parameter YAML (/**/stable_ds_learner: ros__parameters:)")
    parser.add_argument("--plot", default=None, metavar="FILE",
                        help="also write the segmentation figure (hand speed, demonstrations, "
                             "drops) and the learned field with the demonstrations (.png, ...)")
    add_arguments(parser, LEARNER_PARAMS, overlay=True)
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


class ProgressPrinter:
    """Prints ``stage iteration: constraint samples, satisfaction`` at most every ``period`` s."""

    def __init__(self, write, period: float = 0.5):
        self.write = write
        self.period = period
        self._last = {}

    def __call__(self, stage: str, iteration: int, n_constraints: int, satisfaction: float):
        now = time.monotonic()
        if iteration == 0 or now - self._last.get(stage, -math.inf) >= self.period:
            self._last[stage] = now
            name = {"lyapunov": "L", "ds": "DS"}.get(stage, stage)
            self.write(f"  [{name}] iteration {iteration}: {n_constraints} constraint samples, "
                       f"satisfaction {satisfaction:.5f}")


def run_one_shot(ns: argparse.Namespace) -> int:
    """Learn from ``ns.bag`` and write ``ns.out`` (and ``ns.plot``); return the exit status."""
    values = dict(DEFAULTS)
    if ns.params_file:
        values.update(read_params_file(ns.params_file, NODE_NAME))
    values.update({k: v for k, v in vars(ns).items() if k in values and v is not None})
    options = LearnOptions.from_parameters(values)
    out = check_out(values["out"])
    plot = None if ns.plot is None else check_plot(ns.plot)
    say = (lambda line: None) if ns.quiet else (lambda line: print(line, flush=True))
    say(f"reading {[str(b) for b in ns.bag]} ({bag_topic(options.topic)}, {options.source})")
    try:
        demos, figures, report = load_demonstrations(ns.bag, options, with_report=True)
    except LearnError as exc:
        if exc.report is not None:  # what was found, before the one-line reason on stderr
            for line in report_lines(exc.report):
                say(line)
        raise
    for line in figures["extraction"]:
        say(line)
    say(f"{len(demos)} demonstrations of {figures['samples']} samples; "
        f"{'tuning' if options.tune else 'learning'} {options.candidate} "
        f"(R={options.config.n_hidden}, N_C={options.config.n_candidates})")
    result = learn_model(demos, options, progress=ProgressPrinter(say), figures=figures,
                         log=say)
    path = save_model(result, out)
    print(format_figures(result.figures), flush=True)
    print(f"model written to {path}", flush=True)
    if plot is not None:
        plot_segmentation(report, plot, model=result.model, demos=result.demos)
        print(f"figure written to {plot}", flush=True)
    return 0


def main(args: list[str] | None = None) -> int:
    """Entry point of ``learner`` / ``stable-ds-learn``: one-shot with ``--bag``, else the node."""
    argv = list(sys.argv[1:] if args is None else args)
    own, _ = split_ros_args(argv)
    parser = build_parser()
    ns = parser.parse_args(own)
    if not ns.bag:
        extra = [k for k, v in vars(ns).items()
                 if v is not None and k not in ("bag", "quiet") and v is not False]
        if extra:
            parser.error(f"{', '.join('--' + k.replace('_', '-') for k in extra)} only apply with "
                         "--bag; the node takes --ros-args -p NAME:=VALUE")
        from ..nodes import learner as learner_node

        sys.exit(learner_node.main([sys.argv[0], *argv]))
    try:
        code = run_one_shot(ns)
    except LearnError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        code = 1
    except (ValueError, TypeError) as exc:
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        code = 1
    sys.exit(code)


if __name__ == "__main__":
    main()
