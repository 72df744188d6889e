"""Time every test module and write ``test/support/module_costs.json``, the order of ``make test``.

Runs the suite as ``make test`` does (``pytest -n 2 --dist loadfile``) with ``--durations=0``,
or reads the output of such a run (``--from FILE``), and adds up each module's setup, call and
teardown seconds. ``test/conftest.py`` hands the modules to the workers longest first by these
figures, so a run does not end on one long module while the other worker idles. The figures
are an order, not a bar: a stale or missing entry only costs balance.

Run: ``.venv/bin/python benchmarks/test_costs.py [--from pytest_output.txt] [--no-write]``.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from results_log import machine_line, publish

ROOT = Path(__file__).resolve().parents[1]
COSTS = ROOT / "test" / "support" / "module_costs.json"
_DURATION = re.compile(r"^([0-9.]+)s (?:setup|call|teardown)\s+(\S+?)::", re.MULTILINE)


def module_seconds(output: str) -> Counter:
    """``{module file name: seconds}`` summed over the ``--durations=0`` lines of ``output``."""
    costs: Counter = Counter()
    for seconds, path in _DURATION.findall(output):
        costs[Path(path).name] += float(seconds)
    return costs


def run_suite(workers: int) -> tuple[str, float]:
    """The output and the seconds of one ``pytest --durations=0`` run of the suite."""
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-n", str(workers), "--dist", "loadfile", "--no-loadscope-reorder",
                           "--durations=0", "test"], cwd=ROOT, capture_output=True, text=True)
    return proc.stdout + proc.stderr, time.monotonic() - start


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="source", type=Path, default=None,
                    help="read this pytest --durations=0 output instead of running the suite")
    ap.add_argument("--workers", type=int, default=2, help="xdist workers (default 2)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    if args.source is not None:
        output, seconds = args.source.read_text(), None
    else:
        output, seconds = run_suite(args.workers)
    costs = module_seconds(output)
    if not costs:
        print("no --durations lines found: was the run made with --durations=0?",
              file=sys.stderr)
        return 2
    total = sum(costs.values())
    rows = [f"| {s:.1f} | {name} |" for name, s in costs.most_common()]
    run = f"{seconds:.0f} s wall" if seconds is not None else f"read from {args.source}"
    text = "\n".join([
        f"benchmarks/test_costs.py ({run}): {total:.0f} s of tests in {len(costs)} modules; "
        f"this machine now: {machine_line()}", "| s | module |", "|---:|---|", *rows])
    if args.no_write:
        print(text)
    else:
        COSTS.write_text(json.dumps({k: round(v, 1) for k, v in sorted(costs.items())},
                                    indent=1) + "\n")
        publish("test_costs", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
