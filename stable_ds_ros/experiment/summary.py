"""The experiment's summary: what ``summary.json`` holds, and ``summary.md``."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..learning.modelfile import jsonable
from .trials import as_record


def _stats(values) -> dict:
    """Median, max and mean of the finite ``values`` (None each when there is none)."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if not len(v):
        return {"median": None, "max": None, "mean": None}
    return {"median": float(np.median(v)), "max": float(np.max(v)), "mean": float(np.mean(v))}


def summarise(options, setup: dict, found: dict) -> dict:
    """The summary of one run (the keys of ``summary.json``).

    Parameters
    ----------
    options : ExperimentOptions
    setup : dict
        ``bag``, ``results`` (``{candidate: LearnResult}``), ``chain``, ``posture``,
        ``ros_domain_id``, ``model_rollouts``, ``model_rollouts_within_tolerance``,
        ``learning_seconds``, ``startup_seconds``, ``wall_seconds``.
    found : dict
        What the lanes measured: ``pushes``, ``goals``, ``trials``, ``goal_skipped`` and the
        seconds of each phase.
    """
    results = setup["results"]
    arm = results[options.arm_candidate]
    model = arm.model
    lo, hi = model.region
    pushes, moves, trials = found["pushes"], found["goals"], found["trials"]
    accepted = [m for m in moves if m.accepted]
    return {
        "robot": options.robot,
        "bag": str(setup["bag"]),
        "demonstrations": arm.figures["n_demos"],
        "samples": arm.figures["samples"],
        "models": {k: {**{f: v for f, v in r.figures.items() if f not in ("samples",)},
                       "path": str(r.path)} for k, r in results.items()},
        "arm_candidate": options.arm_candidate,
        "omega": [[float(c) for c in lo], [float(c) for c in hi]],
        "target": [float(c) for c in model.target],
        "chain": list(setup["chain"]),
        "posture": [float(c) for c in setup["posture"]],
        "lanes": options.lanes,
        "ros_domain_id": setup["ros_domain_id"],
        "tolerance": options.tolerance,
        "timeout": options.timeout,
        "model_rollouts": setup["model_rollouts"],
        "model_rollouts_within_tolerance": setup["model_rollouts_within_tolerance"],
        "push_count": len(pushes),
        "push_force_range": list(options.force_range),
        "push_duration": options.push_duration,
        "recovered": int(sum(p.recovered for p in pushes)),
        "peak_displacement": _stats(p.peak_displacement for p in pushes),
        "seconds_to_recover": _stats(p.seconds_to_recover for p in pushes if p.recovered),
        "tracking_max": _stats(p.tracking_max for p in pushes),
        "tracking_rms": _stats(p.tracking_rms for p in pushes),
        "max_gap": _stats(p.max_gap for p in pushes),
        "pushes": [as_record(p) for p in pushes],
        "goal_skipped": found["goal_skipped"],
        "max_goal_shift": options.max_goal_shift,
        "goal_moves": [as_record(m) for m in moves],
        "goals_accepted": len(accepted),
        "goals_reached": int(sum(m.reached for m in accepted)),
        "starts": options.starts,
        "converged": int(sum(t.converged for t in trials)),
        "trials": [as_record(t) for t in trials],
        "learning_seconds": setup["learning_seconds"],
        "startup_seconds": setup["startup_seconds"],
        "pushes_seconds": found["pushes_seconds"],
        "goals_seconds": found["goals_seconds"],
        "trials_seconds": found.get("trials_seconds", 0.0),
        "wall_seconds": setup["wall_seconds"],
    }


def write_summary(summary: dict, out: str | Path) -> None:
    """``out/summary.json`` (strict JSON: NaN as null) and ``out/summary.md``."""
    out = Path(out)
    (out / "summary.json").write_text(json.dumps(jsonable(summary, finite=True), indent=1))
    (out / "summary.md").write_text(summary_markdown(summary))


def passed(s: dict) -> bool:
    """Every push recovered, every accepted goal reached, every start converged."""
    return (s["recovered"] == s["push_count"] and s["goals_reached"] == s["goals_accepted"]
            and s["converged"] == s["starts"])


def _mm(stats: dict, key: str) -> str:
    value = stats.get(key)
    return "n/a" if value is None else f"{value * 1000:.2f} mm"


def _s(stats: dict) -> str:
    return "n/a" if stats["median"] is None else \
        f"median {stats['median']:.2f} s, max {stats['max']:.2f} s"


def _fmt(value, scale=1.0, digits=2) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value * scale:.{digits}f}"


def summary_markdown(s: dict) -> str:
    """The summary as markdown (what ``make demo`` prints at the end)."""
    lines = [f"# stable_ds_ros demo: {s.get('robot', 'icub')} teaching bag, pushes by force, "
             "goal moves", "",
             f"Bag `{s['bag']}`: {s['demonstrations']} demonstrations of {s['samples']} samples.",
             "", "| candidate | M | E_velo | E_traj | iterations (DS) | constraint samples (DS) | "
             "learn [s] | certificate |", "|---|---|---|---|---|---|---|---|"]
    for name, f in s["models"].items():
        cert = f.get("certificate")
        cert_text = "not run" if not cert else \
            f"{cert['status']} ({cert['certified_fraction']:.2%}, " \
            f"{cert.get('repair_rounds', 0)} repair rounds, {cert['seconds']:.1f} s)"
        lines.append(f"| {name} | {f.get('violation', math.nan):.4g} | "
                     f"{f.get('e_velo', math.nan):.4g} | {f.get('e_traj', math.nan):.4g} | "
                     f"{f.get('iterations')} | {f.get('constraint_samples')} | "
                     f"{f.get('seconds_learn', math.nan):.1f} | {cert_text} |")
    lo, hi = s["push_force_range"]
    lines += ["", f"Model-only rollouts (Fig. 7 second) from {s['model_rollouts']} random starts "
              f"in Omega within tolerance: {s['model_rollouts_within_tolerance']} of "
              f"{s['model_rollouts']}.", "",
              f"Closed loop ({s['arm_candidate']} model, {s['lanes']} controller + rigid-body "
              f"simulated arm process pairs, ROS_DOMAIN_ID {s['ros_domain_id']}, chain "
              f"{len(s['chain'])} joints):", "",
              f"- **recovered: {s['recovered']} of {s['push_count']} pushes by force** "
              f"({lo:g}-{hi:g} N, random directions, {s['push_duration']:g} s each; back within "
              f"{s['tolerance'] * 1000:g} mm of x* and stopped, timeout {s['timeout']:g} s)",
              f"- peak displacement: median {_mm(s['peak_displacement'], 'median')}, max "
              f"{_mm(s['peak_displacement'], 'max')}",
              f"- time to recover (onset to the last sample outside {s['tolerance'] * 1000:g} "
              f"mm): {_s(s['seconds_to_recover'])}",
              "- tracking error against the field's rollout from the end of the push: max per "
              f"push median {_mm(s['tracking_max'], 'median')}, worst "
              f"{_mm(s['tracking_max'], 'max')}; RMS per push median "
              f"{_mm(s['tracking_rms'], 'median')}",
              f"- largest gap between the stamped hand samples of a push (states the probe missed "
              f"or late arm steps): "
              f"median {_fmt(s['max_gap']['median'], 1000, 0)} ms, max "
              f"{_fmt(s['max_gap']['max'], 1000, 0)} ms (the arms publish every 10 ms)"]
    if s["goal_skipped"]:
        lines.append(f"- goal moves: **skipped**: {s['goal_skipped']}")
    else:
        moves = [m for m in s["goal_moves"] if m["accepted"]]
        lines.append(f"- goal moves (within {s['max_goal_shift']:g} m of x*): "
                     f"**{s['goals_reached']} of {s['goals_accepted']} accepted goals reached**, "
                     f"{len(s['goal_moves']) - len(moves)} refused")
    if s["starts"]:
        lines.append(f"- Sec. V random starts by ~/push: {s['converged']} of {s['starts']} "
                     f"converged")
    lines += [f"- learning {s['learning_seconds']:.1f} s (3 models incl. certificates), "
              f"start-up {s['startup_seconds']:.1f} s, pushes {s['pushes_seconds']:.1f} s, "
              f"goals {s['goals_seconds']:.1f} s" + (f", starts {s['trials_seconds']:.1f} s"
                                                     if s["starts"] else "")
              + f", **wall time {s['wall_seconds']:.1f} s**", "",
              "| push | lane | force [N] | peak [mm] | recover [s] | tracking max [mm] | "
              "tracking RMS [mm] | final [mm] |", "|---:|---|---|---:|---:|---:|---:|---:|"]
    for p in s["pushes"]:
        f = p["force"]
        lines.append(f"| {p['index'] + 1} | {p['lane']} | {p['force_norm']:.0f} along "
                     f"[{f[0] / p['force_norm']:.2f}, {f[1] / p['force_norm']:.2f}, "
                     f"{f[2] / p['force_norm']:.2f}] | {_fmt(p['peak_displacement'], 1000, 1)} | "
                     f"{_fmt(p['seconds_to_recover'])}"
                     f"{'' if p['recovered'] else ' (NOT recovered)'} | "
                     f"{_fmt(p['tracking_max'], 1000, 1)} | {_fmt(p['tracking_rms'], 1000, 1)} | "
                     f"{_fmt(p['final_error'], 1000, 2)} |")
    if s["goal_moves"]:
        lines += ["", "| goal | point [m] | accepted | time to reach [s] | final error [mm] | "
                  "region |", "|---:|---|---|---:|---:|---|"]
        for m in s["goal_moves"]:
            lines.append(f"| {m['index'] + 1} | {np.round(m['goal'], 4).tolist()} | "
                         f"{'yes' if m['accepted'] else 'refused'} | "
                         f"{_fmt(m['seconds_to_reach'])} | {_fmt(m['final_error'], 1000)} | "
                         f"{m['region'] or 'n/a'} |")
    figures = ["fig7_reproductions.png", "rollouts_model.png", "pushes.png"]
    figures += [] if s["goal_skipped"] else ["goals.png"]
    figures += ["recoveries.png"] if s["starts"] else []
    lines += ["", "Figures: " + ", ".join(f"`{f}`" for f in figures) + "."]
    return "\n".join(lines) + "\n"


__all__ = ["passed", "summarise", "summary_markdown", "write_summary"]
