"""Planar reflectors of a building mesh and its wall model (thin sheets or solid bodies).

A **surface** is a maximal set of edge-adjacent, coplanar triangles with one material
and one part. A **body** is a vertex-connected piece of one part. A body that is closed
(every directed edge matched by its reverse) with a positive signed volume is **solid**:
its faces point out of the material, reflect on their normal side only, and their
thickness is measured through the body — unless it is a **room shell**, a closed body at
least :data:`~raytrack.geometry.shells.ROOM_DEPTH_M` deep from every face
(:mod:`raytrack.geometry.shells`), which in ``"auto"`` is thin. Every other body (open,
or closed with inward normals) is **thin**: two-sided sheets of the material's nominal
thickness. Winding is no sign of intent, so
:func:`~raytrack.geometry.building.make_building` first flips a solid body wound inward
(:func:`~raytrack.geometry.shells.inward_faces`) unless the wall model is ``"thin"``: inward and outward winding of
one closed part give one building. A part may take its own wall model
(``part_wall_models``, the sidecar's ``[wall_models]``).

``wall_index`` of solid surfaces (see :class:`~raytrack.geometry.building.Surfaces`):

* a **convex** solid body (a box wall, a cabinet, a slab) is one wall: all its surfaces
  share one index, so any ray through it (in through one face, out through any other)
  is one crossing;
* in a **non-convex** solid body (an extruded floor outline, an L-shaped wall) a
  surface more than twice as thick through the body as its thinnest edge-adjacent
  neighbour of the same body is a *cap* (end caps, door jambs, sills, top and bottom
  faces) and joins that neighbour's wall — the wall it bounds. Two other surfaces share
  an index when the back-ray of one (cast from an interior point along ``-normal``)
  first hits the other and they are anti-parallel: the two faces of one wall leg. So an
  L-shaped wall is two walls, a ring of outer walls one wall per side.

Thickness of a solid surface is the length of that back-ray inside the body; a surface
whose back-ray finds nothing (numerically grazing) keeps its material's thickness. Where
the scene declares a part's thickness and asks for it (``declared_thickness_m``, the
sidecar's ``solid_thickness = "declared"``) its solid surfaces take the declared one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
import shapely
import trimesh
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from raytrack.errors import MapError
from raytrack.geometry.building import Surfaces
from raytrack.materials import Material

ANGLE_TOL_RAD = 1e-5
"""Largest angle between the normals of two adjacent triangles of one surface."""

PAIR_COS = -0.9998
"""cos of the largest deviation (~1.1°) from anti-parallel for the two faces of one solid wall."""


def face_geometry(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twice-area normals and areas of triangles.

    Returns
    -------
    cross : (F, 3) float64
        ``(v1 - v0) × (v2 - v0)``: the normal scaled by twice the area.
    area_m2 : (F,) float64
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return cross, 0.5 * np.linalg.norm(cross, axis=1)


def degenerate_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F,)`` bool: zero-area triangles (repeated or collinear vertices, area ≤ (1e-9·extent)²)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return np.zeros(0, dtype=bool)
    _, area = face_geometry(vertices, faces)
    used = vertices[np.unique(faces)]
    scale = max(float(np.ptp(used, axis=0).max()), 1.0)
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
    return repeated | ~(area > (1e-9 * scale) ** 2)


def duplicate_faces(faces: np.ndarray) -> np.ndarray:
    """``(F,)`` bool: faces repeating an earlier face's vertices in the same cyclic order.

    The same triangle with the opposite winding is not a duplicate (it is a second,
    back-facing sheet; :func:`raytrack.geometry.check.mesh_issues` reports it).
    """
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return np.zeros(0, dtype=bool)
    shift = np.argmin(faces, axis=1)
    cyc = faces[np.arange(len(faces))[:, None], (shift[:, None] + np.arange(3)) % 3]
    _, first = np.unique(cyc, axis=0, return_index=True)
    dup = np.ones(len(faces), dtype=bool)
    dup[first] = False
    return dup


def edge_table(faces: np.ndarray, vertex_ids: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Undirected edges of a triangle list with their faces and winding balance.

    Parameters
    ----------
    faces : (F, 3) int
    vertex_ids : (F, 3) int, optional
        Vertex ids to compare instead of ``faces`` (e.g. made unique per part).

    Returns
    -------
    dict with ``edge`` : (3F,) int64 undirected edge id of each face corner edge,
    ``face`` : (3F,) int64 face of each edge use, ``balance`` : (E,) int64 number of uses
    a→b minus uses b→a (0 on a closed, consistently wound surface), ``count`` : (E,)
    uses per edge, ``vertices`` : (E, 2) the edge's vertex ids (smaller first), and
    ``pairs`` : (P, 2) int64 all pairs of faces sharing an edge.
    """
    ids = np.asarray(faces if vertex_ids is None else vertex_ids, dtype=np.int64)
    directed = ids[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lo, hi = directed.min(axis=1), directed.max(axis=1)
    keys = np.stack([lo, hi], axis=1)
    uniq, edge = np.unique(keys, axis=0, return_inverse=True)
    edge = edge.reshape(-1)
    face = np.repeat(np.arange(len(ids), dtype=np.int64), 3)
    sign = np.where(directed[:, 0] < directed[:, 1], 1, -1)
    n_edges = len(uniq)
    balance = np.bincount(edge, weights=sign, minlength=n_edges).astype(np.int64)
    count = np.bincount(edge, minlength=n_edges).astype(np.int64)
    # All face pairs per edge: compare each sorted edge use with the next o-th one.
    order = np.argsort(edge, kind="stable")
    e_sorted, f_sorted = edge[order], face[order]
    pairs = []
    for o in range(1, int(count.max(initial=1))):
        same = e_sorted[o:] == e_sorted[:-o]
        if not same.any():
            break
        pairs.append(np.stack([f_sorted[:-o][same], f_sorted[o:][same]], axis=1))
    pairs_arr = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
    return {"edge": edge, "face": face, "balance": balance, "count": count, "vertices": uniq, "pairs": pairs_arr}


def part_vertex_ids(faces: np.ndarray, face_part: np.ndarray) -> np.ndarray:
    """``(F, 3)`` vertex ids made unique per part, so parts never connect through shared vertices."""
    faces = np.asarray(faces, dtype=np.int64)
    n_v = int(faces.max(initial=-1)) + 1
    keys = np.asarray(face_part, dtype=np.int64)[:, None] * n_v + faces
    return np.unique(keys.reshape(-1), return_inverse=True)[1].reshape(-1, 3).astype(np.int64)


def face_bodies(faces: np.ndarray, face_part: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Bodies (vertex-connected pieces of one part) and their closedness.

    Returns
    -------
    body : (F,) int64
        Body of each face, numbered in order of first face.
    closed : (B,) bool
        Every edge of the body is used equally often in both directions (watertight and
        consistently wound; two boxes touching along an edge still count as closed).
    edges : dict
        :func:`edge_table` of the per-part vertex ids.
    """
    pv = part_vertex_ids(faces, face_part)
    n = int(pv.max(initial=-1)) + 1
    rows = pv[:, [0, 1, 2]].reshape(-1)
    cols = pv[:, [1, 2, 0]].reshape(-1)
    graph = sp.coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
    _, vlabel = connected_components(graph, directed=False)
    body = _first_order_labels(vlabel[pv[:, 0]])
    edges = edge_table(faces, pv)
    edge_body = body[edges["face"]]
    bad = np.zeros(int(body.max(initial=-1)) + 1, dtype=bool)
    unbalanced_use = edges["balance"][edges["edge"]] != 0
    bad[edge_body[unbalanced_use]] = True
    return body, ~bad, edges


def signed_volume(vertices: np.ndarray, faces: np.ndarray, label: np.ndarray, n_labels: int) -> np.ndarray:
    """``(n_labels,)`` signed volume per label, Σ v0·(v1×v2)/6 (divergence theorem), in m³."""
    v = np.asarray(vertices, dtype=np.float64)
    v = v - 0.5 * (v.min(axis=0) + v.max(axis=0))  # about the centre, to limit cancellation
    tri = v[faces]
    six_v = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    return np.bincount(label, weights=six_v, minlength=n_labels) / 6.0


def volume_tolerance_m3(vertices: np.ndarray) -> float:
    """Signed volumes within this of zero are flat (a sheet folded shut), neither outward nor inward."""
    v = np.asarray(vertices, dtype=np.float64)
    scale = max(float(np.ptp(v, axis=0).max()), 1.0) if len(v) else 1.0
    return 1e-12 * scale**3


def merge_surfaces(
    mesh: trimesh.Trimesh,
    face_material: np.ndarray,
    face_part: np.ndarray,
    materials: Sequence[Material],
    *,
    wall_model: str = "auto",
    part_wall_models: Sequence[str | None] | None = None,
    part_names: Sequence[str] | None = None,
    declared_thickness_m: Sequence[float] | None = None,
    angle_tol_rad: float = ANGLE_TOL_RAD,
) -> tuple[np.ndarray, Surfaces, str]:
    """Group a mesh's triangles into planar surfaces and decide the wall model.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangles with merged vertices and no zero-area faces.
    face_material, face_part : (F,) int
        Material and part of each face.
    materials : sequence of Material
        Indexed by ``face_material``; gives thin surfaces their thickness.
    wall_model : {"auto", "thin", "solid"}
        ``"auto"`` decides per body (closed and outward: solid, unless a room shell,
        :mod:`raytrack.geometry.shells`); ``"solid"`` requires every body to be closed
        with outward normals.
    part_wall_models : sequence of {"auto", "thin", "solid"} or None, optional
        Per part, overriding ``wall_model`` where not None.
    part_names : sequence of str, optional
        For error messages.
    declared_thickness_m : (P,) float, optional
        Per part, the wall thickness the scene declares (a sidecar's ``thickness_m``, a
        Mitsuba bsdf's ``thickness``), NaN where it declares none. A solid surface's slab
        takes it instead of the depth measured through the body.
    angle_tol_rad : float
        Coplanarity tolerance between adjacent triangles.

    Returns
    -------
    face_surface : (F,) int64
    surfaces : Surfaces
    detected : {"thin", "solid", "mixed"}

    Raises
    ------
    MapError
        Empty mesh, zero-area faces, an unknown ``wall_model``, or ``"solid"`` forced on
        a body that is open or inward-oriented (the message names the part).
    """
    from raytrack.geometry.shells import body_wall_models, room_shell_bodies

    if wall_model not in ("auto", "thin", "solid"):
        raise MapError(f"wall_model must be 'auto', 'thin' or 'solid', got {wall_model!r}")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    face_material = np.asarray(face_material, dtype=np.int64)
    face_part = np.asarray(face_part, dtype=np.int64)
    if len(faces) == 0:
        raise MapError("the mesh has no triangles")
    cross, area = face_geometry(vertices, faces)
    scale = max(float(np.ptp(vertices, axis=0).max()), 1.0)
    zero = np.flatnonzero(degenerate_faces(vertices, faces))
    if len(zero):
        raise MapError(f"{len(zero)} zero-area faces, first at index {int(zero[0])}: drop them before merging")
    normal_f = cross / (2.0 * area[:, None])

    body, closed, edges = face_bodies(faces, face_part)
    n_body = len(closed)
    volume = signed_volume(vertices, faces, body, n_body)
    names = list(part_names) if part_names is not None else None

    # --- coplanar merging over shared edges (same part by construction of the ids) ---
    a, b = edges["pairs"][:, 0], edges["pairs"][:, 1]
    sin_ab = np.linalg.norm(np.cross(normal_f[a], normal_f[b]), axis=1)
    same_side = np.einsum("ij,ij->i", normal_f[a], normal_f[b]) > 0
    merge = same_side & (sin_ab <= np.sin(angle_tol_rad)) & (face_material[a] == face_material[b])
    n_f = len(faces)
    graph = sp.coo_matrix((np.ones(int(merge.sum())), (a[merge], b[merge])), shape=(n_f, n_f))
    label = _first_order_labels(connected_components(graph, directed=False)[1])

    label, normal, origin, u_axis, v_axis, polygons = _surface_polygons(vertices, faces, cross, label)
    n_s = len(polygons)
    area_s = np.bincount(label, weights=area, minlength=n_s)
    first_face = np.full(n_s, n_f, dtype=np.int64)
    np.minimum.at(first_face, label, np.arange(n_f))
    mat_s = face_material[first_face]
    part_s = face_part[first_face]
    body_s = body[first_face]

    # --- wall model per body ---
    models = None if part_wall_models is None else [m or wall_model for m in part_wall_models]
    if models is None and wall_model != "auto":
        models = [wall_model] * (int(face_part.max()) + 1)
    mode = body_wall_models(face_part, body, n_body, models)
    body_solid = closed & (volume > volume_tolerance_m3(vertices)) & (mode != "thin")
    auto = body_solid & (mode == "auto")
    if auto.any():
        body_solid &= ~room_shell_bodies(vertices, faces, body, closed, volume, auto)
    forced = mode == "solid"
    if (forced & ~body_solid).any():
        k = int(np.flatnonzero(forced & ~body_solid)[0])
        part = int(face_part[np.flatnonzero(body == k)[0]])
        pname = names[part] if names else f"#{part}"
        why = ("is not closed (it has boundary or inconsistently wound edges)" if not closed[k]
               else f"is closed but its normals point inward (signed volume {volume[k]:.3g} m³)")
        raise MapError(f"wall_model 'solid': part {pname!r} {why}; repair it or use wall_model 'thin'")
    solid_s = body_solid[body_s]
    thickness = np.array([materials[int(m)].thickness_m for m in mat_s], dtype=np.float64)
    wall = np.arange(n_s, dtype=np.int64)
    if solid_s.any():
        thick_solid, wall = _solid_walls(mesh, vertices, faces, body, body_solid, volume, label, edges, normal,
                                         origin, u_axis, v_axis, polygons, solid_s, body_s, scale)
        thickness = np.where(np.isnan(thick_solid), thickness, thick_solid)
        if declared_thickness_m is not None:  # what the scene says the wall is beats what the mesh measures
            declared = np.asarray(declared_thickness_m, dtype=np.float64)[part_s]
            thickness = np.where(solid_s & np.isfinite(declared), declared, thickness)
    detected = "solid" if solid_s.all() else ("thin" if not solid_s.any() else "mixed")
    surfaces = Surfaces(
        normal=normal, offset_m=np.einsum("ij,ij->i", normal, origin), origin_m=origin,
        u_axis=u_axis, v_axis=v_axis, polygons=tuple(polygons), area_m2=area_s,
        material_index=mat_s, part_index=part_s, thickness_m=thickness, two_sided=~solid_s,
        wall_index=_first_order_labels(wall),
    )
    return label, surfaces, detected


def _first_order_labels(label: np.ndarray) -> np.ndarray:
    """Relabel to 0..k-1 in order of first occurrence."""
    _, first, inverse = np.unique(label, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inverse.reshape(-1)]


def _frames(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In-plane axes with ``u × v = normal``; u is horizontal for walls (v then points up)."""
    ref = np.where(np.abs(normal[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(ref, normal)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(normal, u)


def _surface_polygons(vertices, faces, cross, label):
    """Planes, frames and (u, v) outlines per label; labels whose union falls apart are split."""
    n_s = int(label.max()) + 1
    nsum = np.zeros((n_s, 3))
    np.add.at(nsum, label, cross)  # area-weighted normal (Σ 2A·n)
    normal = nsum / np.linalg.norm(nsum, axis=1, keepdims=True)
    area2 = np.linalg.norm(cross, axis=1)
    centroid = vertices[faces].mean(axis=1)
    w = np.bincount(label, weights=area2, minlength=n_s)
    csum = np.stack([np.bincount(label, weights=area2 * centroid[:, k], minlength=n_s) for k in range(3)], axis=1)
    origin = csum / w[:, None]
    u_axis, v_axis = _frames(normal)
    rel = vertices[faces] - origin[label][:, None, :]
    uv = np.stack([np.einsum("fkj,fj->fk", rel, u_axis[label]), np.einsum("fkj,fj->fk", rel, v_axis[label])], axis=2)
    tris = shapely.polygons(uv)
    order = np.argsort(label, kind="stable")
    bounds = np.searchsorted(label[order], np.arange(n_s + 1))
    new_label = label.copy()
    polygons: list[shapely.Polygon] = []
    parent: list[int] = []
    for s in range(n_s):
        idx = order[bounds[s]:bounds[s + 1]]
        geom = tris[idx[0]] if len(idx) == 1 else shapely.union_all(tris[idx])
        if not geom.is_valid:
            geom = geom.buffer(0)
        parts = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, shapely.Polygon) and not g.is_empty]
        if len(parts) == 1:
            polygons.append(shapely.orient_polygons(parts[0]))
            parent.append(s)
            new_label[idx] = len(polygons) - 1
            continue
        # Triangles meeting only at a vertex: one surface per connected piece, by centroid.
        c = uv[idx].mean(axis=1)
        dist = np.stack([shapely.distance(g, shapely.points(c)) for g in parts], axis=1)
        which = np.argmin(dist, axis=1)
        for k, g in enumerate(parts):
            if np.any(which == k):
                polygons.append(shapely.orient_polygons(g))
                parent.append(s)
                new_label[idx[which == k]] = len(polygons) - 1
    parent_arr = np.asarray(parent, dtype=np.int64)
    # Renumber surfaces in order of their first face; split pieces keep the parent's frame.
    final = _first_order_labels(new_label)
    perm = np.empty(len(polygons), dtype=np.int64)
    perm[final] = new_label
    p = parent_arr[perm]
    return final, normal[p], origin[p], u_axis[p], v_axis[p], [polygons[i] for i in perm]


def _solid_walls(mesh, vertices, faces, body, body_solid, volume, label, edges, normal, origin, u_axis, v_axis,
                 polygons, solid_s, body_s, scale):
    """Thickness through the body and wall grouping for solid surfaces (see module docstring)."""
    n_s = len(polygons)
    sidx = np.flatnonzero(solid_s)
    pts = np.array([shapely.get_coordinates(polygons[i].point_on_surface())[0] for i in sidx])
    start = origin[sidx] + pts[:, :1] * u_axis[sidx] + pts[:, 1:] * v_axis[sidx]
    eps = max(1e-5, 1e-7 * scale)  # step into the material so the own face is not hit
    ray_o = start - eps * normal[sidx]
    ray_d = -normal[sidx]
    loc, ray, tri = mesh.ray.intersects_location(ray_o, ray_d, multiple_hits=True)
    dist = np.einsum("ij,ij->i", loc - ray_o[ray], ray_d[ray]) if len(ray) else np.zeros(0)
    keep = (body[tri] == body_s[sidx[ray]]) & (label[tri] != sidx[ray]) & (dist > 0)
    ray, tri, dist = ray[keep], tri[keep], dist[keep]
    order = np.lexsort((dist, ray))
    first = order[np.r_[True, ray[order][1:] != ray[order][:-1]]] if len(order) else order
    thickness = np.full(n_s, np.nan)
    hit = np.full(n_s, -1, dtype=np.int64)
    thickness[sidx[ray[first]]] = dist[first] + eps
    hit[sidx[ray[first]]] = label[tri[first]]

    # Convex bodies: one wall each. Non-convex: caps join a neighbour, then leg faces pair.
    n_body = len(body_solid)
    convex = np.zeros(n_body, dtype=bool)
    by_body = np.argsort(body, kind="stable")
    cut = np.searchsorted(body[by_body], np.arange(n_body + 1))
    for k in np.flatnonzero(body_solid):
        fk = faces[by_body[cut[k]:cut[k + 1]]]
        try:
            hull = ConvexHull(vertices[np.unique(fk)]).volume
        except QhullError:
            continue
        convex[k] = hull <= volume[k] * (1.0 + 1e-6) + 1e-12 * scale**3
    ii, jj = [np.arange(n_s)], [np.arange(n_s)]
    conv_s = solid_s & convex[body_s]
    first_of_body = np.full(n_body, n_s, dtype=np.int64)
    np.minimum.at(first_of_body, body_s[conv_s], np.flatnonzero(conv_s))
    ii.append(np.flatnonzero(conv_s))
    jj.append(first_of_body[body_s[conv_s]])
    # Caps: surfaces clearly thicker through the body than an edge-adjacent neighbour of
    # the same body; each joins its thinnest neighbour (lowest index on a tie). Thickness
    # falls strictly along these links, so each cap ends at one non-cap wall face.
    sa, sb = label[edges["pairs"][:, 0]], label[edges["pairs"][:, 1]]
    cross_s = sa != sb
    na = np.concatenate([sa[cross_s], sb[cross_s]])
    nb = np.concatenate([sb[cross_s], sa[cross_s]])
    loose = solid_s & ~convex[body_s] & np.isfinite(thickness)
    sel = loose[na] & np.isfinite(thickness[nb])
    na, nb = na[sel], nb[sel]
    cap = np.zeros(n_s, dtype=bool)
    if len(na):
        o = np.lexsort((nb, thickness[nb], na))
        na, nb = na[o], nb[o]
        lead = np.r_[True, na[1:] != na[:-1]]
        na, nb = na[lead], nb[lead]
        joins = thickness[nb] < 0.5 * thickness[na]
        cap[na[joins]] = True
        ii.append(na[joins])
        jj.append(nb[joins])
    # The two faces of a wall leg: anti-parallel back-ray pairs of non-cap surfaces.
    s1 = np.flatnonzero(loose & ~cap & (hit >= 0))
    s2 = hit[s1]
    anti = (np.einsum("ij,ij->i", normal[s1], normal[s2]) < PAIR_COS) & ~cap[s2]
    ii.append(s1[anti])
    jj.append(s2[anti])
    i_all, j_all = np.concatenate(ii), np.concatenate(jj)
    graph = sp.coo_matrix((np.ones(len(i_all)), (i_all, j_all)), shape=(n_s, n_s))
    wall = connected_components(graph, directed=False)[1]
    return np.where(solid_s, thickness, np.nan), wall
