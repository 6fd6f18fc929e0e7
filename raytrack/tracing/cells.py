"""Empty cells of a building, for a conservative prefilter of occlusion queries.

The bounding box is cut recursively on the planes of axis-aligned faces (a k-d tree)
until each leaf box is *empty*: no triangle meets its open interior. A segment inside
one empty leaf can meet only triangles on or beyond the leaf's faces; one that leaves
it through a wall lying on a face is stopped there. For each leaf face the tree keeps
what those two arguments need (``legs`` makes them):

* ``face_plane`` — the plane id of the triangles on the face (an end point lying on
  that plane is on the face; the ray walk ignores hits there);
* ``danger`` — boxes of the triangles of other planes within the margin beyond the
  face, near it (what a segment grazing the face's plane could touch);
* ``cover`` — the surfaces lying on the face (what a segment leaving through it hits).

A point's leaf is found on the product grid of all split coordinates (each grid cell
lies in one leaf) by three bucketed lookups. Everything depends on the building only:
built once per :class:`TraceScene`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

_LEAF = -1


@dataclass(frozen=True, slots=True)
class FreeCells:
    """The leaves of a k-d tree of axis-aligned cells, a grid that finds them, and per
    leaf face what lies on it and near it.

    Attributes
    ----------
    box_m : (L, 2, 3) float64 — leaf boxes (low, high corner)
    empty : (L,) bool — no triangle meets the open leaf box
    face_plane : (L, 6) int64 — plane id of the triangles on each face (2·axis + side),
        −1 for none, −2 for several
    danger_bins : (6 L, 2) float64 — per (leaf, face): start and bins per metre of the bins
        that split the face along its first other axis
    danger_first : (6 L + 1,) int64 — bins of (leaf, face) f are
        ``danger_first[f]:danger_first[f + 1]``
    danger_start : (num_bins + 1,) int64 — CSR rows of ``danger_m`` per bin (a box is in
        every bin it comes within ``reach_m`` plus the margin of)
    danger_m : (n, 4) float64 — (lo1, hi1, lo2, hi2) in the face's two other axes (empty
        leaves only: ``legs`` calls a leg clear only inside an empty leaf)
    cover_start : (6 L + 1,) int64 — CSR rows of ``cover_surface`` per (leaf, face)
    cover_surface : (c,) int64 — surfaces lying on each leaf face (walls a segment
        leaving the leaf through that face may be stopped by)
    grid_m : (n0 + n1 + n2,) float64 — per axis, the sorted split coordinates with the
        box's ends: their product grid refines the leaves, so each grid cell lies in one leaf
    grid_start : (4,) int64 — axis a's coordinates are ``grid_m[grid_start[a]:grid_start[a + 1]]``
    bucket : (3, B) int64 — per axis, the grid interval at the start of each of B equal
        buckets of the box (a lookup then scans an interval or two)
    bucket_scale : (3,) float64 — buckets per metre
    cell_leaf : (c0 · c1 · c2,) int64 — the leaf of each grid cell, C order
    surface_axis : (S,) int64 — axis of each surface's normal, −1 if not axis-aligned
    surface_coord_m : (S,) float64 — the surface plane's coordinate on that axis
    plane_id : (S,) int64 — as :attr:`TraceScene.plane_id`
    margin_m, noise_m, reach_m, snap_m : float
        Clearance required (~30x a ray query's float32 round-off); the band around a
        plane where that round-off can make a ray hit it (~10x); largest patch of an own
        plane a segment may graze; how far a point may be from a plane and count as on it.
    """

    box_m: np.ndarray
    empty: np.ndarray
    face_plane: np.ndarray
    danger_bins: np.ndarray
    danger_first: np.ndarray
    danger_start: np.ndarray
    danger_m: np.ndarray
    cover_start: np.ndarray
    cover_surface: np.ndarray
    grid_m: np.ndarray
    grid_start: np.ndarray
    bucket: np.ndarray
    bucket_scale: np.ndarray
    cell_leaf: np.ndarray
    surface_axis: np.ndarray
    surface_coord_m: np.ndarray
    plane_id: np.ndarray
    margin_m: float
    noise_m: float
    reach_m: float
    snap_m: float


def build_free_cells(triangles_m: np.ndarray, face_surface: np.ndarray, normal: np.ndarray, offset_m: np.ndarray,
                     plane_id: np.ndarray, bounds_m: np.ndarray, scale_m: float, max_depth: int = 48) -> FreeCells:
    """Cut the bounding box into empty cells on the planes of axis-aligned triangles.

    Parameters
    ----------
    triangles_m : (F, 3, 3) float64
    face_surface : (F,) int64 — surface of each triangle
    normal, offset_m : (S, 3), (S,) — surface planes
    plane_id : (S,) int64
    bounds_m : (2, 3) float64 — the box to cut (the building's bounds)
    scale_m : float — building size, for the tolerances
    """
    triangles_m = np.asarray(triangles_m, dtype=np.float64)  # a plain array (not trimesh's tracked one)
    face_surface = np.asarray(face_surface, dtype=np.int64)
    face_plane_id = np.asarray(plane_id)[face_surface]
    # A ray query errs by ~3e-7 of the building size (float32 origin, direction and test).
    margin = 1e-5 * scale_m
    noise = 4e-6 * scale_m
    snap = 1e-9 * scale_m
    lo_t, hi_t = triangles_m.min(axis=1), triangles_m.max(axis=1)
    ext = hi_t - lo_t
    flat = ext <= 1e-12 * scale_m
    tri_axis = np.where(flat.any(axis=1), np.argmax(flat, axis=1), -1)
    tri_coord = np.where(tri_axis >= 0, lo_t[np.arange(len(lo_t)), np.maximum(tri_axis, 0)], np.nan)
    area = 0.5 * np.linalg.norm(np.cross(triangles_m[:, 1] - triangles_m[:, 0], triangles_m[:, 2] - triangles_m[:, 0]),
                                axis=1)

    reach = 2e-3 * scale_m  # grazing patches beyond this go to the ray tracer
    grow = reach + 2 * margin
    axis, split, child, boxes, empty, leaf_near = [], [], [], [], [], []
    every = np.arange(len(lo_t))
    stack = [(np.asarray(bounds_m[0], float).copy(), np.asarray(bounds_m[1], float).copy(), 0, -1, 0, every, every)]
    while stack:
        # A child's box lies in its parent's, so its triangles are among the parent's: each
        # node tests only those (a city's 10^4 triangles, not all of them per node).
        lo, hi, depth, parent, which, was_inside, was_near = stack.pop()
        node = len(axis)
        if parent >= 0:
            child[parent][which] = node
        inside = _meeting(lo_t, hi_t, was_inside, lo, hi, 0.0, True)  # meets the open box
        near = _meeting(lo_t, hi_t, was_near, lo, hi, grow, False)
        best = None
        if len(inside) and depth < max_depth:
            ax, c = tri_axis[inside], tri_coord[inside]
            cand = (ax >= 0) & (c > lo[np.maximum(ax, 0)]) & (c < hi[np.maximum(ax, 0)])
            if cand.any():
                # The plane whose triangles cover most of the box's cross-section: real walls
                # first, so the cuts through open space (a pillar's planes) stay in small boxes.
                sel = inside[cand]
                a_sel = ax[cand]
                o1 = np.where(a_sel == 0, 1, 0)
                o2 = np.where(a_sel == 2, 1, 2)
                ov1 = np.clip(np.minimum(hi_t[sel, o1], hi[o1]) - np.maximum(lo_t[sel, o1], lo[o1]), 0, None)
                ov2 = np.clip(np.minimum(hi_t[sel, o2], hi[o2]) - np.maximum(lo_t[sel, o2], lo[o2]), 0, None)
                box_ext = ext[sel, o1] * ext[sel, o2]
                covered = area[sel] * np.where(box_ext > 0, ov1 * ov2 / np.where(box_ext > 0, box_ext, 1), 0)
                section = (hi[o1] - lo[o1]) * (hi[o2] - lo[o2])
                keys, where = np.unique(np.column_stack([a_sel, c[cand]]), axis=0, return_inverse=True)
                score = np.bincount(where.reshape(-1), weights=covered / np.where(section > 0, section, 1))
                best = keys[np.argmax(score)]
        if best is None:
            axis.append(_LEAF)
            split.append(0.0)
            child.append([len(boxes), -1])
            boxes.append(np.stack([lo, hi]))
            empty.append(len(inside) == 0)
            leaf_near.append(near)
            continue
        a, c = int(best[0]), float(best[1])
        axis.append(a)
        split.append(c)
        child.append([-1, -1])
        hi_below, lo_above = hi.copy(), lo.copy()
        hi_below[a] = c
        lo_above[a] = c
        stack.append((lo_above, hi, depth + 1, node, 1, inside, near))
        stack.append((lo, hi_below, depth + 1, node, 0, inside, near))
    box = np.array(boxes).reshape(-1, 2, 3)

    # Per leaf face (row 6·leaf + 2·axis + side), against every triangle at once.
    L = len(box)
    f_leaf = np.repeat(np.arange(L), 6)
    f_ax = np.tile(np.repeat(np.arange(3), 2), L)
    f_side = np.tile(np.array([0, 1] * 3), L)
    f_c = box[f_leaf, f_side, f_ax]
    f_o1 = np.where(f_ax == 0, 1, 0)
    f_o2 = np.where(f_ax == 2, 1, 2)
    # Plane id of the triangles on each face's plane (anywhere on it): per axis the
    # triangles sorted by coordinate, a slice per face, then the exact test.
    face_plane = np.full(6 * L, -1, dtype=np.int64)
    for a in range(3):
        tri = np.flatnonzero(tri_axis == a)
        tri = tri[np.argsort(tri_coord[tri], kind="stable")]
        coord = tri_coord[tri]
        rows = np.flatnonzero(f_ax == a)
        i0 = np.searchsorted(coord, f_c[rows] - 2 * snap, side="left")
        i1 = np.searchsorted(coord, f_c[rows] + 2 * snap, side="right")
        for row, j0, j1 in zip(rows, i0, i1):
            if j1 > j0:
                sel = tri[j0:j1][np.abs(coord[j0:j1] - f_c[row]) <= snap]
                if len(sel):
                    pid = face_plane_id[sel]
                    face_plane[row] = pid[0] if pid.min() == pid.max() else -2
    # The (leaf face, triangle) tests, per leaf against the triangles that come within
    # `grow` of its box (every test below implies that), not 6 L x F dense arrays.
    near_f, near_t, on_f, on_t = [], [], [], []
    for leaf in range(L):
        cand = leaf_near[leaf]  # the triangles within `grow` of the leaf box, from the tree
        if len(cand) == 0:
            continue
        r = slice(6 * leaf, 6 * leaf + 6)
        ax_r, c_r, fp_r = f_ax[r], f_c[r][:, None], face_plane[r]
        lo_c, hi_c, pid_c = lo_t[cand], hi_t[cand], face_plane_id[cand]
        on = (tri_axis[cand][None, :] == ax_r[:, None]) & (np.abs(tri_coord[cand][None, :] - c_r) <= snap)
        lo_a, hi_a = lo_c.T[ax_r], hi_c.T[ax_r]  # (6, n) extents along each face's axis
        # Triangles of other planes within the margin beyond the face, near the face's patch.
        # (A triangle wholly on the leaf's side stays clear of a segment that keeps the margin
        # from the other faces, so only triangles reaching beyond count.)
        beyond = np.where(f_side[r][:, None] == 0, (hi_a >= c_r - margin) & (lo_a < c_r),
                          (lo_a <= c_r + margin) & (hi_a > c_r))

        def overlaps(o, pad, strict):  # triangle boxes against the leaf box (padded) on axes o
            lo_o, hi_o = lo_c.T[o], hi_c.T[o]
            b_lo, b_hi = box[leaf, 0, o][:, None] - pad, box[leaf, 1, o][:, None] + pad
            return (lo_o < b_hi) & (hi_o > b_lo) if strict else (lo_o <= b_hi) & (hi_o >= b_lo)

        o1, o2 = f_o1[r], f_o2[r]
        if empty[leaf]:  # only an empty leaf's legs are ever called clear: the others need no danger boxes
            near = beyond & (pid_c[None, :] != fp_r[:, None]) & overlaps(o1, grow, False) & overlaps(o2, grow, False)
            fi, ti = np.nonzero(near)
            near_f.append(fi + 6 * leaf)
            near_t.append(cand[ti])
        fi, ti = np.nonzero(on & overlaps(o1, 0.0, True) & overlaps(o2, 0.0, True))
        on_f.append(fi + 6 * leaf)
        on_t.append(cand[ti])
    empty_i = np.zeros(0, dtype=np.int64)
    near_f, near_t, on_f, on_t = ([empty_i] + x for x in (near_f, near_t, on_f, on_t))
    fi, ti = np.concatenate(near_f), np.concatenate(near_t)
    rect = np.column_stack([lo_t[ti, f_o1[fi]] - margin, hi_t[ti, f_o1[fi]] + margin,
                            lo_t[ti, f_o2[fi]] - margin, hi_t[ti, f_o2[fi]] + margin])
    # Binned along the face's first other axis: a query reads the boxes near its point only.
    n_rect = np.bincount(fi, minlength=6 * L)
    nb = np.clip(n_rect // 4, 1, 32)
    x0 = box[f_leaf, 0, f_o1] - grow
    x1 = box[f_leaf, 1, f_o1] + grow
    per = np.where(x1 > x0, nb / np.where(x1 > x0, x1 - x0, 1.0), 0.0)
    danger_bins = np.column_stack([x0, per])
    danger_first = np.concatenate([[0], np.cumsum(nb)]).astype(np.int64)
    b_lo = np.clip(np.floor((rect[:, 0] - grow - x0[fi]) * per[fi]), 0, nb[fi] - 1).astype(np.int64)
    b_hi = np.clip(np.floor((rect[:, 1] + grow - x0[fi]) * per[fi]), 0, nb[fi] - 1).astype(np.int64)
    counts = b_hi - b_lo + 1
    entry = np.repeat(np.arange(len(rect)), counts)
    gbin = danger_first[fi[entry]] + b_lo[entry] + np.arange(len(entry)) - np.repeat(np.cumsum(counts) - counts, counts)
    order = np.argsort(gbin, kind="stable")
    danger_m = rect[entry[order]]
    danger_start = np.concatenate([[0], np.cumsum(np.bincount(gbin, minlength=danger_first[-1]))]).astype(np.int64)
    # Surfaces on the face that overlap it: a segment leaving through them is stopped.
    fi, ti = np.concatenate(on_f), np.concatenate(on_t)
    pairs = np.unique(np.column_stack([fi, face_surface[ti]]), axis=0) if len(fi) else np.zeros((0, 2), np.int64)
    cover_surface = pairs[:, 1].astype(np.int64)
    cover_start = np.concatenate([[0], np.cumsum(np.bincount(pairs[:, 0], minlength=6 * L))]).astype(np.int64)
    # Product grid of the split planes: a point's leaf by three short lookups, not a descent.
    split_arr, axis_arr = np.array(split), np.array(axis)
    coords = [np.unique(np.concatenate([[bounds_m[0][a], bounds_m[1][a]], split_arr[axis_arr == a]])) for a in range(3)]
    n_buckets = 256
    bucket = np.zeros((3, n_buckets), dtype=np.int64)
    bucket_scale = np.zeros(3)
    for a, g in enumerate(coords):
        span = g[-1] - g[0]
        bucket_scale[a] = n_buckets / span if span > 0 else 0.0
        starts = g[0] + np.arange(n_buckets) / bucket_scale[a] if span > 0 else np.full(n_buckets, g[0])
        bucket[a] = np.clip(np.searchsorted(g, starts, side="right") - 1, 0, max(len(g) - 2, 0))
    cell_leaf = np.full([max(len(g) - 1, 1) for g in coords], -1, dtype=np.int64)
    for leaf in range(len(box)):
        lo_i = [int(np.searchsorted(coords[a], box[leaf, 0, a])) for a in range(3)]
        hi_i = [int(np.searchsorted(coords[a], box[leaf, 1, a])) for a in range(3)]
        cell_leaf[lo_i[0]:max(hi_i[0], lo_i[0] + 1), lo_i[1]:max(hi_i[1], lo_i[1] + 1),
                  lo_i[2]:max(hi_i[2], lo_i[2] + 1)] = leaf

    n = np.asarray(normal, dtype=np.float64)
    aligned = np.sum(np.abs(n) > 1e-12, axis=1) == 1
    s_axis = np.where(aligned, np.argmax(np.abs(n), axis=1), -1)
    s_coord = np.where(aligned, offset_m / np.where(aligned, n[np.arange(len(n)), np.maximum(s_axis, 0)], 1.0), np.nan)
    return FreeCells(
        box_m=np.ascontiguousarray(box),
        empty=np.array(empty, dtype=np.bool_), face_plane=face_plane.reshape(L, 6).astype(np.int64),
        danger_bins=danger_bins, danger_first=danger_first, danger_start=danger_start,
        danger_m=np.ascontiguousarray(danger_m, dtype=np.float64), cover_start=cover_start, cover_surface=cover_surface,
        grid_m=np.concatenate(coords), grid_start=np.cumsum([0] + [len(g) for g in coords]).astype(np.int64),
        bucket=bucket, bucket_scale=bucket_scale, cell_leaf=cell_leaf.reshape(-1),
        surface_axis=s_axis.astype(np.int64), surface_coord_m=s_coord.astype(np.float64),
        plane_id=np.asarray(plane_id, dtype=np.int64), margin_m=margin, noise_m=noise, reach_m=reach,
        snap_m=snap,
    )


@njit(cache=True, nogil=True)
def _meeting(lo_t, hi_t, idx, lo, hi, pad, strict):  # pragma: no cover - compiled
    """The rows of ``idx`` whose triangle box meets the box ``lo``–``hi``: the open box
    (``strict``), or the closed one grown by ``pad`` (the comparisons of the numpy form
    ``lo_t <= hi + pad`` and ``hi_t >= lo - pad``, in the same float arithmetic)."""
    out = np.empty(len(idx), dtype=np.int64)
    n = 0
    for i in idx:
        ok = True
        for a in range(3):
            if strict:
                if not (lo_t[i, a] < hi[a] and hi_t[i, a] > lo[a]):
                    ok = False
                    break
            elif not (lo_t[i, a] <= hi[a] + pad and hi_t[i, a] >= lo[a] - pad):
                ok = False
                break
        if ok:
            out[n] = i
            n += 1
    return out[:n]


@njit(cache=True, nogil=True)
def _locate_many(grid, start, bucket, scale, cell_leaf, points, snap, out):
    n_buckets = bucket.shape[1]
    for i in range(points.shape[0]):
        cell = 0
        for ax in range(3):  # the grid interval holding the point on each axis
            x = points[i, ax]
            lo, n = start[ax], start[ax + 1] - start[ax]
            ii = 0
            if n >= 2:
                fb = (x - grid[lo]) * scale[ax]
                ii = bucket[ax, 0 if fb < 0 else (n_buckets - 1 if fb > n_buckets - 1 else int(fb))]
                while ii < n - 2 and grid[lo + ii + 1] <= x:
                    ii += 1
            cell = cell * (n - 1 if n >= 2 else 1) + ii
        out[i] = cell_leaf[cell]


def locate_points(cells: FreeCells, points_m: np.ndarray) -> np.ndarray:
    """``(n,) int64``: a leaf whose closed box holds each point (points outside the box get
    a leaf at its border; the tests that use a leaf check what they rely on)."""
    out = np.empty(len(points_m), dtype=np.int64)
    c = cells
    _locate_many(c.grid_m, c.grid_start, c.bucket, c.bucket_scale, c.cell_leaf,
                 np.ascontiguousarray(points_m, dtype=np.float64), c.snap_m, out)
    return out
