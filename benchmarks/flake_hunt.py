"""Run the DDS tests N times, optionally with K cores kept busy, and count failures per test.

Every run is a fresh ``pytest -m dds`` process, on ``--workers`` xdist workers as ``make test``
runs them (each worker on a DDS domain of its own, claimed by conftest.py),
so a flake that needs a particular start-up order or load shows up as a count here. The
burners are plain busy loops, one process per core asked for, stopped by their PIDs at the
end. Prints a table and appends it to ``benchmarks/results/flake_hunt.txt``.

Run: ``.venv/bin/python benchmarks/flake_hunt.py --runs 10 --burn 1 [-k EXPR]``.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from results_log import machine_line, publish

ROOT = Path(__file__).resolve().parents[1]
_FAILED = re.compile(r"^(?:FAILED|ERROR) (\S+)", re.MULTILINE)
_SUMMARY = re.compile(r"^=+ (.*(?:passed|failed|error).*) in ([0-9.]+)s", re.MULTILINE)


def burners(k: int) -> list[subprocess.Popen]:
    """``k`` busy-loop processes (one core each)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(k)]


def one_run(extra: list[str], workers: int) -> tuple[list[str], str, float]:
    """One ``pytest -m dds`` run: the failed test ids, its summary line and its seconds."""
    start = time.monotonic()
    parallel = (["-n", str(workers), "--dist", "loadfile", "--no-loadscope-reorder"]
                if workers > 1 else [])
    proc = subprocess.run([sys.executable, "-m", "pytest", "-m", "dds", "-q", "-rfE",
                           "-p", "no:cacheprovider", *parallel, *extra], cwd=ROOT,
                          capture_output=True, text=True)
    out = proc.stdout + proc.stderr
    summary = _SUMMARY.search(out)
    failed = _FAILED.findall(out)
    if proc.returncode not in (0, 1) and not failed:
        failed = [f"pytest exit {proc.returncode}"]
    # The first assertion lines of a failing run, so a rare failure says why.
    why = [line for line in out.splitlines() if line.startswith("E ")][:6]
    return failed + [f"  {line[:200]}" for line in why], \
        summary.group(1) if summary else out.strip().splitlines()[-1:], time.monotonic() - start


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="pytest runs (default 10)")
    ap.add_argument("--burn", type=int, default=0, help="cores kept busy meanwhile (default 0)")
    ap.add_argument("--workers", type=int, default=2,
                    help="pytest-xdist workers per run, as make test (default 2; 1: none)")
    ap.add_argument("-k", default=None, help="pytest -k expression (default: every DDS test)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    if args.runs < 1 or args.burn < 0 or args.workers < 1:
        ap.error("--runs and --workers must be >= 1, --burn >= 0")
    extra = ["-k", args.k] if args.k else []
    print(machine_line(), flush=True)
    hot = burners(args.burn)
    failures: Counter = Counter()
    lines = []
    try:
        for run in range(1, args.runs + 1):
            failed, summary, seconds = one_run(extra, args.workers)
            failures.update(f for f in failed if not f.startswith("  "))
            line = f"run {run}/{args.runs}: {summary} ({seconds:.0f} s)"
            lines.append(line + "".join(f"\n  failed: {f}" for f in failed))
            print(lines[-1], flush=True)
    finally:
        for proc in hot:
            proc.kill()
            proc.wait()
    rows = [f"{n} of {args.runs} runs: {name}" for name, n in failures.most_common()]
    total = sum(failures.values())
    text = "\n".join([
        f"benchmarks/flake_hunt.py --runs {args.runs} --burn {args.burn} --workers {args.workers}"
        f"{' -k ' + repr(args.k) if args.k else ''}; {machine_line()}", *lines,
        "failures per test:", *(rows or ["(none)"]),
        f"{total} failures in {args.runs} runs of the DDS tests with {args.burn} busy cores"])
    if args.no_write:
        print(text)
    else:
        publish("flake_hunt", text)
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
