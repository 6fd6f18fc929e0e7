"""Exact point-in-polygon tests for the surface outlines, compiled.

A surface outline (shell and holes) is flattened once into its boundary segments in the
surface's local (u, v) frame. A point intersects the polygon (interior or boundary, the
predicate of ``shapely.intersects``) when it lies on a segment or when a ray from it
towards +u crosses the boundary an odd number of times — counted over all rings
together, so a hole is simply more boundary (even-odd rule).

The counting is GEOS's ray-crossing rule (an upward edge includes its start and excludes
its end, a downward edge the reverse; horizontal edges only test on-segment), driven by
the sign of the orientation determinant computed as GEOS computes it: a floating-point
filter (Shewchuk's bound) decides almost every case, double-double arithmetic the rest.
The answer therefore equals shapely's point for point, boundary included.

Speed: a grid over each polygon's bounding box classifies every cell that no edge
touches as wholly inside or wholly outside, so most points are answered by one lookup;
a point in a cell near an edge runs the crossing count over the edges of its grid row
only (edges whose v-range misses the point can neither cross its ray nor touch it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numba import njit

_SPLITTER = 134217729.0  # 2^27 + 1: splits a double into two 26-bit halves (Dekker)
_FILTER_EPS = 1e-15  # relative error bound of the floating-point determinant (GEOS/JTS)
OUTSIDE, INSIDE, NEAR_EDGE = 0, 1, 2


@dataclass(frozen=True, slots=True)
class PolygonIndex:
    """S polygons as grids of classified cells over rows of boundary segments.

    Attributes
    ----------
    frame : (S, 4) float64
        ``(u0, v0, cells per metre along u, along v)`` of each polygon's grid.
    shape : (S, 4) int64
        ``(first cell, nu, nv, first row)``: cells ``first cell + j * nu + i``, rows
        ``first row + j``.
    cells : (num_cells,) uint8
        ``OUTSIDE``, ``INSIDE`` or ``NEAR_EDGE`` (an edge may touch the cell).
    row_start : (num_rows + 1,) int64
        Edges of row r are ``segments[row_start[r]:row_start[r + 1]]``.
    segments : (n, 4) float64
        ``(u1, v1, u2, v2)`` of the edges touching each row, rightmost first (by their
        larger u), so a count can stop at the first edge wholly left of the point.
    """

    frame: np.ndarray
    shape: np.ndarray
    cells: np.ndarray
    row_start: np.ndarray
    segments: np.ndarray


def _cell_of(x: np.ndarray, x0: float, per_m: float, n: int) -> np.ndarray:
    # The compiled query's formula: monotone in x, so an edge's rows cover its v-range.
    return np.clip(np.floor((x - x0) * per_m), 0, n - 1).astype(np.int64)


def index_polygons(polygons, cells_per_edge: float = 8.0, max_cells: int = 128,
                   plain: np.ndarray | None = None) -> PolygonIndex:
    """Classified grids and row-binned boundary segments of shapely polygons (holes included).

    Parameters
    ----------
    polygons : sequence of shapely.Polygon
    plain : (S,) bool, optional
        Polygons that get a single cell (all edges in one row): still exact, for those
        the caller rarely asks about (rectangles, decided by their box).
    cells_per_edge : float
        Grid cells per axis for each sqrt(edge): finer grids answer more points by lookup.
    max_cells : int
        Cells per axis at most.
    """
    S = len(polygons)
    frame = np.zeros((S, 4))
    shape = np.zeros((S, 4), dtype=np.int64)
    cells, rows, parts = [], [], []
    n_cells = n_rows = 0
    for i, poly in enumerate(polygons):
        rings = [shapely.get_coordinates(r) for r in (poly.exterior, *poly.interiors)]
        edges = [np.column_stack([xy[:-1], xy[1:]]) for xy in rings if len(xy) >= 2]
        seg = np.concatenate(edges) if edges else np.zeros((0, 4))
        u0, v0, u1, v1 = poly.bounds if not poly.is_empty else (0.0, 0.0, 0.0, 0.0)
        if plain is not None and plain[i] and len(seg):
            # One cell, every edge in its one row: what the general branch below gives, without
            # its per-edge work (thousands of facets of a furnished floor are plain).
            frame[i] = (u0, v0, 1.0 / (u1 - u0) if u1 > u0 else 0.0, 1.0 / (v1 - v0) if v1 > v0 else 0.0)
            shape[i] = (n_cells, 1, 1, n_rows)
            rows.append(np.array([len(seg)], dtype=np.int64))
            parts.append(seg[np.argsort(-np.maximum(seg[:, 0], seg[:, 2]), kind="stable")])
            cells.append(np.array([NEAR_EDGE], dtype=np.uint8))
            n_cells += 1
            n_rows += 1
            continue
        g = int(np.clip(np.ceil(cells_per_edge * np.sqrt(len(seg))), 1, max_cells))
        if plain is not None and plain[i]:
            g = 1
        nu = g if u1 > u0 else 1
        nv = g if v1 > v0 else 1
        per_u = nu / (u1 - u0) if u1 > u0 else 0.0
        per_v = nv / (v1 - v0) if v1 > v0 else 0.0
        frame[i] = (u0, v0, per_u, per_v)
        shape[i] = (n_cells, nu, nv, n_rows)
        lo_u, hi_u = np.minimum(seg[:, 0], seg[:, 2]), np.maximum(seg[:, 0], seg[:, 2])
        lo_v, hi_v = np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3])
        # Each edge in every row its v-range touches; within a row, rightmost first.
        r_lo, r_hi = _cell_of(lo_v, v0, per_v, nv), _cell_of(hi_v, v0, per_v, nv)
        counts = r_hi - r_lo + 1
        edge = np.repeat(np.arange(len(seg)), counts)
        row = r_lo[edge] + np.arange(len(edge)) - np.repeat(np.cumsum(counts) - counts, counts)
        order = np.lexsort((-hi_u[edge], row))
        rows.append(np.bincount(row, minlength=nv))
        parts.append(seg[edge[order]])
        # A cell no edge's box comes near is wholly on one side: its centre decides it.
        # The margin covers the rounding of the cell lookup.
        cu = (u1 - u0) / nu
        cv = (v1 - v0) / nv
        eps = 1e-9 * max(u1 - u0, v1 - v0, 1e-300)
        cu_lo = u0 + cu * np.arange(nu) - eps
        cv_lo = v0 + cv * np.arange(nv) - eps
        near = np.zeros((nv, nu), dtype=bool)
        i_lo = _cell_of(lo_u, u0, per_u, nu) - 1  # a cell either side of the lookup's: the exact
        i_hi = _cell_of(hi_u, u0, per_u, nu) + 2  # test below decides within the block
        j_lo, j_hi = r_lo - 1, r_hi + 2
        for e in range(len(seg)):
            a, b = max(i_lo[e], 0), min(i_hi[e], nu)
            c, d = max(j_lo[e], 0), min(j_hi[e], nv)
            near[c:d, a:b] |= ((lo_u[e] <= cu_lo[a:b] + cu + 2 * eps) & (hi_u[e] >= cu_lo[a:b]))[None, :] \
                & ((lo_v[e] <= cv_lo[c:d] + cv + 2 * eps) & (hi_v[e] >= cv_lo[c:d]))[:, None]
        state = np.full((nv, nu), NEAR_EDGE, dtype=np.uint8)
        jj, ii = np.nonzero(~near)
        if len(jj):
            inside = shapely.intersects_xy(poly, u0 + (ii + 0.5) * cu, v0 + (jj + 0.5) * cv)
            state[jj, ii] = np.where(inside, INSIDE, OUTSIDE)
        cells.append(state.reshape(-1))
        n_cells += nu * nv
        n_rows += nv
    row_start = np.concatenate([[0], np.cumsum(np.concatenate(rows) if rows else [])]).astype(np.int64)
    segments = np.concatenate(parts) if parts else np.zeros((0, 4))
    return PolygonIndex(frame=frame, shape=shape, cells=np.concatenate(cells) if cells else np.zeros(0, np.uint8),
                        row_start=row_start, segments=np.ascontiguousarray(segments, dtype=np.float64))


@njit(cache=True, nogil=True)
def _dd_add(xh: float, xl: float, yh: float, yl: float) -> tuple[float, float]:
    """Double-double x + y (GEOS ``DD::selfAdd``, operation for operation)."""
    S = xh + yh
    T = xl + yl
    e = S - xh
    f = T - xl
    s = S - e
    t = T - f
    s = (yh - e) + (xh - s)
    t = (yl - f) + (xl - t)
    e = s + T
    H = S + e
    h = e + (S - H)
    e = t + h
    zh = H + e
    return zh, e + (H - zh)


@njit(cache=True, nogil=True)
def _dd_mul(xh: float, xl: float, yh: float, yl: float) -> tuple[float, float]:
    """Double-double x · y (GEOS ``DD::selfMultiply``, Dekker's split)."""
    C = _SPLITTER * xh
    hx = C - xh
    c = _SPLITTER * yh
    hx = C - hx
    tx = xh - hx
    hy = c - yh
    C = xh * yh
    hy = c - hy
    ty = yh - hy
    c = ((((hx * hy - C) + hx * ty) + tx * hy) + tx * ty) + (xh * yl + xl * yh)
    zh = C + c
    return zh, c + (C - zh)


@njit(cache=True, nogil=True)
def orientation(p1x: float, p1y: float, p2x: float, p2y: float, qx: float, qy: float) -> int:
    """Sign of the turn p1 → p2 → q (+1 left, −1 right, 0 collinear), as GEOS computes it."""
    detleft = (p1x - qx) * (p2y - qy)
    detright = (p1y - qy) * (p2x - qx)
    det = detleft - detright
    # Filter: the rounded determinant has the right sign unless it is within the bound.
    if detleft > 0.0:
        if detright <= 0.0:
            return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
        detsum = detleft + detright
    elif detleft < 0.0:
        if detright >= 0.0:
            return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
        detsum = -detleft - detright
    else:
        return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
    if det >= _FILTER_EPS * detsum or -det >= _FILTER_EPS * detsum:
        return 1 if det > 0.0 else -1
    # Double-double: (p2 − p1) × (q − p2), ~106 bits (GEOS CGAlgorithmsDD::orientationIndex).
    dx1h, dx1l = _dd_add(p2x, 0.0, -p1x, 0.0)
    dy1h, dy1l = _dd_add(p2y, 0.0, -p1y, 0.0)
    dx2h, dx2l = _dd_add(qx, 0.0, -p2x, 0.0)
    dy2h, dy2l = _dd_add(qy, 0.0, -p2y, 0.0)
    ah, al = _dd_mul(dx1h, dx1l, dy2h, dy2l)
    bh, bl = _dd_mul(dy1h, dy1l, dx2h, dx2l)
    dh, dl = _dd_add(ah, al, -bh, -bl)
    if dh > 0.0 or (dh == 0.0 and dl > 0.0):
        return 1
    if dh < 0.0 or (dh == 0.0 and dl < 0.0):
        return -1
    return 0


@njit(cache=True, nogil=True)
def polygon_intersects(segments: np.ndarray, lo: int, hi: int, x: float, y: float) -> bool:
    """Whether (x, y) is inside or on the polygon whose segments are rows ``lo:hi``."""
    crossings = 0
    for i in range(lo, hi):
        x1 = segments[i, 0]
        y1 = segments[i, 1]
        x2 = segments[i, 2]
        y2 = segments[i, 3]
        if x1 < x and x2 < x:  # wholly left of the point: cannot cross the +x ray, nor can
            break  # the rest (a row's edges come rightmost first)
        if x == x2 and y == y2:  # on a vertex
            return True
        if y1 == y and y2 == y:  # horizontal edge at the point's height: on it or not counted
            if min(x1, x2) <= x <= max(x1, x2):
                return True
            continue
        # Upward edges include their start, downward edges their end: shared vertices count once.
        if (y1 > y and y2 <= y) or (y2 > y and y1 <= y):
            orient = orientation(x1, y1, x2, y2, x, y)
            if orient == 0:
                return True
            if y2 < y1:
                orient = -orient
            if orient > 0:
                crossings += 1
    return crossings % 2 == 1


@njit(cache=True, nogil=True)
def grid_cell(u: float, v: float, u0: float, v0: float, per_u: float, per_v: float, nu: int,
              nv: int) -> tuple[int, int]:
    """Column and row of the grid cell of (u, v), clamped to the grid."""
    fi = np.floor((u - u0) * per_u)
    fj = np.floor((v - v0) * per_v)
    i = 0 if fi < 0 else (nu - 1 if fi > nu - 1 else int(fi))
    j = 0 if fj < 0 else (nv - 1 if fj > nv - 1 else int(fj))
    return i, j


@njit(cache=True, nogil=True)
def polygon_contains(frame: np.ndarray, shape: np.ndarray, cells: np.ndarray, row_start: np.ndarray,
                     segments: np.ndarray, polygon: int, u: float, v: float) -> bool:
    """Whether (u, v) is inside or on polygon ``polygon`` of a :class:`PolygonIndex`.

    Kernels with a hot loop repeat these lines rather than call this: an array passed to a
    compiled function costs reference counting on every call.
    """
    p = polygon
    i, j = grid_cell(u, v, frame[p, 0], frame[p, 1], frame[p, 2], frame[p, 3], shape[p, 1], shape[p, 2])
    state = cells[shape[p, 0] + j * shape[p, 1] + i]
    if state != NEAR_EDGE:
        return state == INSIDE
    row = shape[p, 3] + j
    return polygon_intersects(segments, row_start[row], row_start[row + 1], u, v)


@njit(cache=True, nogil=True)
def _intersects_many(frame: np.ndarray, shape: np.ndarray, cells: np.ndarray, row_start: np.ndarray,
                     segments: np.ndarray, polygon: np.ndarray, u: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    for i in range(len(polygon)):
        out[i] = polygon_contains(frame, shape, cells, row_start, segments, polygon[i], u[i], v[i])


def intersects_xy(index: PolygonIndex, polygon: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Point-in-polygon (boundary included) of each point against its own polygon.

    Parameters
    ----------
    index : PolygonIndex
    polygon : (n,) int — which polygon each point is tested against
    u, v : (n,) float64 — local coordinates

    Returns
    -------
    (n,) bool
    """
    out = np.empty(len(polygon), dtype=np.bool_)
    _intersects_many(index.frame, index.shape, index.cells, index.row_start, index.segments,
                     np.ascontiguousarray(polygon, dtype=np.int64), np.ascontiguousarray(u, dtype=np.float64),
                     np.ascontiguousarray(v, dtype=np.float64), out)
    return out
