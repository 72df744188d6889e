"""From the learner's ``~/learn`` call to the controller running the new proven model, by stage.

Setting: the learner node (:class:`stable_ds_ros.nodes.learner.LearnerNode`) in this process,
alone on its executor (spun in a thread while the runs are timed, as the learner's own node
process would), the controller and the simulated arm as node processes of their own
(``python -m stable_ds_ros.nodes.controller`` / ``sim_arm``, as a deployment runs them), and
the probe that calls ``~/learn`` and watches the controller in a process of its own (this
program with ``--probe``: its callbacks at 100 Hz would otherwise share this process's GIL
with the learner's job; in one process the fit took 0.84 s where the command takes 0.6), all
under the namespace ``/teach``. Stage marks on both sides are ``time.monotonic()``, one clock
for all processes of the machine. The controller starts without a model (its status says
NO_MODEL) and with ``autostart``, so its first velocity command is one of the new model. The
bundled session (``bags/icub_kinesthetic``) is recorded by the learner first: its markers and
the joint states between them are published in the bag's order on the learner's topics, each
batch waited for (the learner's own counters) before the next, so nothing is dropped and no
clock is waited on.

Then ``~/learn`` is called (``std_srvs/Trigger``) and the stages are timed:

* learner, timed in-process around the functions the node calls: the bag of the recorded
  windows, extraction, the fit (L and the DS, from the job's figures), the certificate search,
  the evaluation (E_velo, E_traj reproductions: it runs in a thread beside the certificate, so
  its row is what it adds after the certificate has ended), saving the model file;
* announce: from the file written to the model path arriving on the learner's ``~/model`` topic
  (the learner hands a finished job to its ROS side on a 0.1 s timer);
* controller load/check: from the announcement to the first controller status that names the
  new ``model_path`` (status at 100 Hz here; whatever the controller does to check the model,
  on its loop or off it, ends there);
* first command: from that status to the first ``~/velocity_command`` received.

The stages are measured from outside and add up to the total up to the hand-offs between them.
Figures on this shared machine are under load (see the load average in the machine report).

    MPLBACKEND=Agg .venv/bin/python benchmarks/teach_latency.py [--repeat 3] [--timeout 120]
        [--certificate-max-seconds 10]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as the bar
os.environ.setdefault("OMP_NUM_THREADS", "1")

import rclpy
from geometry_msgs.msg import TwistStamped
from machine import print_report
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from results_log import publish
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from stable_ds_ros.bags import BagReader
from stable_ds_ros.nodes import learner as learner_module
from stable_ds_ros.nodes.domain import isolate
from stable_ds_ros.robot.kinematics import DEFAULT_ARM_JOINTS

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "icub_kinesthetic"
NS = "/teach"
BATCH = 8  # samples in flight at once: below the learner subscription's depth of 10
STAGES = ("write bag", "extract", "fit (L + DS)", "certificate",
          "evaluate (beyond the certificate)", "save", "announce", "controller load/check",
          "first command")


class Clock:
    """``time.monotonic()`` marks of the stages, set by wrappers around the learner's calls."""

    def __init__(self):
        self.marks: dict[str, float] = {}
        self.figures: dict = {}

    def wrap(self, name, function):
        def timed(*args, **kwargs):
            self.marks[name + ".start"] = time.monotonic()
            try:
                return function(*args, **kwargs)
            finally:
                self.marks[name + ".end"] = time.monotonic()
        return timed


def spin_until(executor, condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not condition():
        executor.spin_once(timeout_sec=0.005)
    return condition()


def session():
    """``(samples between markers, markers)`` of the bundled bag in its order, and the first
    posture of the arm joints."""
    events, posture = [], None
    inside = False
    for topic, msg, _t in BagReader(BAG).messages():
        if topic.endswith("demonstration"):
            inside = msg.data.strip().lower() == "start"
            events.append(("marker", msg))
        elif inside:
            events.append(("sample", msg))
            if posture is None:
                index = {n: i for i, n in enumerate(msg.name)}
                posture = [float(msg.position[index[j]]) for j in DEFAULT_ARM_JOINTS]
    return events, posture


def start_process(name: str, module: str, log_dir: Path, *params: str) -> subprocess.Popen:
    log = open(log_dir / f"{name}.log", "w")  # the process owns it
    argv = [sys.executable, "-m", f"stable_ds_ros.nodes.{module}", "--ros-args", "-r",
            f"__ns:={NS}"]
    for p in params:
        argv += ["-p", p]
    return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True)


def record(executor, learner, probe, events, timeout: float) -> None:
    """Publish the session to the learner, waiting for each batch to be counted."""
    samples = probe.create_publisher(JointState, f"{NS}/teaching/joint_states", 10)
    markers = probe.create_publisher(String, f"{NS}/teaching/demonstration", 10)
    if not spin_until(executor, lambda: samples.get_subscription_count() > 0
                      and markers.get_subscription_count() > 0, timeout):
        raise RuntimeError("the learner's subscriptions were not discovered")
    counters = learner.counters

    def wait(key: str, count: int) -> None:
        if not spin_until(executor, lambda: counters[key] >= count, timeout):
            raise RuntimeError(f"the learner's {key} stayed at {counters[key]} < {count}")

    sent = counters["samples_received"]
    marked = counters["markers_received"]
    for kind, msg in events:
        if kind == "marker":
            wait("samples_received", sent)
            markers.publish(msg)
            marked += 1
            wait("markers_received", marked)
            continue
        samples.publish(msg)
        sent += 1
        if sent % BATCH == 0:
            wait("samples_received", sent)


def probe_main(timeout: float) -> int:
    """``--probe``: for each ``go PATH`` line on stdin, call ``~/learn`` and print the
    monotonic times of the call, the announcement of PATH, the first controller status naming
    it and the first velocity command after that (one JSON line)."""
    rclpy.init()
    node = rclpy.create_node("teach_latency_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    seen: dict = {}
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

    def on_model(msg):
        if msg.data == seen.get("path") and seen.get("announce") is None:
            seen["announce"] = time.monotonic()

    def on_status(msg):  # counted from the announcement on (the controller takes it from there)
        if seen.get("announce") is not None and seen.get("loaded") is None and \
                json.loads(msg.data).get("model_path") == seen.get("path"):
            seen["loaded"] = time.monotonic()

    def on_command(_msg):
        if seen.get("loaded") is not None and seen.get("command") is None:
            seen["command"] = time.monotonic()

    def on_learner(msg):  # a job that fails after the call was accepted ends the wait
        if "t0" in seen and json.loads(msg.data).get("state") == "ERROR":
            seen["learner_error"] = json.loads(msg.data).get("message")

    node.create_subscription(String, f"{NS}/stable_ds_learner/model", on_model, latched)
    node.create_subscription(String, f"{NS}/stable_ds_controller/status", on_status, 100)
    node.create_subscription(TwistStamped, f"{NS}/stable_ds_controller/velocity_command",
                             on_command, 100)
    node.create_subscription(String, f"{NS}/stable_ds_learner/status", on_learner, 10)
    client = node.create_client(Trigger, f"{NS}/stable_ds_learner/learn")
    ready = spin_until(executor, client.service_is_ready, timeout)
    print(json.dumps({"ready": ready}), flush=True)
    for line in sys.stdin:
        if not line.startswith("go "):
            break
        seen.clear()
        seen["path"] = line[3:].strip()
        seen["t0"] = time.monotonic()
        future = client.call_async(Trigger.Request())
        spin_until(executor, lambda f=future: seen.get("command") is not None
                   or "learner_error" in seen or (f.done() and not f.result().success),
                   timeout)
        result = future.result() if future.done() else None
        print(json.dumps({**seen, "success": bool(result and result.success),
                          "message": result.message if result else "no reply"}), flush=True)
    rclpy.shutdown()
    return 0


def _reply(probe: subprocess.Popen) -> dict:
    """The probe's next JSON line (it answers within its own --timeout, or has ended)."""
    line = probe.stdout.readline()
    if not line:
        raise RuntimeError(f"the probe ended (exit status {probe.wait()}); see its probe.log")
    return json.loads(line)


def teach(learner, probe: subprocess.Popen, clock: Clock, out: Path) -> dict:
    """One ``~/learn`` call (by the probe process) to the first command of the new model; the
    stage durations [s]."""
    learner.set_parameters([Parameter("out", value=str(out))])
    clock.marks.clear()
    load = os.getloadavg()[0]
    probe.stdin.write(f"go {out.resolve()}\n")
    probe.stdin.flush()
    seen = _reply(probe)
    if seen.get("command") is None or not seen["success"]:
        raise RuntimeError(f"no command of the new model: learner {learner.state} "
                           f"{learner.message!r}; probe saw {seen}")
    m, fig = clock.marks, learner.figures
    fit = float(fig["seconds_lyapunov"]) + float(fig["seconds_ds"])
    cert = float(fig.get("certificate", {}).get("seconds", 0.0))
    learn_wall = m["learn_model.end"] - m["learn_model.start"]
    return {"write bag": m["write_bag.end"] - m["write_bag.start"],
            "extract": m["load_demonstrations.end"] - m["load_demonstrations.start"],
            "fit (L + DS)": fit, "certificate": cert,
            "evaluate (beyond the certificate)": learn_wall - fit - cert,
            "save": m["save_model.end"] - m["save_model.start"],
            "announce": seen["announce"] - m["save_model.end"],
            "controller load/check": seen["loaded"] - seen["announce"],
            "first command": seen["command"] - seen["loaded"],
            "before the job (service call, thread start)": m["write_bag.start"] - seen["t0"],
            "total": seen["command"] - seen["t0"], "load average": load,
            "E_traj": float(fig.get("e_traj", float("nan")))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="~/learn calls (a new model file each)")
    ap.add_argument("--timeout", type=float, default=120.0, help="per wait [s]")
    ap.add_argument("--certificate-max-seconds", type=float, default=10.0,
                    help="the controller's budget to prove a model again (its default: 10 s; "
                         "a loaded machine may need more, or the controller refuses the model)")
    ap.add_argument("--probe", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.probe:  # the probe process (started by main below, in its DDS domain)
        return probe_main(args.timeout)
    isolate()  # a free DDS domain of this machine, for these nodes and the processes started here
    machine = print_report()
    events, posture = session()
    work = Path(tempfile.mkdtemp(prefix="teach_latency_"))
    clock = Clock()
    for name in ("load_demonstrations", "learn_model", "save_model"):
        setattr(learner_module, name, clock.wrap(name, getattr(learner_module, name)))
    processes = [
        start_process("controller", "controller", work, "status_rate:=100.0", "autostart:=true",
                      f"rest_positions:={posture}",
                      f"certificate_max_seconds:={args.certificate_max_seconds}"),
        start_process("sim_arm", "sim_arm", work, f"initial_positions:={posture}")]
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    rows = []
    try:
        learner = learner_module.LearnerNode(context=context, namespace=NS, parameter_overrides=[
            Parameter("record_dir", value=str(work / "recorded")),
            Parameter("topic", value="teaching/joint_states"),
            Parameter("marker_topic", value="teaching/demonstration")])
        learner._write_bag = clock.wrap("write_bag", learner._write_bag)
        probe = rclpy.create_node("teach_latency_probe", context=context)
        executor.add_node(learner)
        executor.add_node(probe)
        status = []
        first = probe.create_subscription(String, f"{NS}/stable_ds_controller/status",
                                          status.append, 10)
        if not spin_until(executor, lambda: bool(status), args.timeout):
            raise RuntimeError(f"no controller status; see {work}/controller.log")
        probe.destroy_subscription(first)
        t_rec = time.perf_counter()
        record(executor, learner, probe, events, args.timeout)
        recorded = time.perf_counter() - t_rec
        print(f"recorded {len(learner._windows)} demonstrations "
              f"({sum(k == 'sample' for k, _ in events)} samples) in {recorded:.1f} s",
              flush=True)
        # From here the learner is alone on its executor, spun in a thread, as in its own node
        # process; the probe runs in a process of its own.
        executor.remove_node(probe)
        probe.destroy_node()
        spinner = threading.Thread(target=executor.spin, daemon=True)
        spinner.start()
        prober = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--probe",
                                   "--timeout", str(args.timeout)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True,
                                  stderr=open(work / "probe.log", "w"), start_new_session=True)
        processes.append(prober)
        if not _reply(prober).get("ready"):
            raise RuntimeError(f"the probe found no ~/learn; see {work}/probe.log")
        for k in range(args.repeat):
            rows.append(teach(learner, prober, clock, work / f"model_{k}.npz"))
            print(f"run {k + 1}: total {rows[-1]['total']:.3f} s  " + ", ".join(
                f"{s} {rows[-1][s]:.3f}" for s in STAGES), flush=True)
        prober.stdin.close()
    finally:
        executor.shutdown()
        rclpy.shutdown(context=context)
        for proc in processes:
            proc.terminate()
        for proc in processes:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    keys = ["before the job (service call, thread start)", *STAGES, "total", "load average"]
    lines = ["| stage | " + " | ".join(f"run {k + 1} [s]" for k in range(len(rows)))
             + " | median [s] |", "|---|" + "---:|" * (len(rows) + 1)]
    for key in keys:
        values = [r[key] for r in rows]
        lines.append(f"| {key} | " + " | ".join(f"{v:.3f}" for v in values)
                     + f" | {statistics.median(values):.3f} |")
    total = statistics.median(r["total"] for r in rows)
    table = "\n".join([
        f"teach_latency: ~/learn to the first command of the new proven model, bundled session "
        f"({len(learner._windows)} demonstrations), {len(rows)} runs, controller "
        f"certificate_max_seconds {args.certificate_max_seconds:g}; E_traj "
        f"{rows[-1]['E_traj']:.4f}; load average {machine['load_average']:.2f} at the start, "
        f"{os.getloadavg()[0]:.2f} at the end", *lines,
        f"median total {total:.3f} s (target <= 1.0 s: {'met' if total <= 1.0 else 'NOT met'})"])
    publish("teach_latency", table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
