"""The controller node's model hand-off: models are read and accepted on a worker thread
(:class:`~stable_ds_ros.robot.handoff.ModelWorker`) and proven in a child process
(:class:`.proof_process.ProofProcess`); the loop timer takes the result at a period boundary.
Nothing here waits on the worker."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from rclpy.parameter import Parameter

from ..learning import StableDS
from ..robot.handoff import (
    HandoffContext,
    Job,
    ModelWorker,
    Outcome,
    accept_model,
    check_model_file,
    read_model_file,
)
from ..robot.kinematics import ArmKinematics
from .proof_process import ProofProcess


class ModelHandoff:
    """Model checks of one controller node, off its executor.

    Parameters
    ----------
    node : ControllerNode
        Read for the context of a check (its controller, config and autostart intent) and the
        certificate parameters; called back never: :meth:`take` is polled by the loop.
    kinematics : ArmKinematics
        A chain of the worker's own (Pinocchio data must not be shared between threads),
        built like the node's.
    max_bytes : int
        ``max_model_bytes``; may be changed at run time.
    """

    def __init__(self, node, kinematics: ArmKinematics, max_bytes: int) -> None:
        self.node = node
        self.kinematics = kinematics
        self.max_bytes = int(max_bytes)
        p = node._p
        self._certificate = (bool(p["verify_certificate"]), float(p["certificate_max_seconds"]),
                             bool(p["allow_uncertified"]))
        self._private = Path(tempfile.mkdtemp(prefix="stable_ds_controller_"))
        self.prover = ProofProcess()
        self.prover.start()  # its imports take seconds: not at the first model
        self.worker = ModelWorker(self._check, name="stable_ds_model_check")
        self.reverting = False  # model_path set back to the running model: no new check
        self._submitted: tuple = ()  # (path, file identity) of the newest job submitted

    def context(self) -> HandoffContext:
        """The controller as a new model is judged against it, now (copies)."""
        node = self.node
        ctrl = node.controller
        enabled = node._enabled if ctrl is None else ctrl.enabled
        start = ctrl.q_meas if ctrl is not None and ctrl.q_meas is not None \
            else node.kinematics.rest
        return HandoffContext(enabled=bool(enabled),
                              goal=None if ctrl is None else ctrl.target.copy(),
                              start=start.copy(), max_shift=node.config.max_model_shift,
                              tolerance=node.config.goal_tolerance)

    def check(self, path: str) -> None:
        """Refuse at once what is not a model-sized regular file: ValueError with the reason
        (:func:`~stable_ds_ros.robot.handoff.check_model_file`; never blocks)."""
        check_model_file(path, self.max_bytes)

    def request(self, path: str, origin: str) -> bool:
        """:meth:`check`, then queue the full check, superseding any queued or running one;
        False (logged, counted as refused) if the cheap checks refuse ``path``."""
        node = self.node
        try:
            self.check(path)
        except ValueError as exc:
            node.refused(str(exc))
            node.get_logger().error(f"{origin}: {exc}; still running "
                                    f"{node.model_path or '(no model)'}")
            return False
        submitted = (path, _identity(path))
        if self.worker.pending == path and submitted == self._submitted:
            # the same unchanged file asked for again while it is checked (the learner sets
            # model_path and announces it on its topic): superseding would end its proof
            node.get_logger().info(f"{origin}: {path} is being checked already (LOADING)")
            return True
        self._submitted = submitted
        self.worker.submit(path, self.context())
        node.get_logger().info(f"{origin}: checking {path} (LOADING); the loop keeps running "
                               f"{node.model_path or '(no model: holding)'}")
        return True

    @property
    def loading(self) -> str:
        """Path of the model being checked, "" when none is."""
        return self.worker.pending

    @property
    def idle(self) -> bool:
        """True once every model asked for has been taken or refused."""
        return self.worker.idle

    def take(self) -> Outcome | None:
        """The finished check of the newest model, if any: accepted or refused.

        A model accepted against a context that has changed since (enabled or disabled, a new
        goal) is judged again, off the loop, against the present one.
        """
        outcome = self.worker.poll()
        if outcome is None or outcome.refused:
            return outcome
        now = self.context()
        if not now.same(outcome.job.context):
            self.worker.submit(outcome.job.path, now,
                               (outcome.model, outcome.certificate, outcome.robot))
            return None
        return outcome

    def swap(self) -> None:
        """Called by the loop between two periods: run the model the worker accepted
        (``node.set_model``, which blends it in), or report its refusal; else nothing."""
        outcome = self.take()
        if outcome is None:
            return
        node, log = self.node, self.node.get_logger()
        if outcome.refused:
            node.refused(outcome.refused)
            log.error(f"{outcome.refused}; still running {node.model_path or '(no model)'}")
            self._name_running_model()
        else:
            path, certificate = outcome.job.path, outcome.certificate
            message = f"model {path}: certificate {certificate['result']}"
            if certificate["proven"]:  # one severity per call site (rclpy's logger)
                log.info(message)
            else:
                log.warning(message)
            node.set_model(outcome.model, certificate, path)
            log.info(f"model {path} accepted and running"
                     f"{'' if node.enabled else ' (disabled: ~/enable to move the arm)'}")
        node.diagnostics.update()

    def _name_running_model(self) -> None:
        """Set ``model_path`` back to the running model (no new check): it names what runs."""
        node = self.node
        if node.get_parameter("model_path").value != node.model_path:
            self.reverting = True
            try:
                node.set_parameters([Parameter("model_path", value=node.model_path)])
            finally:
                self.reverting = False

    def stop(self) -> None:
        """End the worker thread after its current check, and the proof process."""
        self.worker.stop()
        self.prover.stop()
        shutil.rmtree(self._private, ignore_errors=True)

    def _check(self, job: Job) -> Outcome:
        """On the worker thread: the file read once (:func:`read_model_file`) into a private
        copy, the model parsed from it and accepted (:func:`accept_model`: a model that could
        not run is refused before its proof), then the same bytes proven in the child process
        (:func:`.controller_model.load_model` there)."""
        copy = self._private / f"model_{job.number}.npz"
        try:
            if job.loaded is not None:
                model, certificate, robot = job.loaded
                self._accept(job, model, robot)
                return Outcome(job, model, certificate, robot=robot)
            copy.write_bytes(read_model_file(job.path, self.max_bytes))
            try:
                model = StableDS.load(copy)
                robot = StableDS.load_meta(copy).get("robot")
                self._accept(job, model, robot)
                certificate = self.prover.prove(str(copy), *self._certificate,
                                                cancelled=lambda: self.worker.stale(job))
            except Exception as exc:  # any failure means: refuse this file
                why = str(exc).replace(repr(str(copy)), repr(job.path))
                why = why.replace(str(copy), job.path)
                if not why.startswith("model_path"):
                    why = f"model_path {job.path!r} refused: {type(exc).__name__}: {why}"
                raise ValueError(why) from exc
        except ValueError as exc:
            return Outcome(job, refused=str(exc))
        finally:
            copy.unlink(missing_ok=True)
        return Outcome(job, model, certificate, robot=robot)

    def _accept(self, job: Job, model, robot) -> None:
        try:
            accept_model(model, self.kinematics, job.context, robot)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"model_path {job.path!r} refused: {exc}") from exc


def _identity(path: str) -> tuple:
    """What tells a rewritten file from the same one: device, inode, size, mtime (ns)."""
    try:
        st = os.stat(path)
    except OSError:
        return ()
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
