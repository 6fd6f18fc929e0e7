"""Vectorised queries on sets of 2D segments: do moves cross walls, how far is the nearest,
is a point inside the region a set of rings bounds.

Orientation tests on candidate pairs from a uniform grid of cells; they agree with
GEOS's ``intersects`` on the segments. Semantics: a zero-length move crosses nothing; a
move that touches a wall (ends on it, starts on it, grazes an end point or slides along
it) crosses it. :meth:`SegmentGrid.hits` lists every (move, wall) pair;
:meth:`SegmentGrid.crosses` answers per move with a compiled walk over the same cells and
the same float64 orientation arithmetic, so the two agree bit for bit.

:class:`RegionRaster` answers GEOS's ``contains_xy`` on a polygonal region from a raster
of cells marked inside, outside or boundary: only points in boundary cells reach GEOS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numba import njit
from scipy import ndimage

from raytrack.errors import InputError

SIDE_PER_SQRT_WALL = 3.0
"""Grid cells per side per √(wall count) of the segment index."""


def _orient(ax, ay, bx, by, cx, cy):
    """Twice the signed area of triangle (a, b, c): > 0 when c is left of a→b."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def segments_touch(a: np.ndarray, b: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``(n,)`` bool: closed segments a→b and p→q share a point (rows paired, ``(n, 2)`` each).

    Orientation signs decide proper and touching crossings; the bounding-box overlap
    rules out collinear segments that are disjoint along their common line.
    """
    return _touch(a[:, 0], a[:, 1], b[:, 0], b[:, 1], p[:, 0], p[:, 1], q[:, 0], q[:, 1])


def _touch(ax, ay, bx, by, px, py, qx, qy):
    box = ((np.minimum(ax, bx) <= np.maximum(px, qx)) & (np.minimum(px, qx) <= np.maximum(ax, bx))
           & (np.minimum(ay, by) <= np.maximum(py, qy)) & (np.minimum(py, qy) <= np.maximum(ay, by)))
    o1 = np.sign(_orient(ax, ay, bx, by, px, py))
    o2 = np.sign(_orient(ax, ay, bx, by, qx, qy))
    o3 = np.sign(_orient(px, py, qx, qy, ax, ay))
    o4 = np.sign(_orient(px, py, qx, qy, bx, by))
    return box & (o1 * o2 <= 0) & (o3 * o4 <= 0)


_TWO_63 = 9.223372036854775808e18


@njit(cache=True, nogil=True)
def _cell_index(v, n):
    """``clip(v.astype(int64), 0, n - 1)`` as numpy computes it (x86): truncation toward
    zero, and NaN or |v| >= 2**63 (which cast to the int64 minimum) to 0. A move that far
    out can get a negative cell span (``hits`` then raises); the walk visits no cells."""
    if v >= 1.0 and v < _TWO_63:
        i = int(v)
        return i if i < n else n - 1
    return 0


@njit(cache=True, nogil=True)
def _sign(v):
    """``np.sign``: ±1, 0 and NaN as given."""
    if v > 0.0:
        return 1.0
    if v < 0.0:
        return -1.0
    return v


@njit(cache=True, nogil=True)
def _orient_one(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)  # _orient, term for term


@njit(cache=True, nogil=True)
def _touch_one(ax, ay, bx, by, px, py, qx, qy):
    """:func:`_touch` for one pair, with the same float64 operations.

    NaN anywhere makes an orientation NaN, so the verdict is False whichever way the box
    comparisons (``min``/``max`` here, NaN-propagating ``np.minimum`` there) go.
    """
    if not (min(ax, bx) <= max(px, qx) and min(px, qx) <= max(ax, bx)
            and min(ay, by) <= max(py, qy) and min(py, qy) <= max(ay, by)):
        return False
    if not (_sign(_orient_one(ax, ay, bx, by, px, py)) * _sign(_orient_one(ax, ay, bx, by, qx, qy)) <= 0.0):
        return False
    return _sign(_orient_one(px, py, qx, qy, ax, ay)) * _sign(_orient_one(px, py, qx, qy, bx, by)) <= 0.0


@njit(cache=True, nogil=True)
def _crosses_kernel(a, b, walls, origin, inv, start, items, ny, max_cells, out):
    """out[i] = move a[i]→b[i] touches a wall: the candidates of :meth:`SegmentGrid.hits`
    (its cells, or every wall for a move over more than ``max_cells``), first hit wins."""
    nx = (start.shape[0] - 1) // ny
    ox, oy = origin[0], origin[1]
    for i in range(a.shape[0]):
        out[i] = False
        if a[i, 0] == b[i, 0] and a[i, 1] == b[i, 1]:  # zero-length: crosses nothing
            continue
        ax, ay, bx, by = a[i, 0] - ox, a[i, 1] - oy, b[i, 0] - ox, b[i, 1] - oy
        ix0, ix1 = _cell_index(min(ax, bx) * inv, nx), _cell_index(max(ax, bx) * inv, nx)
        iy0, iy1 = _cell_index(min(ay, by) * inv, ny), _cell_index(max(ay, by) * inv, ny)
        if (ix1 - ix0 + 1) * (iy1 - iy0 + 1) > max_cells:  # long move: every wall
            for w in range(walls.shape[0]):
                if _touch_one(ax, ay, bx, by, walls[w, 0, 0] - ox, walls[w, 0, 1] - oy,
                              walls[w, 1, 0] - ox, walls[w, 1, 1] - oy):
                    out[i] = True
                    break
            continue
        for cx in range(ix0, ix1 + 1):
            for cy in range(iy0, iy1 + 1):
                c = cx * ny + cy
                for k in range(start[c], start[c + 1]):
                    w = items[k]
                    if _touch_one(ax, ay, bx, by, walls[w, 0, 0] - ox, walls[w, 0, 1] - oy,
                                  walls[w, 1, 0] - ox, walls[w, 1, 1] - oy):
                        out[i] = True
                        break
                if out[i]:
                    break
            if out[i]:
                break


@dataclass(frozen=True, slots=True)
class SegmentGrid:
    """Uniform grid over wall segments: cell → segments (CSR), for candidate pairs."""

    origin: np.ndarray
    cell_m: float
    shape: tuple[int, int]
    start: np.ndarray
    items: np.ndarray

    MAX_CELLS_PER_MOVE = 64
    MAX_RINGS = 8
    CHUNK_PAIRS = 1 << 20

    @classmethod
    def build(cls, walls: np.ndarray) -> "SegmentGrid":
        if len(walls) == 0:
            return cls(np.zeros(2), 1.0, (1, 1), np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64))
        lo, hi = walls.reshape(-1, 2).min(axis=0), walls.reshape(-1, 2).max(axis=0)
        side = int(min(512, max(1, np.ceil(SIDE_PER_SQRT_WALL * np.sqrt(len(walls))))))
        cell = max(float((hi - lo).max()) / side, 1e-6)
        shape = (int((hi[0] - lo[0]) / cell) + 1, int((hi[1] - lo[1]) / cell) + 1)
        grid = cls(lo, cell, shape, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        p, q = walls[:, 0] - lo, walls[:, 1] - lo
        seg_id, cells, _ = grid._cells(p, q, np.inf)
        # Keep the cells the segment passes through, not its whole bounding box: a cell
        # (grown by a margin) is missed when all four corners lie strictly on one side.
        cx, cy = (cells // shape[1]) * cell, (cells % shape[1]) * cell
        margin = 1e-6 * cell
        side_sign = []
        for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
            kx = cx + dx * (cell + 2 * margin) - margin
            ky = cy + dy * (cell + 2 * margin) - margin
            side_sign.append(np.sign(_orient(p[seg_id, 0], p[seg_id, 1], q[seg_id, 0], q[seg_id, 1], kx, ky)))
        side_sign = np.stack(side_sign)
        through = ~(np.all(side_sign > 0, axis=0) | np.all(side_sign < 0, axis=0))
        seg_id, cells = seg_id[through], cells[through]
        order = np.argsort(cells, kind="stable")
        start = np.searchsorted(cells[order], np.arange(shape[0] * shape[1] + 1))
        return cls(lo, cell, shape, start.astype(np.int64), seg_id[order])

    def _cells(self, a: np.ndarray, b: np.ndarray, max_cells: float):
        """(row, cell) pairs covering each row's bounding box (local coordinates), and the
        rows spanning more than ``max_cells`` cells (left out of the pairs)."""
        nx, ny = self.shape
        inv = 1.0 / self.cell_m
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        ix0 = np.clip((lo[:, 0] * inv).astype(np.int64), 0, nx - 1)
        iy0 = np.clip((lo[:, 1] * inv).astype(np.int64), 0, ny - 1)
        wx = np.clip((hi[:, 0] * inv).astype(np.int64), 0, nx - 1) - ix0 + 1
        wy = np.clip((hi[:, 1] * inv).astype(np.int64), 0, ny - 1) - iy0 + 1
        count = wx * wy
        single = count == 1
        big = count > max_cells
        multi = np.flatnonzero(~single & ~big)
        rows = [np.flatnonzero(single)]
        cells = [ix0[rows[0]] * ny + iy0[rows[0]]]
        if len(multi):
            cm = count[multi]
            row = np.repeat(multi, cm)
            off = np.arange(len(row)) - np.repeat(np.cumsum(cm) - cm, cm)
            wyr = wy[row]
            rows.append(row)
            cells.append((ix0[row] + off // wyr) * ny + iy0[row] + off % wyr)
        return np.concatenate(rows), np.concatenate(cells), np.flatnonzero(big)

    def hits(self, a: np.ndarray, b: np.ndarray, walls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(move, wall) index pairs where move a→b touches the wall (may repeat)."""
        if len(a) != len(b):
            raise InputError(f"a_xy and b_xy must have the same length, got {len(a)} and {len(b)}")
        moving = np.flatnonzero((a[:, 0] != b[:, 0]) | (a[:, 1] != b[:, 1]))
        if len(moving) == 0 or len(walls) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        a0, b0 = a[moving] - self.origin, b[moving] - self.origin  # local coordinates: smaller rounding
        row, cell, big = self._cells(a0, b0, self.MAX_CELLS_PER_MOVE)
        n_in = self.start[cell + 1] - self.start[cell]
        occupied = n_in > 0
        row, cell, n_in = row[occupied], cell[occupied], n_in[occupied]
        m = np.repeat(row, n_in)
        off = np.arange(len(m)) - np.repeat(np.cumsum(n_in) - n_in, n_in)
        w = self.items[np.repeat(self.start[cell], n_in) + off]
        if len(big):  # long moves: every wall
            m = np.concatenate([m, np.repeat(big, len(walls))])
            w = np.concatenate([w, np.tile(np.arange(len(walls)), len(big))])
        ax, ay, bx, by = a0[:, 0].copy(), a0[:, 1].copy(), b0[:, 0].copy(), b0[:, 1].copy()
        px, py = walls[:, 0, 0] - self.origin[0], walls[:, 0, 1] - self.origin[1]
        qx, qy = walls[:, 1, 0] - self.origin[0], walls[:, 1, 1] - self.origin[1]
        out_m, out_w = [], []
        for s in range(0, len(m), self.CHUNK_PAIRS):
            mm, ww = m[s:s + self.CHUNK_PAIRS], w[s:s + self.CHUNK_PAIRS]
            hit = _touch(ax[mm], ay[mm], bx[mm], by[mm], px[ww], py[ww], qx[ww], qy[ww])
            out_m.append(moving[mm[hit]])
            out_w.append(ww[hit])
        if not out_m:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return np.concatenate(out_m), np.concatenate(out_w)

    def crosses(self, a: np.ndarray, b: np.ndarray, walls: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: move a→b touches some wall — the moves :meth:`hits` lists, bit for bit.

        A compiled walk over the same cells (every wall for moves over more than
        ``MAX_CELLS_PER_MOVE`` cells) with the same orientation arithmetic, stopping at
        the first hit.
        """
        if len(a) != len(b):
            raise InputError(f"a_xy and b_xy must have the same length, got {len(a)} and {len(b)}")
        out = np.zeros(len(a), dtype=bool)
        if len(a) and len(walls):
            _crosses_kernel(np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64),
                            np.ascontiguousarray(walls, dtype=np.float64), self.origin, 1.0 / self.cell_m,
                            self.start, self.items, self.shape[1], self.MAX_CELLS_PER_MOVE, out)
        return out

    def nearest(self, points: np.ndarray, walls: np.ndarray) -> np.ndarray:
        """``(n,)`` exact distance to the nearest wall, searching square rings of cells.

        After the rings up to r around a point's cell, every unseen segment lies outside
        that square, so the search stops once the best distance is within the square.
        """
        out = np.full(len(points), np.inf)
        if len(walls) == 0 or len(points) == 0:
            return out
        nx, ny = self.shape
        h = self.cell_m
        p = points - self.origin
        ci = np.floor(p / h).astype(np.int64)
        a, d = walls[:, 0] - self.origin, walls[:, 1] - walls[:, 0]
        dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
        px, py, ax, ay, dx, dy = p[:, 0].copy(), p[:, 1].copy(), a[:, 0].copy(), a[:, 1].copy(), d[:, 0], d[:, 1]
        active = np.arange(len(points))
        for r in range(self.MAX_RINGS + 1):
            if r == self.MAX_RINGS:  # far from every wall: all segments, in chunks
                step = max(1, self.CHUNK_PAIRS // len(walls))
                for k in range(0, len(active), step):
                    rows = active[k:k + step]
                    q = p[rows, None, :] - a[None]
                    t = np.clip((q[..., 0] * d[:, 0] + q[..., 1] * d[:, 1]) / dd, 0.0, 1.0)
                    dist = np.hypot(q[..., 0] - t * d[:, 0], q[..., 1] - t * d[:, 1]).min(axis=1)
                    out[rows] = np.minimum(out[rows], dist)
                break
            ring = np.array([(dx, dy) for dx in range(-r, r + 1) for dy in range(-r, r + 1)
                             if max(abs(dx), abs(dy)) == r], dtype=np.int64)
            cx = ci[active, 0, None] + ring[None, :, 0]
            cy = ci[active, 1, None] + ring[None, :, 1]
            inside = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
            row = np.broadcast_to(active[:, None], cx.shape)[inside]
            cell = cx[inside] * ny + cy[inside]
            n_in = self.start[cell + 1] - self.start[cell]
            m = np.repeat(row, n_in)
            off = np.arange(len(m)) - np.repeat(np.cumsum(n_in) - n_in, n_in)
            w = self.items[np.repeat(self.start[cell], n_in) + off]
            if len(m):  # m is sorted (active is, and each point's cells are consecutive)
                qx, qy, wx, wy = px[m] - ax[w], py[m] - ay[w], dx[w], dy[w]
                t = np.clip((qx * wx + qy * wy) / dd[w], 0.0, 1.0)
                first = np.flatnonzero(np.r_[True, m[1:] != m[:-1]])
                dist2 = np.minimum.reduceat((qx - t * wx) ** 2 + (qy - t * wy) ** 2, first)
                out[m[first]] = np.minimum(out[m[first]], np.sqrt(dist2))
            # distance from the point to the border of the searched square: a lower bound for the rest
            lo, hi = (ci[active] - r) * h, (ci[active] + r + 1) * h
            bound = np.minimum(p[active] - lo, hi - p[active]).min(axis=1)
            covers = (ci[active, 0] - r <= 0) & (ci[active, 0] + r >= nx - 1) \
                & (ci[active, 1] - r <= 0) & (ci[active, 1] + r >= ny - 1)
            active = active[(out[active] > bound) & ~covers]
            if len(active) == 0:
                break
        return out


RASTER_CELL_M = 0.05
"""Finest cell side of a :class:`RegionRaster`, metres."""

RASTER_MAX_CELLS = 2_000_000
"""Most cells of a :class:`RegionRaster` (int8 each: 2 MB); large regions get coarser cells."""

RASTER_MARGIN = 1e-3
"""Cells are grown by this share of a side before a boundary segment is tested against them:
far above the rounding of (x − origin) / cell, so a point never lands in a cell the
boundary misses only by rounding."""

OUTSIDE, INSIDE, BOUNDARY = 0, 1, 2


@njit(cache=True, nogil=True)
def _mark_boundary(seg, margin, state):
    """state[i, j] = BOUNDARY for each cell (grown by ``margin``) a segment meets.

    seg : (S, 4) float64, ``[u0, v0, u1, v1]`` in cell units. Column by column: the
    segment's part over the (grown) column spans ``[min(va, vb), max(va, vb)]`` in v.
    """
    nx, ny = state.shape
    for k in range(seg.shape[0]):
        u0, v0, u1, v1 = seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3]
        ulo, uhi = min(u0, u1), max(u0, u1)
        for i in range(max(int(np.floor(ulo - margin)), 0), min(int(np.floor(uhi + margin)), nx - 1) + 1):
            xa, xb = max(ulo, i - margin), min(uhi, i + 1 + margin)
            va, vb = v0, v1
            if u1 != u0:
                va = v0 + (xa - u0) / (u1 - u0) * (v1 - v0)
                vb = v0 + (xb - u0) / (u1 - u0) * (v1 - v0)
            j0 = max(int(np.floor(min(va, vb) - margin)), 0)
            j1 = min(int(np.floor(max(va, vb) + margin)), ny - 1)
            for j in range(j0, j1 + 1):
                state[i, j] = BOUNDARY


@njit(cache=True, nogil=True)
def _raster_lookup(points, origin, inv, state, out, pending):
    """out[i] from the cell of points[i] (outside the raster: False); boundary cells'
    points go to ``pending``, whose length is returned."""
    nx, ny = state.shape
    k = 0
    for i in range(points.shape[0]):
        u = (points[i, 0] - origin[0]) * inv
        v = (points[i, 1] - origin[1]) * inv
        out[i] = False
        if u >= 0.0 and u < nx and v >= 0.0 and v < ny:  # False for NaN
            s = state[int(u), int(v)]
            if s == INSIDE:
                out[i] = True
            elif s == BOUNDARY:
                pending[k] = i
                k += 1
    return k


@dataclass(frozen=True, slots=True, eq=False)
class RegionRaster:
    """``shapely.contains_xy(region, x, y)`` from a raster, bit for bit.

    Every cell is OUTSIDE, INSIDE or BOUNDARY. A cell that no segment of the region's
    rings (exterior and interiors of every polygon) meets, even grown by
    ``RASTER_MARGIN``, lies off the boundary, so all its points share one verdict:
    GEOS's for one cell per 4-connected component of such cells. Points in BOUNDARY
    cells are asked of GEOS; points off the raster (one empty cell beyond the region's
    bounds) are outside. Regions that are not polygons go to GEOS whole.

    Attributes
    ----------
    region : shapely geometry
        Prepared.
    origin : (2,) float64
        World XY of cell (0, 0)'s lower corner, metres.
    cell_m : float
        Cell side, metres.
    state : (nx, ny) int8 or None
        Cell verdicts (None: no raster).
    """

    region: object
    origin: np.ndarray
    cell_m: float
    state: np.ndarray | None

    @classmethod
    def build(cls, region, cell_m: float = RASTER_CELL_M, max_cells: int = RASTER_MAX_CELLS) -> "RegionRaster":
        shapely.prepare(region)
        if shapely.is_empty(region):
            return cls(region, np.zeros(2), 1.0, np.zeros((1, 1), dtype=np.int8))
        parts = shapely.get_parts(region)
        if not np.all(shapely.get_type_id(parts) == shapely.GeometryType.POLYGON):
            return cls(region, np.zeros(2), 1.0, None)
        xy, ring = shapely.get_coordinates(shapely.get_rings(parts), return_index=True)
        if not np.isfinite(xy).all():
            return cls(region, np.zeros(2), 1.0, None)
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        ext = hi - lo
        cell = max(float(cell_m), float(np.sqrt(ext[0] * ext[1] / max_cells)), float(ext.max()) / max_cells, 1e-9)
        origin = lo - cell  # one empty cell beyond the bounds on every side
        shape = (int(ext[0] / cell) + 3, int(ext[1] / cell) + 3)
        same = ring[1:] == ring[:-1]
        inv = 1.0 / cell
        uv = (xy - origin) * inv
        seg = np.concatenate([uv[:-1][same], uv[1:][same]], axis=1)
        state = np.zeros(shape, dtype=np.int8)
        _mark_boundary(seg, RASTER_MARGIN, state)
        label, n = ndimage.label(state != BOUNDARY)  # 4-connected
        member = np.zeros(n + 1, dtype=np.int64)
        member[label.ravel()] = np.arange(label.size)  # some cell of each component
        i, j = np.divmod(member[1:], shape[1])
        inside = shapely.contains_xy(region, origin[0] + (i + 0.5) * cell, origin[1] + (j + 0.5) * cell)
        verdict = np.concatenate([[BOUNDARY], np.where(inside, INSIDE, OUTSIDE)]).astype(np.int8)
        return cls(region, origin, cell, verdict[label])

    def contains(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: points ``(n, 2)`` strictly inside the region (on the boundary: False)."""
        p = np.ascontiguousarray(points, dtype=np.float64)
        if self.state is None:
            return shapely.contains_xy(self.region, p[:, 0], p[:, 1])
        out = np.empty(len(p), dtype=bool)
        pending = np.empty(len(p), dtype=np.int64)
        k = _raster_lookup(p, self.origin, 1.0 / self.cell_m, self.state, out, pending)
        if k:
            idx = pending[:k]
            out[idx] = shapely.contains_xy(self.region, p[idx, 0], p[idx, 1])
        return out
