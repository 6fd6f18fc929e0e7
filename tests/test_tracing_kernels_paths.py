"""The compiled geometric stages give the path set of the plain numpy/shapely tracer.

The reference below is the tracer as it was before the compiled kernels: a dense numpy
test of the last reflection with shapely's polygon test, sparse earlier reflections, and
every leg walked hit by hit through embree (no cell prefilter, no face-only query). The
kernels evaluate the same expressions in the same order, so paths must agree exactly:
the same (receiver, surfaces) keys and bit-identical interaction points.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from raytrack.catalog import list_maps
from raytrack.geometry.floorplan import floor_plan, free_space_points
from raytrack.io import load_building
from raytrack.tracing import NONE, Tracer, TraceConfig
from raytrack.tracing.scene import TraceScene

EPS_M = 1e-4


def _walk(scene: TraceScene, a, b, sa, sb, max_hits):
    """Faces met by each segment a → b, first hit by first hit (the occlusion walk)."""
    n = len(a)
    faces = np.full((n, max_hits), -1, dtype=np.int64)
    t_out = np.full((n, max_hits), np.nan)
    more = np.zeros(n, dtype=bool)
    if n == 0:
        return faces, t_out, more
    seg = b - a
    length = np.linalg.norm(seg, axis=1)
    d = seg / np.where(length > 0, length, 1.0)[:, None]
    plane = scene.plane_id
    ignore_a = np.where(sa >= 0, plane[np.maximum(sa, 0)], -1)
    ignore_b = np.where(sb >= 0, plane[np.maximum(sb, 0)], -1)
    pos = np.full(n, EPS_M)
    count = np.zeros(n, dtype=np.int64)
    live = np.flatnonzero(length > 2 * EPS_M)
    for _ in range(4 * max_hits + 8):
        if len(live) == 0:
            break
        face, t = scene.first_hits(a[live] + pos[live, None] * d[live], d[live], length[live] - EPS_M - pos[live])
        hit = face >= 0
        live, face, t = live[hit], face[hit], t[hit]
        if len(live) == 0:
            break
        p = plane[scene.face_surface[face]]
        real = (p != ignore_a[live]) & (p != ignore_b[live])
        at = pos[live] + t
        rec = live[real]
        full = count[rec] >= max_hits
        more[rec[full]] = True
        ok = rec[~full]
        faces[ok, count[ok]] = face[real][~full]
        t_out[ok, count[ok]] = at[real][~full]
        count[ok] += 1
        pos[live] = at + EPS_M
        live = live[~np.isin(live, rec[full])]
    return faces, t_out, more


def _direct(scene: TraceScene, tx, rx, t_max: int) -> dict:
    """LOS and through-wall paths TX → RX: walls counted once, at a solid's entry face."""
    R = len(rx)
    a = np.broadcast_to(tx, (R, 3))
    faces, t, more = _walk(scene, a, rx, np.full(R, -1), np.full(R, -1), 2 * t_max + 1)
    hit = faces >= 0
    s = np.where(hit, scene.face_surface[np.maximum(faces, 0)], -1)
    d = rx - a
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dn = np.einsum("nj,nhj->nh", d, scene.normal[np.maximum(s, 0)])
    counted = hit & (~scene.solid_surface[np.maximum(s, 0)] | (dn < 0))
    valid = ~more & (counted.sum(axis=1) <= t_max)
    out = {}
    for r in np.flatnonzero(valid):
        cols = np.flatnonzero(counted[r])
        out[(r, 0, tuple(s[r, cols]))] = a[r] + t[r, cols, None] * d[r]
    return out


def _backtrack(scene: TraceScene, chain, sequence, rx):
    """Reflection points of the valid (sequence, receiver) pairs, numpy and shapely."""
    N, k = sequence.shape
    surf = scene.building.surfaces
    tol, box_tol = 1e-12 * scene.scale_m, 1e-9 * scene.scale_m
    last, img = sequence[:, -1], chain[:, -1]
    n_l, off_l, two_l = scene.normal[last], scene.offset_m[last], scene.two_sided[last]
    ua, va, origin = surf.u_axis[last], surf.v_axis[last], surf.origin_m[last]
    di = np.einsum("ij,ij->i", img, n_l) - off_l
    u_img, v_img = np.einsum("ij,ij->i", img - origin, ua), np.einsum("ij,ij->i", img - origin, va)
    u_org, v_org = np.einsum("ij,ij->i", origin, ua), np.einsum("ij,ij->i", origin, va)
    lo, hi = scene.uv_min[last], scene.uv_max[last]

    def outer(p, q):
        return p[:, :1] * q[:, 0] + p[:, 1:2] * q[:, 1] + p[:, 2:3] * q[:, 2]

    def inside(s, u, v, ok):
        ok = ok.copy()
        todo = np.flatnonzero(ok & ~scene.is_rectangle[s])
        for sid in np.unique(s[todo]):  # one vectorised shapely call per surface
            rows = todo[s[todo] == sid]
            ok[rows] = shapely.intersects_xy(surf.polygons[int(sid)], u[rows], v[rows])
        return ok

    dq = outer(rx, n_l) - off_l
    ok = (dq * di < 0) & (np.abs(dq) > tol) & (two_l | (dq > 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = dq / (dq - di)
        uq = outer(rx, ua) - u_org
        u = uq + t * (u_img - uq)
        ok &= (u >= lo[:, 0] - box_tol) & (u <= hi[:, 0] + box_tol)
        vq = outer(rx, va) - v_org
        v = vq + t * (v_img - vq)
        ok &= (v >= lo[:, 1] - box_tol) & (v <= hi[:, 1] + box_tol)
    r, node = np.nonzero(ok)
    keep = inside(last[node], u[r, node], v[r, node], np.ones(len(r), dtype=bool))
    r, node, tt = r[keep], node[keep], t[r[keep], node[keep]]
    q = rx[r] + tt[:, None] * (img[node] - rx[r])
    n_q = scene.normal[last[node]]
    q -= (np.einsum("ij,ij->i", q, n_q) - off_l[node])[:, None] * n_q
    points = np.empty((len(node), k, 3))
    points[:, k - 1] = q
    for j in range(k - 2, -1, -1):
        s, im = sequence[node, j], chain[node, j]
        ns, off = scene.normal[s], scene.offset_m[s]
        dq = np.einsum("ij,ij->i", q, ns) - off
        dimg = np.einsum("ij,ij->i", im, ns) - off
        ok = (dq * dimg < 0) & (np.abs(dq) > tol) & (scene.two_sided[s] | (dq > 0))
        tt = dq[ok] / (dq[ok] - dimg[ok])
        p = q[ok] + tt[:, None] * (im[ok] - q[ok])
        p -= (np.einsum("ij,ij->i", p, ns[ok]) - off[ok])[:, None] * ns[ok]
        dd = p - surf.origin_m[s[ok]]
        pu = np.einsum("ij,ij->i", dd, surf.u_axis[s[ok]])
        pv = np.einsum("ij,ij->i", dd, surf.v_axis[s[ok]])
        good = inside(s[ok], pu, pv, scene.in_box(s[ok], pu, pv))
        sel = np.flatnonzero(ok)[good]
        node, r, points = node[sel], r[sel], points[sel]
        q = p[good]
        points[:, j] = q
    return node, r, points


def reference_paths(tracer: Tracer, tx, rx, max_order: int) -> dict:
    """``{(rx, order, surfaces): points}`` of the default trace (opaque reflected legs)."""
    scene, cfg = tracer.scene, tracer.config
    out = _direct(scene, tx, rx, cfg.max_transmissions)
    tree = tracer.image_tree(tx, max_order)
    for k in range(1, tree.max_order + 1):
        chain, seq = tree.images[k - 1], tree.sequences[k - 1]
        if len(seq) == 0:
            continue
        node, rxi, pts = _backtrack(scene, chain, seq, rx)
        m = len(node)
        verts = np.concatenate([np.broadcast_to(tx, (m, 1, 3)), pts, rx[rxi][:, None, :]], axis=1)
        ends = np.concatenate([np.full((m, 1), -1), seq[node], np.full((m, 1), -1)], axis=1)
        keep = np.flatnonzero(np.all(np.linalg.norm(np.diff(verts, axis=1), axis=2) >= cfg.min_segment_m, axis=1))
        for leg in range(k, -1, -1):
            blocked = _walk(scene, verts[keep, leg], verts[keep, leg + 1], ends[keep, leg], ends[keep, leg + 1], 0)[2]
            keep = keep[~blocked]
        for i in keep:
            out[(int(rxi[i]), k, tuple(seq[node[i]]))] = pts[i]
    return out


def traced_paths(paths) -> dict:
    real = paths.interaction != NONE
    return {(int(paths.rx_index[i]), int(paths.order[i]), tuple(paths.surface[i, real[i]])):
            paths.vertices_m[i, real[i]] for i in range(len(paths))}


def _receivers(building, n, rng):
    xy = free_space_points(floor_plan(building), n, rng, clearance_m=0.05)
    return np.column_stack([xy, np.full(n, building.tracking_height_m)])


@pytest.mark.parametrize("name", sorted(list_maps()))
def test_path_set_equals_reference_on_bundled_maps(name, rng):
    building = load_building(name)
    rx = _receivers(building, 60, rng)
    tracer = Tracer(building, TraceConfig(max_order=3))
    for anchor in (building.anchors[0], building.anchors[-1]):
        for order in range(4):
            want = reference_paths(tracer, anchor.position_m, rx, order)
            got = traced_paths(tracer.trace(anchor.position_m, rx, max_order=order))
            missing, extra = sorted(set(want) - set(got)), sorted(set(got) - set(want))
            assert not missing and not extra, (
                f"{name} order {order} anchor {anchor.id}: {len(want)} reference paths, {len(got)} traced; "
                f"missing {missing[:3]}, extra {extra[:3]}"
            )
            for key, pts in want.items():
                np.testing.assert_array_equal(got[key], pts, err_msg=f"{name} order {order}: points of {key}")
