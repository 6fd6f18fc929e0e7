"""The floor plan's walls as mirrors: one reflector per surface, its collinear segments merged.

A reflector is a line (origin, unit tangent and normal) and the parts of it that are wall
(merged intervals along the tangent): the pieces of one surface's triangles, or the two
sides of a doorway, are one reflector with one image. The segments themselves stay the
occluders, and the vertices of their arrangement (end points and proper crossings) are
where what a leg can see changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raytrack.errors import InputError

COLLINEAR_TOL_M = 1e-4
"""A segment this close to a reflector's line at both ends is part of that line (never an occluder of its legs)."""


@dataclass(frozen=True, slots=True, eq=False)
class Reflectors:
    """The walls as mirrors: one per surface, its collinear segments merged.

    Attributes
    ----------
    segments_m : (S, 2, 2) float64
        Every wall segment (the occluders).
    origin_m, tangent, normal : (W, 2) float64
        A point on each reflector's line, its unit direction and unit normal.
    wall_id : (W,) int64
        The id (e.g. ``FloorPlan.wall_surface``) the reflector was grouped by.
    interval_start : (W + 1,) int64
        CSR offsets into ``interval_m``.
    interval_m : (K, 2) float64
        On-wall parts ``[t_lo, t_hi]`` along the tangent from the origin, merged.
    vertices_m : (P, 2) float64
        End points of the segments and their proper crossings.
    """

    segments_m: np.ndarray
    origin_m: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    wall_id: np.ndarray
    interval_start: np.ndarray
    interval_m: np.ndarray
    vertices_m: np.ndarray

    def __len__(self) -> int:
        return len(self.wall_id)


def reflectors(walls_m: np.ndarray, wall_id: np.ndarray) -> Reflectors:
    """Group wall segments ``(S, 2, 2)`` by ``wall_id`` ``(S,)`` into line reflectors.

    Raises
    ------
    InputError
        Shapes disagree, a coordinate is not finite, or the segments of one id are not
        collinear (within :data:`COLLINEAR_TOL_M`).
    """
    seg = np.asarray(walls_m, dtype=np.float64)
    ids = np.asarray(wall_id, dtype=np.int64)
    if seg.ndim != 3 or seg.shape[1:] != (2, 2) or ids.shape != (len(seg),):
        raise InputError(f"walls_m must be (S, 2, 2) and wall_id (S,), got {seg.shape} and {ids.shape}")
    if not np.all(np.isfinite(seg)):
        raise InputError("walls_m contains NaN/inf")
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    seg, ids, length = seg[length > 0], ids[length > 0], length[length > 0]
    uniq = np.unique(ids)
    origin, tangent, start, intervals = [], [], [0], []
    for w in uniq:
        s = seg[ids == w]
        k = np.argmax(np.linalg.norm(s[:, 1] - s[:, 0], axis=1))  # the longest piece sets the line
        o, t = s[k, 0], (s[k, 1] - s[k, 0]) / np.linalg.norm(s[k, 1] - s[k, 0])
        n = np.array([-t[1], t[0]])
        off = np.abs((s.reshape(-1, 2) - o) @ n)
        if off.max() > COLLINEAR_TOL_M:
            raise InputError(f"the segments of wall {int(w)} are not collinear (one end {off.max():.3g} m off its line)")
        tt = np.sort((s - o) @ t, axis=1)
        tt = tt[np.argsort(tt[:, 0])]
        merged = [list(tt[0])]
        for lo, hi in tt[1:]:  # pieces that touch (to the tolerance) are one wall
            if lo <= merged[-1][1] + COLLINEAR_TOL_M:
                merged[-1][1] = max(merged[-1][1], hi)
            else:
                merged.append([lo, hi])
        origin.append(o)
        tangent.append(t)
        intervals += merged
        start.append(len(intervals))
    tangent_a = np.array(tangent).reshape(-1, 2)
    return Reflectors(
        segments_m=seg, origin_m=np.array(origin).reshape(-1, 2), tangent=tangent_a,
        normal=np.column_stack([-tangent_a[:, 1], tangent_a[:, 0]]), wall_id=uniq.astype(np.int64),
        interval_start=np.array(start, dtype=np.int64), interval_m=np.array(intervals).reshape(-1, 2),
        vertices_m=_arrangement_vertices(seg),
    )


def reflectors_of(plan) -> Reflectors:
    """:func:`reflectors` of a :class:`~raytrack.geometry.floorplan.FloorPlan` (by surface)."""
    return reflectors(plan.walls_m, plan.wall_surface)


def _arrangement_vertices(seg: np.ndarray) -> np.ndarray:
    """End points and proper pairwise crossings of segments ``(S, 2, 2)``, deduplicated."""
    a, d = seg[:, 0], seg[:, 1] - seg[:, 0]
    den = d[:, None, 0] * d[None, :, 1] - d[:, None, 1] * d[None, :, 0]
    ap = a[None, :] - a[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (ap[..., 0] * d[None, :, 1] - ap[..., 1] * d[None, :, 0]) / den
        v = (ap[..., 0] * d[:, None, 1] - ap[..., 1] * d[:, None, 0]) / den
    i, j = np.nonzero((u > 1e-9) & (u < 1 - 1e-9) & (v > 1e-9) & (v < 1 - 1e-9) & (np.abs(den) > 0))
    cross = a[i] + u[i, j, None] * d[i]
    pts = np.concatenate([seg.reshape(-1, 2), cross])
    return np.unique(np.round(pts, 9), axis=0)
