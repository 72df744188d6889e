"""The ELM's activations on the real float32 blocks of a fit: numpy's tanh against alternatives.

A default L_ELM fit of a LASA shape scores its candidates with ``t = tanh(a / 2)`` of float32
blocks ``(R, 1024)`` (:meth:`stable_ds_ros.learning.elm.InputLayer.tanh_states`). This program
fits ``--shape`` once with the default configuration, keeps the blocks of its first scoring
calls, and times on them, side by side in one process (least CPU time of this thread over
``--repeat`` rounds in which every pass runs once, ns per element):

* the block's matrix product and the square (the other passes of ``tanh_states``);
* ``np.tanh`` float32 in place (what the fit uses);
* ``np.tanh`` float64 (convert, tanh, convert back);
* ``1 - 2 / (1 + exp(a))`` in float32 (numpy's float32 ``exp``), with its error;
* numba's ``math.tanh`` loop in float32, where numba is installed;

and, for the exact float64 Fermi function of the model's ``velocity``, ``lyapunov`` and the
constraint rows (:func:`stable_ds_ros.learning.elm.fermi`) on the same preactivations in
float64: ``(1 + tanh(a / 2)) / 2`` (the earlier choice above 1000 entries), the exp-based
:func:`stable_ds_ros.learning.logistic.expit` (the choice now) and scipy's ``expit``.

Each alternative's largest absolute error against float64 ``tanh`` of the same float32
arguments is printed beside its time. Run it with and without numpy's AVX-512 loops:

    NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL" .venv/bin/python benchmarks/activations.py
"""
from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from machine import least_time, print_report
from results_log import publish

from stable_ds_ros.learning import LearnerConfig, learn
from stable_ds_ros.learning.elm import BLOCK, InputLayer
from stable_ds_ros.learning.lasa import load_lasa


def capture(shape: str, calls: int):
    """``(Wb, Xb)`` of the first ``calls`` scoring calls of a default fit of ``shape``, as
    ``tanh_states`` builds them (float32, halved weights with the bias as a column)."""
    seen = []
    original = InputLayer.tanh_states

    def spy(self, X, workspace=None, squares=False):
        if len(seen) < calls:
            seen.append((self, np.array(X)))
        return original(self, X, workspace, squares)

    InputLayer.tanh_states = spy
    try:
        learn(load_lasa(shape), candidate="elm", config=LearnerConfig(), seed=0)
    finally:
        InputLayer.tanh_states = original
    blocks = []
    for layer, X in seen:
        d, n = layer.n_dims, X.shape[0]
        k = max(1, -(-n // BLOCK))
        W, b = layer.folded()
        Wb = (0.5 * np.hstack([W, b[:, None]])).astype(np.float32)
        padded = np.zeros((k * BLOCK, d), dtype=np.float32)
        padded[:n] = X
        Xb = np.empty((k, d + 1, BLOCK), dtype=np.float32)
        Xb[:, :d] = padded.reshape(k, BLOCK, d).transpose(0, 2, 1)
        Xb[:, d] = 1.0
        blocks.append((Wb, Xb))
    return blocks


def tanh_exp32(y: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``tanh(y) = 1 - 2 / (1 + exp(2 y))`` in float32 (no overflow: exp -> inf gives 1)."""
    np.multiply(y, 2.0, out=out)
    with np.errstate(over="ignore"):
        np.exp(out, out=out)
    out += 1.0
    np.divide(2.0, out, out=out)
    np.subtract(1.0, out, out=out)
    return out


def tanh_f64(y: np.ndarray, out: np.ndarray) -> np.ndarray:
    out[...] = np.tanh(y.astype(np.float64))
    return out


def numba_tanh():
    """A compiled float32 ``math.tanh`` loop, or None without numba."""
    try:
        import math

        import numba
    except ImportError:
        return None

    @numba.njit(cache=False, fastmath=False)
    def kernel(y, out):
        flat_y, flat_out = y.ravel(), out.ravel()
        for i in range(flat_y.size):
            flat_out[i] = math.tanh(flat_y[i])
        return out

    return kernel


def interleaved(runs: dict, repeat: int) -> dict:
    """Least CPU time [s] of each of ``runs`` over ``repeat`` rounds, one call of each per
    round, so that a change of load on the shared machine hits all of them alike."""
    best = dict.fromkeys(runs, float("inf"))
    for _ in range(repeat):
        for name, run in runs.items():
            best[name] = min(best[name], least_time(run, repeats=1))
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shape", default="Angle")
    ap.add_argument("--calls", type=int, default=3, help="scoring calls of the fit to keep")
    ap.add_argument("--repeat", type=int, default=15, help="rounds of all the passes")
    args = ap.parse_args(argv)
    machine = print_report()
    blocks = capture(args.shape, args.calls)
    # preactivations of every kept block, as the fit forms them (float32)
    Y = np.concatenate([np.matmul(Wb, Xb).ravel() for Wb, Xb in blocks])
    n = Y.size
    out = np.empty_like(Y)
    exact = np.tanh(Y.astype(np.float64))

    def gemm():
        for Wb, Xb in blocks:
            np.matmul(Wb, Xb)

    candidates = {"np.tanh float32 (the fit's)": lambda: np.tanh(Y, out=out),
                  "np.tanh float64 round trip": lambda: tanh_f64(Y, out),
                  "1 - 2/(1 + exp(2y)) float32": lambda: tanh_exp32(Y, out)}
    kernel = numba_tanh()
    if kernel is not None:
        kernel(Y[:16], out[:16])  # compile outside the timing
        candidates["numba math.tanh float32 loop"] = lambda: kernel(Y, out)
    timed = interleaved({"gemm": gemm, "square": lambda: np.multiply(Y, Y, out=out),
                         **candidates}, args.repeat)
    rows = [f"| block matrix product (R, d+1) @ (d+1, {BLOCK}) float32 | "
            f"{1e9 * timed['gemm'] / n:.3f} | - |",
            f"| square t*t float32 | {1e9 * timed['square'] / n:.3f} | - |"]
    for name, run in candidates.items():
        run()
        error = float(np.max(np.abs(out.astype(np.float64) - exact)))
        rows.append(f"| {name} | {1e9 * timed[name] / n:.3f} | {error:.2e} |")
    A = 2.0 * Y.astype(np.float64)
    out64 = np.empty_like(A)
    reference = 1.0 / (1.0 + np.exp(-A.astype(np.longdouble)))

    def fermi_tanh():
        h = np.multiply(A, 0.5, out=out64)
        np.tanh(h, out=h)
        h += 1.0
        h *= 0.5
        return h

    from scipy.special import expit as scipy_expit

    from stable_ds_ros.learning.logistic import expit
    fermis = {"Fermi float64 (1 + tanh(a/2)) / 2": fermi_tanh,
              "Fermi float64 logistic.expit (exp-based)": lambda: expit(A),
              "Fermi float64 scipy.special.expit": lambda: scipy_expit(A)}
    timed = interleaved(fermis, args.repeat)
    for name, run in fermis.items():
        error = float(np.max(np.abs(run().astype(np.longdouble) - reference)))
        rows.append(f"| {name} | {1e9 * timed[name] / n:.3f} | {error:.2e} (vs extended) |")
    table = "\n".join([
        f"activations on the float32 blocks of the first {len(blocks)} scoring calls of a "
        f"default L_ELM fit of {args.shape} ({n} elements, R = {blocks[0][0].shape[0]}); "
        f"least CPU time over {args.repeat} interleaved rounds; NPY_DISABLE_CPU_FEATURES="
        f"{os.environ.get('NPY_DISABLE_CPU_FEATURES', '')!r}, AVX512F used by numpy: "
        f"{machine['simd']['AVX512F']}",
        "| pass | ns per element | max abs error vs float64 tanh |", "|---|---:|---:|",
        *rows])
    publish("activations", table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
