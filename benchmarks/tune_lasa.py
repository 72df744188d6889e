#!/usr/bin/env python3
"""tune() against the defaults on the 26 single-pattern LASA shapes (issue 16, section 2).

For each shape and seed: L_ELM with the library defaults (``learn``) and the model of
``tune(demos, target, seed=seed)`` (default grid, folds and seeds), both judged by the protocol of
``benchmarks/lasa_table.py`` (101 samples per demonstration, all 7 demonstrations, E_traj on all
of them, 100 random starts in Omega over 50 durations). Prints and writes a markdown table:
E_traj per shape (tuned vs defaults, wins and losses), reach, seconds per tune, the chosen
config, and the spread of E_traj over seeds (largest / smallest) where several seeds ran.

    MPLBACKEND=Agg .venv/bin/python benchmarks/tune_lasa.py --jobs 2 [--seeds 0] [--shapes ...]
    .venv/bin/python benchmarks/tune_lasa.py --report-only   # table from the records so far

Every record is appended to ``<out>/tune_lasa.jsonl`` as it finishes (a run can be resumed:
records already there are not recomputed); ``<out>/tune_lasa.md`` is rewritten at the end.
Each (shape, seed) is one process with one BLAS thread; ``--jobs`` runs that many at once, so
the seconds per tune are those of one core (shared with whatever else runs on the machine).
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import lasa_table  # noqa: E402

from stable_ds_ros.learning import metrics, tune  # noqa: E402
from stable_ds_ros.learning.tune import DEFAULT_GRID, DEFAULT_SEEDS, MAX_FOLDS  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
PROTOCOL = lasa_table.Protocol()
#: Records of another default grid, seeds or folds are not reused.
GRID_KEY = repr(([dict(g) for g in DEFAULT_GRID], DEFAULT_SEEDS, MAX_FOLDS,
                 "score: mean of held-out and all-demonstration E_traj"))


def run_one(task: tuple[str, int]) -> dict:
    """Defaults and tuned model of one (shape, seed), judged alike; never raises."""
    shape, seed = task
    record = {"shape": shape, "seed": seed, "grid": GRID_KEY}
    try:
        demos, target, region = lasa_table.load_shape(shape, PROTOCOL)
        starts = metrics.random_starts(region, PROTOCOL.n_starts, shape, seed)
        t0 = time.perf_counter()
        default = lasa_table.fit_method("lelm", demos, target, region, seed, PROTOCOL)
        record["default_seconds"] = time.perf_counter() - t0
        record["default"] = lasa_table.evaluate(default, demos, target, region, starts, PROTOCOL)
        result = tune(demos, target=target, seed=seed, region=region)
        record["tune_seconds"] = result.seconds
        record["tuned"] = lasa_table.evaluate(result.model, demos, target, region, starts,
                                              PROTOCOL)
        tuning = result.model.report.tuning
        record["chosen"] = {"overrides": tuning["overrides"], "seed": tuning["seed"],
                            "rank": tuning["rank"],
                            "validation_e_traj": tuning["validation_e_traj"],
                            "fit_e_traj": tuning["fit_e_traj"]}
        record["fits"] = tuning["fits"]
        record["ok"] = True
    except Exception as exc:  # noqa: BLE001 - a failure is a result of the benchmark
        record["ok"] = False
        record["error"] = f"{type(exc).__name__}: {exc}"
    return record


def load_records(path: Path) -> list[dict]:
    """Records of the current default grid, the last one per (shape, seed)."""
    if not path.exists():
        return []
    latest = {}
    for line in path.read_text().splitlines():
        if line.strip():
            record = json.loads(line)
            if record.get("grid") == GRID_KEY:
                latest[(record["shape"], record["seed"])] = record
    return list(latest.values())


def _overrides(chosen: dict) -> str:
    text = ", ".join(f"{k}={v}" for k, v in chosen["overrides"].items()) or "defaults"
    return f"{text}; seed {chosen['seed']}"


def report(records: list[dict], command: str) -> str:
    ok = [r for r in records if r.get("ok")]
    failed = [r for r in records if not r.get("ok")]
    shapes = sorted({r["shape"] for r in ok})
    seeds = sorted({r["seed"] for r in ok})
    lines = ["# tune() vs defaults on the LASA shapes (L_ELM)", "",
             f"Command: `{command}`. Protocol of `benchmarks/lasa_table.py` (all 7 "
             "demonstrations, 101 samples each, target = mean end point, E_traj on all 7, 100 "
             "random starts in Omega over 50 durations, reached = within 1 % of Omega's "
             "diagonal).", "",
             f"Default grid: {[dict(g) for g in DEFAULT_GRID]}, {DEFAULT_SEEDS} seeds per entry "
             f"(the given seed and derived ones), at most {MAX_FOLDS} left-out demonstrations "
             "(evenly spaced). Seconds per tune: one process, one BLAS thread, on "
             f"{platform.processor() or platform.machine()} with {os.cpu_count()} cores shared "
             "with other jobs (load from other users inflates every time here).", ""]
    for seed in seeds:
        rows = sorted((r for r in ok if r["seed"] == seed), key=lambda r: r["shape"])
        if not rows:
            continue
        lines += [f"## Seed {seed}: {len(rows)} shapes", "",
                  "| shape | E_traj defaults | E_traj tuned | change | reached defaults | "
                  "reached tuned | tune [s] | default fit [s] | tune / fit | chosen |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            d, t = r["default"]["e_traj"], r["tuned"]["e_traj"]
            lines.append(f"| {r['shape']} | {d:.4f} | {t:.4f} | {100 * (t / d - 1):+.1f} % | "
                         f"{100 * r['default']['reached']:.0f} % | "
                         f"{100 * r['tuned']['reached']:.0f} % | {r['tune_seconds']:.1f} | "
                         f"{r['default_seconds']:.2f} | "
                         f"{r['tune_seconds'] / r['default_seconds']:.0f} | "
                         f"{_overrides(r['chosen'])} |")
        d = np.array([r["default"]["e_traj"] for r in rows])
        t = np.array([r["tuned"]["e_traj"] for r in rows])
        secs = np.array([r["tune_seconds"] for r in rows])
        ratio = secs / np.array([r["default_seconds"] for r in rows])
        lines += ["", f"Mean E_traj: defaults {d.mean():.4f}, tuned {t.mean():.4f} "
                  f"({100 * (t.mean() / d.mean() - 1):+.1f} %); wins {int(np.sum(t < d))}, "
                  f"losses {int(np.sum(t > d))} of {len(rows)}. Reached: defaults "
                  f"{np.mean([r['default']['reached'] for r in rows]):.3f}, tuned "
                  f"{np.mean([r['tuned']['reached'] for r in rows]):.3f} (worst shape "
                  f"{min(r['tuned']['reached'] for r in rows):.2f}). Seconds per tune: "
                  f"median {np.median(secs):.1f}, max {secs.max():.1f} "
                  f"({np.median([r['fits'] for r in rows]):.0f} fits each); a tune took "
                  f"{np.median(ratio):.0f} times the default fit of the same shape (median), "
                  f"which at the issue's median default fit of 0.79-0.93 s is "
                  f"{0.79 * np.median(ratio):.0f}-{0.93 * np.median(ratio):.0f} s.", ""]
    multi = [s for s in shapes if len({r["seed"] for r in ok if r["shape"] == s}) > 1]
    if multi:
        lines += ["## Spread over seeds (largest / smallest E_traj)", "",
                  "| shape | seeds | E_traj tuned | spread tuned | E_traj defaults | "
                  "spread defaults |", "|---|---|---|---|---|---|"]
        spreads = []
        for s in multi:
            rows = sorted((r for r in ok if r["shape"] == s), key=lambda r: r["seed"])
            t = [r["tuned"]["e_traj"] for r in rows]
            d = [r["default"]["e_traj"] for r in rows]
            spreads.append(max(t) / min(t))
            lines.append(f"| {s} | {', '.join(str(r['seed']) for r in rows)} | "
                         f"{' / '.join(f'{v:.4f}' for v in t)} | {max(t) / min(t):.2f} | "
                         f"{' / '.join(f'{v:.4f}' for v in d)} | {max(d) / min(d):.2f} |")
        lines += ["", f"Largest tuned spread {max(spreads):.2f} (bar: <= 1.3) over "
                  f"{len(multi)} shapes.", ""]
    if failed:
        lines += ["## Failures", ""] + [f"- {r['shape']} seed {r['seed']}: {r['error']}"
                                        for r in failed] + [""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="+", default=None,
                        help="default: the 26 single-pattern shapes")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", default=str(RESULTS))
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--first", nargs="+", default=None, metavar="SHAPE:SEED",
                        help="run these (shape, seed) tunes before the others")
    args = parser.parse_args()
    if args.first:
        args.first = [(item.split(":")[0], int(item.split(":")[1])) for item in args.first]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    records_path = out / "tune_lasa.jsonl"
    command = "benchmarks/tune_lasa.py " + " ".join(sys.argv[1:])
    if not args.report_only:
        shapes = args.shapes or lasa_table.single_pattern_shapes()
        first = args.first or []
        done = {(r["shape"], r["seed"]) for r in load_records(records_path) if r.get("ok")}
        tasks = first + [(s, seed) for seed in args.seeds for s in shapes
                         if (s, seed) not in done and (s, seed) not in first]
        print(f"{len(tasks)} (shape, seed) tunes, {len(done)} already recorded", flush=True)
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool, \
                records_path.open("a") as sink:
            for record in pool.imap_unordered(run_one, tasks):
                sink.write(json.dumps(record) + "\n")
                sink.flush()
                if record["ok"]:
                    print(f"{record['shape']} seed {record['seed']}: E_traj "
                          f"{record['default']['e_traj']:.4f} -> "
                          f"{record['tuned']['e_traj']:.4f}, reached "
                          f"{record['tuned']['reached']:.2f}, tune "
                          f"{record['tune_seconds']:.1f} s", flush=True)
                else:
                    print(f"{record['shape']} seed {record['seed']}: {record['error']}",
                          flush=True)
    text = report(load_records(records_path), command)
    print(text)
    (out / "tune_lasa.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
