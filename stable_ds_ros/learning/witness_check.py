"""Checking a certificate's witness (:mod:`.witness`): every stored box bounded once, no search.

:func:`check_witness` accepts a witness for a field and a candidate only if

1. **coverage**: the boxes of each partition tile their box exactly (:func:`tiling_error`);
2. **the boxes**: every box's stored tag holds on it, all boxes of a kind bounded in one
   vectorised pass (in cache-sized blocks) through the interval bounds of :mod:`.taylor` --
   ``L-dot < 0`` by the named Taylor bound, ``L > 0`` by
   :func:`.taylor.affine_lyapunov_lower`, ``L >= level`` on the faces with ``level > 0``; a
   :data:`~.witness.BALL` box lies in its local ball;
3. **the local balls**: the curvature argument at x* (:func:`local_argument`) holds on both
   radii, leaving a residual ball smaller than each.

It makes no refinement decision and shares no code with the search (:mod:`.certify`) beyond
those bounds. Soundness as the search's (:mod:`.rounding`): each box is rebuilt from its
integers in float64 and enlarged by a bound of that rebuilding's rounding
(:func:`rebuild_boxes`), so the bounds hold on the exact dyadic boxes, which cover Omega.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import rounding
from .bounds import SigmoidField, SigmoidScalar
from .taylor import (
    affine_lyapunov_lower,
    local_lie_model,
    local_lyapunov_model,
    taylor_lie_bounds,
)
from .witness import BALL, COARSE, FIRST, LEVEL, MAX_DEPTH, POSITIVE, SECOND, TAG_NAMES, Witness


@dataclass(frozen=True)
class WitnessCheck:
    """Outcome of :func:`check_witness`.

    Attributes
    ----------
    ok : bool
    reason : str
        Why the witness is refused ("" when accepted).
    level : float
        The boundary level of L the witness proves (its ``level``) when accepted.
    residual_radius : float
        Largest residual radius of the two local arguments (unit box), when accepted.
    boxes : int
        Boxes bounded.
    seconds : float
    """

    ok: bool
    reason: str
    level: float = float("nan")
    residual_radius: float = float("nan")
    boxes: int = 0
    seconds: float = 0.0


def _levels(axes: np.ndarray, depth: np.ndarray, n_dims: int) -> np.ndarray:
    """``l_i`` (n, n_dims): how often each axis is halved in ``axes[:depth]``."""
    counts = np.zeros((axes.shape[0] + 1, n_dims), dtype=np.int64)
    if axes.shape[0]:
        counts[1:] = np.cumsum(np.eye(n_dims, dtype=np.int64)[axes], axis=0)
    return counts[depth]


def tiling_error(part, n_dims: int) -> str:
    """"" if the boxes of ``part`` tile the unit box exactly, else what is wrong.

    Each box is a node of the k-d tree of ``part.axes``; its path (the side of each split) is
    read from its index bits. The boxes tile the box iff the paths form a complete prefix
    code: **Kraft's sum** ``sum 2**-depth = 1`` (exact, in integers) says the volumes add up
    to the whole (a box of depth ``t`` has volume ``2**-t``), and **no path is a prefix of
    another** (checked between neighbours in sorted order, where a prefix would show) says
    that any two boxes lie on opposite sides of some split: their interiors are disjoint.
    Closed boxes with disjoint interiors and the whole volume cover the box (what they miss
    would be open, so of positive volume).
    """
    axes, depth, index = part.axes, part.depth, part.index
    n, T = index.shape[0], axes.shape[0]
    if n == 0:
        return "no boxes"
    if index.shape[1] != n_dims:
        return f"boxes have {index.shape[1]} coordinates, the box has {n_dims}"
    if T > MAX_DEPTH or np.any((axes < 0) | (axes >= n_dims)):
        return f"split axes must be {T} <= {MAX_DEPTH} values in [0, {n_dims})"
    if np.any((depth < 0) | (depth > T)):
        return f"box depths must lie in [0, {T}]"
    levels = _levels(axes, depth, n_dims)
    if np.any((index < 0) | (index >= np.left_shift(np.int64(1), levels))):
        return "a box index lies outside the box"
    path = np.zeros(n, dtype=np.int64)
    seen = np.zeros((n, n_dims), dtype=np.int64)
    for j in range(T):  # over split levels (<= 62), each vectorised over the boxes
        a = axes[j]
        active = depth > j
        seen[:, a] += active
        bit = (index[:, a] >> np.maximum(levels[:, a] - seen[:, a], 0)) & 1
        path = (path << 1) | np.where(active, bit, 0)
    counts = np.bincount(depth, minlength=T + 1)
    kraft = sum(int(c) << (T - t) for t, c in enumerate(counts) if c)
    if kraft != 1 << T:
        return (f"the boxes' volumes sum to {kraft / 2.0 ** T:.17g} of the box, not 1 "
                "(a box missing or too small)" if kraft < 1 << T else
                f"the boxes' volumes sum to {kraft / 2.0 ** T:.17g} of the box, more than 1")
    order = np.lexsort((depth, path))
    p, t = path[order], depth[order]
    shift = T - t[:-1]
    clash = (p[1:] >> shift) == (p[:-1] >> shift)
    if np.any(clash):
        k = int(np.flatnonzero(clash)[0])
        return f"boxes {int(order[k])} and {int(order[k + 1])} overlap"
    return ""


def rebuild_boxes(part, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres and enlarged half widths (n, d) of the boxes of ``part`` over ``[lower, upper]``.

    ``centre = lower + (index + 1/2) 2**-l (upper - lower)``: ``(index + 1/2) 2**-l`` is exact,
    the difference, the product and the sum are rounded once each, so the computed centre is
    within ``3 u (|lower| + |upper - lower|)`` of the exact one and the half width within
    ``u |upper - lower|``; the half widths are enlarged by twice that (:mod:`.rounding`).
    """
    extent = upper - lower
    levels = _levels(part.axes, part.depth, lower.shape[0])
    unit = np.ldexp(part.index.astype(float) + 0.5, -levels)
    centre = lower + unit * extent
    slack = 8.0 * rounding.UNIT * (np.maximum(np.abs(lower), np.abs(upper)) + np.abs(extent))
    half = np.ldexp(extent * np.ones_like(unit), -levels - 1) + slack + 1e-300
    return centre, half


def _residual(value: float, slope: float, mu: float) -> float:
    """Largest root ``t`` of ``value + slope t - mu t^2`` (0 if there is none above 0)."""
    disc = slope * slope + 4.0 * mu * value
    return 0.0 if disc < 0 else max((slope + float(np.sqrt(disc))) / (2.0 * mu), 0.0)


def local_argument(field: SigmoidField, lyap: SigmoidScalar, scale: np.ndarray,
                   radius: float, part: str) -> tuple[bool, float, float]:
    """The curvature argument at x* on the ball of ``radius`` (unit box); ``(ok, margin,
    residual)``.

    ``part="decrease"``: with the model of :func:`.taylor.local_lie_model`,
    ``phi <= phi0 + slope t - mu t^2`` for ``t = |y| <= radius``, ``mu = -lambda_max(Q) -
    Q_error - K radius``; ``part="positive"``: :func:`.taylor.local_lyapunov_model`,
    ``-L <= -L0 + slope t - mu t^2``, ``mu = (lambda_min(H) - H_error) / 2 - K radius``. Each
    margin loses ``gamma(16)`` of its terms and the residual root gains it (rounding). ``ok``:
    ``mu > 0`` and the residual root below ``radius``.
    """
    g = rounding.gamma(16)
    if part == "decrease":
        m = local_lie_model(field, lyap, scale, radius)
        lam = float(np.linalg.eigvalsh(m["Q"]).max())
        terms = (-lam, -m["Q_error"], -m["K"] * radius)
        value = m["phi0"]
    else:
        m = local_lyapunov_model(lyap, scale, radius)
        lam = float(np.linalg.eigvalsh(m["H"]).min())
        terms = (0.5 * lam, -0.5 * m["H_error"], -m["K"] * radius)
        value = -m["L0"]
    mu = sum(terms) - g * sum(abs(t) for t in terms)
    if not mu > 0:
        return False, float(mu), float("inf")
    residual = _residual(value, m["slope"], mu) * (1.0 + g)
    return bool(residual < radius), float(mu), float(residual)


def _in_ball(centre, half, target, scale, radius) -> np.ndarray:
    """Whether each box lies in the ball of ``radius`` (unit box) around x*: its farthest
    point's unit distance, computed with a relative error of a few ulps, below
    ``radius (1 - 1e-9)``."""
    far = (np.abs(centre - target) + half) * scale
    return np.sqrt(np.einsum("ni,ni->n", far, far)) <= radius * (1.0 - 1e-9)


def face_boxes(witness: Witness) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Centres, enlarged half widths (the face's own axis ~0) and tags of the boxes of all
    faces, in face order, and "" -- or Nones and what is wrong with a face's tiling."""
    region = witness.region
    d = region.shape[1]
    centres, halves, tags = [], [], []
    for k, part in enumerate(witness.faces):
        axis, side = divmod(k, 2)
        others = [j for j in range(d) if j != axis]
        problem = tiling_error(part, d - 1)
        if problem:
            return None, None, None, f"face {k} (axis {axis}, side {side}): {problem}"
        c, h = rebuild_boxes(part, region[0, others], region[1, others])
        centre = np.empty((part.n_boxes, d))
        half = np.zeros((part.n_boxes, d))
        centre[:, others], half[:, others] = c, h
        centre[:, axis] = region[side, axis]
        half[:, axis] = 1e-300
        centres.append(centre)
        halves.append(half)
        tags.append(part.tag)
    return np.vstack(centres), np.vstack(halves), np.concatenate(tags), ""


def _first_failure(held: np.ndarray, centre: np.ndarray, what: str) -> str:
    bad = np.flatnonzero(~held)
    return (f"{bad.size} box(es) where {what} does not hold, first centred at "
            f"{np.round(centre[bad[0]], 6).tolist()}")


#: Largest witness checked (a search's default budget is 20e6 boxes bounded, of which about
#: half end as boxes; the bundled bag's model has 11348): a bigger one is refused unread.
MAX_BOXES = 10_000_000

#: Boxes bounded per block: the (block, R) arrays of a layer stay in cache (bag model, one
#: BLAS thread: 0.096 s CPU in blocks of 512, 0.135 s in one block of 8133).
BLOCK = 512


def window_bounds(bound, centre, half, cheap, forms=(True, False), n_parts: int = 2) -> tuple:
    """``bound(centre, half, coarse)`` of every box, a tuple of ``n_parts`` (n,) arrays.

    The coarse form on each whole window of :data:`BLOCK` consecutive boxes that holds a
    ``cheap`` one (kept for those), the exact form on the other boxes together, in blocks of
    :data:`BLOCK`. ``forms`` limits the passes (a witness's recorder predicts the checker's
    floats with them: the same inputs in the same blocks); rows not computed are NaN.
    """
    out = tuple(np.full(centre.shape[0], np.nan) for _ in range(n_parts))
    for coarse in forms:
        if coarse:
            for start in range(0, centre.shape[0], BLOCK):
                w = slice(start, start + BLOCK)
                rows = np.flatnonzero(cheap[w])
                if rows.size:
                    for o, p in zip(out, bound(centre[w], half[w], True)):
                        o[start + rows] = p[rows]
        else:
            rows = np.flatnonzero(~cheap)
            for start in range(0, rows.size, BLOCK):
                sel = rows[start:start + BLOCK]
                for o, p in zip(out, bound(centre[sel], half[sel], False)):
                    o[sel] = p
    return out


@dataclass(frozen=True, eq=False)
class BoxGroup:
    """Boxes of one claim to bound: ``what`` ("decrease", "positive" or "level"), their
    centres and enlarged half widths, tags, ``rows`` in their partition (the faces': in face
    order) and the threshold of ``L`` (0 or the level)."""

    what: str
    centre: np.ndarray
    half: np.ndarray
    tag: np.ndarray
    rows: np.ndarray
    threshold: float = 0.0


def group_held(group: BoxGroup, field, lyap, cheap=None, forms=(True, False)) -> np.ndarray:
    """Whether each box's tagged bound holds (:func:`window_bounds`; ``cheap`` default: the
    boxes tagged :data:`COARSE`). For ``"decrease"`` with ``forms`` a single form, the result
    for each order is also returned: ``(held, first < 0, second < 0)``."""
    cheap = (group.tag & COARSE) != 0 if cheap is None else cheap
    if group.what == "decrease":
        _, first, second = window_bounds(
            lambda c, h, k: taylor_lie_bounds(field, lyap, c, h, k), group.centre, group.half,
            cheap, forms, 3)
        base = group.tag & ~COARSE
        held = np.where(base == FIRST, first < 0, second < 0)
        return (held, first < 0, second < 0) if len(forms) == 1 else held
    _, lower = window_bounds(lambda c, h, k: affine_lyapunov_lower(lyap, c, h, k),
                             group.centre, group.half, cheap, forms)
    return lower >= group.threshold if group.what == "level" else lower > group.threshold


def _group(what, tags, centre, half, ball_ok, want, threshold=0.0):
    """(problem, BoxGroup) of a partition's boxes: BALL boxes must pass ``ball_ok``, the
    others carry a tag of the bounds in ``want``."""
    ball = tags == BALL
    if np.any(ball):
        if ball_ok is None:
            return "a face box claims the local ball", None
        inside = ball_ok(centre[ball], half[ball])
        if not np.all(inside):
            return _first_failure(inside, centre[ball], "the claim 'inside the local ball'"), None
    rest = np.flatnonzero(~ball)
    tag = tags[rest]
    if np.any(~np.isin(tag & ~COARSE, want)):
        return f"a box carries a tag other than {[TAG_NAMES[w] for w in want]}", None
    return "", BoxGroup(what, centre[rest], half[rest], tag, rest, threshold)


def check_structure(model, witness: Witness, lyapunov=None) -> tuple[str, dict]:
    """Every condition of :func:`check_witness` but the bounds of the boxes: ``(problem,
    context)``, ``problem`` "" when they hold; ``context`` holds ``field``, ``lyap``,
    ``residual`` and the ``groups`` (:class:`BoxGroup`) whose bounds remain to check."""
    if not isinstance(witness, Witness):
        raise TypeError(f"witness must be a Witness, got {type(witness).__name__}")
    if witness.n_boxes > MAX_BOXES:
        return f"the witness holds {witness.n_boxes} boxes, more than {MAX_BOXES}", {}
    field = SigmoidField.from_model(model)
    candidate = getattr(model, "candidate", None) if lyapunov is None else lyapunov
    if candidate is None:
        return "the model has no Lyapunov candidate", {}
    lyap = SigmoidScalar.from_candidate(candidate)
    if not np.array_equal(np.asarray(lyap.target), np.asarray(field.target)):
        return "the candidate's x* is not the field's", {}
    region = np.asarray(witness.region, dtype=float)
    own = getattr(model, "region", None)
    if own is None or not np.array_equal(np.asarray(own, dtype=float), region):
        return "the witness is for another region than the model's Omega", {}
    d = field.n_dims
    if region.shape != (2, d) or not np.all(region[1] > region[0]):
        return f"the witness region {region.tolist()} is not a {d}-D box", {}
    for name in ("decrease_radius", "positive_radius"):
        r = getattr(witness, name)
        if not 0 < r < 1:
            return f"witness {name} must lie in (0, 1), got {r!r}", {}
    for name, part in (("decrease", witness.decrease), ("positive", witness.positive)):
        problem = tiling_error(part, d)
        if problem:
            return f"the {name} boxes do not tile Omega: {problem}", {}
    if len(witness.faces) != 2 * d:
        return f"the witness needs {2 * d} face partitions, has {len(witness.faces)}", {}
    face_centre, face_half, face_tag, problem = face_boxes(witness)
    if problem:
        return f"the face boxes do not tile the boundary of Omega: {problem}", {}
    if not witness.level > 0:
        return f"the witness level {witness.level!r} is not positive", {}
    scale = 2.0 / (region[1] - region[0])
    residual = 0.0
    for part, r in (("decrease", witness.decrease_radius), ("positive", witness.positive_radius)):
        ok, margin, res = local_argument(field, lyap, scale, r, part)
        if not ok:
            return (f"the local {part} argument fails on radius {r:g} (margin {margin:.3g}, "
                    f"residual {res:.3g})"), {}
        residual = max(residual, res)
    target = np.asarray(field.target, dtype=float)
    groups = []
    for what, part, r, want in (("decrease", witness.decrease, witness.decrease_radius,
                                 (FIRST, SECOND)),
                                ("positive", witness.positive, witness.positive_radius,
                                 (POSITIVE,))):
        centre, half = rebuild_boxes(part, region[0], region[1])
        problem, group = _group(what, part.tag, centre, half,
                                lambda c, h, r=r: _in_ball(c, h, target, scale, r), want)
        if problem:
            return f"{CLAIMS[what]}: {problem}", {}
        groups.append(group)
    problem, group = _group("level", face_tag, face_centre, face_half, None, (LEVEL,),
                            witness.level)
    if problem:
        return f"{CLAIMS['level']}: {problem}", {}
    groups.append(group)
    return "", {"field": field, "lyap": lyap, "residual": residual, "groups": groups}


#: What each group of boxes claims, for the reasons.
CLAIMS = {"decrease": "L-dot < 0", "positive": "L > 0", "level": "L >= level on the boundary"}
_WHAT = {"decrease": "the named L-dot bound < 0", "positive": TAG_NAMES[POSITIVE],
         "level": TAG_NAMES[LEVEL]}


def check_witness(model, witness: Witness, lyapunov=None) -> WitnessCheck:
    """Check ``witness`` for the field of ``model`` and its candidate (or ``lyapunov``).

    Parameters
    ----------
    model : StableDS or SigmoidField
        The field, with its ``region`` (Omega) and ``target``.
    witness : Witness
    lyapunov : candidate, optional
        Default: the model's own candidate.

    Returns
    -------
    WitnessCheck
        Refused with a reason on the first failing condition of the module docstring.
    """
    t0 = time.perf_counter()
    problem, context = check_structure(model, witness, lyapunov)
    if problem:
        return WitnessCheck(False, problem, seconds=time.perf_counter() - t0)
    boxes = 0
    for group in context["groups"]:
        boxes += group.rows.shape[0]
        if not group.rows.shape[0]:
            continue
        held = group_held(group, context["field"], context["lyap"])
        if not np.all(held):
            reason = _first_failure(held, group.centre, _WHAT[group.what])
            if group.what == "level":
                reason = f"L >= {witness.level:.6g} on the boundary: {reason}"
            else:
                reason = f"{CLAIMS[group.what]}: {reason}"
            return WitnessCheck(False, reason, boxes=boxes, seconds=time.perf_counter() - t0)
    return WitnessCheck(True, "", float(witness.level), float(context["residual"]), boxes,
                        time.perf_counter() - t0)
