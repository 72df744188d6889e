"""Figures of the experiment of ``stable-ds-demo`` (headless matplotlib; no ROS).

* :func:`plot_reproductions`: Fig. 7 (first) of the paper, demonstrations and reproductions for
  L_q, L_P and L_ELM in 3D.
* :func:`plot_recoveries`: the perturbation experiment (Fig. 7, second) run on the simulated arm:
  the hand paths after each push, and the distance to the target over time.
* :func:`plot_pushes`: hand paths under pushes by force (3D, with the demonstrations, and near
  x* with the field's own rollouts), and the distance to x* over time.
* :func:`plot_goal_moves`: hand paths to moved goals.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..learning.metrics import rollout

_TITLES = {"quadratic": "$L_q$", "matrix": "$L_P$", "elm": "$L_{ELM}$"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _demos(ax, demos, label=True):
    for i, demo in enumerate(demos):
        x = demo.positions
        ax.plot(x[:, 0], x[:, 1], x[:, 2], color="0.2", lw=1.2, ls="--",
                label="demonstrations" if label and i == 0 else None)


def _label(ax):
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=20, azim=-60)


def plot_reproductions(results: dict, path: str | Path) -> Path:
    """Demonstrations (dashed) and reproductions from their starts, one panel per candidate.

    Parameters
    ----------
    results : dict
        ``{candidate: LearnResult}`` (``model``, ``demos``, ``reproductions``, ``figures``).
    path : path of the PNG
    """
    plt = _pyplot()
    fig = plt.figure(figsize=(5.0 * len(results), 4.6))
    for k, (name, result) in enumerate(results.items()):
        ax = fig.add_subplot(1, len(results), k + 1, projection="3d")
        _demos(ax, result.demos)
        for i, rep in enumerate(result.reproductions):
            ax.plot(rep[:, 0], rep[:, 1], rep[:, 2], color="tab:red", lw=1.6,
                    label="reproductions" if i == 0 else None)
        target = result.model.target
        ax.scatter(*target, color="k", marker="*", s=90, label="target $x^*$")
        f = result.figures
        ax.set_title(f"{_TITLES.get(name, name)}: M={f.get('violation', np.nan):.3g}, "
                     f"$E_{{traj}}$={f.get('e_traj', np.nan):.3g}", fontsize=10)
        _label(ax)
        if k == 0:
            ax.legend(loc="upper left", fontsize=8)
    fig.suptitle("iCub teaching bag: demonstrations and reproductions (cf. Fig. 7)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_recoveries(trials: Sequence, demos, target, region, tolerance: float,
                    path: str | Path) -> Path:
    """Closed-loop hand paths after each push (3D) and their distance to the target over time."""
    plt = _pyplot()
    fig = plt.figure(figsize=(11.0, 4.8))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    _demos(ax, demos)
    for trial in trials:
        if trial.path is None or not len(trial.path):
            continue
        color = "tab:blue" if trial.converged else "tab:red"
        p = trial.path
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=color, lw=0.7, alpha=0.8)
        ax.scatter(*trial.start, color=color, s=6)
    ax.scatter(*np.asarray(target), color="k", marker="*", s=90)
    lo, hi = np.asarray(region)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    n_ok = sum(t.converged for t in trials)
    ax.set_title(f"{n_ok} of {len(trials)} pushes recovered (simulated arm over DDS)",
                 fontsize=10)
    _label(ax)
    ax2 = fig.add_subplot(1, 2, 2)
    for trial in trials:
        if trial.path is None or not len(trial.path):
            continue
        d = np.linalg.norm(trial.path - np.asarray(target), axis=1)
        ax2.semilogy(trial.times, d, color="tab:blue" if trial.converged else "tab:red",
                     lw=0.7, alpha=0.7)
    ax2.axhline(tolerance, color="k", ls=":", lw=1, label=f"tolerance {tolerance * 1000:g} mm")
    ax2.set_xlabel("time after the push [s]")
    ax2.set_ylabel("hand distance to $x^*$ [m]")
    ax2.legend(fontsize=8)
    ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_rollouts(model, starts: np.ndarray, demos, path: str | Path, dt: float = 0.02,
                  n_steps: int = 1500) -> tuple[Path, np.ndarray]:
    """Model-only RK4 rollouts from ``starts`` (Fig. 7 second, no robot); returns final errors."""
    plt = _pyplot()
    paths = rollout(model.velocity, starts, dt, n_steps)
    final = np.linalg.norm(paths[-1] - model.target, axis=1)
    fig = plt.figure(figsize=(5.4, 4.8))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    _demos(ax, demos)
    for i in range(paths.shape[1]):
        ax.plot(paths[:, i, 0], paths[:, i, 1], paths[:, i, 2], color="tab:green", lw=0.6)
    ax.scatter(*model.target, color="k", marker="*", s=90)
    ax.set_title(f"$L_{{ELM}}$ rollouts from {len(starts)} starts (model only)", fontsize=10)
    _label(ax)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path, np.where(np.isfinite(final), final, np.inf)


def _save(fig, path) -> Path:
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def plot_pushes(pushes: Sequence, demos, target, tolerance: float, path: str | Path) -> Path:
    """Hand paths under pushes by force: with the demonstrations (3D), near x* with the learned
    field's rollouts from the end of each push (dotted), and the distance to x* over time."""
    plt = _pyplot()
    fig = plt.figure(figsize=(15.0, 4.8))
    target = np.asarray(target)
    shown = [p for p in pushes if p is not None and p.path is not None and len(p.path)]
    n_ok = sum(p.recovered for p in pushes if p is not None)
    for k, zoom in enumerate((False, True)):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        if not zoom:
            _demos(ax, demos)
        for push in shown:
            color = "tab:blue" if push.recovered else "tab:red"
            p = push.path
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=color, lw=0.7, alpha=0.8)
            if zoom and push.ideal is not None:
                q = push.ideal
                ax.plot(q[:, 0], q[:, 1], q[:, 2], color="tab:green", lw=0.9, ls="--",
                        alpha=0.9, zorder=3)
        ax.scatter(*target, color="k", marker="*", s=90)
        if zoom and shown:
            reach = max(float(np.abs(p.path - target).max()) for p in shown)
            for axis, c in zip("xyz", target):
                getattr(ax, f"set_{axis}lim")(c - reach, c + reach)
        ax.set_title(f"{n_ok} of {len(pushes)} pushes (10-60 N) recovered" if not zoom else
                     "near $x^*$: hand (blue), field rollouts from the push's end (green)",
                     fontsize=9)
        _label(ax)
    ax = fig.add_subplot(1, 3, 3)
    for push in shown:
        d = np.linalg.norm(push.path - target, axis=1)
        ax.plot(push.times, 1000 * d, color="tab:blue" if push.recovered else "tab:red",
                lw=0.7, alpha=0.7)
    ax.axhline(1000 * tolerance, color="k", ls=":", lw=1,
               label=f"tolerance {tolerance * 1000:g} mm")
    ax.set_xlabel("time after the push's onset [s]")
    ax.set_ylabel("hand distance to $x^*$ [mm]")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


def plot_goal_moves(moves: Sequence, demos, target, path: str | Path) -> Path:
    """The hand's path through the goal moves (3D, with the demonstrations and x*)."""
    plt = _pyplot()
    fig = plt.figure(figsize=(10.5, 4.8))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    _demos(ax, demos)
    ax.scatter(*np.asarray(target), color="k", marker="*", s=90, label="learned $x^*$")
    ax2 = fig.add_subplot(1, 2, 2)
    colors = plt.get_cmap("tab10")
    for move in moves:
        color = colors(move.index % 10)
        ax.scatter(*move.goal, color=color, marker="x" if move.accepted else "o", s=50)
        if move.path is not None and len(move.path):
            p = move.path
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=color, lw=1.2,
                    label=f"goal {move.index + 1}" + ("" if move.accepted else " (refused)"))
            ax2.semilogy(move.times, np.maximum(np.linalg.norm(p - move.goal, axis=1), 1e-5),
                         color=color, lw=1.0)
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title("moving the goal: hand paths", fontsize=10)
    _label(ax)
    ax2.set_xlabel("time after the goal was sent [s]")
    ax2.set_ylabel("hand distance to the goal [m]")
    ax2.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


__all__ = ["plot_goal_moves", "plot_pushes", "plot_recoveries", "plot_reproductions",
           "plot_rollouts"]
