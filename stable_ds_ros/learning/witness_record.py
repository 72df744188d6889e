"""Turning the boxes a proof's search ended with into its witness (:mod:`.witness`).

The search (:mod:`.certify`) bisects float boxes; :func:`record_witness` reads each final box
back as a dyadic box of the k-d tree over the partitioned box (its level per axis from its
half width, its index from its centre) and the tree's split axes from the levels of the boxes
(at each depth all boxes have the same; any order of the splits between two depths that hold
boxes gives the same tiling). Boxes whose bound also holds in its cheaper form
(``coarse=True`` of :mod:`.taylor`) are tagged :data:`~.witness.COARSE`, so the checker takes
that form there. A witness is kept only if the checker will accept it (:func:`keep_witness`):
one it would refuse (a box whose bound is within rounding of zero after the rebuild, say) is
dropped, and the model is then proven again on loading instead.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .witness import COARSE, FIRST, LEVEL, MAX_DEPTH, SECOND, Partition, Witness
from .witness_check import check_structure, group_held


class NotDyadic(ValueError):
    """The search's boxes do not form a k-d tree this format can hold."""


def _split_axes(depth: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Split axes (T,) consistent with every box's level vector at its depth."""
    n_dims = levels.shape[1]
    order = np.argsort(depth, kind="stable")
    depth, levels = depth[order], levels[order]
    start = np.flatnonzero(np.r_[True, depth[1:] != depth[:-1]])
    group = np.cumsum(np.r_[True, depth[1:] != depth[:-1]]) - 1
    if not np.array_equal(levels, levels[start][group]):
        raise NotDyadic("boxes of one depth differ in shape")
    axes, previous = [], np.zeros(n_dims, dtype=np.int64)
    for t, lv in zip(depth[start].tolist(), levels[start]):  # at most MAX_DEPTH + 1 depths
        step = lv - previous
        if np.any(step < 0) or int(step.sum()) != t - len(axes):
            raise NotDyadic(f"levels at depth {t} do not follow from the shallower boxes")
        for axis in range(n_dims):
            axes.extend([axis] * int(step[axis]))
        previous = lv
    return np.array(axes, dtype=np.int64)


def dyadic_partition(centre: np.ndarray, half: np.ndarray, tag: np.ndarray,
                     lower: np.ndarray, upper: np.ndarray) -> Partition:
    """The :class:`~.witness.Partition` of float boxes (n, k) over ``[lower, upper]``."""
    extent = upper - lower
    ratio = extent / (2.0 * half)
    levels = np.rint(np.log2(ratio)).astype(np.int64)
    if np.any(levels < 0) or not np.allclose(np.ldexp(1.0, levels), ratio, rtol=1e-6):
        raise NotDyadic("a box's side is not a power-of-two part of the region")
    depth = levels.sum(axis=1)
    if depth.size and int(depth.max()) > MAX_DEPTH:
        raise NotDyadic(f"boxes deeper than {MAX_DEPTH} splits")
    index = np.floor((centre - lower) / extent * np.ldexp(1.0, levels)).astype(np.int64)
    return Partition(_split_axes(depth, levels), depth, tag, index)


def _stack(chunks: list, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not chunks:
        return np.zeros((0, d)), np.zeros((0, d)), np.zeros(0, dtype=np.int64)
    return (np.vstack([c for c, _, _ in chunks]), np.vstack([h for _, h, _ in chunks]),
            np.concatenate([t for _, _, t in chunks]).astype(np.int64))


def record_witness(region: np.ndarray, decrease_radius: float, positive_radius: float,
                   level: float, decrease: list, positive: list, faces: list) -> Witness:
    """The witness of a finished proof.

    Parameters
    ----------
    region : ndarray, shape (2, d)
    decrease_radius, positive_radius, level : float
    decrease, positive : list of (centre, half, tag)
        The final boxes of the two searches over Omega, in chunks.
    faces : list of (face, centre, half, tag)
        The final boxes of the boundary search; ``face = 2 axis + side``, ``half[:, axis]``
        zero.

    Raises
    ------
    NotDyadic
        The boxes do not form k-d trees of at most ``MAX_DEPTH`` splits.
    """
    d = region.shape[1]
    parts = [dyadic_partition(*_stack(chunks, d), region[0], region[1])
             for chunks in (decrease, positive)]
    face_parts = []
    for k in range(2 * d):
        axis = k // 2
        others = [j for j in range(d) if j != axis]
        centre, half, tag = _stack([(c, h, t) for f, c, h, t in faces if f == k], d)
        if not centre.shape[0]:
            raise NotDyadic(f"no boxes on face {k}")
        if others:
            face_parts.append(dyadic_partition(centre[:, others], half[:, others], tag,
                                               region[0, others], region[1, others]))
        else:
            face_parts.append(Partition(np.zeros(0, np.int64), np.zeros(1, np.int64), tag[:1],
                                        np.zeros((1, 0), np.int64)))
    return Witness(np.asarray(region, dtype=float), float(decrease_radius),
                   float(positive_radius), float(level), parts[0], parts[1], tuple(face_parts))


def keep_witness(model, candidate, region: np.ndarray, radii: tuple, level: float,
                 leaves: tuple) -> Witness | None:
    """The witness of a proof if the checker will accept it, else None.

    ``radii`` are the two local radii, ``leaves`` the final boxes of the decrease, positive
    and boundary searches ((centre, half, tag) chunks; the boundary's (centre, half)). The
    witness claims ``level (1 - 1e-9)``: the checker rebuilds each box from its integers, and
    its bounds may differ from the search's by rounding. Every box the cheaper bound proves is
    tagged :data:`~.witness.COARSE`; the checker's conditions but the bounds are checked
    (:func:`.witness_check.check_structure`), and the bounds are evaluated as the checker
    will (:func:`.witness_check.group_held`: the same boxes in the same windows, hence the
    same floats), so the witness is checked once, not twice. A box only the exact form proves
    is tagged with the order that holds there (the search names the order of its cheaper
    bound).
    """
    d = region.shape[1]
    faces = []
    for centre, half in leaves[2]:
        if not centre.shape[0]:
            continue
        axis = np.argmin(half, axis=1) if d > 1 else np.zeros(centre.shape[0], dtype=int)
        rows = np.arange(centre.shape[0])
        side = (centre[rows, axis] == region[1, axis]).astype(int)
        face = 2 * axis + side
        for k in np.unique(face):
            sel = face == k
            faces.append((int(k), centre[sel], half[sel], np.full(int(sel.sum()), LEVEL)))
    claimed = level - 1e-9 * abs(level)
    try:
        witness = record_witness(region, radii[0], radii[1], claimed, leaves[0], leaves[1],
                                 faces)
    except NotDyadic:
        return None
    problem, context = check_structure(model, witness, candidate)
    if problem:
        return None
    tags = {}
    for group in context["groups"]:
        if not group.rows.shape[0]:
            tags[group.what] = group.tag
            continue
        every = np.ones(group.rows.shape[0], dtype=bool)
        if group.what == "decrease":
            _, first, second = group_held(group, context["field"], context["lyap"], every,
                                          (True,))
            cheap = first | second
            tag = np.where(cheap, np.where(second, SECOND, FIRST) + COARSE, group.tag)
        else:
            cheap = group_held(group, context["field"], context["lyap"], every, (True,))
            tag = np.where(cheap, group.tag | COARSE, group.tag)
        exact = replace(group, tag=tag)
        held = group_held(exact, context["field"], context["lyap"], cheap, (False,))
        if group.what == "decrease":
            # the exact form of either order may prove a box the search's order named
            _, first, second = held
            held = first | second
            tag = np.where(~cheap & held, np.where(second, SECOND, FIRST), tag)
        if not np.all(held[~cheap]):
            return None
        tags[group.what] = tag
    return _retagged(witness, context["groups"], tags)


def _retagged(witness: Witness, groups, tags: dict) -> Witness:
    """``witness`` with the tags of each group's boxes replaced."""
    by_name = {g.what: g for g in groups}
    parts = {}
    for name in ("decrease", "positive"):
        part = getattr(witness, name)
        tag = part.tag.copy()
        tag[by_name[name].rows] = tags[name]
        parts[name] = replace(part, tag=tag)
    level = tags["level"]
    faces, start = [], 0
    for part in witness.faces:
        faces.append(replace(part, tag=np.asarray(level[start:start + part.n_boxes])))
        start += part.n_boxes
    return replace(witness, decrease=parts["decrease"], positive=parts["positive"],
                   faces=tuple(faces))
