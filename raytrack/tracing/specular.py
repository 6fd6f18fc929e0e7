"""Stage 2 of the tracer: the exact image method for each (image sequence, receiver).

For a sequence s1 … sk with image chain I1 … Ik, the path is found backwards from the
receiver: the last reflection point is where the segment RX → Ik crosses the plane of
sk, the one before where that point → I(k−1) crosses s(k−1), and so on. A candidate
survives only if, at every step,

* the current point and the image lie on opposite sides of the plane (a reflection,
  not a transmission) and the point is on the reflecting side of a one-sided face;
* the crossing lies inside the surface's polygon (wall-intersection constraint,
  seed eq. 25): its bounding box, then the exact polygon (``polygon``) where the
  outline is not its box.

The law of reflection (seed eqs. 23–24) then holds by construction; the tracer reports
its residual. One compiled kernel does all of it: per image chain, a branch-free pass
over all receivers for the last reflection (most candidates fail there, for a few
multiplications), then the earlier reflections over the survivors. It evaluates the
expressions of the plain numpy formulation in the same order, so the points are
bit-identical to it. Images are processed in chunks so each batch's output stays bounded.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numba import njit

from raytrack.tracing.polygon import INSIDE, NEAR_EDGE, grid_cell, polygon_intersects
from raytrack.tracing.scene import TraceScene


@njit(cache=True, nogil=True)
def _dot(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> float:
    # numpy's einsum("ij,ij->i") sums in this order; keeping it makes results bit-identical.
    return (a0 * b0 + a2 * b2) + a1 * b1


@njit(cache=True, nogil=True, error_model="numpy")
def _backtrack_nodes(rx_t: np.ndarray, node_lo: int, node_hi: int, sequence: np.ndarray, chain: np.ndarray,
                     di: np.ndarray, u_img: np.ndarray, v_img: np.ndarray, u_org: np.ndarray, v_org: np.ndarray,
                     normal: np.ndarray, offset: np.ndarray, two_sided: np.ndarray, origin: np.ndarray,
                     u_axis: np.ndarray, v_axis: np.ndarray, uv_min: np.ndarray, uv_max: np.ndarray,
                     is_rect: np.ndarray, frame: np.ndarray, shape: np.ndarray, cells: np.ndarray,
                     row_start: np.ndarray, segments: np.ndarray, tol: float, box_tol: float):
    """All valid (node, receiver) pairs of nodes ``node_lo:node_hi`` and their reflection points.

    Per image chain the last reflection is one branch-free pass over all receivers (the
    chain's plane and image are constants of the pass), which the compiler runs on SIMD
    lanes; each reflection's survivors are then compacted with the exact polygon test
    where an outline is not its box, and passed to the reflection before. The polygon
    lookup is written out rather than called: a compiled helper taking arrays pays
    reference counting on every call. ``rx_t`` is the receivers transposed, ``(3, R)``.

    Returns the output buffers ``node (cap,)``, ``rx (cap,)``, ``points (cap · k · 3,)``
    and the number m of rows filled.
    """
    R = rx_t.shape[1]
    k = sequence.shape[1]
    cap = 256
    out_node = np.empty(cap, dtype=np.int64)
    out_rx = np.empty(cap, dtype=np.int64)
    out_pts = np.empty(cap * k * 3)  # flat (m, k, 3)
    m = 0
    keep = np.empty(R, dtype=np.uint8)
    hit_rx = np.empty(R, dtype=np.int64)  # receiver of each survivor
    first = np.empty(R, dtype=np.int64)  # its row in the point arrays
    tt = np.empty(R)
    uu = np.empty(R)
    vv = np.empty(R)
    qx, qy, qz = np.empty(R), np.empty(R), np.empty(R)  # current point of each survivor
    cx, cy, cz = np.empty(R), np.empty(R), np.empty(R)
    px = np.empty((k, R))  # reflection points by level, indexed by `first`
    py = np.empty((k, R))
    pz = np.empty((k, R))
    X, Y, Z = rx_t[0], rx_t[1], rx_t[2]
    for node in range(node_lo, node_hi):
        # -- last reflection: dense over all receivers ------------------------------------
        s = sequence[node, k - 1]
        n0, n1, n2 = normal[s, 0], normal[s, 1], normal[s, 2]
        off = offset[s]
        two = two_sided[s]
        a0, a1, a2 = u_axis[s, 0], u_axis[s, 1], u_axis[s, 2]
        b0, b1, b2 = v_axis[s, 0], v_axis[s, 1], v_axis[s, 2]
        ulo, uhi = uv_min[s, 0] - box_tol, uv_max[s, 0] + box_tol
        vlo, vhi = uv_min[s, 1] - box_tol, uv_max[s, 1] + box_tol
        dimg, ui, vi, uo, vo = di[node], u_img[node], v_img[node], u_org[node], v_org[node]
        for r in range(R):
            dq = (X[r] * n0 + Y[r] * n1) + Z[r] * n2 - off  # signed distance of the receiver to the last plane
            t = dq / (dq - dimg)  # where RX → image crosses the plane (NaN/inf only where masked)
            uq = (X[r] * a0 + Y[r] * a1) + Z[r] * a2 - uo
            u = uq + t * (ui - uq)  # local coordinates of the crossing, linear along the segment
            vq = (X[r] * b0 + Y[r] * b1) + Z[r] * b2 - vo
            v = vq + t * (vi - vq)
            tt[r], uu[r], vv[r] = t, u, v
            keep[r] = ((dq * dimg < 0.0) & (abs(dq) > tol) & (two | (dq > 0.0))
                       & (u >= ulo) & (u <= uhi) & (v >= vlo) & (v <= vhi))
        img0, img1, img2 = chain[node, k - 1, 0], chain[node, k - 1, 1], chain[node, k - 1, 2]
        # -- then level by level: a pass over the survivors, compacted with the exact polygon
        #    test (written once for all levels: it is the bulk of the compiled code) ----------
        n = R
        for level in range(k - 1, -1, -1):
            sl = sequence[node, level]
            if level < k - 1:
                m0, m1, m2 = normal[sl, 0], normal[sl, 1], normal[sl, 2]
                offj = offset[sl]
                twoj = two_sided[sl]
                i0, i1, i2 = chain[node, level, 0], chain[node, level, 1], chain[node, level, 2]
                dij = _dot(i0, i1, i2, m0, m1, m2) - offj
                o0, o1, o2 = origin[sl, 0], origin[sl, 1], origin[sl, 2]
                a0, a1, a2 = u_axis[sl, 0], u_axis[sl, 1], u_axis[sl, 2]
                b0, b1, b2 = v_axis[sl, 0], v_axis[sl, 1], v_axis[sl, 2]
                ulo, uhi = uv_min[sl, 0] - box_tol, uv_max[sl, 0] + box_tol
                vlo, vhi = uv_min[sl, 1] - box_tol, uv_max[sl, 1] + box_tol
                for h in range(n):  # (not vectorised on purpose: most fail the first test)
                    q0, q1, q2 = qx[h], qy[h], qz[h]
                    dqj = _dot(q0, q1, q2, m0, m1, m2) - offj
                    if not (dqj * dij < 0.0):
                        keep[h] = 0
                        continue
                    tj = dqj / (dqj - dij)
                    c0 = q0 + tj * (i0 - q0)
                    c1 = q1 + tj * (i1 - q1)
                    c2 = q2 + tj * (i2 - q2)
                    e = _dot(c0, c1, c2, m0, m1, m2) - offj  # snap onto the plane
                    c0, c1, c2 = c0 - e * m0, c1 - e * m1, c2 - e * m2
                    d0, d1, d2 = c0 - o0, c1 - o1, c2 - o2
                    uj = _dot(d0, d1, d2, a0, a1, a2)
                    vj = _dot(d0, d1, d2, b0, b1, b2)
                    cx[h], cy[h], cz[h], uu[h], vv[h] = c0, c1, c2, uj, vj
                    keep[h] = ((abs(dqj) > tol) & (twoj | (dqj > 0.0))
                               & (uj >= ulo) & (uj <= uhi) & (vj >= vlo) & (vj <= vhi))
            n_next = 0
            for h in range(n):
                if keep[h] == 0:
                    continue
                if not is_rect[sl]:  # (read here: a loop-invariant test would double the code)
                    ci, cj = grid_cell(uu[h], vv[h], frame[sl, 0], frame[sl, 1], frame[sl, 2], frame[sl, 3],
                                       shape[sl, 1], shape[sl, 2])
                    state = cells[shape[sl, 0] + cj * shape[sl, 1] + ci]
                    if state == NEAR_EDGE:
                        row = shape[sl, 3] + cj
                        lo, hi = row_start[row], row_start[row + 1]
                        # Two call sites on purpose: the compiler inlines a function called once,
                        # and inlining the edge count here doubles the compile time.
                        if level == k - 1:
                            inside = polygon_intersects(segments, lo, hi, uu[h], vv[h])
                        else:
                            inside = polygon_intersects(segments, lo, hi, uu[h], vv[h])
                        if not inside:
                            continue
                    elif state != INSIDE:
                        continue
                if level == k - 1:  # candidates are receivers
                    hit_rx[n_next], first[n_next] = h, n_next
                else:
                    f = first[h]
                    px[level, f], py[level, f], pz[level, f] = cx[h], cy[h], cz[h]
                    hit_rx[n_next], first[n_next] = hit_rx[h], f
                    qx[n_next], qy[n_next], qz[n_next] = cx[h], cy[h], cz[h]
                n_next += 1
            n = n_next
            if level == k - 1:
                for h in range(n):  # the last reflection points, snapped onto their plane
                    r = hit_rx[h]
                    x0, x1, x2 = X[r], Y[r], Z[r]
                    t = tt[r]
                    q0 = x0 + t * (img0 - x0)
                    q1 = x1 + t * (img1 - x1)
                    q2 = x2 + t * (img2 - x2)
                    e = _dot(q0, q1, q2, n0, n1, n2) - off
                    q0, q1, q2 = q0 - e * n0, q1 - e * n1, q2 - e * n2
                    qx[h], qy[h], qz[h] = q0, q1, q2
                    px[k - 1, h], py[k - 1, h], pz[k - 1, h] = q0, q1, q2
            if n == 0:
                break
        if m + n > cap:  # grow the output geometrically (plain loops: cheap to compile)
            while m + n > cap:
                cap *= 2
            out_node = _grow_int(out_node, m, cap)
            out_rx = _grow_int(out_rx, m, cap)
            out_pts = _grow_float(out_pts, m * k * 3, cap * k * 3)
        for h in range(n):
            f = first[h]
            out_node[m] = node
            out_rx[m] = hit_rx[h]
            for j in range(k):
                at = (m * k + j) * 3
                out_pts[at], out_pts[at + 1], out_pts[at + 2] = px[j, f], py[j, f], pz[j, f]
            m += 1
    return out_node, out_rx, out_pts, m


@njit(cache=True, nogil=True)
def _grow_int(a: np.ndarray, n: int, cap: int) -> np.ndarray:
    b = np.empty(cap, dtype=np.int64)
    for i in range(n):
        b[i] = a[i]
    return b


@njit(cache=True, nogil=True)
def _grow_float(a: np.ndarray, n: int, cap: int) -> np.ndarray:
    b = np.empty(cap)
    for i in range(n):
        b[i] = a[i]
    return b


def backtrack(
    scene: TraceScene,
    chain: np.ndarray,
    sequence: np.ndarray,
    rx_m: np.ndarray,
    chunk: int = 1_000_000,
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Reflection points of every geometrically valid (sequence, receiver) pair.

    Parameters
    ----------
    scene : TraceScene
    chain : (N, k, 3) float64
        Image chains of one order k (``ImageTree.images[k-1]``).
    sequence : (N, k) int64
        Surface sequences.
    rx_m : (R, 3) float64
    chunk : int
        Candidate (image, receiver) pairs per batch.

    Yields
    ------
    node : (m,) int64 — row of ``chain``/``sequence``
    rx : (m,) int64 — receiver index
    points_m : (m, k, 3) float64 — reflection points from the TX side
    """
    N, k = sequence.shape
    R = len(rx_m)
    if N * R == 0:
        return
    surf = scene.building.surfaces
    chain = np.ascontiguousarray(chain, dtype=np.float64)
    sequence = np.ascontiguousarray(sequence, dtype=np.int64)
    rx_m = np.ascontiguousarray(rx_m, dtype=np.float64)
    # Per-image constants of the last reflection (the receiver-independent half of each test).
    last = sequence[:, -1]
    img = chain[:, -1]
    ua, va, origin = surf.u_axis[last], surf.v_axis[last], surf.origin_m[last]
    di = np.einsum("ij,ij->i", img, scene.normal[last]) - scene.offset_m[last]
    u_img = np.einsum("ij,ij->i", img - origin, ua)
    v_img = np.einsum("ij,ij->i", img - origin, va)
    u_org = np.einsum("ij,ij->i", origin, ua)
    v_org = np.einsum("ij,ij->i", origin, va)
    pi = scene.polygon_index
    rx_t = np.ascontiguousarray(rx_m.T)
    tol = 1e-12 * scene.scale_m
    box_tol = 1e-9 * scene.scale_m
    step = max(1, chunk // R)
    for start in range(0, N, step):
        node, rx, points, m = _backtrack_nodes(
            rx_t, start, min(start + step, N), sequence, chain, di, u_img, v_img, u_org, v_org,
            scene.normal, scene.offset_m, scene.two_sided, surf.origin_m, surf.u_axis, surf.v_axis,
            scene.uv_min, scene.uv_max, scene.is_rectangle, pi.frame, pi.shape, pi.cells, pi.row_start,
            pi.segments, tol, box_tol,
        )
        if m:
            node, rx, points = node[:m], rx[:m], points[:m * k * 3].reshape(m, k, 3)
            order = np.argsort(rx * N + node, kind="stable")  # receiver-major, as the paths are reported
            yield node[order], rx[order], points[order]
