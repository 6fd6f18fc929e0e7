"""Order-1 visibility tables of virtual anchors, and the compiled kernels that read them.

For the image VA of an anchor A across a reflector, the specular point S of a point p is
parametrised by its position ``t`` along the reflector's line. The line is cut at the
projections onto it of every vertex of the wall arrangement in front of the wall — from
the VA (where the ray VA → S beyond S changes the first segment it meets) and, for
vertices between A and the line, from A (where the leg A → S changes from clear to
blocked). Between two cuts nothing changes: the interval is on the wall or not, its first
leg clear or not, and the ray beyond S meets one fixed segment first (or none). A point
is visible iff its ``t`` falls in an interval that is on the wall with a clear first leg
and it lies before that segment on the ray VA → p. Lines through a vertex are measure
zero: there the tables and the exact leg tests may differ.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.tracking.reflectors import COLLINEAR_TOL_M, Reflectors


def order1_table(refl: Reflectors, k: int, va: np.ndarray, anchor: np.ndarray, side: np.ndarray):
    """Events ``t_e`` along reflector k and, per interval ``[t_e, t_{e+1})``, ok and hit."""
    o, t = refl.origin_m[k], refl.tangent[k]
    h_a = float((anchor - o) @ side)
    if not h_a > 0:  # the anchor on the wall's line: no reflection
        return np.zeros(0), np.zeros(0, bool), np.zeros(0, np.int64)
    seg = refl.segments_m
    hs = (seg - o) @ side
    skip = np.all(np.abs(hs) <= COLLINEAR_TOL_M, axis=1)  # the reflector's own line
    x = refl.vertices_m
    hx = (x - o) @ side
    tol = COLLINEAR_TOL_M
    # second leg: vertices in front, seen from the VA; first leg: vertices between the anchor and the line
    front = hx >= -tol
    s2 = h_a / (h_a + hx[front])
    t2 = (va + s2[:, None] * (x[front] - va) - o) @ t
    low = (hx >= -tol) & (hx < h_a)
    s1 = h_a / (h_a - hx[low])
    t1 = (anchor + s1[:, None] * (x[low] - anchor) - o) @ t
    iv = refl.interval_m[refl.interval_start[k]:refl.interval_start[k + 1]]
    lo, hi = iv[0, 0], iv[-1, 1]
    ev = np.unique(np.concatenate([iv.ravel(), t1, t2]))
    ev = ev[(ev >= lo) & (ev <= hi)]
    mid = 0.5 * (ev[:-1] + ev[1:])
    on = np.any((mid[:, None] >= iv[None, :, 0]) & (mid[:, None] <= iv[None, :, 1]), axis=1)
    ok = np.zeros(len(ev), bool)
    hit = np.full(len(ev), -1, np.int64)
    if len(mid):
        s_xy = o + mid[:, None] * t
        clear = np.zeros(len(mid), bool)
        first = np.full(len(mid), -1, np.int64)
        _interval_kernel(s_xy, va, anchor, seg, skip, on, clear, first)
        ok[:-1], hit[:-1] = on & clear, first
    if not ok.any():  # never reached from the anchor: no table, never visible
        return np.zeros(0), np.zeros(0, bool), np.zeros(0, np.int64)
    return ev, ok, hit


@njit(cache=True, nogil=True)
def _touches(ax, ay, bx, by, px, py, qx, qy):
    """Closed segments a-b and p-q share a point (orientation tests and box overlap)."""
    if max(ax, bx) < min(px, qx) or max(px, qx) < min(ax, bx) or max(ay, by) < min(py, qy) or max(py, qy) < min(ay, by):
        return False
    o1 = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
    o2 = (bx - ax) * (qy - ay) - (by - ay) * (qx - ax)
    o3 = (qx - px) * (ay - py) - (qy - py) * (ax - px)
    o4 = (qx - px) * (by - py) - (qy - py) * (bx - px)
    return (np.sign(o1) * np.sign(o2) <= 0.0) and (np.sign(o3) * np.sign(o4) <= 0.0)


@njit(cache=True, nogil=True)
def _interval_kernel(s_xy, va, anchor, seg, skip, on, clear, first):
    """Per specular point S: is anchor → S clear, and which segment does the ray VA → S meet beyond S."""
    for i in range(s_xy.shape[0]):
        if not on[i]:
            continue
        sx, sy = s_xy[i, 0], s_xy[i, 1]
        blocked = False
        for w in range(seg.shape[0]):
            if not skip[w] and _touches(anchor[0], anchor[1], sx, sy, seg[w, 0, 0], seg[w, 0, 1], seg[w, 1, 0], seg[w, 1, 1]):
                blocked = True
                break
        clear[i] = not blocked
        if blocked:
            continue
        dx, dy = sx - va[0], sy - va[1]
        best, arg = np.inf, -1
        for w in range(seg.shape[0]):
            if skip[w]:
                continue
            ex, ey = seg[w, 1, 0] - seg[w, 0, 0], seg[w, 1, 1] - seg[w, 0, 1]
            den = dx * ey - dy * ex
            if den == 0.0:
                continue
            qx, qy = seg[w, 0, 0] - sx, seg[w, 0, 1] - sy
            lam = (qx * ey - qy * ex) / den  # along the ray beyond S (in units of |S − VA|)
            mu = (qx * dy - qy * dx) / den  # along the segment
            if lam > 0.0 and 0.0 <= mu <= 1.0 and lam < best:
                best, arg = lam, w
        first[i] = arg


@njit(cache=True, nogil=True, fastmath=True)
def delay_kernel(px, py, dz2, va, anchor_index, delay):
    """``delay[v, i] = |VA_v − p_i| / c`` with the anchor-tag height difference (3-D)."""
    inv_c = 1.0 / SPEED_OF_LIGHT_M_S
    for v in range(va.shape[0]):
        vx, vy, h2 = va[v, 0], va[v, 1], dz2[anchor_index[v]]
        row = delay[v]
        for i in range(px.shape[0]):
            dx, dy = px[i] - vx, py[i] - vy
            row[i] = np.sqrt(dx * dx + dy * dy + h2) * inv_c


@njit(cache=True, nogil=True)
def visible_kernel(px, py, va, side, origin, tangent, start, ev, ok, hit, bin_start, first, seg, visible):
    """Order-1 visibility of every (VA, point) pair from the tables (exact arithmetic: no fastmath)."""
    n = px.shape[0]
    cand = np.empty(n, np.bool_)
    for v in range(va.shape[0]):
        e0, e1 = start[v], start[v + 1]
        if e1 - e0 < 2:
            continue
        vx, vy = va[v, 0], va[v, 1]
        ox, oy, nx, ny, tx, ty = origin[v, 0], origin[v, 1], side[v, 0], side[v, 1], tangent[v, 0], tangent[v, 1]
        hv = (vx - ox) * nx + (vy - oy) * ny
        t_lo, t_hi = ev[e0], ev[e1 - 1]
        ax, ay = ox + t_lo * tx - vx, oy + t_lo * ty - vy  # the window's ends, from the VA
        bx, by = ox + t_hi * tx - vx, oy + t_hi * ty - vy
        for i in range(n):  # branch-free (vectorised) prefilter: in front of the wall, inside the VA's wedge
            dx, dy = px[i] - vx, py[i] - vy
            cand[i] = ((px[i] - ox) * nx + (py[i] - oy) * ny > 0.0) & ((ax * dy - ay * dx) * (bx * dy - by * dx) <= 0.0)
        g0, nb = bin_start[v], bin_start[v + 1] - bin_start[v]
        scale = nb / (t_hi - t_lo) if t_hi > t_lo else 0.0
        row = visible[v]
        for i in range(n):
            if not cand[i]:
                continue
            hp = (px[i] - ox) * nx + (py[i] - oy) * ny
            s = hv / (hv - hp)
            ts = (vx + s * (px[i] - vx) - ox) * tx + (vy + s * (py[i] - vy) - oy) * ty
            if ts < t_lo or ts > t_hi:
                continue
            # the interval ev[lo] <= ts < ev[lo + 1]: a uniform bin, then a short scan
            g = min(int((ts - t_lo) * scale), nb - 1)
            lo = e0 + first[g0 + g]
            while lo + 2 < e1 and ev[lo + 1] <= ts:
                lo += 1
            if not ok[lo]:
                continue
            w = hit[lo]
            if w < 0:
                row[i] = True
                continue
            ex, ey = seg[w, 1, 0] - seg[w, 0, 0], seg[w, 1, 1] - seg[w, 0, 1]
            dx, dy = px[i] - vx, py[i] - vy
            lam = ((seg[w, 0, 0] - vx) * ey - (seg[w, 0, 1] - vy) * ex) / (dx * ey - dy * ex)
            row[i] = lam > 1.0  # p before the segment the ray meets beyond S


def event_bins(start: np.ndarray, event_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per VA, 4 uniform bins per event over its events' range, each holding the last event at or
    before the bin's start (relative to the VA's first): a lookup instead of a binary search."""
    n_ev = np.diff(start)
    n_bins = np.where(n_ev >= 2, 4 * n_ev, 0)
    bin_start = np.concatenate([[0], np.cumsum(n_bins)]).astype(np.int64)
    first = np.zeros(int(bin_start[-1]), np.int64)
    for v in np.flatnonzero(n_bins):
        ev = event_t[start[v]:start[v + 1]]
        edges = ev[0] + (ev[-1] - ev[0]) * np.arange(n_bins[v]) / n_bins[v]
        first[bin_start[v]:bin_start[v + 1]] = np.searchsorted(ev, edges, side="right") - 1
    return bin_start, np.maximum(first, 0)
