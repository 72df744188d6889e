"""Learner: demonstrations -> stable DS model file (node ``stable_ds_learner``, ``stable-ds-learn``).

Two modes, one set of options (node parameters; defaults in ``config/learner.yaml``):

* **One-shot** (``--bag`` given): ``stable-ds-learn --bag BAG [--bag ...] --out model.npz``
  extracts the demonstrations, fits the Lyapunov candidate and the stabilised DS, prints progress
  and the figures, writes the model atomically and exits (0; 1 with one line on bad input).
* **Live node** (no ``--bag``): records demonstrations from ``topic`` between ``start``/``stop``
  markers on ``marker_topic`` or the ``~/start_recording`` / ``~/stop_recording`` services
  (``std_srvs/Trigger``), learns on ``~/learn``, writes the model, announces its path on the
  transient-local ``~/model`` topic and sets ``model_path`` on ``controller_node`` so a running
  controller hot-reloads it. ``~/status`` carries a JSON status.

The learning itself is :mod:`stable_ds_ros.learn_job` (no ROS); the node only records,
schedules the job on a worker thread and publishes.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import threading
import traceback
import time
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path

import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue, SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ..bags import BagWriter
from ..learn_job import (ICUB_CONFIG, LearnError, LearnOptions, format_figures, learn_model,
                         load_demonstrations, save_model)
from ..learning import LearnerConfig
from ..learning.lyapunov import CANDIDATES
from ..learning.modelfile import _jsonable
from ._params import declare_all, describe

NODE_NAME = "stable_ds_learner"
SOURCES = ("joint_states", "pose", "point")
SPLITS = ("auto", "markers", "rests", "none")

#: LearnerConfig fields exposed as parameters, with their ranges.
_CONFIG_INT = {"n_hidden": (1, 10_000), "n_candidates": (100, 10_000_000),
               "max_iterations": (1, 1_000_000), "points_per_iteration": (1, 10_000),
               "lyapunov_n_hidden": (1, 10_000)}
_CONFIG_FLOAT = {"ridge": (1e-12, 1e3), "lyapunov_ridge": (1e-12, 1e3),
                 "satisfaction": (0.5, 0.999999), "weight_range": (1e-3, 1e3),
                 "bias_range": (0.0, 1e3), "lyapunov_input_range": (1e-3, 1e3),
                 "alpha": (1e-6, 1.0)}


def parameter_defaults() -> dict:
    """Every option of both modes with its default (what ``config/learner.yaml`` holds)."""
    values = {
        "bags": [""],
        "topic": "/joint_states",
        "source": "joint_states",
        "marker_topic": "/demonstration",
        "split": "auto",
        "candidate": "elm",
        "seed": 0,
        "out": "model.npz",
        "min_samples": 50,
        "min_demonstrations": 1,
        "max_end_spread": 0.02,
        "certify": True,
        "allow_uncertified": False,
        "certify_seconds": 120.0,
        "repair_rounds": 3,
        "model_topic": "~/model",
        "status_topic": "~/status",
        "controller_node": "/stable_ds_controller",
        "record_dir": "",
        "max_record_seconds": 600.0,
    }
    values.update({name: getattr(ICUB_CONFIG, name) for name in (*_CONFIG_INT, *_CONFIG_FLOAT)})
    return values


_DESCRIPTIONS = {
    "bags": "bag folders/files to learn from at start ([''] or []: none; one-shot: --bag)",
    "topic": "demonstration topic (sensor_msgs/JointState, geometry_msgs/PoseStamped or "
             "PointStamped, see source)",
    "source": "what topic carries: joint_states (hand position through the arm kinematics), "
              "pose or point",
    "marker_topic": "std_msgs/String start/stop markers around each demonstration",
    "split": "how a bag is cut into demonstrations: auto, markers, rests or none",
    "candidate": "Lyapunov candidate: quadratic (L_q), matrix (L_P) or elm (L_ELM)",
    "seed": "seed of the random networks and the constraint sampling",
    "out": "model file (.npz), written atomically",
    "min_samples": "demonstrations with fewer samples are dropped",
    "min_demonstrations": "fewer demonstrations than this is an error",
    "max_end_spread": "largest distance between two demonstration end points [m]",
    "certify": "prove stability on Omega ex post before writing the model",
    "allow_uncertified": "write the model even if the certificate is not proven",
    "certify_seconds": "time budget of each certificate [s]",
    "repair_rounds": "refits with the certificate's counterexamples as constraints while it is "
                     "refuted",
    "model_topic": "std_msgs/String (transient local) announcing each new model path",
    "status_topic": "std_msgs/String with a JSON status",
    "controller_node": "controller whose model_path is set after learning; empty: only announce",
    "record_dir": "folder for the recorded bags of the live mode; empty: a temporary folder",
    "max_record_seconds": "longest demonstration recorded [s]; longer ones are cut",
    "n_hidden": "R: hidden neurons of the DS network",
    "n_candidates": "N_C: candidate samples per iteration",
    "max_iterations": "iterations of each sampling loop before it gives up",
    "points_per_iteration": "violating samples added per iteration",
    "lyapunov_n_hidden": "R of the L_ELM network",
    "ridge": "eps_RR of the DS network (paper, iCub: 1e-5)",
    "lyapunov_ridge": "eps_RR of the L_ELM network (paper, iCub: 1e-5)",
    "satisfaction": "p: fraction of fresh candidates that must satisfy the constraints",
    "weight_range": "input weights uniform in [-range, range] (inputs in the unit box)",
    "bias_range": "biases uniform in [-range, range]",
    "lyapunov_input_range": "L_ELM input weights and biases uniform in [-range, range]; "
                            "6-10 lowers M where demonstrations move away from x*",
    "alpha": "smallest eigenvalue of P for L_P",
}

_READ_ONLY = {"topic", "source", "marker_topic", "model_topic", "status_topic", "bags",
              "record_dir"}
_INT_RANGES = {"seed": (0, 2 ** 31 - 1), "min_samples": (2, 1_000_000),
               "min_demonstrations": (1, 1000), "repair_rounds": (0, 100), **_CONFIG_INT}
_FLOAT_RANGES = {"max_end_spread": (1e-6, 10.0), "certify_seconds": (1.0, 3600.0),
                 "max_record_seconds": (1.0, 36000.0), **_CONFIG_FLOAT}
_CHOICES = {"source": SOURCES, "split": SPLITS, "candidate": CANDIDATES}


def options_from(values: dict) -> LearnOptions:
    """LearnOptions from a dict of parameter values; raises ValueError/TypeError naming a bad one."""
    for name, choices in _CHOICES.items():
        if values[name] not in choices:
            raise ValueError(f"{name} must be one of {list(choices)}, got {values[name]!r}")
    config = LearnerConfig.from_dict({**ICUB_CONFIG.to_dict(),
                                      **{n: values[n] for n in (*_CONFIG_INT, *_CONFIG_FLOAT)}})
    return LearnOptions(
        candidate=values["candidate"], seed=int(values["seed"]), source=values["source"],
        topic=values["topic"], marker_topic=values["marker_topic"], split=values["split"],
        min_samples=int(values["min_samples"]),
        min_demonstrations=int(values["min_demonstrations"]),
        max_end_spread=float(values["max_end_spread"]), config=config,
        certify=bool(values["certify"]), allow_uncertified=bool(values["allow_uncertified"]),
        certify_seconds=float(values["certify_seconds"]),
        repair_rounds=int(values["repair_rounds"]))


def read_params_file(path: str | Path) -> dict:
    """``stable_ds_learner: ros__parameters:`` (or ``/**:``) of a ROS 2 parameter YAML file."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise LearnError(f"--params-file {str(path)!r}: {exc}") from exc
    values = {}
    for key in ("/**", NODE_NAME, "/" + NODE_NAME):
        section = (data or {}).get(key) if isinstance(data, dict) else None
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            values.update(section["ros__parameters"])
    unknown = sorted(set(values) - set(parameter_defaults()))
    if unknown:
        raise LearnError(f"--params-file {str(path)!r}: unknown parameters {unknown}")
    return values


# --------------------------------------------------------------------------------- one-shot
def build_parser() -> argparse.ArgumentParser:
    defaults = parameter_defaults()
    parser = argparse.ArgumentParser(
        prog="stable-ds-learn",
        description="Learn a stable dynamical system from demonstration bags (one-shot, with "
                    "--bag) or run the learner node (without --bag: records demonstrations, "
                    "learns on ~/learn, announces the model; options then come from "
                    "--ros-args -p NAME:=VALUE / --params-file).",
        epilog="Defaults: config/learner.yaml. Exit status 1 with one line on bad input.")
    parser.add_argument("--bag", action="append", default=[], metavar="BAG",
                        help="bag folder or file (repeat for several)")
    parser.add_argument("--params-file", default=None,
                        help="ROS 2 parameter YAML (stable_ds_learner: ros__parameters:)")
    for name in ("topic", "source", "marker_topic", "split", "candidate", "seed", "out",
                 "min_samples", "min_demonstrations", "max_end_spread", *_CONFIG_INT,
                 *_CONFIG_FLOAT, "certify_seconds", "repair_rounds"):
        kind = type(defaults[name])
        parser.add_argument("--" + name.replace("_", "-"), dest=name, type=kind, default=None,
                            choices=_CHOICES.get(name), metavar=None if name in _CHOICES
                            else name.upper(),
                            help=f"{_DESCRIPTIONS[name]} (default {defaults[name]})")
    certify = parser.add_mutually_exclusive_group()
    certify.add_argument("--certify", dest="certify", action="store_true", default=None,
                         help="prove stability ex post before writing (default "
                              f"{defaults['certify']})")
    certify.add_argument("--no-certify", dest="certify", action="store_false")
    parser.add_argument("--allow-uncertified", action="store_true", default=None,
                        help=_DESCRIPTIONS["allow_uncertified"])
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
    """Learn from ``ns.bag`` and write ``ns.out``; return the exit status."""
    values = parameter_defaults()
    if ns.params_file:
        values.update(read_params_file(ns.params_file))
    values.update({k: v for k, v in vars(ns).items() if k in values and v is not None})
    options = options_from(values)
    out = Path(values["out"]).expanduser()
    if out.suffix != ".npz":
        raise LearnError(f"--out must end with .npz, got {str(out)!r}")
    say = (lambda line: None) if ns.quiet else (lambda line: print(line, flush=True))
    say(f"reading {ns.bag} ({options.topic}, {options.source})")
    demos, figures = load_demonstrations(ns.bag, options)
    say(f"{len(demos)} demonstrations of {figures['samples']} samples; learning "
        f"{options.candidate} (R={options.config.n_hidden}, N_C={options.config.n_candidates})")
    result = learn_model(demos, options, progress=ProgressPrinter(say), figures=figures)
    path = save_model(result, out)
    print(format_figures(result.figures), flush=True)
    print(f"model written to {path}", flush=True)
    return 0


# --------------------------------------------------------------------------------- node
def _parameter_spec() -> dict:
    out = {}
    for name, default in parameter_defaults().items():
        out[name] = (default, describe(
            _DESCRIPTIONS[name], read_only=name in _READ_ONLY,
            float_range=_FLOAT_RANGES.get(name), int_range=_INT_RANGES.get(name)))
    return out


class LearnerNode(Node):
    """Records demonstrations, learns on request, announces the model."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._values = declare_all(self, _parameter_spec())
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        v = self._values
        if v["source"] not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {v['source']!r}")
        self._lock = threading.Lock()
        self._windows: list[dict] = []      # finished demonstrations
        self._current: dict | None = None   # the one being recorded
        self._worker: threading.Thread | None = None
        self._finished: tuple | None = None
        self.state = "IDLE"
        self.message = "waiting for demonstrations"
        self.model_path = ""
        self.figures: dict = {}
        self.learn_count = 0
        self._published_message = ""
        self._record_root = Path(v["record_dir"]).expanduser() if v["record_dir"] else \
            Path(tempfile.mkdtemp(prefix="stable_ds_learner_"))

        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_model = self.create_publisher(String, v["model_topic"], latched)
        self.pub_status = self.create_publisher(String, v["status_topic"], latched)
        msg_type = self._message_type(v["source"])
        self._msg_type_name = {"joint_states": "sensor_msgs/msg/JointState",
                               "pose": "geometry_msgs/msg/PoseStamped",
                               "point": "geometry_msgs/msg/PointStamped"}[v["source"]]
        self.create_subscription(msg_type, v["topic"], self._on_sample, 100)
        self.create_subscription(String, v["marker_topic"], self._on_marker, 10)
        self.create_service(Trigger, "~/start_recording", self._srv_start)
        self.create_service(Trigger, "~/stop_recording", self._srv_stop)
        self.create_service(Trigger, "~/learn", self._srv_learn)
        self.create_service(Trigger, "~/clear", self._srv_clear)
        self._client_group = MutuallyExclusiveCallbackGroup()
        self._param_client = None
        self.create_timer(0.1, self._on_timer)
        self._publish_status()
        bags = [b for b in v["bags"] if b]
        if bags:
            self._start_learning(lambda: bags, f"learning from {bags}", recorded=False)
        self.get_logger().info(
            f"recording {v['topic']} ({v['source']}) between markers on {v['marker_topic']}; "
            f"models to {v['out']}, announced on {self.pub_model.topic_name}")

    @staticmethod
    def _message_type(source: str):
        if source == "joint_states":
            from sensor_msgs.msg import JointState
            return JointState
        if source == "pose":
            from geometry_msgs.msg import PoseStamped
            return PoseStamped
        from geometry_msgs.msg import PointStamped
        return PointStamped

    # -------------------------------------------------------------- parameters
    def _validate_parameters(self, params) -> SetParametersResult:
        merged = dict(self._values)
        merged.update({p.name: p.value for p in params})
        try:
            options_from(merged)
            out = Path(str(merged["out"]))
            if out.suffix != ".npz":
                raise ValueError(f"out must end with .npz, got {str(out)!r}")
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        for p in params:
            self._values[p.name] = p.value

    # -------------------------------------------------------------- recording
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _begin(self, why: str) -> tuple[bool, str]:
        with self._lock:
            if self._current is not None:
                return False, "already recording"
            if self.state == "LEARNING":
                return False, "learning; record after it finishes"
            self._current = {"start": self._now_ns(), "stop": None, "samples": []}
            self.state = "RECORDING"
            self.message = f"recording demonstration {len(self._windows) + 1} ({why})"
        self._publish_status()
        return True, self.message

    def _end(self, why: str) -> tuple[bool, str]:
        with self._lock:
            if self._current is None:
                return False, "not recording"
            window, self._current = self._current, None
            window["stop"] = self._now_ns()
            n = len(window["samples"])
            if n < 2:
                self.state = "IDLE"
                self.message = (f"demonstration dropped: {n} samples on "
                                f"{self._values['topic']} while recording ({why})")
                ok = False
            else:
                self._windows.append(window)
                self.state = "IDLE"
                self.message = (f"recorded demonstration {len(self._windows)} "
                                f"({n} samples, {why})")
                ok = True
        if ok:  # one call site per severity: rclpy refuses to mix them
            self.get_logger().info(self.message)
        else:
            self.get_logger().warning(self.message)
        self._publish_status()
        return ok, self.message

    def _on_sample(self, msg) -> None:
        with self._lock:
            window = self._current
            if window is None:
                return
            now = self._now_ns()
            if (now - window["start"]) * 1e-9 > self._values["max_record_seconds"]:
                cut = True
            else:
                window["samples"].append((now, msg))
                cut = False
        if cut:
            self._end("max_record_seconds reached")

    def _on_marker(self, msg) -> None:
        word = msg.data.strip().lower()
        if word == "start":
            ok, text = self._begin("start marker")
        elif word == "stop":
            ok, text = self._end("stop marker")
        else:
            ok, text = False, f"unknown marker {msg.data!r} (expected 'start' or 'stop')"
        if not ok:
            self.get_logger().warning(f"marker on {self._values['marker_topic']}: {text}")

    def _write_bag(self, windows: list[dict]) -> Path:
        """The recorded demonstrations as a bag with start/stop markers (what is learned)."""
        stamp = datetime.now(timezone.utc).strftime("%Y%m%d_%H%M%S_%f")
        path = self._record_root / f"recording_{stamp}"
        topic = _absolute(self._values["topic"])
        marker_topic = "/demonstration"
        with BagWriter(path) as bag:
            bag.add_topic(topic, self._msg_type_name)
            bag.add_topic(marker_topic, "std_msgs/msg/String")
            for window in windows:
                bag.write(marker_topic, String(data="start"), window["start"])
                for t_ns, msg in window["samples"]:
                    bag.write(topic, msg, t_ns)
                bag.write(marker_topic, String(data="stop"), window["stop"])
        return path

    # -------------------------------------------------------------- learning
    def _start_learning(self, bags_fn, why: str, recorded: bool) -> tuple[bool, str]:
        with self._lock:
            if self._worker is not None and self._worker.is_alive():
                return False, "already learning"
            if self._current is not None:
                return False, "still recording; stop the demonstration first"
            try:
                options = options_from(self._values)
            except (ValueError, TypeError) as exc:
                return False, str(exc)
            out = Path(str(self._values["out"])).expanduser()
            self.state = "LEARNING"
            self.message = why
            self.learn_count += 1
            self._worker = threading.Thread(target=self._learn, daemon=True,
                                            args=(bags_fn, options, out, recorded))
            self._worker.start()
        self.get_logger().info(why)
        self._publish_status()
        return True, why

    def _on_progress(self, stage: str, iteration: int, n_constraints: int,
                     satisfaction: float) -> None:
        name = {"lyapunov": "L", "ds": "DS"}.get(stage, stage)
        self.message = (f"learning [{name}] iteration {iteration}: {n_constraints} "
                        f"constraint samples, satisfaction {satisfaction:.5f}")

    def _learn(self, bags_fn, options: LearnOptions, out: Path, recorded: bool) -> None:
        """Worker thread: never touches ROS entities; hands the outcome to the timer."""
        try:
            bags = bags_fn()
            if recorded:  # our own bag: markers on /demonstration around every window
                options = replace(options, split="markers", marker_topic="/demonstration",
                                  topic=_absolute(options.topic))
            demos, figures = load_demonstrations(bags, options)
            result = learn_model(demos, options, figures=figures,
                                 progress=self._on_progress)
            save_model(result, out)
            self._finished = ("ok", result)
        except LearnError as exc:
            self._finished = ("error", str(exc))
        except Exception as exc:  # noqa: BLE001 -- the node must survive any failure
            where = traceback.extract_tb(exc.__traceback__)[-1]
            self._finished = ("error", f"{type(exc).__name__}: {exc} (at "
                                       f"{Path(where.filename).name}:{where.lineno})")

    def _on_timer(self) -> None:
        finished, self._finished = self._finished, None
        if finished is None:
            if self.state == "LEARNING" and self.message != self._published_message:
                self._publish_status()  # progress of the worker
            return
        kind, payload = finished
        if kind == "error":
            self.state = "ERROR"
            self.message = payload
            self.get_logger().error(f"learning failed: {payload}")
            self._publish_status()
            return
        result = payload
        self.figures = result.figures
        self.model_path = str(result.path.resolve())
        self.state = "DONE"
        self.message = f"model written to {self.model_path}"
        for line in format_figures(result.figures).splitlines():
            self.get_logger().info(line)
        self.pub_model.publish(String(data=self.model_path))
        self._publish_status()
        self._tell_controller(self.model_path)

    def _tell_controller(self, path: str) -> None:
        node = str(self._values["controller_node"]).rstrip("/")
        if not node:
            return
        if self._param_client is None or self._param_client.srv_name != node + "/set_parameters":
            self._param_client = self.create_client(SetParameters, node + "/set_parameters",
                                                    callback_group=self._client_group)
        if not self._param_client.service_is_ready():
            self.get_logger().warning(f"{node} not reachable; the model is only announced on "
                                      f"{self.pub_model.topic_name}")
            return
        request = SetParameters.Request(parameters=[ParameterMsg(
            name="model_path", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                    string_value=path))])
        future = self._param_client.call_async(request)
        future.add_done_callback(lambda f: self._controller_answered(node, f))

    def _controller_answered(self, node: str, future) -> None:
        try:
            result = future.result().results[0]
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"{node} set_parameters failed: {exc}")
            return
        if result.successful:
            self.get_logger().info(f"{node} now runs {self.model_path}")
        else:
            self.state = "ERROR"
            self.message = f"{node} refused the model: {result.reason}"
            self.get_logger().error(self.message)
            self._publish_status()

    # -------------------------------------------------------------- services
    def _srv_start(self, _request, response):
        response.success, response.message = self._begin("service")
        return response

    def _srv_stop(self, _request, response):
        response.success, response.message = self._end("service")
        return response

    def _srv_learn(self, _request, response):
        with self._lock:
            windows = list(self._windows)
        if not windows:
            response.success = False
            response.message = (f"no demonstrations recorded on {self._values['topic']}; "
                                "record some first (markers or ~/start_recording)")
            return response
        response.success, response.message = self._start_learning(
            lambda: self._write_bag(windows),
            f"learning from {len(windows)} recorded demonstrations", recorded=True)
        return response

    def _srv_clear(self, _request, response):
        with self._lock:
            n = len(self._windows)
            self._windows.clear()
            self._current = None
            if self.state == "RECORDING":
                self.state = "IDLE"
        response.success, response.message = True, f"cleared {n} demonstrations"
        self._publish_status()
        return response

    # -------------------------------------------------------------- status
    def _publish_status(self) -> None:
        with self._lock:
            body = {"state": self.state, "message": self.message,
                    "demonstrations": len(self._windows),
                    "recording_samples": (len(self._current["samples"])
                                          if self._current else 0),
                    "model_path": self.model_path, "learn_count": self.learn_count,
                    "figures": _jsonable(self.figures, finite=True)}
            self._published_message = self.message
        self.pub_status.publish(String(data=json.dumps(body)))



def _absolute(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def run_node(argv: list[str]) -> int:
    """Spin a :class:`LearnerNode` (two threads: services answer while a model is learned)."""
    rclpy.init(args=argv)
    node = None
    try:
        node = LearnerNode()
        executor = MultiThreadedExecutor(num_threads=2)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f"stable_ds_learner: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(args: list[str] | None = None) -> int:
    """Entry point of ``learner`` / ``stable-ds-learn``."""
    argv = list(sys.argv[1:] if args is None else args)
    own, in_ros = [], False
    for arg in argv:  # everything after --ros-args (up to --) belongs to rcl
        if arg == "--ros-args":
            in_ros = True
        elif arg == "--" and in_ros:
            in_ros = False
        elif not in_ros:
            own.append(arg)
    parser = build_parser()
    ns = parser.parse_args(own)
    if not ns.bag:
        extra = [k for k, v in vars(ns).items()
                 if v is not None and k not in ("bag", "quiet") and v is not False]
        if extra:
            parser.error(f"{', '.join('--' + k.replace('_', '-') for k in extra)} only apply with "
                         "--bag; the node takes --ros-args -p NAME:=VALUE")
        sys.exit(run_node([sys.argv[0], *argv]))
    try:
        code = run_one_shot(ns)
    except LearnError as exc:
        print(f"stable-ds-learn: error: {exc}", file=sys.stderr)
        code = 1
    except (ValueError, TypeError) as exc:
        print(f"stable-ds-learn: error: {' '.join(str(exc).split())}", file=sys.stderr)
        code = 1
    sys.exit(code)


if __name__ == "__main__":
    main()
