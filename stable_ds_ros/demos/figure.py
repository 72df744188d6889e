"""The extraction report as text lines and as a figure (headless matplotlib; no ROS).

``report_lines`` is what ``stable-ds-learn`` prints; ``plot_segmentation`` draws what
``stable-ds-learn --plot FILE`` writes: per bag the hand speed over time with the kept
demonstrations shaded, the pauses joined and the stops the data cannot decide marked, the
dropped movements hatched, and the learned field with the demonstrations in the plane of their
two main directions.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def report_lines(report) -> list[str]:
    """The :class:`~stable_ds_ros.demos.ExtractionReport` as lines of text.

    One line per bag (messages and repairs), per time-base, target and pause-threshold note,
    per demonstration (bag, start, duration, samples, arc length, the pauses joined with their
    times and durations), per dropped movement (bag, time window, reason), per stop the data
    cannot decide (both readings and the one taken), and a last line with the totals.
    """
    lines = [f"{s.bag} {s.topic}: {s.n_messages} messages, {s.nan_dropped} NaN dropped, "
             f"{s.out_of_order} stamps backwards, {s.repeated} repeated, "
             f"{s.duplicates_dropped} messages recorded twice, {s.log_time_fallbacks} without "
             f"header stamp, {len(s.markers)} markers" for s in report.streams]
    lines += list(report.notes)
    for k, d in enumerate(report.demonstrations, 1):
        joined = "".join(f"{', ' if j else ': '}at {t:.2f} s for {dur:.2f} s"
                         for j, (t, dur) in enumerate(d.pause_times))
        lines.append(f"demonstration {k}: {d.bag} from {d.start:.2f} s, {d.duration:.2f} s, "
                     f"{d.samples} samples, arc length {d.arc_length:.3f}, "
                     f"{d.pauses} pauses joined{joined}")
    for d in report.dropped:
        lines.append(f"dropped: {d.bag} {d.start:.2f}-{d.stop:.2f} s: {d.reason}")
    lines += [u.describe() for u in report.undecided]
    lines.append(f"{len(report.demonstrations)} demonstrations, {len(report.dropped)} movements "
                 f"dropped ({report.too_short} too short), {report.joined_pauses} pauses "
                 f"joined, end spread {report.end_spread:.4g} before alignment")
    return lines


def _plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre and the two main directions (2, d) of ``points`` (N, d)."""
    centre = points.mean(axis=0)
    if points.shape[1] == 2:
        return centre, np.eye(2)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    return centre, vt[:2]


def _field_panel(ax, model, demos, target) -> None:
    points = np.vstack([d.positions for d in demos])
    centre, axes = _plane(points)
    uv = (points - centre) @ axes.T
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    pad = 0.15 * (hi - lo) + 1e-9
    u = np.linspace(lo[0] - pad[0], hi[0] + pad[0], 40)
    v = np.linspace(lo[1] - pad[1], hi[1] + pad[1], 40)
    U, V = np.meshgrid(u, v)
    X = centre + np.c_[U.ravel(), V.ravel()] @ axes
    flow = np.asarray(model.velocity(X)) @ axes.T
    ax.streamplot(U, V, flow[:, 0].reshape(U.shape), flow[:, 1].reshape(U.shape),
                  color="0.6", density=1.2, linewidth=0.7)
    for d in demos:
        p = (d.positions - centre) @ axes.T
        ax.plot(p[:, 0], p[:, 1], lw=1.5)
        ax.plot(*p[0], "o", ms=4, color="k")
    if target is not None:
        t = (np.asarray(target) - centre) @ axes.T
        ax.plot(*t, "*", ms=12, color="k")
    ax.set_title("learned field and demonstrations (plane of the two main directions)")
    ax.set_xlabel("first direction")
    ax.set_ylabel("second direction")
    ax.set_aspect("equal", adjustable="datalim")


def plot_segmentation(report, path, model=None, demos=None) -> Path:
    """Write the segmentation figure of ``report`` (and the field of ``model``) to ``path``.

    Parameters
    ----------
    report : ExtractionReport
    path : str or Path
        Image file (format from its suffix, e.g. ``.png``).
    model : object, optional
        Has ``velocity(X)`` for ``X`` (n, d) -> (n, d); with ``demos`` adds the field panel.
    demos : sequence of Demonstration, optional

    Returns
    -------
    Path
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bags = [s.bag for s in report.streams]
    traces = {t.bag: t for t in report.traces}
    field = model is not None and demos
    rows = len(bags) + (1 if field else 0)
    fig, axs = plt.subplots(rows, 1, figsize=(10, 2.6 * len(bags) + (5 if field else 0)),
                            squeeze=False, gridspec_kw={
                                "height_ratios": [1] * len(bags) + ([2] if field else [])})
    for ax, bag in zip(axs[:, 0], bags):
        trace = traces.get(bag)
        if trace is not None:
            ax.plot(trace.times, trace.speed, lw=0.8, color="k")
        kept = [d for d in report.demonstrations if d.bag == bag]
        for k, d in enumerate(kept):
            ax.axvspan(d.start, d.start + d.duration, color="tab:green", alpha=0.25,
                       label="demonstration" if k == 0 else None)
        pauses = [p for d in kept for p in d.pause_times]
        for k, (t, dur) in enumerate(pauses):
            ax.axvspan(t, t + dur, color="tab:blue", alpha=0.3,
                       label="pause joined" if k == 0 else None)
        for k, u in enumerate([u for u in report.undecided if u.bag == bag]):
            ax.axvspan(u.time, u.time + u.duration, color="tab:orange", alpha=0.5,
                       label="undecided stop" if k == 0 else None)
            ax.annotate(f"undecided: taken as a {u.taken}", (u.time + 0.5 * u.duration, 0.85),
                        xycoords=("data", "axes fraction"), ha="center", va="top", fontsize=7,
                        color="tab:orange")
        for k, d in enumerate([d for d in report.dropped if d.bag == bag]):
            ax.axvspan(d.start, d.stop, color="tab:red", alpha=0.15, hatch="//",
                       label="dropped" if k == 0 else None)
            ax.annotate(d.reason.split(":")[-1].strip(), (0.5 * (d.start + d.stop), 1.0),
                        xycoords=("data", "axes fraction"), ha="center", va="top",
                        fontsize=7, color="tab:red")
        ax.set_title(Path(bag).name, fontsize=9)
        ax.set_xlabel("time [s from the first sample]")
        ax.set_ylabel("hand speed [units/s]")
        if kept or report.dropped:
            ax.legend(loc="upper right", fontsize=7)
    if field:
        _field_panel(axs[-1, 0], model, list(demos), report.target)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


__all__ = ["plot_segmentation", "report_lines"]
