"""Learner node ``stable_ds_learner``: records demonstrations, learns, announces the model.

Records ``topic`` between ``start``/``stop`` markers on ``marker_topic`` or the
``~/start_recording`` / ``~/stop_recording`` services (``std_srvs/Trigger``), learns on
``~/learn``, writes the model, announces its path on the transient-local ``~/model`` topic and
sets ``model_path`` on ``controller_node``. ``~/status`` carries a JSON status, ``/diagnostics``
a status named after the node (ERROR after a failed job, else OK). Every default name is
relative or private, so the node works in any namespace. Parameters:
:data:`stable_ds_ros.learn_params.LEARNER_PARAMS` (``config/learner.yaml``); the one-shot mode
is :mod:`stable_ds_ros.cli.learn`, the learning itself :mod:`stable_ds_ros.learn_job`.
"""
from __future__ import annotations

import json
import tempfile
import threading
import traceback
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ..bags import BagWriter, message_class
from ..demos.samples import MARKER, MARKER_TOPIC, SOURCE_TYPES
from ..learn_job import (
    LearnError,
    LearnOptions,
    format_figures,
    learn_model,
    load_demonstrations,
    save_model,
)
from ..learn_params import LEARNER_PARAMS, SOURCES, check_out
from ..learning.modelfile import jsonable
from ._cli import run_node
from ._params import RemoteParameter, declare_all, spec_from_table
from .diagnostics import ERROR, OK, WARN, Diagnostics, Report
from .robot_source import DESCRIPTION_QOS

NODE_NAME = "stable_ds_learner"


class LearnerNode(Node):
    """Records demonstrations, learns on request, announces the model."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._values = declare_all(self, spec_from_table(LEARNER_PARAMS))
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
        self.last_error = ""
        self.counters = {"samples_received": 0, "markers_received": 0, "bad_markers": 0,
                         "demonstrations_dropped": 0, "models_written": 0, "learn_failures": 0}
        self._published_message = ""
        self._record_root = Path(v["record_dir"]).expanduser() if v["record_dir"] else \
            Path(tempfile.mkdtemp(prefix="stable_ds_learner_"))

        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_model = self.create_publisher(String, v["model_topic"], latched)
        self.pub_status = self.create_publisher(String, v["status_topic"], latched)
        (self._msg_type_name,) = SOURCE_TYPES[v["source"]]
        # raw: the samples are kept as the CDR bytes that arrived and written to the bag as
        # they are (no message object per sample, no serialisation when learning starts)
        self._sample_sub = self.create_subscription(message_class(self._msg_type_name),
                                                    v["topic"], self._on_sample, 100, raw=True)
        self._marker_sub = self.create_subscription(String, v["marker_topic"], self._on_marker, 10)
        self.create_service(Trigger, "~/start_recording", self._srv_start)
        self.create_service(Trigger, "~/stop_recording", self._srv_stop)
        self.create_service(Trigger, "~/learn", self._srv_learn)
        self.create_service(Trigger, "~/clear", self._srv_clear)
        self._controller = RemoteParameter(self, "model_path")
        self._robot_xml = ""  # the URDF received on robot_description_topic
        self._robot_sub = None
        if v["robot_description_topic"]:
            self._robot_sub = self.create_subscription(
                String, v["robot_description_topic"], self._on_robot_description,
                DESCRIPTION_QOS)
        self.create_timer(0.1, self._on_timer)
        # a finished job wakes the executor at once (the timer would take up to 0.1 s more)
        self._wake = self.create_guard_condition(self._on_timer)
        self.diagnostics = Diagnostics(self, self._diagnose)
        self._publish_status()
        bags = [b for b in v["bags"] if b]
        self._pending_bags = bags if self._robot_sub is not None else []  # until the URDF
        if bags and self._robot_sub is None:
            self._start_learning(lambda: bags, f"learning from {bags}", recorded=False)
        self.get_logger().info(
            f"recording {self._sample_sub.topic_name} ({v['source']}) between markers on "
            f"{self._marker_sub.topic_name}; "
            f"models to {v['out']}, announced on {self.pub_model.topic_name}")

    # -------------------------------------------------------------- parameters
    def _validate_parameters(self, params) -> SetParametersResult:
        merged = dict(self._values)
        merged.update({p.name: p.value for p in params})
        try:
            LearnOptions.from_parameters(merged)
            check_out(merged["out"])
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        self._values.update({p.name: p.value for p in params})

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
            self.state = "IDLE"
            ok = n >= 2
            if ok:
                self._windows.append(window)
                self.message = (f"recorded demonstration {len(self._windows)} "
                                f"({n} samples, {why})")
            else:
                self.counters["demonstrations_dropped"] += 1
                self.message = (f"demonstration dropped: {n} samples on "
                                f"{self._sample_sub.topic_name} while recording ({why})")
        if ok:  # one call site per severity: rclpy refuses to mix them
            self.get_logger().info(self.message)
        else:
            self.get_logger().warning(self.message)
        self._publish_status()
        return ok, self.message

    def _on_sample(self, data: bytes) -> None:
        with self._lock:
            self.counters["samples_received"] += 1
            window = self._current
            if window is None:
                return
            now = self._now_ns()
            cut = (now - window["start"]) * 1e-9 > self._values["max_record_seconds"]
            if not cut:
                window["samples"].append((now, data))
        if cut:
            self._end("max_record_seconds reached")

    def _on_marker(self, msg) -> None:
        self.counters["markers_received"] += 1
        word = msg.data.strip().lower()
        if word == "start":
            ok, text = self._begin("start marker")
        elif word == "stop":
            ok, text = self._end("stop marker")
        else:
            self.counters["bad_markers"] += 1
            ok, text = False, f"unknown marker {msg.data!r} (expected 'start' or 'stop')"
        if not ok:
            self.get_logger().warning(f"marker on {self._marker_sub.topic_name}: {text}")

    def _write_bag(self, windows: list[dict]) -> Path:
        """The recorded demonstrations as a bag with start/stop markers (what is learned)."""
        stamp = datetime.now(timezone.utc).strftime("%Y%m%d_%H%M%S_%f")
        path = self._record_root / f"recording_{stamp}"
        topic = self._sample_sub.topic_name  # fully qualified, as a recorder would store it
        with BagWriter(path) as bag:
            bag.add_topic(topic, self._msg_type_name)
            bag.add_topic(MARKER_TOPIC, MARKER)
            for window in windows:
                bag.write(MARKER_TOPIC, String(data="start"), window["start"])
                for t_ns, data in window["samples"]:
                    bag.write_serialized(topic, self._msg_type_name, data, t_ns)
                bag.write(MARKER_TOPIC, String(data="stop"), window["stop"])
        return path

    # -------------------------------------------------------------- learning
    def _start_learning(self, bags_fn, why: str, recorded: bool) -> tuple[bool, str]:
        with self._lock:
            if self._worker is not None and self._worker.is_alive():
                return False, "already learning"
            if self._current is not None:
                return False, "still recording; stop the demonstration first"
            if self._robot_sub is not None and not self._robot_xml:
                return False, f"waiting for robot_description on {self._robot_sub.topic_name}"
            try:
                options = LearnOptions.from_parameters(self._values)
                if self._robot_xml:
                    options = replace(options, robot=options.robot.with_xml(self._robot_xml))
            except (ValueError, TypeError) as exc:
                return False, str(exc)
            out = check_out(self._values["out"])
            self.state = "LEARNING"
            self.message = why
            self.learn_count += 1
            self._worker = threading.Thread(target=self._learn, daemon=True,
                                            args=(bags_fn, options, out, recorded))
            self._worker.start()
        self.get_logger().info(why)
        self._publish_status()
        return True, why

    def _on_robot_description(self, msg: String) -> None:
        """The URDF of the arm whose joint states are learned from (the latest one counts)."""
        with self._lock:
            self._robot_xml = msg.data
        self.get_logger().info(f"URDF received on {self._robot_sub.topic_name} "
                               f"({len(msg.data)} characters)")
        bags, self._pending_bags = self._pending_bags, []
        if bags:
            self._start_learning(lambda: bags, f"learning from {bags}", recorded=False)

    def _on_progress(self, stage: str, iteration: int, n_constraints: int,
                     satisfaction: float) -> None:
        name = {"lyapunov": "L", "ds": "DS"}.get(stage, stage)
        self.message = (f"learning [{name}] iteration {iteration}: {n_constraints} "
                        f"constraint samples, satisfaction {satisfaction:.5f}")

    def _on_tune_line(self, line: str) -> None:
        self.message = line
        self.get_logger().info(line)

    def _learn(self, bags_fn, options: LearnOptions, out: Path, recorded: bool) -> None:
        """Worker thread: touches no ROS entity but the (thread-safe) logger and the guard
        condition that wakes the timer's callback (its trigger is thread-safe); hands the outcome
        to that callback."""
        try:
            bags = bags_fn()
            if recorded:  # our own bag: markers around every window
                options = replace(options, split="markers", marker_topic=MARKER_TOPIC,
                                  topic=self._sample_sub.topic_name)
            demos, figures = load_demonstrations(bags, options)
            result = learn_model(demos, options, figures=figures,
                                 progress=self._on_progress, log=self._on_tune_line)
            save_model(result, out)
            self._finished = ("ok", result)
        except LearnError as exc:
            self._finished = ("error", str(exc))
        except Exception as exc:  # the node must survive any failure
            where = traceback.extract_tb(exc.__traceback__)[-1]
            self._finished = ("error", f"{type(exc).__name__}: {exc} (at "
                                       f"{Path(where.filename).name}:{where.lineno})")
        try:
            self._wake.trigger()
        except Exception:  # noqa: BLE001 - a node destroyed meanwhile: nobody is waiting
            pass

    def _on_timer(self) -> None:
        finished, self._finished = self._finished, None
        if finished is None:
            if self.state == "LEARNING" and self.message != self._published_message:
                self._publish_status()  # progress of the worker
            return
        kind, payload = finished
        if kind == "error":
            self.state = "ERROR"
            self.message = self.last_error = payload
            self.counters["learn_failures"] += 1
            self.get_logger().error(f"learning failed: {payload}")
            self._publish_status()
            return
        result = payload
        self.figures = result.figures
        self.model_path = str(result.path.resolve())
        self.state = "DONE"
        self.counters["models_written"] += 1
        self.message = f"model written to {self.model_path}"
        for line in [*result.figures.get("extraction", []),
                     *format_figures(result.figures).splitlines()]:
            self.get_logger().info(line)
        self.pub_model.publish(String(data=self.model_path))
        self._publish_status()
        self._tell_controller(self.model_path)

    def _tell_controller(self, path: str) -> None:
        node = str(self._values["controller_node"]).rstrip("/")
        if node and not self._controller.set(node, path, lambda why: self._answered(node, why)):
            self.get_logger().warning(f"{node} not reachable; the model is only announced on "
                                      f"{self.pub_model.topic_name}")

    def _answered(self, node: str, refusal: str | None) -> None:
        if refusal is None:
            self.get_logger().info(f"{node} took {self.model_path} for checking (its status "
                                   "has the outcome)")
            return
        self.state = "ERROR"
        self.message = self.last_error = f"{node} {refusal}"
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
            response.message = (f"no demonstrations recorded on {self._sample_sub.topic_name}; "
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
    def _snapshot(self) -> dict:
        """What the status and the diagnostics both show (call with the lock held)."""
        return {"state": self.state, "model_path": self.model_path,
                "learn_count": self.learn_count, "demonstrations": len(self._windows),
                "recording_samples": len(self._current["samples"]) if self._current else 0}

    def _publish_status(self) -> None:
        with self._lock:
            body = {**self._snapshot(), "message": self.message,
                    "figures": jsonable(self.figures, finite=True)}
            self._published_message = self.message
        self.pub_status.publish(String(data=json.dumps(body)))

    def _diagnose(self) -> Report:
        """The diagnostic status: ERROR after a failed job (until the next one), else OK."""
        with self._lock:
            values = {**self._snapshot(), "last_error": self.last_error,
                      "topic": self._sample_sub.topic_name,
                      "marker_topic": self._marker_sub.topic_name, **self.counters}
            message = self.message
            waiting = self._robot_sub is not None and not self._robot_xml
        if waiting and self.state != "ERROR":
            return Report(WARN, f"{message}; waiting for robot_description on "
                                f"{self._robot_sub.topic_name}", values)
        return Report(ERROR if self.state == "ERROR" else OK, message, values)

def main(args: list[str] | None = None) -> int:
    """Spin a :class:`LearnerNode` (two threads: services answer while a model is learned).

    ``args`` go to ``rclpy.init`` (program name first; None: ``sys.argv``). Without ``--bag``,
    ``stable-ds-learn`` / ``ros2 run stable_ds_ros learner`` end up here.
    """
    return run_node(LearnerNode, args, prog=NODE_NAME, threads=2)


if __name__ == "__main__":
    raise SystemExit(main())
