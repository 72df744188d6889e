"""What machine a benchmark figure came from: CPU, cores, numpy's SIMD, BLAS and a calibration.

Every benchmark prints :func:`report` next to its figures and writes it into its results file,
so that a figure from a slower CPU (or one without AVX-512, or with numpy's AVX-512 loops
disabled by ``NPY_DISABLE_CPU_FEATURES``) can be told from a regression. The calibration
times the kernels the fits are made of, on this process's numpy, in ns per element:

* ``tanh`` float32 and float64, ``exp`` float64 on 2**20 elements (the ELM's activations);
* a float32 GEMM ``(100, 5) @ (5, 2**16)``, shaped like the ELM's blocks, and a square
  ``(256, 256) @ (256, 256)`` float32 GEMM, in ns per multiply-add, on one BLAS thread.

Each figure is the least CPU time of this thread over a few repeats (time spent waiting for a
core on a shared machine is not counted, cache and core sharing still are); the whole
calibration takes about 0.1-0.3 s.

    .venv/bin/python benchmarks/machine.py
"""
from __future__ import annotations

import os
import platform
import time

import numpy as np

_REPEATS = 5


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as stream:
            for line in stream:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cores() -> str:
    """Logical cores, and those this process may run on."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return f"{os.cpu_count()} logical cores ({usable} usable)"


def simd() -> dict:
    """numpy's SIMD report (as ``numpy.show_runtime()``): baseline, the dispatched features
    this CPU has and numpy uses, those it lacks or were disabled, and the environment."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as umath
    features = umath.__cpu_features__
    dispatch = list(umath.__cpu_dispatch__)
    return {"baseline": list(umath.__cpu_baseline__),
            "found": [f for f in dispatch if features.get(f)],
            "not found": [f for f in dispatch if not features.get(f)],
            "NPY_DISABLE_CPU_FEATURES": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
            "AVX512F": bool(features.get("AVX512F"))}


def blas() -> str:
    """The BLAS numpy calls: library, version, kernel architecture and threads."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return "threadpoolctl not installed"
    libs = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    env = {k: os.environ[k] for k in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS",
                                      "OMP_NUM_THREADS") if k in os.environ}
    text = "; ".join(f"{i.get('internal_api')} {i.get('version')} {i.get('architecture', '')} "
                     f"{i.get('num_threads')} threads" for i in libs) or "none found"
    return text + (f" ({', '.join(f'{k}={v}' for k, v in env.items())})" if env else "")


def least_time(f, *args, repeats: int = _REPEATS) -> float:
    """Least CPU time [s] of this thread over ``repeats`` calls of ``f(*args)``: on a shared
    machine, time the thread waited for a core is not counted (single-threaded kernels)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.thread_time()
        f(*args)
        best = min(best, time.thread_time() - t0)
    return best


def calibration() -> dict:
    """ns per element of tanh (float32, float64) and exp (float64) on 2**20 elements, and ns
    per multiply-add of two float32 GEMMs (the ELM block shape and a square one)."""
    rng = np.random.default_rng(0)
    n = 1 << 20
    x64 = rng.uniform(-4.0, 4.0, n)
    x32 = x64.astype(np.float32)
    out32, out64 = np.empty_like(x32), np.empty_like(x64)
    W = rng.normal(size=(100, 5)).astype(np.float32)
    X = rng.normal(size=(5, 1 << 16)).astype(np.float32)
    H = np.empty((100, 1 << 16), dtype=np.float32)
    A = rng.normal(size=(256, 256)).astype(np.float32)
    S = np.empty_like(A)
    values = {"tanh_f32_ns": 1e9 * least_time(np.tanh, x32, out32) / n,
              "tanh_f64_ns": 1e9 * least_time(np.tanh, x64, out64) / n,
              "exp_f64_ns": 1e9 * least_time(np.exp, x64, out64) / n}
    with _one_blas_thread():  # as the fits run; a second thread only waits on a shared machine
        values["gemm_f32_elm_ns"] = 1e9 * least_time(np.matmul, W, X, H) / H.size / W.shape[1]
        values["gemm_f32_square_ns"] = 1e9 * least_time(np.matmul, A, A, S) / A.size / A.shape[1]
    return values


def _one_blas_thread():
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        import contextlib
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def facts() -> dict:
    """Everything :func:`report` prints, as a dict (for JSON results)."""
    return {"cpu": cpu_model(), "cores": cores(), "load_average": os.getloadavg()[0],
            "numpy": np.__version__, "simd": simd(), "blas": blas(),
            "calibration": calibration()}


def report(values: dict | None = None) -> str:
    """A few lines naming the machine and its calibration (``values``: from :func:`facts`)."""
    v = facts() if values is None else values
    s, c = v["simd"], v["calibration"]
    disabled = (f", NPY_DISABLE_CPU_FEATURES={s['NPY_DISABLE_CPU_FEATURES']!r}"
                if s["NPY_DISABLE_CPU_FEATURES"] else "")
    return (f"machine: {v['cpu']}, {v['cores']}, load average {v['load_average']:.2f}\n"
            f"numpy {v['numpy']} SIMD: baseline {' '.join(s['baseline'])}; dispatch found "
            f"{' '.join(s['found']) or '-'}; not found or disabled "
            f"{' '.join(s['not found']) or '-'}{disabled}\n"
            f"BLAS: {v['blas']}\n"
            f"calibration [ns/element]: tanh f32 {c['tanh_f32_ns']:.2f}, tanh f64 "
            f"{c['tanh_f64_ns']:.2f}, exp f64 {c['exp_f64_ns']:.2f}; float32 GEMM "
            f"{c['gemm_f32_elm_ns']:.3f} (ELM block 100x5 @ 5x65536), "
            f"{c['gemm_f32_square_ns']:.4f} (256^3) ns per multiply-add")


def print_report() -> dict:
    """Print :func:`report` (before a benchmark's figures) and return its facts."""
    values = facts()
    print(report(values), flush=True)
    return values


if __name__ == "__main__":
    print_report()
