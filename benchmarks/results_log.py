"""Printing a benchmark table and appending it, time-stamped, to its results file."""
from __future__ import annotations

import os
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def machine_line() -> str:
    """Load and core count: the context every timing figure needs."""
    return f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


def publish(name: str, table: str) -> Path:
    """Print ``table`` and append it to ``benchmarks/results/<name>.txt``; return that path."""
    print(table)
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.txt"
    with path.open("a", encoding="utf-8") as stream:
        stream.write(time.strftime("%Y-%m-%d %H:%M:%S UTC\n", time.gmtime()) + table + "\n\n")
    return path
