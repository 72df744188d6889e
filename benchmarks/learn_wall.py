"""Wall time of ``stable-ds-learn --bag bags/icub_kinesthetic``, imports included, by stage.

Each run is a fresh process of the console script (one BLAS thread:
``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1``), timed from outside; beside it, in the same
rounds, the floor of any such run (``python -c "import numpy"``), the import of the command's
module alone, and the controller's ``load_model`` of the model just written (its witness
checked; timed inside its process, imports excluded). The stages come from the command's own
``times:`` and ``certificate`` lines; what is left of the wall time is the interpreter, the
imports, what the evaluation adds beyond the certificate (it runs beside it) and the file.
With ``--compare TREE`` (a source tree holding ``stable_ds_ros``, e.g. one exported by
``git archive BASE stable_ds_ros | tar -x -C TREE``) the same command runs from that tree too,
interleaved round by round, so both see the same load. Medians, wall and CPU (user + system
of all threads: the steadier figure on a loaded machine); the load average is printed beside
every figure (the machine is shared: compare the columns of one run, not runs).

    .venv/bin/python benchmarks/learn_wall.py [--repeat 7] [--compare /tmp/base]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # the calibration beside the figures on one BLAS thread

from results_log import publish  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "icub_kinesthetic"
STAGES = {"extract": r"extract ([\d.]+) s", "L": r", L ([\d.]+) s", "DS": r", DS ([\d.]+) s",
          "certificate": r"certificate \w+: .*, ([\d.]+) s$"}


def _env(tree: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    return env


def _script() -> list[str]:
    """The console script next to this interpreter, else the module."""
    script = Path(sys.executable).with_name("stable-ds-learn")
    return [str(script)] if script.exists() else [sys.executable, "-m", "stable_ds_ros.cli.learn"]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(cmd: list[str], tree: Path) -> tuple[float, float, float, str]:
    """``(wall seconds, load average at the start, CPU seconds, stdout)`` of one fresh
    process (CPU: user + system of all its threads; on a loaded machine the steadier figure)."""
    load = os.getloadavg()[0]
    cpu = _children_cpu()
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=_env(tree), cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    wall = time.perf_counter() - t0
    cpu = _children_cpu() - cpu
    if done.returncode:
        raise SystemExit(f"{cmd} from {tree} failed ({done.returncode}):\n{done.stderr}")
    return wall, load, cpu, done.stdout


def stages(stdout: str) -> dict:
    """The command's own stage figures [s] and its E_traj."""
    out = {}
    for name, pattern in STAGES.items():
        match = re.search(pattern, stdout, re.MULTILINE)
        out[name] = float(match.group(1)) if match else float("nan")
    match = re.search(r"E_traj ([\d.e+-]+)", stdout)
    out["E_traj"] = float(match.group(1)) if match else float("nan")
    return out


#: One ``load_model`` of a model file, timed in its process, after the imports and the kinematics.
LOAD = """import json, time
try:
    from stable_ds_ros.nodes.controller_model import load_model
except ImportError:  # a tree from before the controller's parameter table moved
    from stable_ds_ros.nodes.controller_params import load_model
from stable_ds_ros.robot.description import RobotDescription
kinematics = RobotDescription().kinematics()
t, c = time.perf_counter(), time.process_time()
result = load_model({path!r}, kinematics=kinematics)[1]
print(json.dumps({{"wall": time.perf_counter() - t, "cpu": time.process_time() - c,
                  "result": result["result"]}}))"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--compare", type=Path, default=None,
                        help="another source tree (holding stable_ds_ros) to run alongside")
    parser.add_argument("--name", default="learn_wall", help="results file stem")
    args = parser.parse_args(argv)
    trees = {"this tree": ROOT}
    if args.compare is not None:
        trees = {f"compare ({args.compare})": args.compare.resolve(), **trees}
    rows = {"python -c 'import numpy' (floor)": [], "import stable_ds_ros.cli.learn": []}
    rows.update({f"stable-ds-learn, {label}": [] for label in trees})
    figures = {label: [] for label in trees}
    loads = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            rows["python -c 'import numpy' (floor)"].append(
                timed([sys.executable, "-c", "import numpy"], ROOT)[:3])
            rows["import stable_ds_ros.cli.learn"].append(
                timed([sys.executable, "-c", "import stable_ds_ros.cli.learn"], ROOT)[:3])
            for label, tree in trees.items():
                out = str(Path(tmp) / f"m{k}.npz")
                wall, load, cpu, stdout = timed(
                    [*_script(), "--bag", str(BAG), "--out", out, "--quiet"], tree)
                rows[f"stable-ds-learn, {label}"].append((wall, load, cpu))
                figures[label].append(stages(stdout))
            loads.append(timed([sys.executable, "-c", LOAD.format(path=out)], ROOT))
            print(f"round {k + 1}/{args.repeat}: " + ", ".join(
                f"{name.split(',')[-1].strip()} {runs[-1][0]:.3f} s" for name, runs in rows.items())
                + f" (load {os.getloadavg()[0]:.2f})", flush=True)
    lines = [f"stable-ds-learn --bag bags/icub_kinesthetic: wall time of fresh processes "
             f"(imports included), one BLAS thread, {args.repeat} interleaved rounds; medians",
             "| run | wall [s] | min wall [s] | CPU [s] | load average (median at start) |",
             "|---|---:|---:|---:|---:|"]
    for name, runs in rows.items():
        walls = [w for w, _, _ in runs]
        lines.append(f"| {name} | {statistics.median(walls):.3f} | {min(walls):.3f} | "
                     f"{statistics.median([c for _, _, c in runs]):.3f} | "
                     f"{statistics.median([load for _, load, _ in runs]):.2f} |")
    lines += ["", "stages as the command prints them (medians) [s]:",
              "| tree | extract | L | DS | certificate | rest of the wall | E_traj |",
              "|---|---:|---:|---:|---:|---:|---:|"]
    for label, runs in figures.items():
        med = {key: statistics.median([r[key] for r in runs]) for key in runs[0]}
        wall = statistics.median([w for w, _, _ in rows[f"stable-ds-learn, {label}"]])
        rest = wall - sum(med[key] for key in STAGES)
        lines.append(f"| {label} | {med['extract']:.3f} | {med['L']:.3f} | {med['DS']:.3f} | "
                     f"{med['certificate']:.3f} | {rest:.3f} | {med['E_traj']:.5g} |")
    checks = [json.loads(stdout.strip().splitlines()[-1]) for _, _, _, stdout in loads]
    lines += ["", "the controller's nodes.controller_model.load_model on this tree's model "
              "(witness checked, no search), in each round's fresh process [s]: wall "
              f"{statistics.median(c['wall'] for c in checks):.3f}, CPU "
              f"{statistics.median(c['cpu'] for c in checks):.3f} (median; load average "
              f"{statistics.median(load for _, load, _, _ in loads):.2f}); "
              f"{checks[-1]['result']}"]
    walls = [w for w, _, _ in rows["stable-ds-learn, this tree"]]
    lines.append(f"\nmedian {statistics.median(walls):.3f} s (target <= 1.5 s: "
                 f"{'met' if statistics.median(walls) <= 1.5 else 'NOT met'} at load "
                 f"{os.getloadavg()[0]:.2f})")
    publish(args.name, "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
