"""``stable-ds-fit``: a stable DS learned from a LASA shape, the paper's measures, Fig. 5."""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ..learning import LearnerConfig, StableDS, fit_elm, learn
from ..learning.demonstration import mean_duration
from ..learning.lasa import lasa_shapes, load_lasa
from ..learning.lyapunov import CANDIDATES
from ..learning.metrics import convergence, e_traj, e_velo, reproduce


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="stable-ds-fit", description=__doc__)
    parser.add_argument("--lasa", required=True, help="LASA shape, e.g. Angle, JShape_2")
    parser.add_argument("--candidate", default="elm", choices=[*CANDIDATES, "none"],
                        help="Lyapunov candidate; 'none' fits the unconstrained ELM of Fig. 3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--demos", type=int, default=None, help="use the first N demonstrations")
    parser.add_argument("--n-candidates", type=int, default=LearnerConfig.n_candidates)
    parser.add_argument("--out", help="write the model here (.npz)")
    parser.add_argument("--plot", help="write a Fig. 5-like figure here (.png)")
    return parser


def plot(model: StableDS, demos, path: str, title: str) -> None:
    """Streamlines of the field, level sets of L, demonstrations and reproductions (Fig. 5)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lo, hi = model.region
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 120), np.linspace(lo[1], hi[1], 120))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    V = model.velocity(grid)
    fig, ax = plt.subplots(figsize=(6, 5.5))
    ax.streamplot(gx, gy, V[:, 0].reshape(gx.shape), V[:, 1].reshape(gx.shape),
                  color="0.6", density=1.4, linewidth=0.6)
    if model.candidate is not None:
        L = model.lyapunov(grid).reshape(gx.shape)
        ax.contour(gx, gy, L, levels=np.quantile(L, np.linspace(0.02, 0.9, 12)),
                   colors="tab:blue", linewidths=0.7, alpha=0.7)
    for demo in demos:
        ax.plot(demo.positions[:, 0], demo.positions[:, 1], color="k", lw=2.0, alpha=0.6)
    for path_ in reproduce(model.velocity, demos):
        ax.plot(path_[:, 0], path_[:, 1], color="tab:red", lw=1.2)
    ax.plot(*model.target, "k*", ms=12)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_title(title)
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.lasa not in lasa_shapes():
            raise ValueError(f"unknown LASA shape {args.lasa!r}; known: {', '.join(lasa_shapes())}")
        demos = load_lasa(args.lasa, n_demos=args.demos)
        config = LearnerConfig(n_candidates=args.n_candidates)
        t0 = time.perf_counter()
        if args.candidate == "none":
            model = fit_elm(demos, config=config, seed=args.seed)
        else:
            model = learn(demos, candidate=args.candidate, config=config, seed=args.seed)
        seconds = time.perf_counter() - t0
    except (ValueError, TypeError, FileNotFoundError, RuntimeError) as exc:
        print(f"stable-ds-fit: {exc}", file=sys.stderr)
        return 2
    data_range = np.ptp(np.vstack([d.positions for d in demos]), axis=0).max()
    starts = np.random.default_rng(args.seed).uniform(model.region[0], model.region[1], (100, 2))
    dist = convergence(model.velocity, starts, model.target, 50 * mean_duration(demos),
                       model.region)
    report = model.report
    print(f"shape {args.lasa}  candidate {args.candidate}  seed {args.seed}")
    print(f"time [s]        {seconds:.3f}")
    if args.candidate != "none":
        print(f"M (Eq. 12)      {report.violation:.5f}")
        print(f"iterations      {report.lyapunov.get('iterations', 0)} (L) + "
              f"{report.iterations} (DS)")
        print(f"constraints     {report.lyapunov.get('constraint_samples', 0)} (L) + "
              f"{report.constraint_samples} (DS)")
        print(f"satisfaction    {report.satisfaction:.5f}")
    print(f"E_velo (Eq. 16) {e_velo(model.velocity, demos):.4f}")
    print(f"E_traj (Eq. 17) {e_traj(model.velocity, demos):.4f}")
    print(f"random starts reaching x* (1% of range): {int(np.sum(dist < 0.01 * data_range))}/100")
    if args.out:
        print(f"model written to {model.save(args.out)}")
    if args.plot:
        plot(model, demos, args.plot, f"{args.lasa}, {args.candidate}")
        print(f"figure written to {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
