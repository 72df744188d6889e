"""Node processes of the experiment's lanes: started to die with their parent, stopped by group."""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import time
from collections.abc import Sequence


def die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent dies (Linux), so no node outlives a
    killed experiment or test run; elsewhere a no-op."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def stop_processes(processes: Sequence[subprocess.Popen], timeout: float = 5.0) -> None:
    """SIGINT each process group, then SIGKILL what is still alive after ``timeout``."""
    for proc in processes:
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGCONT)
                os.killpg(proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + timeout
    for proc in processes:
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()


__all__ = ["die_with_parent", "stop_processes"]
