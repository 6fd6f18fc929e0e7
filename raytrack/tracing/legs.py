"""Which legs of candidate paths need a ray query at all: lengths and the cell prefilter.

A candidate path TX → p1 → … → pk → RX is valid only if every leg is at least
``min_segment_m`` long and no face other than those on its end points' own planes lies
on any leg. Most legs are decided here without a ray query, exactly as the query would
decide them (``occlusion.segment_hits``: its float32 round-off is ~3e-7 of the building
size, the margin ``FreeCells.margin_m`` 1e-5):

*clear* — both ends in one empty leaf, every face of the leaf at least the margin away
except an end point's own plane, and where the leg runs within the margin of that plane
(arc length ≤ margin / cos θ from the end) no triangle of another plane lies beyond it.
The distance to a plane is linear along a segment, so the end points bound the leg.

*blocked* — followed from one end through the leaves, the leg crosses a leaf face, with
both ends at least the margin (plus the walk's step) off that face's plane, at a point
inside a surface lying on the face by the margin over cos θ. The walk's self-hits near
an own plane happen only where the leg is within the round-off band of it
(``noise_m``); bounding that stretch to a few walk steps, well before the crossing,
means the walk meets the wall before it gives up.

Everything else is left to the ray query (``QUERY``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from raytrack.tracing.polygon import INSIDE, grid_cell
from raytrack.tracing.scene import TraceScene

QUERY, CLEAR, BLOCKED = 0, 1, 2
_WALK_STEPS = 6  # own-plane self-hits a blocked leg may cost the walk before its wall (it gives up after 8)
_MARCH_LEAVES = 4  # leaves a blocked leg is followed through, looking for its wall


@njit(cache=True, nogil=True, error_model="numpy")
def _classify(grid, g_start, bucket, b_scale, cell_leaf, box, empty, face_plane, danger_bins, danger_first,
              danger_start, danger, cover_start, cover_surface, surface_axis, surface_coord, plane_id,
              margin, noise, reach, snap,
              normal, offset, origin, u_axis, v_axis, uv_min, uv_max, is_rect, frame, shape, cells,
              tx, tx_leaf, rx, rx_leaf, rx_index, pts, surf, min_seg, eps, decide_blocked, valid, status):
    """Fill ``valid (m,)`` and ``status (m, k + 1)`` for candidate paths.

    One flat loop over small scratch vectors: compiled helpers taking arrays would cost
    reference counting per call.
    """
    m, k = surf.shape
    n_buckets = bucket.shape[1]
    V = np.empty((k + 2, 3))  # the candidate's polyline TX, p1 … pk, RX
    vs = np.empty(k + 2, dtype=np.int64)  # surface of each vertex (−1: TX, RX)
    vl = np.empty(k + 2, dtype=np.int64)  # a leaf holding it
    D = np.empty(3)  # leg direction, a → b, unnormalised
    X = np.empty(3)  # a crossing point
    zone = np.empty(2)
    for i in range(m):
        r = rx_index[i]
        for ax in range(3):
            V[0, ax] = tx[ax]
            V[k + 1, ax] = rx[r, ax]
            for j in range(k):
                V[j + 1, ax] = pts[i, j, ax]
        vs[0], vs[k + 1], vl[0], vl[k + 1] = -1, -1, tx_leaf, rx_leaf[r]
        ok = True
        for leg in range(k + 1):  # lengths as numpy's norm computes them: the same cut
            e0, e1, e2 = V[leg + 1, 0] - V[leg, 0], V[leg + 1, 1] - V[leg, 1], V[leg + 1, 2] - V[leg, 2]
            if not np.sqrt((e0 * e0 + e1 * e1) + e2 * e2) >= min_seg:
                ok = False
        valid[i] = ok
        if not ok:
            continue
        # The leaf of each interaction point, entered towards the next vertex: both legs at a
        # reflection lie on one side of its plane, so one leaf serves both. (Any leaf whose
        # closed box holds the point would do: the tests below check what they rely on.)
        for j in range(1, k + 1):
            vs[j] = surf[i, j - 1]
            cell = 0
            for ax in range(3):  # the grid interval on each axis, as ``cells.locate_points``
                x = V[j, ax]
                dx = V[j + 1, ax] - x
                lo, n = g_start[ax], g_start[ax + 1] - g_start[ax]
                ii = 0
                if n >= 2:
                    fb = (x - grid[lo]) * b_scale[ax]
                    ii = bucket[ax, 0 if fb < 0 else (n_buckets - 1 if fb > n_buckets - 1 else int(fb))]
                    while ii < n - 2 and grid[lo + ii + 1] <= x:
                        ii += 1
                    if x - grid[lo + ii] <= snap and dx < 0.0 and ii > 0:
                        ii -= 1
                    elif grid[lo + ii + 1] - x <= snap and dx > 0.0 and ii < n - 2:
                        ii += 1
                cell = cell * (n - 1 if n >= 2 else 1) + ii
            vl[j] = cell_leaf[cell]
        for leg in range(k, -1, -1):
            status[i, leg] = QUERY
            a, b = leg, leg + 1
            sa, sb = vs[a], vs[b]
            for ax in range(3):
                D[ax] = V[b, ax] - V[a, ax]
            length = np.sqrt(D[0] * D[0] + D[1] * D[1] + D[2] * D[2])
            # Stretches next to an own plane where the ray's round-off could make it self-hit.
            for e in range(2):
                se = sa if e == 0 else sb
                zone[e] = 0.0
                if se >= 0:
                    o = b if e == 0 else a
                    rise = abs((V[o, 0] * normal[se, 0] + V[o, 1] * normal[se, 1]) + V[o, 2] * normal[se, 2]
                               - offset[se])
                    zone[e] = noise * length / rise if rise > 0.0 else np.inf
            prev = -1
            for attempt in range(2):  # from the leaf of each end
                p = a if attempt == 0 else b
                leaf = vl[p]
                if leaf < 0 or not empty[leaf]:
                    continue
                if leaf != prev:
                    # -- clear: both ends inside the leaf with the margins ---------------------
                    clear = True
                    for f in range(6):
                        ax, side = f // 2, f % 2
                        c = box[leaf, side, ax]
                        da = V[a, ax] - c if side == 0 else c - V[a, ax]  # inward distances from the face
                        db = V[b, ax] - c if side == 0 else c - V[b, ax]
                        own_a = sa >= 0 and surface_axis[sa] == ax and abs(surface_coord[sa] - c) <= snap \
                            and face_plane[leaf, f] == plane_id[sa]
                        own_b = sb >= 0 and surface_axis[sb] == ax and abs(surface_coord[sb] - c) <= snap \
                            and face_plane[leaf, f] == plane_id[sb]
                        if not own_a and not own_b:
                            if da <= margin or db <= margin:
                                clear = False
                                break
                            continue
                        rise = (db - da) if own_a else (da - db)  # the other end's height over the face
                        if (own_a and own_b) or rise <= margin:
                            clear = False
                            break
                        graze = margin * length / rise  # arc length within the margin of the face
                        if graze > reach:
                            clear = False
                            break
                        rr = min(graze, length) + margin
                        q = a if own_a else b
                        o1 = 1 if ax == 0 else 0
                        o2 = 1 if ax == 2 else 2
                        lf = 6 * leaf + f
                        nb = danger_first[lf + 1] - danger_first[lf]
                        fb = (V[q, o1] - danger_bins[lf, 0]) * danger_bins[lf, 1]
                        bi = danger_first[lf] + (0 if fb < 0 else (nb - 1 if fb > nb - 1 else int(fb)))
                        for j in range(danger_start[bi], danger_start[bi + 1]):
                            if V[q, o1] + rr >= danger[j, 0] and V[q, o1] - rr <= danger[j, 1] \
                                    and V[q, o2] + rr >= danger[j, 2] and V[q, o2] - rr <= danger[j, 3]:
                                clear = False
                                break
                        if not clear:
                            break
                    if clear:
                        status[i, leg] = CLEAR
                        break
                prev = leaf
                if not decide_blocked or max(zone[0], zone[1]) > _WALK_STEPS * eps:
                    continue
                # -- blocked: followed from this end through the leaves, the leg crosses a wall
                # lying on a leaf face (any such crossing will do: the ray walk stops at the
                # first face it meets, and the stretches where it may self-hit are short).
                sgn = 1.0 if p == a else -1.0  # the march runs along sgn · D from vertex p
                cur = leaf
                hit = False
                for step in range(_MARCH_LEAVES):
                    t_exit, fx, fs = np.inf, -1, 0
                    for ax in range(3):
                        sd = sgn * D[ax]
                        if sd != 0.0:
                            side = 1 if sd > 0.0 else 0
                            t = (box[cur, side, ax] - V[p, ax]) / sd
                            if t < t_exit:
                                t_exit, fx, fs = t, ax, side
                    if fx < 0 or not t_exit < 1.0:
                        break
                    c = box[cur, fs, fx]
                    for ax in range(3):
                        X[ax] = c if ax == fx else V[p, ax] + t_exit * sgn * D[ax]
                    s_cross = t_exit * length if p == a else (1.0 - t_exit) * length  # from a
                    # Both ends well off the face's plane, the crossing clear of the self-hit stretches.
                    if abs(V[a, fx] - c) > margin + eps and abs(V[b, fx] - c) > margin + eps \
                            and s_cross > zone[0] + 2.0 * eps and length - s_cross > zone[1] + 2.0 * eps:
                        m_in = margin * (1.0 + length / abs(D[fx]))  # margin over cos θ, in the face
                        f = 2 * fx + fs
                        for j in range(cover_start[6 * cur + f], cover_start[6 * cur + f + 1]):
                            s = cover_surface[j]
                            if (sa >= 0 and plane_id[s] == plane_id[sa]) or (sb >= 0 and plane_id[s] == plane_id[sb]):
                                continue
                            g0, g1, g2 = X[0] - origin[s, 0], X[1] - origin[s, 1], X[2] - origin[s, 2]
                            u = g0 * u_axis[s, 0] + g1 * u_axis[s, 1] + g2 * u_axis[s, 2]
                            v = g0 * v_axis[s, 0] + g1 * v_axis[s, 1] + g2 * v_axis[s, 2]
                            if not (uv_min[s, 0] + m_in < u < uv_max[s, 0] - m_in
                                    and uv_min[s, 1] + m_in < v < uv_max[s, 1] - m_in):
                                continue
                            if not is_rect[s]:  # the square around the crossing lies in cells wholly inside
                                if m_in * frame[s, 2] >= 1.0 or m_in * frame[s, 3] >= 1.0:
                                    continue
                                inner = True
                                for corner in range(4):
                                    cu = u + (m_in if corner & 1 else -m_in)
                                    cv = v + (m_in if corner & 2 else -m_in)
                                    ci, cj = grid_cell(cu, cv, frame[s, 0], frame[s, 1], frame[s, 2], frame[s, 3],
                                                       shape[s, 1], shape[s, 2])
                                    if cells[shape[s, 0] + cj * shape[s, 1] + ci] != INSIDE:
                                        inner = False
                                if not inner:
                                    continue
                            hit = True
                            break
                    if hit:
                        break
                    # Into the next leaf through the face (the grid lookup, entering along the leg).
                    cell = 0
                    for ax in range(3):
                        x = X[ax]
                        dx = sgn * D[ax]
                        lo, n = g_start[ax], g_start[ax + 1] - g_start[ax]
                        ii = 0
                        if n >= 2:
                            fb = (x - grid[lo]) * b_scale[ax]
                            ii = bucket[ax, 0 if fb < 0 else (n_buckets - 1 if fb > n_buckets - 1 else int(fb))]
                            while ii < n - 2 and grid[lo + ii + 1] <= x:
                                ii += 1
                            if x - grid[lo + ii] <= snap and dx < 0.0 and ii > 0:
                                ii -= 1
                            elif grid[lo + ii + 1] - x <= snap and dx > 0.0 and ii < n - 2:
                                ii += 1
                        cell = cell * (n - 1 if n >= 2 else 1) + ii
                    nxt = cell_leaf[cell]
                    if nxt == cur or nxt < 0:
                        break
                    cur = nxt
                if hit:
                    status[i, leg] = BLOCKED
                    valid[i] = False
                    break
            if not valid[i]:
                break


def classify_legs(scene: TraceScene, tx_m: np.ndarray, tx_leaf: int, rx_m: np.ndarray, rx_leaf: np.ndarray,
                  rx_index: np.ndarray, points_m: np.ndarray, surface: np.ndarray, min_segment_m: float,
                  decide_blocked: bool, eps_m: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Lengths and prefilter status of every leg of candidate paths.

    Parameters
    ----------
    scene : TraceScene
    tx_m : (3,) float64
    tx_leaf : int — the TX's leaf (``cells.locate_points``)
    rx_m : (R, 3) float64
    rx_leaf : (R,) int64 — leaves of the receivers
    rx_index : (m,) int64 — receiver of each candidate
    points_m : (m, k, 3) float64 — interaction points from the TX side
    surface : (m, k) int64 — their surfaces
    min_segment_m : float
    decide_blocked : bool
        Also decide blocked legs (only where any face stops a leg: opaque walls).
    eps_m : float — the occlusion walk's step

    Returns
    -------
    valid : (m,) bool — every leg long enough and none certainly blocked
    status : (m, k + 1) uint8 — per leg ``QUERY``, ``CLEAR`` or ``BLOCKED`` (legs after a
        decided invalid leg are left ``QUERY``; meaningful only where ``valid``)
    """
    m, k = surface.shape
    valid = np.empty(m, dtype=np.bool_)
    status = np.zeros((m, k + 1), dtype=np.uint8)
    if m == 0:
        return valid, status
    c, s, g = scene.cells, scene.building.surfaces, scene.polygon_index
    _classify(c.grid_m, c.grid_start, c.bucket, c.bucket_scale, c.cell_leaf, c.box_m, c.empty, c.face_plane,
              c.danger_bins, c.danger_first, c.danger_start, c.danger_m, c.cover_start, c.cover_surface,
              c.surface_axis, c.surface_coord_m, c.plane_id, c.margin_m, c.noise_m, c.reach_m, c.snap_m,
              scene.normal, scene.offset_m, s.origin_m, s.u_axis, s.v_axis, scene.uv_min, scene.uv_max,
              scene.is_rectangle, g.frame, g.shape, g.cells,
              np.ascontiguousarray(tx_m, dtype=np.float64), int(tx_leaf), np.ascontiguousarray(rx_m, dtype=np.float64),
              np.ascontiguousarray(rx_leaf, dtype=np.int64), np.ascontiguousarray(rx_index, dtype=np.int64),
              np.ascontiguousarray(points_m, dtype=np.float64), np.ascontiguousarray(surface, dtype=np.int64),
              float(min_segment_m), float(eps_m), bool(decide_blocked), valid, status)
    return valid, status
