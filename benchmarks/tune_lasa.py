#!/usr/bin/env python3
"""tune() against the defaults on the 26 single-pattern LASA shapes (issue 16, section 2).

For each shape and seed: L_ELM with the library defaults (``learn``) and the model of
``tune(demos, target, seed=seed)`` (default grid, folds and draws), both judged by the protocol of
``benchmarks/lasa_protocol.py`` (101 samples per demonstration unless ``--subsample``, all 7
demonstrations, E_traj on all of them, 100 random starts in Omega over 50 durations); the tuned
model is then certified with repair. Prints and writes a markdown table:
E_traj per shape (tuned vs defaults, wins and losses), reach, seconds per tune, the chosen
config, and the spread of E_traj over seeds (largest / smallest) where several seeds ran.

    MPLBACKEND=Agg .venv/bin/python benchmarks/tune_lasa.py --jobs 2 [--seeds 0] [--shapes ...]
    .venv/bin/python benchmarks/tune_lasa.py --jobs 2 --subsample 1 --target zeros  # issue 16
    .venv/bin/python benchmarks/tune_lasa.py --report-only   # table from the records so far

Every record is appended to ``<out>/tune_lasa.jsonl`` as it finishes (a run can be resumed:
records already there are not recomputed); ``<out>/tune_lasa.md`` (``tune_lasa_s<k>_<target>.md``
for another ``--subsample`` or ``--target``) is rewritten at the end.
Each (shape, seed) is one process; its tune runs its fits on ``--workers`` processes (tune's
default: the usable cores), one BLAS thread each; ``--jobs`` runs that many tunes at once
(``--jobs 2 --workers 1``: one core per tune, as before 2026-12-21). The seconds per tune
are wall-clock, shared with whatever else runs on the machine; each shape's line prints them
with its E_traj.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from results_log import RESULTS, machine_summary  # noqa: E402

from stable_ds_ros.learning import lasa_protocol, metrics, tune  # noqa: E402
from stable_ds_ros.learning.repair import certify_and_repair  # noqa: E402
from stable_ds_ros.learning.tune import (  # noqa: E402
    DEFAULT_DRAWS,
    DEFAULT_GRID,
    DEFAULT_KEEP,
    DEFAULT_SEEDS,
    MAX_FOLDS,
)

#: Records of another default grid, seeds, folds or selection are not reused.
GRID_KEY = repr(([dict(g) for g in DEFAULT_GRID], DEFAULT_SEEDS, DEFAULT_KEEP, DEFAULT_DRAWS,
                 MAX_FOLDS, "entries by geometric mean of held-out and all E_traj over draws, "
                 "draws by E_traj on all, certified"))


def run_one(task: tuple[str, int, int, str, int | None]) -> dict:
    """Defaults and tuned model of one (shape, seed, subsample, target, workers), judged
    alike, the tuned one certified (with repair) like any other model; never raises."""
    shape, seed, subsample, target_mode, workers = task
    protocol = lasa_protocol.Protocol(subsample=subsample)
    record = {"shape": shape, "seed": seed, "subsample": subsample, "target": target_mode,
              "grid": GRID_KEY}
    try:
        demos, target, region = lasa_protocol.load_shape(shape, protocol)
        if target_mode == "zeros":
            target = np.zeros(2)
        starts = metrics.random_starts(region, protocol.n_starts, shape, seed)
        t0 = time.perf_counter()
        default = lasa_protocol.fit_method("lelm", demos, target, region, seed, protocol)
        record["default_seconds"] = time.perf_counter() - t0
        record["default"] = lasa_protocol.evaluate(default, demos, target, region, starts,
                                                   protocol)
        result = tune(demos, target=target, seed=seed, region=region, workers=workers)
        record["tune_seconds"] = result.seconds
        record["tuned"] = lasa_protocol.evaluate(result.model, demos, target, region, starts,
                                              protocol)
        t0 = time.perf_counter()
        certified, cert = certify_and_repair(demos, seed=seed, target=target, region=region,
                                             model=result.model, max_seconds=60.0)
        record["certificate"] = {"status": str(cert.status), "proven": bool(cert.proven),
                                 "repair_rounds": int(certified.report.repair_rounds),
                                 "seconds": time.perf_counter() - t0}
        tuning = result.model.report.tuning
        record["chosen"] = {"overrides": tuning["overrides"], "seed": tuning["seed"],
                            "kept": tuning["kept"], "rank": tuning["rank"],
                            "validation_e_traj": tuning["validation_e_traj"],
                            "fit_e_traj": tuning["fit_e_traj"]}
        record["fits"] = tuning["fits"]
        record["workers"] = tuning["workers"]
        # CPU seconds of the tasks of each stage in their processes (absent before issue 27)
        record["tune_cpu"] = tuning.get("cpu_seconds")
        record["ok"] = True
    except Exception as exc:  # a failure is a result of the benchmark
        record["ok"] = False
        record["error"] = f"{type(exc).__name__}: {exc}"
    return record


def load_records(path: Path, subsample: int, target: str) -> list[dict]:
    """Records of the current default grid and this protocol, the last one per (shape, seed)."""
    if not path.exists():
        return []
    latest = {}
    for line in path.read_text().splitlines():
        if line.strip():
            record = json.loads(line)
            if record.get("grid") == GRID_KEY and record.get("subsample") == subsample \
                    and record.get("target") == target:
                latest[(record["shape"], record["seed"])] = record
    return list(latest.values())


def _certificate(record: dict) -> str:
    cert = record["certificate"]
    rounds = cert["repair_rounds"]
    return cert["status"] + (f" ({rounds} repair rounds)" if rounds else "")


def _overrides(chosen: dict) -> str:
    text = ", ".join(f"{k}={v}" for k, v in chosen["overrides"].items()) or "defaults"
    return f"{text}; seed {chosen['seed']}"


def report(records: list[dict], command: str, subsample: int, target: str) -> str:
    ok = [r for r in records if r.get("ok")]
    failed = [r for r in records if not r.get("ok")]
    shapes = sorted({r["shape"] for r in ok})
    seeds = sorted({r["seed"] for r in ok})
    samples = len(range(0, 1000, subsample))
    lines = ["# tune() vs defaults on the LASA shapes (L_ELM)", "",
             f"Command: `{command}`. Protocol of `benchmarks/lasa_protocol.py` (all 7 "
             f"demonstrations, {samples} samples each, target = "
             f"{'the origin' if target == 'zeros' else 'mean end point'}, E_traj on all 7, "
             "100 random starts in Omega over 50 durations, reached = within 1 % of Omega's "
             "diagonal). Defaults: `learn(demos, target, seed=seed)`; tuned: "
             "`tune(demos, target, seed=seed)`, then certified with repair "
             "(`certify_and_repair(..., model=tuned)`).", "",
             f"Default grid: {[dict(g) for g in DEFAULT_GRID]}; validation: {DEFAULT_SEEDS} "
             f"draws per entry (the given seed and derived ones) x at most {MAX_FOLDS} "
             "left-out demonstrations (evenly spaced), plus each draw fitted on all; draws: "
             f"the best {DEFAULT_KEEP} entries "
             f"x {DEFAULT_DRAWS} seeds fitted on all demonstrations (the best one that is "
             "certified, with repair, is returned). Seconds per tune: wall-clock, its fits on "
             f"{sorted({r.get('workers', 1) for r in ok})} worker processes, one BLAS thread "
             f"each, on {machine_summary()}, cores shared with the other jobs of the run.", ""]
    for seed in seeds:
        rows = sorted((r for r in ok if r["seed"] == seed), key=lambda r: r["shape"])
        if not rows:
            continue
        lines += [f"## Seed {seed}: {len(rows)} shapes", "",
                  "| shape | E_traj defaults | E_traj tuned | change | reached defaults | "
                  "reached tuned | certificate | tune [s] | default fit [s] | tune / fit | "
                  "chosen |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            d, t = r["default"]["e_traj"], r["tuned"]["e_traj"]
            lines.append(f"| {r['shape']} | {d:.4f} | {t:.4f} | {100 * (t / d - 1):+.1f} % | "
                         f"{100 * r['default']['reached']:.0f} % | "
                         f"{100 * r['tuned']['reached']:.0f} % | "
                         f"{_certificate(r)} | {r['tune_seconds']:.1f} | "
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
                  f"({np.median([r['fits'] for r in rows]):.0f} fits each), "
                  f"{np.median(ratio):.0f} times the default fit of the same shape (median). "
                  f"Certificates of the tuned models: "
                  f"{sum(r['certificate']['proven'] for r in rows)} of {len(rows)} proven.",
                  ""]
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
    parser.add_argument("--subsample", type=int, default=lasa_protocol.Protocol().subsample,
                        help="keep every k-th of the 1000 samples (1: all, as tune() is "
                             "judged by issue 16)")
    parser.add_argument("--target", choices=("mean", "zeros"), default="mean",
                        help="x*: the mean end point (lasa_table's protocol) or the origin")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes of each tune (default: tune's, the usable "
                             "cores; use 1 with --jobs 2 on 2 cores)")
    parser.add_argument("--out", default=str(RESULTS))
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--first", nargs="+", default=None, metavar="SHAPE:SEED",
                        help="run these (shape, seed) tunes before the others")
    args = parser.parse_args()
    print(machine_summary(), flush=True)
    if args.first:
        args.first = [(item.split(":")[0], int(item.split(":")[1])) for item in args.first]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    records_path = out / "tune_lasa.jsonl"
    command = "benchmarks/tune_lasa.py " + " ".join(sys.argv[1:])
    if not args.report_only:
        shapes = args.shapes or lasa_protocol.single_pattern_shapes()
        first = args.first or []
        done = {(r["shape"], r["seed"])
                for r in load_records(records_path, args.subsample, args.target) if r.get("ok")}
        first = [(s, seed) for s, seed in first if (s, seed) not in done]
        pairs = first + [(s, seed) for seed in args.seeds for s in shapes
                         if (s, seed) not in done and (s, seed) not in first]
        tasks = [(s, seed, args.subsample, args.target, args.workers) for s, seed in pairs]
        print(f"{len(tasks)} (shape, seed) tunes, {len(done)} already recorded", flush=True)
        # ProcessPoolExecutor: its workers are not daemonic, so each tune may start its own
        with ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) \
                as pool, records_path.open("a") as sink:
            for record in (f.result() for f in as_completed(
                    [pool.submit(run_one, task) for task in tasks])):
                sink.write(json.dumps(record) + "\n")
                sink.flush()
                if record["ok"]:
                    print(f"{record['shape']} seed {record['seed']}: E_traj "
                          f"{record['default']['e_traj']:.4f} -> "
                          f"{record['tuned']['e_traj']:.4f}, reached "
                          f"{record['tuned']['reached']:.2f}, certificate "
                          f"{_certificate(record)}, tune {record['tune_seconds']:.1f} s "
                          f"({sum((record.get('tune_cpu') or {}).values()):.1f} CPU s in "
                          f"its tasks), chosen {_overrides(record['chosen'])}",
                          flush=True)
                else:
                    print(f"{record['shape']} seed {record['seed']}: {record['error']}",
                          flush=True)
    text = report(load_records(records_path, args.subsample, args.target), command,
                  args.subsample, args.target)
    print(text)
    name = "tune_lasa" if (args.subsample, args.target) == (lasa_protocol.Protocol().subsample,
                                                            "mean") \
        else f"tune_lasa_s{args.subsample}_{args.target}"
    (out / f"{name}.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
