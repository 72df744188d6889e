"""A child process that proves model files (:func:`.controller_model.load_model`) for the
controller: the proof runs on another interpreter, so it never holds the loop's GIL.

The child is started once (``spawn``: nothing of the node's threads or DDS state is copied) and
serves one request at a time over a pipe; a request that is superseded or overruns its time is
ended by terminating the child, and the next request starts a fresh one. It runs at the node's
priority: the proof's budget is wall-clock time, so a lower one would starve it into refusals on
a busy machine (nice 10 made no difference to the loop's gaps measured on this loaded one).
"""
from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable

#: Beyond the proof's own budget, how long [s] a child may take to answer (its start included)
#: before it is ended and the model refused.
GRACE_SECONDS = 60.0


def _serve(conn) -> None:
    """The child: answer ``(path, verify, max_seconds, allow_uncertified)`` with
    ``("ok", certificate)`` or ``("refused", reason)`` until the pipe closes."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent ends it, not a Ctrl-C
    from .controller_model import load_model

    while True:
        try:
            path, *args = conn.recv()
        except (EOFError, OSError):
            return
        try:
            conn.send(("ok", load_model(path, *args)[1]))
        except ValueError as exc:
            conn.send(("refused", str(exc)))
        except Exception as exc:  # any failure refuses the model
            conn.send(("refused", f"{type(exc).__name__}: {exc}"))


class ProofProcess:
    """Proves model files in a child process; :meth:`prove` blocks its caller (a worker thread,
    never the loop) and releases the GIL while it waits."""

    def __init__(self) -> None:
        self._context = multiprocessing.get_context("spawn")
        self._process = None
        self._conn = None

    def start(self) -> None:
        """Start the child now (it imports the package: seconds), if it is not running."""
        if self._process is not None and self._process.is_alive():
            return
        self.stop()
        parent, child = self._context.Pipe()
        self._process = self._context.Process(target=_serve, args=(child,), daemon=True,
                                              name="stable_ds_model_proof")
        self._process.start()
        child.close()
        self._conn = parent

    def prove(self, path: str, verify: bool, max_seconds: float, allow_uncertified: bool,
              cancelled: Callable[[], bool]) -> dict:
        """:func:`load_model`'s certificate dict of ``path``; ValueError with the reason if it
        is refused, overruns ``max_seconds`` + :data:`GRACE_SECONDS`, or ``cancelled()``
        turns true meanwhile (then the child is ended at once)."""
        self.start()
        self._conn.send((path, verify, max_seconds, allow_uncertified))
        deadline = time.monotonic() + max_seconds + GRACE_SECONDS
        while not self._conn.poll(0.05):
            why = ("superseded by a newer model" if cancelled() else
                   "the proof did not answer in time" if time.monotonic() > deadline else
                   "the proof process ended" if not self._process.is_alive() else "")
            if why:
                self.stop()
                raise ValueError(f"model_path {path!r} refused: {why}")
        try:
            kind, value = self._conn.recv()
        except (EOFError, OSError) as exc:
            self.stop()
            raise ValueError(f"model_path {path!r} refused: the proof process failed: "
                             f"{exc}") from exc
        if kind != "ok":
            raise ValueError(value)
        return value

    def stop(self) -> None:
        """End the child (if any) without waiting for its proof."""
        process, conn, self._process, self._conn = self._process, self._conn, None, None
        if conn is not None:
            conn.close()
        if process is not None and process.is_alive():
            process.terminate()
            process.join(timeout=1.0)
