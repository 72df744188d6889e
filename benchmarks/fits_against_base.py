"""The same fits from this tree and from a base tree: E_traj, M, iterations, reach, certificate.

For a change meant to leave the models alone (a faster solve, a faster search): each tree fits
a few LASA shapes (default L_ELM config, seed 0, ``certify_and_repair``) in a process of its own
and the figures are printed side by side with the largest read-out difference.

    .venv/bin/python benchmarks/fits_against_base.py --base /tmp/base [--shapes Angle Worm]

``--base`` is a source tree holding ``stable_ds_ros`` (``git archive BASE stable_ds_ros | tar -x
-C /tmp/base``).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from results_log import publish

ROOT = Path(__file__).resolve().parents[1]
SHAPES = ("Angle", "Sshape", "Worm", "CShape")

FIT = """import json, sys
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.metrics import e_traj, evaluate, random_starts
from stable_ds_ros.learning.repair import certify_and_repair
from stable_ds_ros.learning.stable_ds import learn
out = {}
for shape in sys.argv[1:]:
    demos = load_lasa(shape)
    model = learn(demos, candidate="elm", seed=0)
    model, cert = certify_and_repair(demos, seed=0, max_rounds=3, max_seconds=120, model=model)
    starts = random_starts(model.region, 50, shape, 0)
    judged = evaluate(model, demos, model.target, model.region, starts)
    out[shape] = {"E_traj": e_traj(model.velocity, demos), "M": model.report.violation,
                  "iterations": model.report.iterations, "reach": judged["reached"],
                  "certificate": cert.status, "fraction": cert.certified_fraction,
                  "level": cert.level, "boxes": cert.boxes,
                  "readout": model.readout.ravel().tolist()}
print(json.dumps(out))
"""


def fits(tree: Path, shapes) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    done = subprocess.run([sys.executable, "-c", FIT, *shapes], env=env, cwd="/",
                          capture_output=True, text=True, timeout=3600)
    if done.returncode:
        raise SystemExit(f"fits from {tree} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, required=True)
    parser.add_argument("--shapes", nargs="+", default=list(SHAPES))
    args = parser.parse_args(argv)
    base, new = fits(args.base.resolve(), args.shapes), fits(ROOT, args.shapes)
    keys = ("E_traj", "M", "iterations", "reach", "certificate", "fraction", "level", "boxes")
    lines = [f"the same fits from {args.base} (base) and this tree (new), L_ELM seed 0",
             "| shape | " + " | ".join(f"{k} base / new" for k in keys)
             + " | read-out max difference |", "|---|" + "---|" * (len(keys) + 1)]
    for shape in args.shapes:
        a, b = base[shape], new[shape]
        diff = float(np.max(np.abs(np.array(a["readout"]) - np.array(b["readout"]))))
        cells = [f"{a[k]:.6g} / {b[k]:.6g}" if isinstance(a[k], float) else f"{a[k]} / {b[k]}"
                 for k in keys]
        lines.append(f"| {shape} | " + " | ".join(cells) + f" | {diff:.2g} |")
    publish("fits_against_base", "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
