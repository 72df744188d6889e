"""One learning job: demonstrations from bags -> checks -> L and the stable DS -> model file.

Shared by the learner node (one-shot and live mode) and the end-to-end demo. No node, no
executor: plain numpy and the learning library, and rclpy only where the bag reader
(:mod:`stable_ds_ros.bags.reader`) deserialises messages with ``rclpy.serialization``.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .demos import extract_demonstrations_with_report, report_lines
from .demos.samples import JOINT_STATE
from .learn_params import CONFIG_FIELDS, DEFAULTS, ICUB_CONFIG, bag_topic, check_choices
from .learning.config import LearnerConfig
from .learning.demonstration import Demonstration
from .learning.lyapunov import CANDIDATES
from .learning.lyapunov_fit import Progress
from .learning.metrics import e_traj, e_velo, reproduce
from .learning.stable_ds import StableDS, learn
from .robot.description import RobotDescription
from .robot.identity import chain_identity, frame_identity

# The tuner and the certificate (with their scipy modules) are imported by the calls that use
# them: a job that does not tune pays nothing for the tuner.


@dataclass(frozen=True)
class LearnOptions:
    """What to read from the bags, how to check it and how to learn.

    Defaults (and admissible ranges) are those of the learner parameter table,
    :data:`stable_ds_ros.learn_params.LEARNER_PARAMS`.

    Parameters
    ----------
    candidate : {"quadratic", "matrix", "elm"}
        Lyapunov candidate L_q, L_P or L_ELM.
    seed : int
        Seeds both random networks and the constraint sampling.
    source : {"joint_states", "pose", "point", "auto"}
        What ``topic`` carries (see :func:`stable_ds_ros.demos.extract_demonstrations`).
    topic, marker_topic : str
        Demonstration topic and the ``std_msgs/String`` start/stop marker topic; in a bag,
        a relative name is looked up under ``/`` (:func:`~stable_ds_ros.learn_params.bag_topic`).
    split : {"auto", "markers", "rests", "none"}
        How a bag is cut into demonstrations.
    max_pause : float
        Longest stop [s] inside a demonstration of a session cut by the session rule; 0:
        estimated per session from its rests
        (:func:`stable_ds_ros.demos.session.pause_threshold`).
    min_samples : int
        Demonstrations with fewer samples are dropped; none left is an error.
    min_demonstrations : int
        Fewer demonstrations than this is an error.
    max_end_spread : float
        Largest allowed distance [task-space units, m] between two end points before they
        are aligned onto their mean: demonstrations that end far apart do not share a target.
    config : LearnerConfig
        Both learning stages (default :data:`~stable_ds_ros.learn_params.ICUB_CONFIG`:
        eps_RR = 1e-5 as in the paper's iCub experiment).
    certify : bool
        Prove stability on Omega ex post (:func:`stable_ds_ros.learning.certify.certify`).
    allow_uncertified : bool
        Write the model even when the certificate is not proven.
    certify_seconds : float
        Time budget of each certificate.
    repair_rounds : int
        While the certificate is refuted, refit Alg. 1 with its counterexamples as extra
        constraints, at most this many times (:func:`stable_ds_ros.learning.certify_and_repair`).
    tune : bool
        Choose the hyperparameters and the random draws by
        :func:`stable_ds_ros.learning.tune` around ``config`` (seeded by ``seed``) instead of
        fitting ``config`` once; the chosen model is certified like any other.
    robot : RobotDescription
        The arm whose joint states a bag holds (default the bundled iCub's right arm); the
        model records its chain (:func:`stable_ds_ros.robot.identity.chain_identity`).
    """

    candidate: str = DEFAULTS["candidate"]
    seed: int = DEFAULTS["seed"]
    source: str = DEFAULTS["source"]
    topic: str = DEFAULTS["topic"]
    marker_topic: str = DEFAULTS["marker_topic"]
    split: str = DEFAULTS["split"]
    max_pause: float = DEFAULTS["max_pause"]
    min_samples: int = DEFAULTS["min_samples"]
    min_demonstrations: int = DEFAULTS["min_demonstrations"]
    max_end_spread: float = DEFAULTS["max_end_spread"]
    config: LearnerConfig = field(default_factory=lambda: ICUB_CONFIG)
    certify: bool = DEFAULTS["certify"]
    allow_uncertified: bool = DEFAULTS["allow_uncertified"]
    certify_seconds: float = DEFAULTS["certify_seconds"]
    repair_rounds: int = DEFAULTS["repair_rounds"]
    tune: bool = DEFAULTS["tune"]
    robot: RobotDescription = field(default_factory=RobotDescription)

    def __post_init__(self):
        if self.candidate not in CANDIDATES:
            raise ValueError(f"candidate must be one of {tuple(CANDIDATES)}, got "
                             f"{self.candidate!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an int >= 0, got {self.seed!r}")
        if isinstance(self.min_samples, bool) or not isinstance(self.min_samples, int) \
                or self.min_samples < 2:
            raise ValueError(f"min_samples must be an int >= 2, got {self.min_samples!r}")
        if isinstance(self.max_pause, bool) or not isinstance(self.max_pause, (int, float)) \
                or not 0 <= self.max_pause < math.inf:
            raise ValueError(f"max_pause must be a number of seconds >= 0 (0: estimated from the "
                             f"session's rests), got {self.max_pause!r}")
        if isinstance(self.min_demonstrations, bool) \
                or not isinstance(self.min_demonstrations, int) or self.min_demonstrations < 1:
            raise ValueError(f"min_demonstrations must be an int >= 1, got "
                             f"{self.min_demonstrations!r}")
        if not (isinstance(self.max_end_spread, (int, float)) and self.max_end_spread > 0):
            raise ValueError(f"max_end_spread must be > 0, got {self.max_end_spread!r}")
        if not isinstance(self.config, LearnerConfig):
            raise TypeError(f"config must be a LearnerConfig, got {type(self.config).__name__}")
        if not (isinstance(self.certify_seconds, (int, float)) and self.certify_seconds > 0):
            raise ValueError(f"certify_seconds must be > 0, got {self.certify_seconds!r}")
        if isinstance(self.repair_rounds, bool) or not isinstance(self.repair_rounds, int) \
                or self.repair_rounds < 0:
            raise ValueError(f"repair_rounds must be an int >= 0, got {self.repair_rounds!r}")
        if not isinstance(self.tune, bool):
            raise TypeError(f"tune must be a bool, got {self.tune!r}")
        if not isinstance(self.robot, RobotDescription):
            raise TypeError(f"robot must be a RobotDescription, got {type(self.robot).__name__}")

    def with_config(self, **changes) -> LearnOptions:
        """A copy whose LearnerConfig has ``changes`` applied."""
        return replace(self, config=replace(self.config, **changes))

    @classmethod
    def from_parameters(cls, values: dict) -> LearnOptions:
        """Options from ``{name: value}`` of the learner parameter table
        (:data:`stable_ds_ros.learn_params.LEARNER_PARAMS`; the live-node-only entries are
        ignored). Raises ValueError/TypeError naming a bad value.
        """
        check_choices(values)
        config = LearnerConfig.from_dict({**ICUB_CONFIG.to_dict(),
                                          **{n: values[n] for n in CONFIG_FIELDS}})
        return cls(
            candidate=values["candidate"], seed=int(values["seed"]), source=values["source"],
            topic=values["topic"], marker_topic=values["marker_topic"], split=values["split"],
            max_pause=float(values["max_pause"]),
            min_samples=int(values["min_samples"]),
            min_demonstrations=int(values["min_demonstrations"]),
            max_end_spread=float(values["max_end_spread"]), config=config,
            certify=bool(values["certify"]), allow_uncertified=bool(values["allow_uncertified"]),
            certify_seconds=float(values["certify_seconds"]),
            repair_rounds=int(values["repair_rounds"]), tune=bool(values["tune"]),
            robot=RobotDescription.from_values(values))


@dataclass
class LearnResult:
    """A learned model and its figures.

    Attributes
    ----------
    model : StableDS
    demos : list of Demonstration
        The demonstrations it was learned from (end points aligned).
    figures : dict
        ``n_demos``, ``samples``, ``end_spread``, ``violation`` (M, Eq. 12), ``e_velo``
        (Eq. 16), ``e_traj`` (Eq. 17), ``iterations``, ``constraint_samples``,
        ``satisfaction``, ``seconds_extract``, ``seconds_lyapunov``, ``seconds_ds``,
        ``seconds_learn``, and ``certificate`` (a dict) when certified.
    reproductions : list of ndarray
        RK4 reproductions ``(m, d)`` from each demonstration's start.
    path : Path or None
        Where the model was written.
    """

    model: StableDS
    demos: list
    figures: dict
    reproductions: list
    path: Path | None = None


class LearnError(ValueError):
    """The job cannot produce a model (bad input, failed fit or refused certificate).

    Attributes
    ----------
    report : ExtractionReport or None
        What the extraction found, when it got that far (e.g. demonstrations that end too far
        apart), so a caller can show it beside the one-line reason.
    """

    def __init__(self, message: str, report=None) -> None:
        super().__init__(message)
        self.report = report


def load_demonstrations(bags: Sequence | str | Path, options: LearnOptions,
                        with_report: bool = False):
    """Demonstrations of ``bags`` checked against ``options``.

    Parameters
    ----------
    bags : path or sequence of paths
    options : LearnOptions
        ``topic`` and ``marker_topic`` relative names are looked up under ``/``.
    with_report : bool
        Also return the :class:`~stable_ds_ros.demos.ExtractionReport`.

    Returns
    -------
    demos : list of Demonstration
    figures : dict
        ``n_demos``, ``samples``, ``end_spread`` (before alignment), ``seconds_extract``,
        ``extraction``: the report as text lines (:func:`~stable_ds_ros.demos.report_lines`;
        lines only, so they can be saved with the model) and ``robot``: what the model records
        of its robot (:mod:`stable_ds_ros.robot.identity`; :func:`save_model` stores it).
    report : ExtractionReport
        Only with ``with_report``.

    Raises
    ------
    LearnError
        One line naming the problem: a missing or damaged bag, a wrong topic or type, no
        demonstration, too few of them, or end points further apart than ``max_end_spread``
        (then its ``report`` holds what was extracted).
    """
    t0 = time.perf_counter()
    try:
        topic = bag_topic(options.topic, "topic")
        marker_topic = bag_topic(options.marker_topic, "marker_topic")
        kinematics = (options.robot.kinematics() if options.source in ("joint_states", "auto")
                      else None)
        demos, report = extract_demonstrations_with_report(
            bags, options.source, topic, split=options.split, kinematics=kinematics,
            marker_topic=marker_topic, min_samples=options.min_samples,
            max_pause=options.max_pause or None)
    except (ValueError, TypeError, FileNotFoundError) as exc:  # BagError is a ValueError
        raise LearnError(_one_line(exc)) from exc
    joint_space = kinematics is not None and any(s.type == JOINT_STATE for s in report.streams)
    figures = {"n_demos": len(demos), "samples": list(report.samples),
               "end_spread": float(report.end_spread),
               "seconds_extract": time.perf_counter() - t0,
               "extraction": report_lines(report),
               "robot": chain_identity(kinematics) if joint_space
               else frame_identity(next((s.frame for s in report.streams if s.frame), ""))}
    try:
        check_count_and_end_spread(demos, figures["end_spread"], options, report.too_short)
    except LearnError as exc:
        exc.report = report
        raise
    return (demos, figures, report) if with_report else (demos, figures)


def check_count_and_end_spread(demos: Sequence[Demonstration], end_spread: float,
                               options: LearnOptions, too_short: int = 0) -> None:
    """Raise LearnError if ``demos`` are fewer than ``options.min_demonstrations`` or end
    further apart than ``options.max_end_spread`` (then they do not share one target)."""
    if len(demos) < options.min_demonstrations:
        raise LearnError(f"need at least {options.min_demonstrations} demonstrations of "
                         f">= {options.min_samples} samples, got {len(demos)} "
                         f"({too_short} too short)")
    if not math.isfinite(end_spread) or end_spread > options.max_end_spread:
        raise LearnError(f"demonstrations end {end_spread:.4g} apart, more than max_end_spread="
                         f"{options.max_end_spread:g}: they do not share one target")


def learn_model(demos: Sequence[Demonstration], options: LearnOptions,
                progress: Progress | None = None, figures: dict | None = None,
                evaluate: bool = True, log: Callable[[str], None] | None = None) -> LearnResult:
    """Fit the candidate and the stabilised DS (or tune them, ``options.tune``); measure M,
    E_velo, E_traj; certify if asked.

    ``progress(stage, iteration, constraints, satisfaction)`` follows a single fit; ``log(line)``
    gets one line per fit of a tuning run. With ``options.tune`` the figures also hold
    ``tuning``: the chosen overrides and seed, their validation figures and the time taken.

    Raises
    ------
    LearnError
        The fit failed (infeasible constraints, too many iterations, fewer than two
        demonstrations to tune with) or the certificate was not proven and
        ``allow_uncertified`` is False.
    """
    figures = dict(figures or {})
    figures.setdefault("n_demos", len(demos))
    figures.setdefault("samples", [d.n_samples for d in demos])
    t0 = time.perf_counter()
    try:
        if options.tune:
            from .learning.tune import tune

            model = tune(list(demos), candidate=options.candidate, config=options.config,
                         seed=options.seed, progress=log,
                         certify_seconds=options.certify_seconds if options.certify else None,
                         repair_rounds=options.repair_rounds).model
            figures["tuning"] = {k: v for k, v in model.report.tuning.items()
                                 if k in ("overrides", "seed", "validation_e_traj", "fit_e_traj",
                                          "fits", "seconds")}
        else:
            model = learn(list(demos), candidate=options.candidate, config=options.config,
                          seed=options.seed, progress=progress)
    except (ValueError, TypeError, RuntimeError) as exc:
        what = "tuning" if options.tune else "learning"
        raise LearnError(f"{what} {options.candidate} failed: {_one_line(exc)}") from exc
    report = model.report
    figures.update(
        candidate=options.candidate, seconds_learn=time.perf_counter() - t0,
        seconds_lyapunov=float(report.seconds_lyapunov), seconds_ds=float(report.seconds_ds),
        iterations=int(report.iterations), constraint_samples=int(report.constraint_samples),
        satisfaction=float(report.satisfaction),
        violation=math.nan if report.violation is None else float(report.violation))
    scores = None
    if evaluate and options.certify and not options.tune:
        # the rollouts (small arrays, Python-bound) run beside the certificate (large arrays,
        # which release the GIL); a repaired model is scored again below
        scores = _Scores(model, demos)
        scores.start()
    if options.certify:  # a tuned model was certified (and repaired) by tune
        fitted = model
        model, figures["certificate"] = _certify(model, demos, options,
                                                 done=options.tune)
        if scores is not None:
            scores.join()
            if not _same_field(model, fitted):  # repaired: its own scores
                scores = None
    reproductions = []
    if evaluate:
        if scores is None:
            scores = _Scores(model, demos)
            scores.run()
        reproductions, figures["e_velo"], figures["e_traj"] = scores.result()
    return LearnResult(model, list(demos), figures, reproductions)


def _same_field(a: StableDS, b: StableDS) -> bool:
    """Whether ``a`` and ``b`` share their field (a certificate's ``with_report`` copy does)."""
    return (a.layer is b.layer and a.readout is b.readout and a.speed_scale == b.speed_scale
            and a.target is b.target)


class _Scores(threading.Thread):
    """RK4 reproductions, E_velo and E_traj of a model (on :meth:`run`, or in a thread)."""

    def __init__(self, model: StableDS, demos):
        super().__init__(name="learn-scores", daemon=True)
        self.model, self.demos = model, demos
        self._out, self._error = None, None

    def run(self):
        try:
            fast = self.model.velocity_function()
            reproductions = reproduce(fast, self.demos)
            self._out = (reproductions, e_velo(self.model.velocity, self.demos),
                         e_traj(fast, self.demos, reproductions=reproductions))
        except BaseException as exc:  # raised again by result()
            self._error = exc

    def result(self):
        if self._error is not None:
            raise self._error
        return self._out


def _certify(model: StableDS, demos, options: LearnOptions, done: bool = False
             ) -> tuple[StableDS, dict]:
    """Certify (and repair while refuted) unless ``done`` (the model's report holds its
    certificate); raise LearnError if not proven and not allowed."""
    t0 = time.perf_counter()
    reused = done and model.report.certificate is not None
    if reused:
        cert = model.report.certificate
    else:
        from .learning.repair import certify_and_repair

        model, cert = certify_and_repair(list(demos), seed=options.seed,
                                         max_rounds=options.repair_rounds,
                                         max_seconds=options.certify_seconds, model=model)
    summary = {"proven": bool(cert.proven), "status": str(cert.status),
               "certified_fraction": float(cert.certified_fraction),
               "counterexamples": int(len(cert.counterexamples)),
               "repair_rounds": int(model.report.repair_rounds),
               "seconds": float(cert.seconds) if reused else time.perf_counter() - t0}
    if not cert.proven and not options.allow_uncertified:
        where = ""
        if len(cert.counterexamples):
            where = f", L-dot >= 0 at {np.round(np.asarray(cert.counterexamples[0]), 4).tolist()}"
        raise LearnError(f"certificate {cert.status} after {summary['repair_rounds']} repair "
                         f"rounds ({cert.certified_fraction:.4%} of Omega proven{where}); not "
                         "writing the model (set allow_uncertified to write it anyway)")
    return model, summary


def save_model(result: LearnResult, out: str | Path) -> Path:
    """Write ``result.model`` to ``out`` (``.npz``) atomically, with the job's figures (the
    certificate itself is in the model's report)."""
    out = Path(out)
    if out.suffix != ".npz":
        raise LearnError(f"model path must end with .npz, got {str(out)!r}")
    figures = {k: v for k, v in result.figures.items() if k not in ("certificate", "robot")}
    out.parent.mkdir(parents=True, exist_ok=True)
    result.path = Path(result.model.save(out, meta={"figures": figures,
                                                    "robot": result.figures.get("robot")}))
    return result.path


def format_figures(figures: dict) -> str:
    """The figures as a few ``name value`` lines for a terminal or a log."""
    lines = [f"demonstrations {figures.get('n_demos')} of {figures.get('samples')} samples, "
             f"end spread {figures.get('end_spread', math.nan):.4g} m",
             f"candidate {figures.get('candidate')}: M {figures.get('violation', math.nan):.4g}, "
             f"E_velo {figures.get('e_velo', math.nan):.4g}, "
             f"E_traj {figures.get('e_traj', math.nan):.4g}",
             f"iterations {figures.get('iterations')}, constraint samples "
             f"{figures.get('constraint_samples')}, satisfaction "
             f"{figures.get('satisfaction', math.nan):.6g}",
             f"times: extract {figures.get('seconds_extract', math.nan):.2f} s, L "
             f"{figures.get('seconds_lyapunov', math.nan):.2f} s, DS "
             f"{figures.get('seconds_ds', math.nan):.2f} s, total learn "
             f"{figures.get('seconds_learn', math.nan):.2f} s"]
    tuning = figures.get("tuning")
    if tuning:
        lines.append(f"tuned: {tuning['overrides'] or 'defaults'} seed {tuning['seed']} "
                     f"(held-out E_traj {tuning['validation_e_traj']:.4g}), {tuning['fits']} "
                     f"fits in {tuning['seconds']:.1f} s")
    cert = figures.get("certificate")
    if cert:
        lines.append(f"certificate {cert['status']}: {cert['certified_fraction']:.4%} of Omega, "
                     f"{cert['counterexamples']} counterexamples, {cert['repair_rounds']} repair "
                     f"rounds, {cert['seconds']:.1f} s")
    return "\n".join(lines)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


__all__ = ["ICUB_CONFIG", "LearnError", "LearnOptions", "LearnResult",
           "check_count_and_end_spread", "format_figures", "learn_model", "load_demonstrations",
           "save_model"]
