"""The ELM's activations on the real float32 blocks of a fit: numpy's tanh against alternatives.

A default L_ELM fit of a LASA shape scores its candidates with ``t = tanh(a / 2)`` of float32
blocks ``(R, 1024)`` (:meth:`stable_ds_ros.learning.elm.InputLayer.tanh_states`). This program
fits ``--shape`` once with the default configuration, keeps the blocks of its first scoring
calls, and times on them, side by side in one process (least CPU time of this thread over
``--repeat`` rounds in which every pass runs once, ns per element):

* the block's matrix product and the square (the other passes of ``tanh_states``);
* ``np.tanh`` float32 in place (what the fit used before);
* ``np.tanh`` float64 (convert, tanh, convert back);
* ``2 / (1 + exp(-2 y)) - 1`` in float32 (:func:`stable_ds_ros.learning.elm.tanh_from_exp`,
  what the fit uses since 2026-12-21 21:35 UTC; here with a pass forming ``-2 y`` that the
  fit's matrix product does), with its error;
* numba's ``math.tanh`` loop in float32, where numba is installed;
* the compiled kernel's tanh (``learning/_activations.c``, the same formula with its own
  ``exp``), and a draw's first read-out (two sums, as the DS fit's) by numpy's passes against
  the kernel's fused pass, where it runs;

and, for the exact float64 Fermi function of the model's ``velocity``, ``lyapunov`` and the
constraint rows (:func:`stable_ds_ros.learning.elm.fermi`) on the same preactivations in
float64: ``(1 + tanh(a / 2)) / 2`` (the earlier choice above 1000 entries), the exp-based
:func:`stable_ds_ros.learning.logistic.expit` (the choice now) and scipy's ``expit``.

Each alternative's largest absolute error against float64 ``tanh`` of the same float32
arguments is printed beside its time. Run it with and without numpy's AVX-512 loops:

    NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL" .venv/bin/python benchmarks/activations.py

``--exhaustive`` instead checks ``tanh_from_exp`` and the compiled kernel's tanh on every
float32 argument ``-2 y`` in
[-100, 100] (about 2.2e9; beyond, both sides are +-1 to within 1e-38) against float64 ``tanh``
and prints the largest error next to the bound ``elm.TANH_FROM_EXP_ERROR`` (about a minute).
"""
from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from machine import least_time, print_report
from results_log import publish

from stable_ds_ros.learning import LearnerConfig, elm, learn
from stable_ds_ros.learning.elm import BLOCK, TANH_FROM_EXP_ERROR, InputLayer, tanh_from_exp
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
    """The fit's :func:`tanh_from_exp` of ``y``, after a pass forming ``-2 y``."""
    np.multiply(y, -2.0, out=out)
    return tanh_from_exp(out)


def kernel_tanh(x: np.ndarray) -> np.ndarray:
    """The compiled kernel's tanh of ``x`` (``-2 y``), padded to a multiple of 8 lanes."""
    z = np.concatenate([x, np.zeros(-x.size % 8, np.float32)])
    out = np.empty_like(z)
    elm._kernel.tanh_values(z, out)
    return out[:x.size]


def exhaustive(limit: float = 100.0, step: int = 1 << 24) -> str:
    """Largest ``|tanh(x) - tanh(-x / 2)|`` of :func:`tanh_from_exp` and of the compiled kernel
    (where it runs) over every float32 ``x`` in ``[-limit, limit]``, in slices of ``step``
    consecutive bit patterns."""
    import time

    forms = {"tanh_from_exp": lambda x: tanh_from_exp(x.copy())}
    if elm._kernel is not None:
        forms["compiled kernel"] = kernel_tanh
    top = int(np.float32(limit).view(np.uint32))
    worst, where, t0 = dict.fromkeys(forms, 0.0), dict.fromkeys(forms, 0.0), time.perf_counter()
    for start in range(0, top + 1, step):
        x = np.arange(start, min(start + step, top + 1), dtype=np.uint32).view(np.float32)
        for xs in (x, -x):
            exact = np.tanh(-0.5 * xs.astype(np.float64))
            for name, form in forms.items():
                err = np.abs(form(xs) - exact)
                k = int(np.argmax(err))
                if err[k] > worst[name]:
                    worst[name], where[name] = float(err[k]), float(xs[k])
    lines = []
    for name in forms:
        verdict = "holds" if worst[name] <= TANH_FROM_EXP_ERROR else "FAILS"
        lines.append(f"{name} on every float32 argument in [-{limit:g}, {limit:g}] "
                     f"({2 * (top + 1)} values): largest absolute error against float64 tanh "
                     f"{worst[name]:.3e} (at -2y = {where[name]:.6g}); bound "
                     f"TANH_FROM_EXP_ERROR {TANH_FROM_EXP_ERROR:.1e}: {verdict}")
    return "\n".join(lines + [f"{time.perf_counter() - t0:.0f} s"])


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
    ap.add_argument("--exhaustive", action="store_true",
                    help="check tanh_from_exp on every float32 argument in [-100, 100]")
    args = ap.parse_args(argv)
    machine = print_report()
    if args.exhaustive:
        publish("activations", exhaustive())
        return 0
    blocks = capture(args.shape, args.calls)
    # preactivations of every kept block, as the fit forms them (float32)
    Y = np.concatenate([np.matmul(Wb, Xb).ravel() for Wb, Xb in blocks])
    n = Y.size
    out = np.empty_like(Y)
    exact = np.tanh(Y.astype(np.float64))

    def gemm():
        for Wb, Xb in blocks:
            np.matmul(Wb, Xb)

    # as tanh_states runs them: block by block, each (R, BLOCK) block in the L2 cache
    size = blocks[0][0].shape[0] * BLOCK
    starts = range(0, n, size)
    minus_2y = -2.0 * Y

    def blocked_tanh():
        for i in starts:
            np.tanh(Y[i:i + size], out=out[i:i + size])

    def blocked_exp():
        for i in starts:
            np.copyto(out[i:i + size], minus_2y[i:i + size])
            tanh_from_exp(out[i:i + size])

    candidates = {"np.tanh float32 (the fit's before), whole array": lambda: np.tanh(Y, out=out),
                  "np.tanh float32, by (R, 1024) blocks": blocked_tanh,
                  "np.tanh float64 round trip": lambda: tanh_f64(Y, out),
                  "tanh_from_exp float32, -2y formed, whole array": lambda: tanh_exp32(Y, out),
                  "tanh_from_exp float32 (the fit's), by (R, 1024) blocks, with a copy of -2y":
                      blocked_exp}
    if elm._kernel is not None:
        candidates["compiled kernel tanh float32 (-2y formed)"] = lambda: np.copyto(
            out, kernel_tanh(-2.0 * Y))
        # what a fit's first read-out of a draw costs per state: numpy's stored states and a
        # product with the (d, R) read-out, against the compiled fused read-out
        readout = np.random.default_rng(0).uniform(-1, 1, (2, blocks[0][0].shape[0]))

        def readout_numpy():
            for Wb, Xb in blocks:
                t = np.matmul(-2.0 * Wb, Xb)
                for k in range(t.shape[0]):
                    tanh_from_exp(t[k])
                np.matmul(readout.astype(np.float32), t)

        def readout_fused():
            for Wb, Xb in blocks:
                elm.KernelStates((-2.0 * Wb), Xb, Xb.shape[0] * BLOCK).combine(readout)

        timed_readouts = interleaved({"numpy": readout_numpy, "fused": readout_fused},
                                     args.repeat)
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
    if elm._kernel is not None:
        rows += [f"| first read-out of a draw (2 sums), numpy: product, tanh_from_exp, product | "
                 f"{1e9 * timed_readouts['numpy'] / n:.3f} | - |",
                 f"| first read-out of a draw (2 sums), compiled kernel fused | "
                 f"{1e9 * timed_readouts['fused'] / n:.3f} | - |"]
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
