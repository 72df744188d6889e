"""Where benchmark results go and how they are stamped: the one place for both.

Every benchmark writes under :data:`RESULTS` (``benchmarks/results/``) and stamps its figures
with the machine they were measured on (:mod:`machine`: CPU, cores, numpy SIMD, BLAS,
calibration) and, where a run must be traced to code, the commit (:func:`provenance`).
:func:`publish` prints a table and appends it, time-stamped, with the machine report.

Benchmarks import the library and these two shared helpers (this module and :mod:`machine`),
never each other.
"""
from __future__ import annotations

import functools
import os
import platform
import subprocess
import time
from pathlib import Path

import machine

RESULTS = Path(__file__).resolve().parent / "results"


@functools.lru_cache(maxsize=1)
def machine_facts() -> dict:
    """:func:`machine.facts` of this run, measured once."""
    return machine.facts()


def machine_line() -> str:
    """CPU, load and core count: the context every timing figure needs."""
    return f"{machine.cpu_model()}, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


@functools.lru_cache(maxsize=1)
def machine_summary() -> str:
    """The machine report (CPU, cores, SIMD, BLAS, calibration) on one line, with the versions
    of Linux, Python and scipy."""
    import scipy

    return (f"{'; '.join(machine.report().splitlines())}; Linux {platform.release()}, "
            f"Python {platform.python_version()}, scipy {scipy.__version__}")


def provenance() -> dict:
    """Git commit of the work tree and the library files that differ from it (if any)."""
    root = Path(__file__).resolve().parents[1]

    def git(*cmd):
        try:
            return subprocess.run(["git", *cmd], cwd=root, capture_output=True, text=True,
                                  timeout=10, check=True).stdout
        except (OSError, subprocess.SubprocessError):
            return ""

    # porcelain lines are "XY path"; keep the leading status column
    dirty = [line[3:] for line in git("status", "--porcelain", "stable_ds_ros").splitlines()
             if line.strip()]
    commit = git("rev-parse", "--short", "HEAD").strip()
    if not commit:
        # a snapshot without .git (git archive of a commit, so nothing is dirty)
        commit = os.environ.get("STABLE_DS_ROS_COMMIT", "unknown")
    return {"commit": commit, "dirty": dirty}


def publish(name: str, table: str) -> Path:
    """Print ``table`` and the machine report and append both to
    ``benchmarks/results/<name>.txt``; return that path."""
    text = table + "\n" + machine.report(machine_facts())
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.txt"
    with path.open("a", encoding="utf-8") as stream:
        stream.write(time.strftime("%Y-%m-%d %H:%M:%S UTC\n", time.gmtime()) + text + "\n\n")
    return path
