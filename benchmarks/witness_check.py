"""Loading a proven model: checking its witness against proving it again from scratch.

For the bundled bag (learned as ``stable-ds-learn --bag bags/icub_kinesthetic`` does, default
options) and a few LASA shapes (``certify_and_repair`` with L_ELM), each model file is loaded
``--repeats`` times

* with its witness, as the controller does (``nodes.controller_model.load_model`` for the
  3-D bag model; ``StableDS.load`` + ``certificate_gate`` for the 2-D shapes, which the arm
  controller does not take): the witness is checked, no search;
* without it (the ``witness_*`` arrays stripped, as an older file): the model is proven again
  (budget ``BUDGET``, not the controller's default 10 s, which a loaded machine can exceed);

and an altered copy (one read-out weight changed by 2 %) must be refused. Prints the CPU
(``lscpu``), the load, a short calibration (tanh, exp, GEMM), a table (medians of wall and
CPU seconds; under load the CPU seconds are the steadier figure) and writes it to
``benchmarks/results/witness_check.md``.

    OPENBLAS_NUM_THREADS=1 MPLBACKEND=Agg .venv/bin/python benchmarks/witness_check.py
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # one BLAS thread, as the bar measures

import numpy as np  # noqa: E402
from results_log import RESULTS  # noqa: E402

from stable_ds_ros.learn_job import (  # noqa: E402
    LearnOptions,
    learn_model,
    load_demonstrations,
    save_model,
)
from stable_ds_ros.learning import StableDS, certificate_gate  # noqa: E402
from stable_ds_ros.learning.lasa import load_lasa  # noqa: E402
from stable_ds_ros.learning.modelfile import load_model_file, save_model_file  # noqa: E402
from stable_ds_ros.learning.repair import certify_and_repair  # noqa: E402
from stable_ds_ros.nodes.controller_model import load_model  # noqa: E402

BAG = Path(__file__).resolve().parents[1] / "bags" / "icub_kinesthetic"
REPORT = RESULTS / "witness_check.md"
SHAPES = ("Angle", "Sshape", "Worm", "CShape")


def cpu_lines() -> list[str]:
    """CPU model name and core count from ``lscpu``, and the load."""
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        info = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
        model = info.get("Model name", "?").strip()
    except (OSError, subprocess.CalledProcessError):
        model = "? (no lscpu)"
    return [f"CPU: {model}, {os.cpu_count()} cores; BLAS threads "
            f"{os.environ.get('OPENBLAS_NUM_THREADS')}",
            f"load average {os.getloadavg()[0]:.2f} (other work on the machine slows the wall "
            "clock; the CPU seconds are less affected)"]


#: Budget of a proof from scratch; the controller's default (10 s) is too short under load.
BUDGET = 120.0


def calibration() -> str:
    """A short calibration beside the figures: tanh and exp per element, a GEMM per flop
    (min of 5, one thread); a slower figure here than on a quiet machine scales the rest."""
    x = np.linspace(-4.0, 4.0, 1 << 20)
    a = np.random.default_rng(0).normal(size=(256, 256))

    def best(function, count):
        times = []
        for _ in range(5):
            t = time.perf_counter()
            function()
            times.append(time.perf_counter() - t)
        return 1e9 * min(times) / count
    return (f"calibration: tanh {best(lambda: np.tanh(x), x.size):.2f} ns/element, exp "
            f"{best(lambda: np.exp(x), x.size):.2f} ns/element, GEMM 256^3 "
            f"{best(lambda: a @ a, 2 * 256 ** 3):.3f} ns/flop")


def _loader(dims: int):
    if dims == 3:
        return lambda path: load_model(str(path), certificate_max_seconds=BUDGET)[1]["result"]

    def gate(path):
        return certificate_gate(StableDS.load(path), max_seconds=BUDGET)["result"]
    return gate


def timed(function, path, repeats: int) -> tuple[float, float, str]:
    """Median wall and CPU seconds of ``function(path)`` and its last result."""
    walls, cpus, result = [], [], ""
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        result = function(path)
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return statistics.median(walls), statistics.median(cpus), result


def _rewrite(source: Path, out: Path, edit) -> Path:
    arrays, meta = load_model_file(source)
    return save_model_file(out, meta["kind"], edit(arrays), meta)  # shapes recorded anew


def _altered(arrays: dict) -> dict:
    readout = arrays["ds_readout"].copy()
    r = int(np.argmax(np.abs(readout[0])))
    readout[0, r] *= 1.02
    return dict(arrays, ds_readout=readout)


def refused(function, path) -> bool:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            function(path)
        except ValueError:
            return True
    return False


def models(folder: Path) -> list[tuple[str, Path]]:
    """The bundled bag's model and the LASA models, written to ``folder``."""
    options = LearnOptions()
    demos, figures = load_demonstrations(BAG, options)
    out = [("icub_kinesthetic (bag)",
            save_model(learn_model(demos, options, figures=figures, evaluate=False),
                       folder / "icub.npz"))]
    for shape in SHAPES:
        model, cert = certify_and_repair(load_lasa(shape), candidate="elm", max_seconds=60)
        if cert.proven:
            out.append((f"LASA {shape}", model.save(folder / f"{shape}.npz")))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=str(REPORT))
    args = parser.parse_args()
    header = cpu_lines() + [calibration()]
    print("\n".join(header), flush=True)
    lines = ["| model | witness boxes | check: wall s | CPU s | prove again: wall s | CPU s "
             "| speed-up (CPU) | altered copy |", "|---|---:|---:|---:|---:|---:|---:|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name, path in models(folder):
            model = StableDS.load(path)
            witness = model.report.certificate.witness
            load = _loader(model.n_dims)
            wall, cpu, result = timed(load, path, args.repeats)
            if "witness checked" not in result:
                raise RuntimeError(f"{name}: the witness was not used: {result}")
            old = _rewrite(path, folder / "old.npz", lambda a: {
                k: v for k, v in a.items() if not k.startswith("witness_")})
            wall0, cpu0, result0 = timed(load, old, max(args.repeats // 2, 1))
            if "proven again" not in result0:
                raise RuntimeError(f"{name}: not proven again: {result0}")
            bad = refused(load, _rewrite(path, folder / "altered.npz", _altered))
            lines.append(f"| {name} | {witness.n_boxes} | {wall:.3f} | {cpu:.3f} | {wall0:.3f} "
                         f"| {cpu0:.3f} | {cpu0 / cpu:.1f}x | "
                         f"{'refused' if bad else 'ACCEPTED'} |")
            print(lines[-1], flush=True)
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    text = "\n".join([f"# Witness check vs proof from scratch ({stamp})", "",
                      *[f"- {h}" for h in header], "",
                      f"Medians of {args.repeats} loads (proof from scratch: "
                      f"{max(args.repeats // 2, 1)}); the times include reading the file and "
                      "its digests.", "", *lines, ""])
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text, encoding="utf-8")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
