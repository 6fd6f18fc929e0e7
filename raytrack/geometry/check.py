"""Mesh checks and repairs of raw triangles (the geometry behind ``raytrack maps check``).

:func:`mesh_issues` reports each defect of raw triangles (as read, before the loader
drops anything) with where it is; :func:`building_issues` the carrier problems of a
:class:`Building`; :func:`repair_parts` removes what cannot be right and makes the
winding consistent and outward. Reading files and materials is
:mod:`raytrack.io.check`'s (the loader's own readers, so both name parts alike).

Checks (code — severity — meaning):

* ``empty-mesh`` — error — no triangles;
* ``invalid-face`` — error — a face indexes a vertex that does not exist;
* ``nan-vertex`` — error — a vertex used by a face is NaN or infinite;
* ``degenerate-face`` / ``duplicate-face`` — warning — zero-area triangles, or a triangle
  repeating an earlier one (same vertices, same winding); the loaders drop both;
* ``inconsistent-normals`` — warning — two faces of a part share an edge in the same
  direction (one of them is wound the other way round);
* ``wound-inward`` — warning — a closed body whose normals all point into it; the
  loader flips it (unless the wall model is ``"thin"``), so it is the solid it is when
  wound outward. A room shell (:mod:`raytrack.geometry.shells`) is not reported: its
  winding is no defect;
* ``two-faced-wall`` — warning — overlapping coplanar faces with opposite normals
  within 1 mm (a zero-thickness double wall a tracer meets twice); a solid (closed)
  body resting against another body is not reported: its one-sided face is met only
  from inside the material;
* ``gap`` — warning — boundary edges of a nearly closed body (one meant to be solid),
  or vertices closer than 1 mm that are not shared (cracks between walls);
* ``frequency-range`` — error — the carrier is outside a material's validity range
  (``no-material`` and ``unknown-material`` come from loading a file).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import trimesh
from scipy.spatial import cKDTree

from raytrack.errors import FrequencyRangeError
from raytrack.geometry.building import Building
from raytrack.geometry.shells import ROOM_DEPTH_M, inward_faces
from raytrack.geometry.surfaces import (
    degenerate_faces, duplicate_faces, face_bodies, face_geometry, part_vertex_ids, signed_volume,
    volume_tolerance_m3,
)

CRACK_M = 1e-3
"""Unshared vertices closer than this are a crack; coincident planes closer than this a double wall."""

NEARLY_CLOSED = 0.25
"""A body with at most this fraction of boundary edges is taken as meant to be closed."""


@dataclass(frozen=True, slots=True)
class Issue:
    """One finding of :func:`mesh_issues` (or of :func:`raytrack.io.check.check_mesh`).

    Attributes
    ----------
    severity : {"error", "warning"}
    code : str
        Stable identifier, e.g. ``"degenerate-face"``.
    message : str
    count : int
        How many faces/edges/vertices the finding covers (the location is the first).
    face, vertex : int or None
        Index into the file's faces / vertices (as read, parts stacked in order).
    part : str or None
    point_m : (3,) tuple of float or None
        World coordinates of the first occurrence.
    """

    severity: str
    code: str
    message: str
    count: int = 1
    face: int | None = None
    vertex: int | None = None
    part: str | None = None
    point_m: tuple[float, float, float] | None = None

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly form (``None`` fields left out)."""
        return {k: getattr(self, k) if k != "point_m" else list(self.point_m)
                for k in self.__slots__ if getattr(self, k) is not None}


@dataclass(frozen=True, slots=True)
class CheckReport:
    """Findings for one mesh.

    Attributes
    ----------
    source : str
    issues : tuple of Issue
    faces, vertices : int
        Counts as read.
    parts : tuple of str
    repairs : tuple of str
        What :func:`raytrack.io.check.repair` changed (empty for a plain check).
    """

    source: str
    issues: tuple[Issue, ...]
    faces: int
    vertices: int
    parts: tuple[str, ...]
    repairs: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """No errors (warnings allowed)."""
        return not any(i.severity == "error" for i in self.issues)

    def codes(self) -> set[str]:
        """The distinct issue codes."""
        return {i.code for i in self.issues}

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly form."""
        return {"source": self.source, "ok": self.ok, "faces": self.faces, "vertices": self.vertices,
                "parts": list(self.parts), "issues": [i.to_dict() for i in self.issues],
                "repairs": list(self.repairs)}

    def lines(self) -> list[str]:
        """Human-readable lines, one per issue."""
        n = len(self.parts)
        out = [f"{self.source}: {self.faces} triangles, {n} part{'' if n == 1 else 's'}: "
               f"{'OK' if self.ok else 'ERRORS'}"]
        out += [f"  {r}" for r in self.repairs]
        for i in self.issues:
            where = ", ".join(x for x in (
                f"part {i.part!r}" if i.part else "", f"face {i.face}" if i.face is not None else "",
                f"vertex {i.vertex}" if i.vertex is not None else "",
                "at (" + ", ".join(f"{c:.4g}" for c in i.point_m) + ")" if i.point_m else "") if x)
            out.append(f"  {i.severity}: {i.code}: {i.message}" + (f" [{where}]" if where else ""))
        return out


def mesh_issues(vertices: np.ndarray, faces: np.ndarray, face_part: np.ndarray,
                part_names: tuple[str, ...]) -> list[Issue]:
    """Defects of raw triangles, each located (see the module docstring for the codes).

    Parameters
    ----------
    vertices : (V, 3) float64
        May hold NaN (reported).
    faces : (F, 3) int64
        May index past ``V`` (reported).
    face_part : (F,) int64
        Index into ``part_names`` per face.
    part_names : tuple of str
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    fp = np.asarray(face_part, dtype=np.int64).reshape(-1)
    if len(f) == 0:
        return [Issue("error", "empty-mesh", "the mesh has no triangles")]
    out: list[Issue] = []
    valid = np.all((f >= 0) & (f < len(v)), axis=1)
    if not valid.all():
        i = int(np.flatnonzero(~valid)[0])
        out.append(Issue("error", "invalid-face", f"{int((~valid).sum())} faces index vertices outside "
                         f"0..{len(v) - 1}", int((~valid).sum()), face=i, part=part_names[fp[i]]))
    finite = np.all(np.isfinite(v), axis=1)
    used = np.zeros(len(v), dtype=bool)
    used[f[valid].reshape(-1)] = True
    nan_v = np.flatnonzero(used & ~finite)
    if len(nan_v):
        out.append(Issue("error", "nan-vertex", f"{len(nan_v)} vertices used by faces are NaN or infinite",
                         len(nan_v), vertex=int(nan_v[0])))
    valid[valid] = finite[f[valid]].all(axis=1)
    idx = np.flatnonzero(valid)  # original face index of each checked face
    if len(idx) == 0:
        return out
    mesh = trimesh.Trimesh(np.where(finite[:, None], v, 0.0), f[idx], process=False, validate=False)
    mesh.merge_vertices()
    mv, mf, mp = np.asarray(mesh.vertices), np.asarray(mesh.faces), fp[idx]
    centroid = mv[mf].mean(axis=1)
    bad = degenerate_faces(mv, mf)
    dup = duplicate_faces(mf) & ~bad
    for mask, code, what in ((bad, "degenerate-face", "zero-area faces"), (dup, "duplicate-face", "duplicate faces")):
        if mask.any():
            k = int(np.flatnonzero(mask)[0])
            out.append(Issue("warning", code, f"{int(mask.sum())} {what} (dropped on load)", int(mask.sum()),
                             face=int(idx[k]), part=part_names[mp[k]], point_m=_pt(centroid[k])))
    good = ~(bad | dup)
    idx, mf, mp = idx[good], mf[good], mp[good]
    if len(mf) == 0:
        return out
    body, closed, edges = face_bodies(mf, mp)
    out += _winding_issues(mv, mf, mp, idx, part_names, edges)
    out += _inward_issues(mv, mf, mp, idx, part_names)
    out += _gap_issues(mv, mf, mp, idx, part_names, body, closed, edges)
    out += _double_walls(mv, mf, mp, idx, part_names, body, closed)
    return out


def building_issues(building: Building) -> list[Issue]:
    """Carrier problems of a building: each material must cover its ``frequency_hz``."""
    b = building
    out = []
    for m_index, m in enumerate(b.materials):
        try:
            m.check_frequency(b.frequency_hz)
        except FrequencyRangeError as exc:
            parts = sorted({b.part_names[p] for p in np.unique(b.face_part[b.face_material == m_index])})
            out.append(Issue("error", "frequency-range", str(exc), part=", ".join(parts) or None))
    return out


def repair_parts(vertices: np.ndarray, faces: np.ndarray, face_part: np.ndarray, part_names: tuple[str, ...]
                 ) -> tuple[list[tuple[str, np.ndarray, np.ndarray]], list[str]]:
    """Repaired triangles per part and what was done.

    Removes faces with invalid indices or NaN vertices, zero-area and duplicate faces;
    flips the minority winding of each edge-connected piece of a part so all its faces
    agree, then turns each closed body wound inward outward (as the loader would).

    Returns
    -------
    parts : list of (name, (V, 3) float64, (F, 3) int64)
        Parts that keep faces, in order.
    done : list of str
        One line per kind of change.
    """
    v, f, fp = (np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64),
                np.asarray(face_part, dtype=np.int64))
    done: list[str] = []
    valid = np.all((f >= 0) & (f < len(v)), axis=1)
    valid[valid] = np.all(np.isfinite(v[f[valid]]), axis=(1, 2))
    finite = np.all(np.isfinite(v), axis=1)[:, None]
    mesh = trimesh.Trimesh(np.where(finite, v, 0.0), f[valid], process=False, validate=False)
    mesh.merge_vertices()
    bad = degenerate_faces(mesh.vertices, mesh.faces)
    dup = duplicate_faces(mesh.faces) & ~bad
    for n, what in ((int((~valid).sum()), "with invalid indices or NaN vertices"),
                    (int(bad.sum()), "degenerate (zero-area)"), (int(dup.sum()), "duplicate")):
        if n:
            done.append(f"removed {n} faces {what}")
    keep = ~(bad | dup)
    kept, fpart = np.asarray(mesh.faces)[keep], fp[valid][keep]
    parts, flipped, turned = [], 0, []
    for k, name in enumerate(part_names):
        pf = kept[fpart == k]
        if len(pf) == 0:
            continue
        used, inv = np.unique(pf, return_inverse=True)
        part = trimesh.Trimesh(mesh.vertices[used], inv.reshape(-1, 3), process=False, validate=False)
        flipped += _fix_winding(part)
        pfaces = np.asarray(part.faces).copy()
        # every closed body wound inward, room shells too (thin either way: turning them costs nothing)
        inward = inward_faces(part.vertices, pfaces, np.zeros(len(pfaces), dtype=np.int64), ["solid"])
        if inward.any():
            pfaces[inward] = pfaces[inward][:, ::-1]
            turned.append(f"{name!r} ({int(inward.sum())} faces)")
        parts.append((name, np.asarray(part.vertices), pfaces))
    if flipped:
        done.append(f"flipped the winding of {flipped} faces")
    if turned:
        done.append(f"turned closed bodies wound inward outward: {', '.join(turned)}")
    return parts, done


def _fix_winding(part: trimesh.Trimesh) -> int:
    """Make each edge-connected piece consistently wound, keeping its majority (by area); flips done."""
    before = np.asarray(part.faces).copy()
    trimesh.repair.fix_winding(part)
    after = np.asarray(part.faces)
    changed = ~np.all(_cyclic(before) == _cyclic(after), axis=1)
    if not changed.any():
        return 0
    adj = part.face_adjacency
    label = trimesh.graph.connected_component_labels(adj, node_count=len(after))
    area = part.area_faces
    flipped_area = np.bincount(label, weights=area * changed)
    revert = flipped_area > 0.5 * np.bincount(label, weights=area)  # the majority was reversed
    faces = after.copy()
    back = revert[label]
    faces[back] = faces[back][:, ::-1]
    part.faces = faces
    return int(np.sum(changed != back))


def _cyclic(faces: np.ndarray) -> np.ndarray:
    shift = np.argmin(faces, axis=1)
    return faces[np.arange(len(faces))[:, None], (shift[:, None] + np.arange(3)) % 3]


def _pt(x) -> tuple[float, float, float]:
    return tuple(float(c) for c in np.asarray(x, dtype=np.float64).reshape(3))


def _winding_issues(mv, mf, mp, idx, names, edges) -> list[Issue]:
    """Manifold edges used twice in one direction: a face of the pair is wound the other way."""
    same_dir = (edges["count"] == 2) & (np.abs(edges["balance"]) == 2)
    if not same_dir.any():
        return []
    out = []
    e_face = edges["face"]
    use = same_dir[edges["edge"]]
    faces_bad, edge_bad = e_face[use], edges["edge"][use]
    for part in np.unique(mp[faces_bad]):
        sel = mp[faces_bad] == part
        k = int(faces_bad[sel][0])
        e = edges["vertices"][int(edge_bad[sel][0])]
        n_edges = len(np.unique(edge_bad[sel]))
        out.append(Issue("warning", "inconsistent-normals",
                         f"{n_edges} edges join faces wound in opposite senses (flipped normals)", n_edges,
                         face=int(idx[k]), part=names[part], point_m=_pt(_edge_mid(mv, mf, mp, k, e))))
    return out


def _inward_issues(mv, mf, mp, idx, names) -> list[Issue]:
    """Solid bodies wound inward, one warning per part (a room shell's winding is no defect)."""
    inward = inward_faces(mv, mf, mp)
    out = []
    for part in np.unique(mp[inward]):
        sel = np.flatnonzero(inward & (mp == part))
        vol = -float(signed_volume(mv, mf[sel], np.zeros(len(sel), dtype=np.int64), 1)[0])
        out.append(Issue("warning", "wound-inward", f"a closed body of {vol:.3g} m³ is wound inward (normals into "
                         "the material): repaired on load, its faces flipped so it is a solid as if wound outward "
                         f"(a room shell less than {ROOM_DEPTH_M:g} m deep needs wall_model 'thin')", len(sel), face=int(idx[sel[0]]),
                         part=names[part], point_m=_pt(mv[mf[sel]].mean(axis=(0, 1)))))
    return out


def _edge_mid(mv, mf, mp, face, pv_edge):
    """Midpoint of a face's edge given in per-part ids: the face corners matching it."""
    pv = part_vertex_ids(mf, mp)[face]
    corners = mf[face][np.isin(pv, pv_edge)]
    return mv[corners].mean(axis=0)


def _gap_issues(mv, mf, mp, idx, names, body, closed, edges) -> list[Issue]:
    out = []
    boundary = edges["count"] == 1
    e_body = body[edges["face"]]
    b_use = boundary[edges["edge"]]
    n_b = np.bincount(e_body[b_use], minlength=len(closed))
    n_all = np.bincount(body[edges["face"]], minlength=len(closed)) / 2.0  # ≈ edges per body
    cross, _ = face_geometry(mv, mf)
    for k in np.flatnonzero((n_b > 0) & (n_b <= NEARLY_CLOSED * n_all)):
        fk = np.flatnonzero(body == k)
        nrm = cross[fk] / np.linalg.norm(cross[fk], axis=1, keepdims=True)
        if np.all(np.abs(nrm @ nrm[0]) > 0.999):
            continue  # a flat sheet is open by nature
        first = int(np.flatnonzero(b_use & (e_body == k))[0])
        face = int(edges["face"][first])
        out.append(Issue("warning", "gap", f"a nearly closed body has {int(n_b[k])} boundary edges (not watertight: "
                         "it cannot be a solid wall)", int(n_b[k]), face=int(idx[face]), part=names[mp[face]],
                         point_m=_pt(_edge_mid(mv, mf, mp, face, edges["vertices"][edges["edge"][first]]))))
    used = np.unique(mf)
    pairs = cKDTree(mv[used]).query_pairs(CRACK_M, output_type="ndarray")
    if len(pairs):
        a, b = used[pairs[:, 0]], used[pairs[:, 1]]
        e = np.sort(mf[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        n_v = len(mv)
        joined = np.isin(np.minimum(a, b) * n_v + np.maximum(a, b), e[:, 0] * n_v + e[:, 1])
        a, b = a[~joined], b[~joined]
        if len(a):
            d = float(np.linalg.norm(mv[a[0]] - mv[b[0]]))
            out.append(Issue("warning", "gap", f"{len(a)} pairs of vertices are closer than {CRACK_M * 1e3:g} mm but "
                             f"not shared (a crack of {d * 1e3:.3g} mm)", len(a), point_m=_pt(mv[a[0]])))
    return out


def _double_walls(mv, mf, mp, idx, names, body, closed) -> list[Issue]:
    """Overlapping coplanar faces of opposite normals (planes within CRACK_M)."""
    cross, area = face_geometry(mv, mf)
    n = cross / (2.0 * area[:, None])
    dominant = np.argmax(np.abs(n), axis=1)
    sign = np.sign(n[np.arange(len(n)), dominant])
    nc = n * sign[:, None]
    d = np.einsum("ij,ij->i", nc, mv[mf[:, 0]])
    key = np.column_stack([np.round(nc * 1e4).astype(np.int64), np.floor(d / CRACK_M).astype(np.int64)])
    # closed either way round: the loader turns an inward body outward
    solid = closed & (np.abs(signed_volume(mv, mf, body, len(closed))) > volume_tolerance_m3(mv))
    pos, neg = np.flatnonzero(sign > 0), np.flatnonzero(sign < 0)
    if len(pos) == 0 or len(neg) == 0:
        return []
    _, inv = np.unique(np.concatenate([key[pos]] + [key[neg] + [0, 0, 0, s] for s in (-1, 0, 1)]),
                       axis=0, return_inverse=True)
    gp, gn = inv[:len(pos)], inv[len(pos):].reshape(3, -1)
    hits = []
    for g in np.intersect1d(gp, gn):
        p, q = pos[gp == g], neg[np.any(gn == g, axis=0)]
        pi, qi = np.repeat(p, len(q)), np.tile(q, len(p))
        keep = ~((solid[body[pi]] | solid[body[qi]]) & (body[pi] != body[qi]))
        pi, qi = pi[keep], qi[keep]
        if len(pi) == 0:
            continue
        axes = [a for a in range(3) if a != dominant[pi[0]]]
        tp = shapely.polygons(mv[mf[pi]][:, :, axes])
        tq = shapely.polygons(mv[mf[qi]][:, :, axes])
        over = shapely.area(shapely.intersection(tp, tq))
        hit = over > 1e-6 * np.minimum(area[pi], area[qi]) + 1e-9
        hits += list(zip(pi[hit], qi[hit]))
    if not hits:
        return []
    a, b = hits[0]
    return [Issue("warning", "two-faced-wall", f"{len(hits)} face pairs overlap back to back in one plane "
                  f"(a zero-thickness double wall, met twice by a ray); first with face {int(idx[b])} "
                  f"of part {names[mp[b]]!r}", len(hits), face=int(idx[a]), part=names[mp[a]],
                  point_m=_pt(mv[mf[a]].mean(axis=0)))]


