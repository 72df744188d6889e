"""Printing a benchmark table and appending it, time-stamped, to its results file, with the
machine it was measured on (:mod:`machine`: CPU, cores, numpy SIMD, BLAS, calibration)."""
from __future__ import annotations

import functools
import os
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
