"""Ex-post stability certificate of a learned system over the continuous region Omega.

The sampled constraints of Alg. 1 hold at finitely many points; the paper (Sec. IV, ref. [17])
notes that stability between the samples "can be constructively and effectively proven ex-post
if needed". :func:`certify` does that proof for a one-hidden-layer sigmoid field ``v`` and a
candidate ``L`` (L_q, L_P or L_ELM):

1. **Local part.** Inside the ball ``B`` of radius ``exclude_radius`` (unit-box coordinates of
   Omega) around x*, ``phi = L-dot = grad L^T v`` and its gradient vanish at x* (up to the
   round-off of the QP equalities). A Taylor model at x* bounds
   ``phi <= phi0 + slope t + y^T Q y + K t^3`` for ``t = |y| <= r``; if
   ``mu = -lambda_max(Q) - K r > 0``, ``phi < 0`` on ``B`` minus a residual ball whose radius
   is set by that round-off (zero for exact systems). The same with ``L`` and
   ``lambda_min(D^2 L)`` proves ``L > 0``.
2. **Branch and bound** over Omega minus ``B``: every box gets a rigorous upper bound of
   ``phi`` from Taylor models of ``v`` and ``grad L`` at its centre with per-neuron remainder
   bounds (:mod:`.bounds`), vectorised over boxes. Boxes with bound < 0 are proven; a box
   whose centre has ``phi >= 0``, confirmed by evaluating the model itself, is a
   counterexample; others are bisected along their widest side. ``-L`` is bounded the same
   way for ``L > 0``.
3. **Region of attraction.** A rigorous lower bound ``c`` of ``min L`` on the boundary of Omega
   (branch and bound on the faces). If ``phi < 0`` on Omega minus x*, grad L vanishes only at
   x*, so ``{x in Omega : L(x) < c}`` is connected, forward invariant and every trajectory in it
   converges to x* (LaSalle): the certified region of attraction.

Floating point: every bound carries the a-priori rounding error bounds of :mod:`.rounding`
and every box is enlarged by :func:`.rounding.box_slack`, so the proof is about the exact field
of the stored parameters.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .bounds import SigmoidField, SigmoidScalar
from .certificate import Certificate, binding_digests
from .local_ball import local_counterexamples, local_radius
from .region import check_region
from .rounding import box_slack
from .taylor import affine_lyapunov_lower, taylor_lie_bounds
from .witness import BALL, FIRST, POSITIVE, SECOND
from .witness_record import keep_witness

#: Boxes processed per vectorised step: the bounds' arrays of a step stay in cache (4096 boxes
#: took 1.6x as long per box as 512-1024 on the bag's model: 100 neurons, 3-D).
CHUNK = 1024

#: Boxes per axis of a search's first grid over Omega, by dimension (else 4). For ``L-dot < 0``
#: in 3-D an 8-grid and its next two bisections almost never prove (the bag's model: 5 of 3574
#: boxes): that search starts on the grid they end on (a fifth fewer boxes, the same tiling but
#: for the few boxes proven sooner). ``L > 0`` is proven on coarse boxes: 8 per axis.
INITIAL_PER_DIM, DECREASE_PER_DIM = {1: 8, 2: 8, 3: 8}, {1: 8, 2: 8, 3: 16}


# -- the pieces --------------------------------------------------------------------------

@dataclass
class _Search:
    """Outcome of one branch and bound run (volumes in unit-box coordinates, total 2**d)."""

    proven: float = 0.0
    ball: float = 0.0
    undecided: float = 0.0
    refuted: float = 0.0
    boxes: int = 0
    points: list = field(default_factory=list)
    extra: list = field(default_factory=list)
    complete: bool = True
    #: Undecided boxes (centre, half) as chunks: where the bound is closest to zero.
    open_boxes: list = field(default_factory=list)
    #: The boxes it ended with, (centre, half, tag) chunks: the witness (:mod:`.witness`).
    leaves: list = field(default_factory=list)


def _initial_grid(region: np.ndarray, per_dim: int) -> tuple[np.ndarray, np.ndarray]:
    d = region.shape[1]
    edges = [np.linspace(region[0, i], region[1, i], per_dim + 1) for i in range(d)]
    mids = [0.5 * (e[1:] + e[:-1]) for e in edges]
    centre = np.stack([g.ravel() for g in np.meshgrid(*mids, indexing="ij")], axis=1)
    half = np.broadcast_to(0.5 * (region[1] - region[0]) / per_dim, centre.shape).copy()
    return centre, half


def _branch_and_bound(bound, direct, region, target, radius, deadline, max_boxes,
                      max_points, refute_half=2.0 ** -6, tiny_half=1e-8,
                      per_dim=INITIAL_PER_DIM) -> _Search:
    """Prove ``F < 0`` on ``region`` minus the ball of ``radius`` (unit box) around ``target``.

    ``bound(centre, half) -> (centre_value_mid, upper, tag)`` encloses F (``tag``: which bound,
    for the witness); ``direct(X)`` evaluates F with the model's own code and confirms
    counterexamples (``F >= 0``). ``per_dim``: boxes per axis of the first grid, by dimension.
    """
    d = region.shape[1]
    s = 2.0 / (region[1] - region[0])
    slack = box_slack(region)
    out = _Search()
    queue = [_initial_grid(region, per_dim.get(d, 4))]
    ticks = np.array([0.0, -2.0 / 3.0, 2.0 / 3.0])
    stencil = np.stack([g.ravel() for g in np.meshgrid(*[ticks] * d, indexing="ij")], axis=1)
    while queue:
        centre, half = queue.pop()
        if centre.shape[0] > CHUNK:
            queue.append((centre[CHUNK:], half[CHUNK:]))
            centre, half = centre[:CHUNK], half[:CHUNK]
        uhalf = half * s
        volume = np.prod(2.0 * uhalf, axis=1)
        if time.perf_counter() > deadline or out.boxes >= max_boxes:
            out.undecided += volume.sum() + sum(np.prod(2.0 * h * s, axis=1).sum()
                                                for _, h in queue)
            out.open_boxes.append((centre, half))
            out.open_boxes.extend(queue)
            out.complete = False
            break
        offset = np.abs(centre - target) * s
        inside = np.linalg.norm(offset + (half + slack) * s, axis=1) <= radius * (1 - 1e-9)
        out.ball += volume[inside].sum()
        out.leaves.append((centre[inside], half[inside], np.full(int(inside.sum()), BALL)))
        keep = ~inside
        centre, half, uhalf, volume = centre[keep], half[keep], uhalf[keep], volume[keep]
        if not centre.shape[0]:
            continue
        out.boxes += centre.shape[0]
        value, upper, tag = bound(centre, half + slack)
        proven = upper < 0
        out.proven += volume[proven].sum()
        out.leaves.append((centre[proven], half[proven], tag[proven]))
        rest = ~proven
        suspect = rest & (value >= 0) & (np.linalg.norm((centre - target) * s, axis=1) > radius)
        if np.any(suspect):
            idx = np.flatnonzero(suspect)
            confirmed = idx[direct(centre[idx]) >= 0]
            out.refuted += volume[confirmed].sum()
            out.points.extend(centre[confirmed[:max(max_points - len(out.points), 0)]])
            for k in confirmed:
                if len(out.extra) >= max_points:
                    break
                # The violating points of a 3^d grid in the box show the pocket's extent.
                grid = centre[k] + half[k] * stencil[1:]
                out.extra.extend(grid[direct(grid) >= 0])
            rest[confirmed] = False
        widest = uhalf.max(axis=1)
        stop = rest & ((widest < tiny_half) | ((widest < refute_half) & (out.refuted > 0)))
        if np.any(stop):
            out.undecided += volume[stop].sum()
            out.open_boxes.append((centre[stop], half[stop]))
            out.complete = False
            rest &= ~stop
        if np.any(rest):
            c, h = centre[rest], half[rest].copy()
            axis = np.argmax(h * s, axis=1)
            rows = np.arange(c.shape[0])
            h[rows, axis] *= 0.5
            step = np.zeros_like(h)
            step[rows, axis] = h[rows, axis]
            queue.append((np.vstack([c - step, c + step]), np.vstack([h, h])))
    # Centres of all refuted boxes first (spread over every pocket), then grid points.
    out.points = (out.points + out.extra)[:max_points]
    return out


def _open_centres(search: _Search, d: int, count: int) -> np.ndarray:
    """Centres (k, d) of the ``count`` smallest undecided boxes of a search (where the bound
    is nearest zero), spread by taking every j-th of them in order of size."""
    if not search.open_boxes:
        return np.zeros((0, d))
    centre = np.vstack([c for c, _ in search.open_boxes])
    size = np.concatenate([np.prod(h, axis=1) for _, h in search.open_boxes])
    order = np.argsort(size, kind="stable")[:max(50 * count, count)]
    step = max(len(order) // max(count, 1), 1)
    return centre[order[::step][:count]]


def _decrease_bound(vf: SigmoidField, lyap: SigmoidScalar):
    """``bound(centre, half) -> (phi(centre), upper bound of phi on the box, which bound)``:
    the cheaper form of :func:`.taylor.taylor_lie_bounds` (``coarse=True``), a third of the
    exact form's cost per box; a box it leaves open is bisected, which costs less than bounding
    it exactly (measured side by side: docs/certificate.md, *Branch and bound*). The tag names
    the order that proves (the witness's recorder decides which form the checker takes)."""
    def bound(centre, half):
        value, first, second = taylor_lie_bounds(vf, lyap, centre, half, coarse=True)
        return value, np.minimum(first, second), np.where(first < 0, FIRST, SECOND)
    return bound


def _positive_bound(lyap: SigmoidScalar):
    """Bounds of ``-L`` (so that ``-L < 0`` means ``L > 0``)."""
    def bound(centre, half):
        value, lower = affine_lyapunov_lower(lyap, centre, half)
        return -value, -lower, np.full(value.shape[0], POSITIVE)
    return bound


def _boundary_minimum(lyap: SigmoidScalar, region: np.ndarray, deadline: float,
                      tol: float = 1e-3, leaves: list | None = None) -> tuple[float, int]:
    """Rigorous lower bound of ``min L`` on the faces of the box ``region``; (bound, boxes).
    The boxes it ended with go to ``leaves`` as (centre, half) chunks."""
    leaves = [] if leaves is None else leaves
    d = region.shape[1]
    bound = _positive_bound(lyap)  # bounds of -L: lower L = -upper
    per_dim = 16 if d <= 3 else 4
    centres, halves = [], []
    for i in range(d):
        others = [j for j in range(d) if j != i]
        if others:
            grid, grid_half = _initial_grid(region[:, others], per_dim)
        else:
            grid, grid_half = np.zeros((1, 0)), np.zeros((1, 0))
        for side in (0, 1):
            c = np.empty((grid.shape[0], d))
            h = np.zeros((grid.shape[0], d))
            c[:, others], h[:, others] = grid, grid_half
            c[:, i] = region[side, i]
            centres.append(c)
            halves.append(h)
    centre, half = np.vstack(centres), np.vstack(halves)
    slack = box_slack(region)
    best, retired, boxes = np.inf, np.inf, 0
    while centre.shape[0]:
        boxes += centre.shape[0]
        value, upper, _ = bound(centre, half + slack)
        lower = -upper
        best = min(best, float(np.min(lyap.value(centre))))
        if time.perf_counter() > deadline:
            retired = min(retired, float(lower.min()))
            leaves.append((centre, half))
            break
        target_gap = best - tol * abs(best)
        done = lower >= target_gap
        if np.any(done):
            retired = min(retired, float(lower[done].min()))
            leaves.append((centre[done], half[done]))
        rest = ~done
        c, h = centre[rest], half[rest].copy()
        if not c.shape[0]:
            break
        axis = np.argmax(h, axis=1)
        rows = np.arange(c.shape[0])
        h[rows, axis] *= 0.5
        step = np.zeros_like(h)
        step[rows, axis] = h[rows, axis]
        if 2 * c.shape[0] > 200_000:
            retired = min(retired, float(lower[rest].min()))
            leaves.append((c, half[rest]))
            break
        centre, half = np.vstack([c - step, c + step]), np.vstack([h, h])
    return min(retired, best), boxes


# -- the entry point ---------------------------------------------------------------------

def certify(model, lyapunov=None, region=None, exclude_radius: float | None = None,
            max_seconds: float = 60.0, max_boxes: int = 20_000_000,
            max_counterexamples: int = 1000, seed: int = 0, witness: bool = True) -> Certificate:
    """Prove ``L-dot(x) = grad L(x)^T v(x) < 0`` and ``L(x) > 0`` on Omega minus x*.

    Parameters
    ----------
    model : StableDS or SigmoidField
        The field ``v`` (``velocity(X)``, ``target``, ``region``); its one sigmoid layer is what
        the enclosures go through.
    lyapunov : candidate, optional
        QuadraticCandidate, MatrixCandidate, ElmCandidate or SigmoidScalar; by default the
        model's own candidate (a ``fit_elm`` model has none: pass one).
    region : array_like, shape (2, d), optional
        The box to certify, ``[lower; upper]``; default ``model.region``. Must contain x*.
    exclude_radius : float, optional
        Radius, in unit-box coordinates of ``region``, of the ball around x* handled by the
        local curvature argument; default ``model.config.exclude_radius`` (else 0.01). If the
        argument fails on it, the radius is halved (at most 10 times).
    max_seconds : float
        Time budget; what is not decided by then is ``undecided``.
    max_boxes : int
        Budget of bounded boxes.
    max_counterexamples : int
        Counterexamples kept: the centres of refuted boxes (one per box, coarsest first, so
        every pocket is represented), then the violating points of a 3^d grid in each.
    seed : int
        Seeds the Monte Carlo estimate of the attraction fraction.
    witness : bool
        Keep the boxes a proof ended with as its witness (:mod:`.witness`), checked once
        (:func:`.witness_record.keep_witness`), when ``region`` is the model's.

    Returns
    -------
    Certificate
    """
    t0 = time.perf_counter()
    vf = SigmoidField.from_model(model)
    d = vf.n_dims
    candidate = lyapunov
    if candidate is None:
        candidate = getattr(model, "candidate", None)
        if candidate is None:
            raise ValueError("the model has no Lyapunov candidate (an unconstrained fit_elm "
                             "model): pass lyapunov=")
    lyap = SigmoidScalar.from_candidate(candidate)
    if lyap.n_dims != d:
        raise ValueError(f"the candidate is {lyap.n_dims}-D but the field is {d}-D")
    target = np.asarray(vf.target, dtype=float)
    if region is None:
        region = getattr(model, "region", None)
        if region is None:
            raise ValueError("the model has no region: pass region= as [lower; upper]")
    region = check_region(region, d, target)
    if exclude_radius is None:
        exclude_radius = float(getattr(getattr(model, "config", None), "exclude_radius", 0.01))
    if isinstance(exclude_radius, bool) or not isinstance(exclude_radius, (int, float)) \
            or not 0 < exclude_radius < 1:
        raise ValueError(f"exclude_radius must be a number in (0, 1), got {exclude_radius!r}")
    if not (isinstance(max_seconds, (int, float)) and max_seconds > 0):
        raise ValueError(f"max_seconds must be > 0, got {max_seconds!r}")

    binding = getattr(model, "binding", None)
    digests = {} if binding is None else binding_digests(*binding(candidate))
    velocity = model.velocity
    gradient = candidate.gradient
    value = candidate.value

    def decrease_direct(X):
        return np.einsum("ni,ni->n", np.asarray(gradient(X)), np.asarray(velocity(X)))

    def positive_direct(X):
        return -np.asarray(value(X))

    s = 2.0 / (region[1] - region[0])
    radius, local = local_radius(vf, lyap, s, float(exclude_radius), "decrease")
    radius_pos, local_pos = local_radius(vf, lyap, s, float(exclude_radius), "positive")
    local = {"decrease_ok": local["decrease_ok"], "mu_decrease": local["mu_decrease"],
             "residual_decrease": local["residual_decrease"],
             "positive_ok": local_pos["positive_ok"], "mu_positive": local_pos["mu_positive"],
             "residual_positive": local_pos["residual_positive"],
             "positive_radius": radius_pos}
    deadline = t0 + max_seconds
    dec = _branch_and_bound(_decrease_bound(vf, lyap), decrease_direct, region, target, radius,
                            t0 + 0.75 * max_seconds, max_boxes, max_counterexamples,
                            per_dim=DECREASE_PER_DIM)
    pos = _branch_and_bound(_positive_bound(lyap), positive_direct, region, target, radius_pos,
                            deadline, max_boxes, max_counterexamples)
    cex = list(dec.points)
    if not local["decrease_ok"]:
        cex = (local_counterexamples(vf, lyap, target, s, radius, decrease_direct)
               + cex)[:max(max_counterexamples, 1)]
    total = 2.0 ** d
    ball = dec.ball if local["decrease_ok"] else 0.0
    certified = min((dec.proven + ball) / total, 1.0)
    positive = min((pos.proven + (pos.ball if local["positive_ok"] else 0.0)) / total, 1.0)
    decrease_proven = local["decrease_ok"] and dec.complete and not cex
    positive_proven = local["positive_ok"] and pos.complete and not pos.points
    level, attraction, boxes, faces, kept = None, None, dec.boxes + pos.boxes, [], None
    if decrease_proven and positive_proven:
        level, nb = _boundary_minimum(lyap, region, deadline, leaves=faces)
        boxes += nb
        if witness and level > 0 and np.array_equal(region, getattr(model, "region", None)):
            kept = keep_witness(model, candidate, region, (radius, radius_pos), level,
                                (dec.leaves, pos.leaves, faces))
            level = level if kept is None else kept.level
        rng = np.random.default_rng(seed)
        U = rng.uniform(region[0], region[1], size=(20_000, d))
        attraction = float(np.mean(np.asarray(value(U)) < level))
    proven = bool(decrease_proven and positive_proven and level is not None and level > 0)
    if proven:
        status, reason = "proven", ""
    elif cex or pos.points:
        status = "refuted"
        reason = (f"{len(cex)} point(s) with L-dot >= 0" if cex else
                  f"{len(pos.points)} point(s) with L <= 0")
    else:
        status = "undecided"
        if not local["decrease_ok"]:
            reason = (f"L-dot is not provably negative definite near x* (curvature margin "
                      f"{local['mu_decrease']:.3g})")
        elif not local["positive_ok"]:
            reason = (f"L is not provably positive definite near x* (curvature margin "
                      f"{local['mu_positive']:.3g})")
        elif not (dec.complete and pos.complete):
            reason = (f"budget exhausted ({max_seconds:g} s or {max_boxes} boxes) with "
                      f"{100 * (1 - certified):.4f} % of Omega undecided")
        else:
            reason = f"no positive level of L on the boundary of Omega (bound {level})"
    nonpos = np.asarray(pos.points, dtype=float).reshape(-1, d)
    undecided = _open_centres(dec, d, max_counterexamples)
    undecided_pos = _open_centres(pos, d, max_counterexamples)
    residual = max(local["residual_decrease"], local["residual_positive"])
    local_info = {k: v for k, v in local.items() if not k.startswith("residual")}
    return Certificate(proven=proven, status=status, certified_fraction=float(certified),
                       counterexamples=np.asarray(cex, dtype=float).reshape(-1, d),
                       nonpositive=nonpos, region=region, exclude_radius=radius,
                       residual_radius=float(residual), boxes=int(boxes),
                       seconds=time.perf_counter() - t0, positive_fraction=float(positive),
                       level=level, attraction_fraction=attraction, local=local_info,
                       reason=reason, undecided=undecided, undecided_positive=undecided_pos,
                       digests=digests, witness=kept).sealed()
