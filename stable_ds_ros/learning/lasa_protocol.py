"""The protocol of the paper's Table I (Sec. IV) on the LASA handwriting set: what is measured
per shape and how it is summed up.

Methods: the unconstrained ELM (Fig. 3), SEDS (:func:`.seds.fit_seds`), and the stable ELM with
the candidates L_q, L_P and L_ELM (:func:`.stable_ds.learn`). Every method gets the same data, the
same region Omega, the same random starts and the functions of :mod:`.metrics`;
:func:`run_one` fits and evaluates one (shape, method, seed), :func:`aggregate` sums records up
per group of shapes, :func:`claims` checks them against the paper. ``benchmarks/lasa_table.py``
runs it and writes the report and figures.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import metrics
from .config import LearnerConfig
from .demonstration import stack
from .lasa import lasa_shapes, load_lasa
from .region import default_region
from .seds import fit_seds
from .stable_ds import fit_elm, learn

METHODS = ("elm", "seds", "lq", "lp", "lelm")
LABELS = {"elm": "ELM (no stability)", "seds": "SEDS", "lq": "L_q", "lp": "L_P",
          "lelm": "L_ELM"}
CANDIDATE = {"lq": "quadratic", "lp": "matrix", "lelm": "elm"}
NAMED_SHAPES = {"Angle": "A-shape", "JShape_2": "J-2-shape"}

#: Paper, Table I: time [s], M, E_velo (mean, std), E_traj (mean, std). No ELM row.
PAPER_TABLE = {
    "A-shape": {"seds": (22.1, 1.3, 0.008, .113, .0029, .0168, .0004),
                "lq": (9.2, 0.9, 0.008, .106, .0006, .0081, .0003),
                "lp": (7.8, 0.8, 0.000, .096, .0015, .0053, .0002),
                "lelm": (50.5, 4.6, 0.000, .103, .0023, .0066, .0004)},
    "J-2-shape": {"seds": (23.0, 1.4, 0.198, .119, .0008, .0338, .0001),
                  "lq": (49.8, 3.5, 0.198, .093, .0015, .0298, .0032),
                  "lp": (36.4, 2.7, 0.147, .143, .0011, .0241, .0004),
                  "lelm": (55.2, 4.8, 0.000, .069, .0013, .0079, .0004)},
    "LASA all": {"seds": (22.6, 1.3, 0.0582, .109, .0020, .0169, .0003),
                 "lq": (14.3, 1.5, 0.0582, .114, .0003, .0218, .0005),
                 "lp": (15.9, 2.3, 0.0180, .110, .0004, .0177, .0003),
                 "lelm": (52.4, 4.0, 0.0001, .103, .0006, .0145, .0004)},
}


def single_pattern_shapes() -> list[str]:
    """The 26 LASA shapes with one pattern: every ``.mat`` except ``Multi_Models_1..4``.

    Each ``Multi_Models_k`` file holds two or three different motions started from separate
    regions (e.g. 3 demos from (28, 0) and 2 from (-20, -1)); they test multi-pattern learning,
    not one shape, and the paper's "library of 20 human handwriting motions" predates them.
    """
    return [s for s in lasa_shapes() if not s.startswith("Multi_Models")]


@dataclass(frozen=True)
class Protocol:
    """The data and evaluation protocol, identical for every method.

    Parameters
    ----------
    subsample : int
        Keep every ``subsample``-th of the 1000 samples of each of the 7 demonstrations.
    n_starts : int
        Random starts per fit, uniform in Omega (the same starts for every method).
    start_horizon : float
        Random-start rollouts run this many mean demonstration durations (adaptive
        Dormand-Prince per start, :func:`metrics.integrate`): long enough for a globally stable
        but slow field (SEDS far from its Gaussians) to arrive, so "reached" tests convergence.
    early_horizon : float
        The share reached after this many durations is recorded too, to show slow convergence.
    tolerance : float
        A rollout reaches the target when its final distance is at most this fraction of the
        diagonal of Omega.
    traj_horizon : float
        Reproductions for E_traj run this many demonstration durations.
    n_components, max_iter : int
        SEDS: K and the iteration limit (paper: 5, 500).
    """

    subsample: int = 10
    n_starts: int = 100
    start_horizon: float = 50.0
    early_horizon: float = 10.0
    tolerance: float = 0.01
    traj_horizon: float = 3.0
    n_components: int = 5
    max_iter: int = 500


def load_shape(shape: str, protocol: Protocol):
    """Demonstrations, target (mean end point) and Omega of ``shape`` under ``protocol``."""
    demos = load_lasa(shape, subsample=protocol.subsample)
    X, _ = stack(demos)
    target = np.mean([d.positions[-1] for d in demos], axis=0)
    region = default_region(X, LearnerConfig().region_margin)
    return demos, target, region


def fit_method(method: str, demos, target, region, seed: int, protocol: Protocol):
    """Fit ``method``; return the model. The library's defaults, no per-method tuning."""
    if method == "elm":
        return fit_elm(demos, seed=seed, target=target, region=region)
    if method == "seds":
        return fit_seds(demos, target=target, n_components=protocol.n_components, seed=seed,
                        max_iter=protocol.max_iter)
    if method in CANDIDATE:
        return learn(demos, target=target, candidate=CANDIDATE[method], seed=seed, region=region)
    raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")


def evaluate(model, demos, target, region, starts, protocol: Protocol,
             has_candidate: bool = True) -> dict:
    """:func:`metrics.evaluate` with the horizons and tolerance of ``protocol``."""
    return metrics.evaluate(model, demos, target, region, starts, tolerance=protocol.tolerance,
                            traj_horizon=protocol.traj_horizon,
                            early_horizon=protocol.early_horizon,
                            start_horizon=protocol.start_horizon, has_candidate=has_candidate)


def run_one(task: tuple) -> dict:
    """Fit and evaluate one (shape, method, seed); never raises (a failure is recorded)."""
    shape, method, seed, protocol_dict = task
    protocol = Protocol(**protocol_dict)
    record = {"shape": shape, "method": method, "seed": seed, "ok": False}
    try:
        demos, target, region = load_shape(shape, protocol)
        start = time.perf_counter()
        model = fit_method(method, demos, target, region, seed, protocol)
        record["time"] = time.perf_counter() - start
        starts = metrics.random_starts(region, protocol.n_starts, shape, seed)
        record.update(evaluate(model, demos, target, region, starts, protocol,
                               has_candidate=method != "elm"))
        report = getattr(model, "report", None)
        if report is not None:
            record["iterations"] = report.iterations
            record["constraint_samples"] = report.constraint_samples
            if method == "lelm":
                record["lyapunov_iterations"] = report.lyapunov.get("iterations")
        else:  # SEDS
            record["iterations"] = model.info.get("iterations")
            record["constraint_samples"] = model.info.get("constraint_samples")
        record["ok"] = True
    except Exception as exc:
        record["error"] = f"{type(exc).__name__}: {exc}"
    return record


def _finite(values):
    """The finite values of ``values`` (None and inf dropped)."""
    return [v for v in values if v is not None and np.isfinite(v)]


def _stats(values) -> dict:
    """Mean, std, count, median and maximum of the finite ``values``; ``n_inf`` counts the
    infinite ones."""
    vals = _finite(values)
    n_inf = sum(v is not None and not np.isfinite(v) for v in values)
    if not vals:
        return {"mean": None, "std": None, "n": 0, "n_inf": n_inf}
    return {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "n": len(vals),
            "n_inf": n_inf, "median": float(np.median(vals)),
            "max": float(np.max(vals))}


MEASURES = ("time", "violation", "violation_fraction", "e_velo", "e_traj", "reached",
            "reached_early", "left_region")


def aggregate(records: list[dict], shapes: list[str], label: str) -> dict:
    """Per method: mean +/- std of each measure over the group ``shapes``.

    One shape: statistics over seeds. Several shapes: each seed's mean over the shapes (the
    paper's averaging over ten initialisations), then mean +/- std over seeds; ``time`` also
    gives the median and maximum fit time per single fit. Failed fits are counted, not averaged.
    """
    group = {}
    for method in METHODS:
        rows = [r for r in records if r["method"] == method and r["shape"] in shapes]
        if not rows:
            continue
        ok = [r for r in rows if r["ok"]]
        entry = {"fits": len(rows), "failed": len(rows) - len(ok),
                 "errors": sorted({r.get("error", "") for r in rows if not r["ok"]})[:3]}
        seeds = sorted({r["seed"] for r in ok})
        for measure in MEASURES:
            if len(shapes) == 1:
                entry[measure] = _stats([r.get(measure) for r in ok])
            else:
                per_seed = []
                for seed in seeds:
                    vals = [r.get(measure) for r in ok if r["seed"] == seed]
                    fin = _finite(vals)
                    per_seed.append(float(np.mean(fin)) if len(fin) == len(vals) and fin
                                    else (float("inf") if vals and vals[0] is not None
                                          else None))
                entry[measure] = _stats(per_seed)
        times = [r["time"] for r in ok]
        entry["time_per_fit"] = _stats(times)
        entry["reached_all"] = bool(ok) and all(r["reached"] == 1.0 for r in ok)
        entry["reached_min"] = min((r["reached"] for r in ok), default=None)
        entry["shapes_not_all_reached"] = sorted({r["shape"] for r in ok if r["reached"] < 1.0})
        group[method] = entry
    return {"label": label, "shapes": shapes, "methods": group}


def in_report_order(records: list[dict]) -> list[dict]:
    """``records`` sorted by shape, then method (in :data:`METHODS` order), then seed."""
    order = {m: i for i, m in enumerate(METHODS)}
    return sorted(records, key=lambda r: (r["shape"], order[r["method"]], r["seed"]))


def complete_seeds(records: list[dict], shapes: list[str], methods: list[str]) -> list[int]:
    """The seeds of ``records`` that hold every (shape, method) pair: those a run stopped
    early can report."""
    have = {(r["shape"], r["method"], r["seed"]) for r in records}
    return [seed for seed in sorted({r["seed"] for r in records})
            if all((s, m, seed) in have for s in shapes for m in methods)]


def groups_for(shapes: list[str]) -> list[tuple[str, list[str]]]:
    """The groups of a report: each named shape that was run alone, then all run shapes
    together ("LASA all" when they are the 26 single-pattern shapes)."""
    groups = [(NAMED_SHAPES[s], [s]) for s in NAMED_SHAPES if s in shapes]
    if len(shapes) > 1:
        everything = single_pattern_shapes()
        label = "LASA all" if sorted(shapes) == sorted(everything) else \
            f"all run shapes ({len(shapes)})"
        groups.append((label, list(shapes)))
    return groups


def _fmt(stat: dict, digits: int = 4, pct: bool = False) -> str:
    """A statistic of :func:`_stats` as "mean ± std" (or a percentage), "diverged" or "n/a"."""
    if stat is None or stat.get("mean") is None:
        if stat and stat.get("n_inf"):
            return "diverged"
        return "n/a"
    if pct:
        text = f"{100 * stat['mean']:.1f} %"
    else:
        text = f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"
    if stat.get("n_inf"):
        text += f" ({stat['n_inf']} inf)"
    return text


def table_markdown(group: dict, early_horizon: float = Protocol.early_horizon) -> str:
    """The table of one group of :func:`aggregate` in markdown, with the paper's beside it."""
    lines = [f"**{group['label']}** ({len(group['shapes'])} shape(s))", "",
             "| method | time [s] | median time [s] | M | M (fraction) | E_velo | E_traj "
             f"| reached target | reached within {early_horizon:g} durations "
             "| ended outside Omega | failed fits |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for method, e in group["methods"].items():
        reached = _fmt(e["reached"], pct=True)
        if e["reached_min"] is not None and e["reached_min"] < 1.0:
            reached += f" (worst fit {100 * e['reached_min']:.0f} %)"
        lines.append(
            f"| {LABELS[method]} | {_fmt(e['time'], 2)} | "
            f"{e['time_per_fit'].get('median', float('nan')):.2f} | "
            f"{_fmt(e['violation'], 4)} | {_fmt(e['violation_fraction'], 4)} | "
            f"{_fmt(e['e_velo'], 4)} | {_fmt(e['e_traj'], 4)} | {reached} | "
            f"{_fmt(e['reached_early'], pct=True)} | {_fmt(e['left_region'], pct=True)} "
            f"| {e['failed']}/{e['fits']} |")
    paper = PAPER_TABLE.get(group["label"])
    if paper:
        lines += ["", f"Paper, Table I, {group['label']} (matlab R2010a, 2+ GHz Intel):", "",
                  "| method | time [s] | M | E_velo | E_traj |", "|---|---|---|---|---|"]
        for method, (t, ts, m, ev, evs, et, ets) in paper.items():
            lines.append(f"| {LABELS[method]} | {t} ± {ts} | {m} | {ev} ± {evs} | "
                         f"{et} ± {ets} |")
    return "\n".join(lines)


def _mean(group, method, measure):
    """The mean of ``measure`` for ``method`` in ``group`` (None when absent)."""
    e = group["methods"].get(method)
    return None if e is None else e[measure].get("mean")


def claims(groups: list[dict]) -> list[str]:
    """The acceptance claims on aggregated ``groups`` (L_ELM's M and E_traj against the paper,
    every stable method reaching the target, the unconstrained ELM not, L_ELM's median fit
    time), each a line with PASS/FAIL and the numbers."""
    out = []
    by_label = {g["label"]: g for g in groups}
    allg = by_label.get("LASA all") or next((g for g in groups if len(g["shapes"]) > 1), None)

    def verdict(ok):
        return "PASS" if ok else "FAIL"

    if allg and "lelm" in allg["methods"]:
        m = _mean(allg, "lelm", "violation")
        mf = _mean(allg, "lelm", "violation_fraction")
        out.append(f"- {verdict(m is not None and m <= 1e-3)}: L_ELM M <= 1e-3 on "
                   f"{allg['label']} (paper 0.0001): M = {m:.2e}, fraction = {mf:.2e}")
    for g in [by_label.get("J-2-shape"), allg]:
        if not g:
            continue
        vals = {k: _mean(g, k, "e_traj") for k in g["methods"]}
        vals = {k: (v if v is not None else float("inf")) for k, v in vals.items()}
        if "lelm" in vals:
            best = min(vals, key=vals.get)
            out.append(f"- {verdict(best == 'lelm')}: L_ELM has the lowest E_traj on "
                       f"{g['label']}: " + ", ".join(f"{LABELS[k]} {v:.4f}"
                                                     for k, v in vals.items()))
    for g in groups:
        for method, e in g["methods"].items():
            if method == "elm":
                continue
            out.append(f"- {verdict(e['reached_all'])}: {LABELS[method]} reaches the target "
                       f"from 100 % of random starts on every fit of {g['label']}: worst fit "
                       f"{100 * (e['reached_min'] or 0):.0f} %"
                       + (f", shapes below 100 %: {', '.join(e['shapes_not_all_reached'])}"
                          if e["shapes_not_all_reached"] else ""))
        if "elm" in g["methods"]:
            e = g["methods"]["elm"]
            out.append(f"- {verdict(not e['reached_all'])}: the unconstrained ELM does NOT "
                       f"reach the target from all random starts on {g['label']}: mean "
                       f"{100 * (e['reached']['mean'] or 0):.1f} %")
    for g in groups:
        if "lelm" in g["methods"]:
            med = g["methods"]["lelm"]["time_per_fit"].get("median")
            if med is not None:
                out.append(f"- {verdict(med <= 52.0 / 25)}: L_ELM median fit time on "
                           f"{g['label']} {med:.2f} s <= 52 s / 25 = 2.08 s "
                           f"(SEDS median {_seds_median(g):.2f} s)")
    return out


def _seds_median(group: dict) -> float:
    return group["methods"].get("seds", {}).get("time_per_fit", {}).get("median", float("nan"))
