"""Mesh checks and repairs for building files (``raytrack maps check``).

:func:`check_mesh` reads the raw triangles (with trimesh, so a file the loaders reject
can still be diagnosed) and reports each defect with where it is. When the file also
loads as a building, material problems are reported too. :func:`repair` removes what
cannot be right, makes the winding consistent and writes a GLB that keeps part names.

Checks (code — severity — meaning):

* ``empty-mesh`` — error — no triangles;
* ``invalid-face`` — error — a face indexes a vertex that does not exist;
* ``nan-vertex`` — error — a vertex used by a face is NaN or infinite;
* ``degenerate-face`` / ``duplicate-face`` — warning — zero-area triangles, or a triangle
  repeating an earlier one (same vertices, same winding); the loaders drop both;
* ``inconsistent-normals`` — warning — two faces of a part share an edge in the same
  direction (one of them is wound the other way round);
* ``two-faced-wall`` — warning — overlapping coplanar faces with opposite normals
  within 1 mm (a zero-thickness double wall a tracer meets twice); a solid (closed,
  outward) body resting against another body is not reported: its one-sided face is
  met only from inside the material;
* ``gap`` — warning — boundary edges of a nearly closed body (one meant to be solid),
  or vertices closer than 1 mm that are not shared (cracks between walls);
* ``no-material``, ``unknown-material``, ``frequency-range`` — error — from loading the
  file as a building (its materials and sidecar).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
import trimesh
from scipy.spatial import cKDTree

from raytrack.atomic import write_bytes
from raytrack.errors import FrequencyRangeError, InputError, MapError, MaterialError, RaytrackError, RaytrackWarning
from raytrack.geometry.building import Building
from raytrack.geometry.surfaces import (
    degenerate_faces, duplicate_faces, face_bodies, face_geometry, part_vertex_ids, signed_volume,
)

CRACK_M = 1e-3
"""Unshared vertices closer than this are a crack; coincident planes closer than this a double wall."""

NEARLY_CLOSED = 0.25
"""A body with at most this fraction of boundary edges is taken as meant to be closed."""


@dataclass(frozen=True, slots=True)
class Issue:
    """One finding of :func:`check_mesh`.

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
        What :func:`repair` changed (empty for a plain check).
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
        out = [f"{self.source}: {self.faces} triangles, {len(self.parts)} parts: "
               f"{'OK' if self.ok else 'ERRORS'}"]
        out += [f"  {r}" for r in self.repairs]
        for i in self.issues:
            where = ", ".join(x for x in (
                f"part {i.part!r}" if i.part else "", f"face {i.face}" if i.face is not None else "",
                f"vertex {i.vertex}" if i.vertex is not None else "",
                "at (" + ", ".join(f"{c:.4g}" for c in i.point_m) + ")" if i.point_m else "") if x)
            out.append(f"  {i.severity}: {i.code}: {i.message}" + (f" [{where}]" if where else ""))
        return out


@dataclass(frozen=True)
class _Raw:
    """Triangles as read, with their parts; ``materials`` maps part → the file's material object."""

    vertices: np.ndarray
    faces: np.ndarray
    face_part: np.ndarray
    part_names: tuple[str, ...]
    source: str
    path: Path | None = None
    building: Building | None = None
    materials: dict = field(default_factory=dict)


def check_mesh(source: str | Path | Building | trimesh.Trimesh | trimesh.Scene) -> CheckReport:
    """Check a building file, a bundled map name, a :class:`Building` or a trimesh object.

    Raises
    ------
    MapError
        The file is missing or unreadable as a mesh at all.
    """
    raw = _read(source)
    issues = _geometry_issues(raw)
    issues += _material_issues(raw, has_errors=any(i.severity == "error" for i in issues))
    return CheckReport(raw.source, tuple(issues), len(raw.faces), len(raw.vertices), raw.part_names)


def repair(source: str | Path | Building | trimesh.Trimesh | trimesh.Scene, out_path: str | Path) -> CheckReport:
    """Repair a mesh and write it as GLB (one node per part, names and material names kept).

    Removes faces with invalid indices or NaN vertices, zero-area and duplicate faces,
    and flips the minority winding of each edge-connected piece of a part so all its
    faces agree (a piece whose faces are all inward, like a room shell, stays so). The
    file is written to a temporary file beside ``out_path`` and moved into place.

    Returns
    -------
    CheckReport
        The check of the written file, with :attr:`CheckReport.repairs` listing the changes.
    """
    out = Path(out_path)
    if out.suffix.lower() != ".glb":
        raise InputError(f"repair writes GLB only; give an output path ending in .glb, got {out}")
    raw = _read(source)
    v, f, fp = raw.vertices, raw.faces, raw.face_part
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
    faces, fpart = np.asarray(mesh.faces)[keep], fp[valid][keep]
    if len(faces) == 0:
        raise MapError(f"{raw.source}: nothing left to write after removing broken faces")
    scene = trimesh.Scene()
    flipped = 0
    for k, name in enumerate(raw.part_names):
        pf = faces[fpart == k]
        if len(pf) == 0:
            continue
        used, inv = np.unique(pf, return_inverse=True)
        part = trimesh.Trimesh(mesh.vertices[used], inv.reshape(-1, 3), process=False, validate=False)
        flipped += _fix_winding(part)
        material = raw.materials.get(name)
        if material is not None:
            part.visual = trimesh.visual.TextureVisuals(material=material)
        scene.add_geometry(part, geom_name=name, node_name=name)
    if flipped:
        done.append(f"flipped the winding of {flipped} faces")
    data = scene.export(file_type="glb")
    write_bytes(out, data)
    report = check_mesh(out)
    return CheckReport(report.source, report.issues, report.faces, report.vertices, report.parts,
                       tuple(done) or ("nothing to repair",))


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


def _read(source) -> _Raw:
    if isinstance(source, Building):
        m = source.mesh
        names = tuple(source.part_names)
        materials = {}
        for k, name in enumerate(names):  # keep each part's material name for the GLB
            used = source.face_material[source.face_part == k]
            if len(used):
                materials[name] = trimesh.visual.material.PBRMaterial(name=source.materials[int(used[0])].name)
        return _Raw(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64),
                    np.asarray(source.face_part, dtype=np.int64), names, str(source.source or source.name),
                    building=source, materials=materials)
    if isinstance(source, trimesh.Trimesh):
        return _Raw(np.asarray(source.vertices, dtype=np.float64), np.asarray(source.faces, dtype=np.int64),
                    np.zeros(len(source.faces), dtype=np.int64), ("mesh",), "<trimesh>")
    if isinstance(source, trimesh.Scene):
        return _from_scene(source, "<scene>", None)
    from raytrack.catalog import resolve_map
    from raytrack.io.meshes import TRIMESH_ERRORS, trimesh_failure

    path = resolve_map(source)
    suffix = path.suffix.lower()
    try:
        if suffix == ".xml":  # Mitsuba: only raytrack reads it
            from raytrack.io import read_raw

            r = read_raw(path)
            return _Raw(r.vertices, r.faces, r.face_part, tuple(r.part_names), str(path), path)
        if suffix == ".obj":
            scene = trimesh.load_scene(str(path), process=False, split_objects=True, group_material=False)
        elif suffix in (".ply", ".stl"):
            mesh = trimesh.load_mesh(str(path), process=False)
            return _Raw(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64),
                        np.zeros(len(mesh.faces), dtype=np.int64), (path.stem,), str(path), path)
        else:
            scene = trimesh.load_scene(str(path), process=False)
    except RaytrackError:
        raise
    except TRIMESH_ERRORS as exc:  # what trimesh raises on a corrupt file; a bug of raytrack's propagates
        why = trimesh_failure(exc)
        if why is None:
            raise
        raise MapError(f"{path}: not a readable mesh ({why})"[:400]) from None
    return _from_scene(scene, str(path), path)


def _from_scene(scene: trimesh.Scene, source: str, path: Path | None) -> _Raw:
    verts, faces, fpart, names, materials, off = [], [], [], [], {}, 0
    for node in sorted(scene.graph.nodes_geometry, key=str):
        transform, gname = scene.graph[node]
        geom = scene.geometry.get(gname)
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        name = str(gname) if re.fullmatch(r"\d+(_\d+)?", str(node)) else str(node)
        while name in names:
            name += "_1"
        m = np.asarray(transform, dtype=np.float64)
        f = np.asarray(geom.faces, dtype=np.int64)
        verts.append(np.asarray(geom.vertices, dtype=np.float64) @ m[:3, :3].T + m[:3, 3])
        faces.append((f[:, ::-1] if np.linalg.det(m[:3, :3]) < 0 else f) + off)
        fpart.append(np.full(len(f), len(names), dtype=np.int64))
        materials[name] = getattr(geom.visual, "material", None)
        names.append(name)
        off += len(geom.vertices)
    if not names:
        return _Raw(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64), (), source, path)
    return _Raw(np.concatenate(verts), np.concatenate(faces), np.concatenate(fpart), tuple(names), source, path,
                materials=materials)


def _pt(x) -> tuple[float, float, float]:
    return tuple(float(c) for c in np.asarray(x, dtype=np.float64).reshape(3))


def _geometry_issues(raw: _Raw) -> list[Issue]:
    v, f, fp, names = raw.vertices, raw.faces, raw.face_part, raw.part_names
    if len(f) == 0:
        return [Issue("error", "empty-mesh", "the mesh has no triangles")]
    out: list[Issue] = []
    valid = np.all((f >= 0) & (f < len(v)), axis=1)
    if not valid.all():
        i = int(np.flatnonzero(~valid)[0])
        out.append(Issue("error", "invalid-face", f"{int((~valid).sum())} faces index vertices outside "
                         f"0..{len(v) - 1}", int((~valid).sum()), face=i, part=names[fp[i]]))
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
                             face=int(idx[k]), part=names[mp[k]], point_m=_pt(centroid[k])))
    good = ~(bad | dup)
    idx, mf, mp, centroid = idx[good], mf[good], mp[good], centroid[good]
    if len(mf) == 0:
        return out
    body, closed, edges = face_bodies(mf, mp)
    out += _winding_issues(mv, mf, mp, idx, names, edges)
    out += _gap_issues(mv, mf, mp, idx, names, body, closed, edges)
    out += _double_walls(mv, mf, mp, idx, names, body, closed)
    return out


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
    solid = closed & (signed_volume(mv, mf, body, len(closed)) > 0)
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


def _material_issues(raw: _Raw, has_errors: bool) -> list[Issue]:
    """Material and carrier problems, from the building itself or from loading the file."""
    if raw.building is not None:
        b = raw.building
        out = []
        for m_index, m in enumerate(b.materials):
            try:
                m.check_frequency(b.frequency_hz)
            except FrequencyRangeError as exc:
                parts = sorted({b.part_names[p] for p in np.unique(b.face_part[b.face_material == m_index])})
                out.append(Issue("error", "frequency-range", str(exc), part=", ".join(parts) or None))
        return out
    if raw.path is None:
        return []
    try:
        from raytrack.io import load_building
    except ImportError:
        return []
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RaytrackWarning)  # dropped faces are reported above
            load_building(raw.path)
    except FrequencyRangeError as exc:
        return [Issue("error", "frequency-range", str(exc), part=_part_in(str(exc)))]
    except MaterialError as exc:
        return [Issue("error", "unknown-material", str(exc), part=_part_in(str(exc)))]
    except MapError as exc:
        text = str(exc)
        if "material" in text:
            return [Issue("error", "no-material", text, part=_part_in(text))]
        if not has_errors:
            return [Issue("error", "load-error", text)]
    except RaytrackError as exc:
        if not has_errors:
            return [Issue("error", "load-error", str(exc))]
    return []


def _part_in(text: str) -> str | None:
    m = re.search(r"part '([^']+)'", text)
    return m.group(1) if m else None
