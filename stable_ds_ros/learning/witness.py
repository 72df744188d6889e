"""The witness of a certificate: the partitions of Omega the proof ended with, as plain arrays.

A proven certificate (:func:`.certify.certify`) keeps what its search found, so that a checker
(:func:`.witness_check.check_witness`) can confirm it without searching:

* ``decrease``: a partition of Omega into boxes, each tagged with the bound that proves
  ``L-dot < 0`` on it (:data:`FIRST` or :data:`SECOND` order Taylor model of
  :func:`.taylor.taylor_lie_bounds`, plus :data:`COARSE` if its cheaper form suffices) or
  :data:`BALL` (inside the local ball of radius ``decrease_radius`` around x*, proven by the
  curvature argument);
* ``positive``: the same for ``L > 0`` (:data:`POSITIVE`: :func:`.taylor.affine_lyapunov_lower`,
  or :data:`BALL` of radius ``positive_radius``);
* ``faces``: for each of the ``2 d`` faces of Omega a partition of the face (``d - 1``
  dimensions), every box tagged :data:`LEVEL`: ``L >= level`` on it.

**Boxes are dyadic.** In the unit coordinates ``u = (x - lower) / (upper - lower)`` of the
partitioned box, a box of depth ``t`` is the ``t``-th level of a k-d tree whose ``j``-th split
halves the axis ``axes[j]``: its side along axis ``i`` is ``2**-l_i`` with ``l_i`` the count of
``i`` in ``axes[:t]``, and its lower corner is ``index_i * 2**-l_i``. Integers make the
coverage check exact (see :mod:`.witness_check`).

File form (:meth:`Witness.to_arrays`): ``witness_region`` (2, d), ``witness_scalars``
``[decrease_radius, positive_radius, level]``, and per partition ``witness_<name>_axes`` (T,)
and ``witness_<name>_boxes`` (n, 2 + d') int64 rows ``[depth, tag, index...]``; the faces are
stacked, ``witness_faces_axes`` (2 d, T) padded with -1 and ``witness_faces_boxes`` rows
``[face, depth, tag, index...]`` (face ``2 i + side``: axis ``i`` at ``lower``/``upper``).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

#: Tags: which argument decides a box. ``COARSE`` added to a bound's tag: the bound with
#: the cheaper remainders of :func:`.bounds.fermi_peaks_near` (``coarse=True``).
BALL, FIRST, SECOND, POSITIVE, LEVEL, COARSE = 0, 1, 2, 3, 4, 8
TAG_NAMES = {BALL: "local ball", FIRST: "first-order L-dot bound",
             SECOND: "second-order L-dot bound", POSITIVE: "L > 0 bound", LEVEL: "L >= level"}
TAG_NAMES.update({t + COARSE: f"{TAG_NAMES[t]} (coarse)" for t in (FIRST, SECOND, POSITIVE,
                                                                   LEVEL)})
#: Deepest box a witness may hold: paths fit in an int64.
MAX_DEPTH = 62
PREFIX = "witness_"


def _int_array(value, name: str, ndim: int) -> np.ndarray:
    array = np.asarray(value)
    if array.dtype.kind not in "iu" or array.ndim != ndim:
        raise ValueError(f"witness {name} must be a {ndim}-D integer array, got dtype "
                         f"{array.dtype} and shape {array.shape}")
    return array.astype(np.int64)


@dataclass(frozen=True, eq=False)
class Partition:
    """Dyadic boxes of a k-d tree over a box of ``n_dims`` dimensions.

    Attributes
    ----------
    axes : ndarray, shape (T,)
        Axis halved by the ``j``-th split, ``0 <= axes[j] < n_dims``.
    depth : ndarray, shape (n,)
        Splits from the whole box to each box, ``0 <= depth <= T``.
    tag : ndarray, shape (n,)
        The argument that decides each box (:data:`TAG_NAMES`).
    index : ndarray, shape (n, n_dims)
        Position of each box along each axis in units of its side.
    """

    axes: np.ndarray
    depth: np.ndarray
    tag: np.ndarray
    index: np.ndarray

    def __post_init__(self):
        for name, ndim in (("axes", 1), ("depth", 1), ("tag", 1), ("index", 2)):
            object.__setattr__(self, name, _int_array(getattr(self, name), name, ndim))
        n = self.index.shape[0]
        if self.depth.shape != (n,) or self.tag.shape != (n,):
            raise ValueError(f"witness partition needs depth ({n},) and tag ({n},) for index "
                             f"{self.index.shape}, got {self.depth.shape} and {self.tag.shape}")

    @property
    def n_boxes(self) -> int:
        return int(self.index.shape[0])

    def rows(self) -> np.ndarray:
        """``[depth, tag, index...]`` per box, (n, 2 + n_dims)."""
        return np.column_stack([self.depth, self.tag, self.index]).astype(np.int64)

    @classmethod
    def from_rows(cls, axes, rows, n_dims: int) -> Partition:
        rows = _int_array(rows, "boxes", 2)
        if rows.shape[1] != 2 + n_dims:
            raise ValueError(f"witness boxes must have {2 + n_dims} columns [depth, tag, "
                             f"index...], got {rows.shape[1]}")
        return cls(axes, rows[:, 0], rows[:, 1], rows[:, 2:])


@dataclass(frozen=True, eq=False)
class Witness:
    """What a proven certificate's search ended with (see the module docstring).

    Attributes
    ----------
    region : ndarray, shape (2, d)
    decrease_radius, positive_radius : float
        Radii (unit-box coordinates) of the local balls of the two claims.
    level : float
        Lower bound of L on the boundary of Omega the ``faces`` prove.
    decrease, positive : Partition
        Partitions of Omega (``d`` dimensions).
    faces : tuple of Partition
        ``2 d`` partitions of the faces (``d - 1`` dimensions, the face's axis left out).
    """

    region: np.ndarray
    decrease_radius: float
    positive_radius: float
    level: float
    decrease: Partition
    positive: Partition
    faces: tuple

    @property
    def n_boxes(self) -> int:
        return (self.decrease.n_boxes + self.positive.n_boxes
                + sum(f.n_boxes for f in self.faces))

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The ``witness_*`` arrays of a model file."""
        d = self.region.shape[1]
        width = max([1] + [f.axes.shape[0] for f in self.faces])
        face_axes = np.full((2 * d, width), -1, dtype=np.int64)
        face_rows = []
        for k, face in enumerate(self.faces):
            face_axes[k, :face.axes.shape[0]] = face.axes
            face_rows.append(np.column_stack([np.full(face.n_boxes, k), face.rows()]))
        out = {"region": np.asarray(self.region, dtype=float),
               "scalars": np.array([self.decrease_radius, self.positive_radius, self.level],
                                   dtype=float),
               "decrease_axes": self.decrease.axes, "decrease_boxes": self.decrease.rows(),
               "positive_axes": self.positive.axes, "positive_boxes": self.positive.rows(),
               "faces_axes": face_axes,
               "faces_boxes": np.vstack(face_rows).astype(np.int64).reshape(-1, d + 2)}
        return {PREFIX + k: v for k, v in out.items()}

    @classmethod
    def from_arrays(cls, arrays: Mapping) -> Witness | None:
        """The witness of a model file's arrays; None if it has none (older files).

        Raises
        ------
        ValueError
            Some but not all ``witness_*`` arrays, or arrays of the wrong kind or shape.
        """
        names = ["region", "scalars", "decrease_axes", "decrease_boxes", "positive_axes",
                 "positive_boxes", "faces_axes", "faces_boxes"]
        present = [n for n in names if PREFIX + n in arrays]
        if not present:
            return None
        if len(present) != len(names):
            missing = sorted(set(names) - set(present))
            raise ValueError("witness incomplete: missing "
                             + ", ".join(PREFIX + m for m in missing))
        a = {n: np.asarray(arrays[PREFIX + n]) for n in names}
        region, scalars = a["region"].astype(float), a["scalars"].astype(float)
        if region.ndim != 2 or region.shape[0] != 2 or scalars.shape != (3,):
            raise ValueError(f"witness_region must be (2, d) and witness_scalars (3,), got "
                             f"{region.shape} and {scalars.shape}")
        d = region.shape[1]
        face_axes = _int_array(a["faces_axes"], "faces_axes", 2)
        face_rows = _int_array(a["faces_boxes"], "faces_boxes", 2)
        if face_axes.shape[0] != 2 * d or face_rows.shape[1] != d + 2:
            raise ValueError(f"witness_faces_axes must have {2 * d} rows and witness_faces_boxes "
                             f"{d + 2} columns, got {face_axes.shape} and {face_rows.shape}")
        faces = []
        for k in range(2 * d):
            axes = face_axes[k]
            faces.append(Partition.from_rows(axes[axes >= 0], face_rows[face_rows[:, 0] == k, 1:],
                                             d - 1))
        return cls(region, float(scalars[0]), float(scalars[1]), float(scalars[2]),
                   Partition.from_rows(a["decrease_axes"], a["decrease_boxes"], d),
                   Partition.from_rows(a["positive_axes"], a["positive_boxes"], d), tuple(faces))
