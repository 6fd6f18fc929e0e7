"""Diffracting edges (wedges) of a building mesh, for the uniform theory of diffraction.

A wedge is a straight edge segment where two non-coplanar faces meet, or the free edge
of a thin sheet (a half-plane screen). Per wedge the edge-fixed frame of Kouyoumjian and
Pathak is stored: the *0-face* tangent t̂₀ (in face 0, perpendicular to the edge, pointing
into the face), its exterior normal n̂₀ and the edge direction ê = t̂₀ × n̂₀, so that the
angle φ about the edge, measured from the 0-face through the air (exterior) region, grows
from t̂₀ towards n̂₀. The n-face lies at φ = nπ: **the exterior angle is nπ**, 1 ≤ n ≤ 2
(n = 3/2 for a convex right-angled corner, n = 2 for a screen).

What is a wedge here (and what is not):

* an edge shared by exactly two faces whose planes differ by more than
  :data:`COPLANAR_TOL_RAD` — seams between coplanar triangles (a wall split into
  triangles, two coplanar surfaces of different parts) are no wedge;
* a wedge's solid interior is the sector behind a face of a closed solid (its normal
  points into the air); between two thin sheets it is the smaller of the two sectors.
  Concave edges (exterior angle < π, an inside corner) do not diffract and are dropped;
* a boundary edge of a thin (two-sided) sheet is a screen, n = 2, with both faces the
  sheet itself;
* an edge lying inside a third surface — the foot of a wall on the floor, its head at a
  ceiling, the end of a partition against another wall, a pane's rim in its frame — is a
  junction, not a free wedge: the third surface splits the exterior angle into concave
  corners (≤ π of air each), so it is dropped. **Edges on the ground and ceiling boundary
  therefore never diffract**; a floor slab's free edge (a screen in the open) does;
* edges of more than two faces (non-manifold junctions) are dropped.

Collinear triangle edges of the same two surfaces are joined into one segment, so an
edge split by the triangulation is one wedge and a diffraction point on a shared vertex is
found once. Everything is vectorised over the mesh's edges; :func:`wedges_of` caches the
result per :class:`~raytrack.tracing.scene.TraceScene`.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import shapely

from raytrack.geometry.surfaces import edge_table
from raytrack.tracing.scene import TraceScene

COPLANAR_TOL_RAD = 1e-3
"""Faces whose planes meet at less than this angle form no wedge (UTD's D → 0 as n → 1)."""

_FOLD_TOL = 1e-9  # |sin| of the angle between the two face tangents below which a fold is a screen


@dataclass(frozen=True, slots=True)
class Wedges:
    """Straight diffracting edges of a building, as flat arrays over E wedges.

    Attributes
    ----------
    origin_m : (E, 3) float64
        Start of the edge segment; the edge is ``origin_m + t · edge`` for t ∈ [0, length_m].
    edge : (E, 3) float64
        Unit edge direction ê = t̂₀ × n̂₀.
    length_m : (E,) float64
    tangent0 : (E, 3) float64
        t̂₀: unit vector in the 0-face, perpendicular to the edge, pointing into the face.
    normal0, normaln : (E, 3) float64
        Unit normals of the 0-face and the n-face on the exterior (air) side.
    n : (E,) float64
        Exterior angle over π (1 < n ≤ 2).
    surface0, surfacen : (E,) int64
        Surfaces of the two faces (equal for a screen).
    material0, materialn : (E,) int64
        Their materials (indices into ``Building.materials``).
    screen : (E,) bool
        Free edge of a thin sheet (n = 2).
    """

    origin_m: np.ndarray
    edge: np.ndarray
    length_m: np.ndarray
    tangent0: np.ndarray
    normal0: np.ndarray
    normaln: np.ndarray
    n: np.ndarray
    surface0: np.ndarray
    surfacen: np.ndarray
    material0: np.ndarray
    materialn: np.ndarray
    screen: np.ndarray

    def __post_init__(self) -> None:
        e = len(self.length_m)
        for name in ("origin_m", "edge", "tangent0", "normal0", "normaln"):
            if np.shape(getattr(self, name)) != (e, 3):
                raise ValueError(f"Wedges.{name} must have shape ({e}, 3), got {np.shape(getattr(self, name))}")
        for name in ("n", "surface0", "surfacen", "material0", "materialn", "screen"):
            if np.shape(getattr(self, name)) != (e,):
                raise ValueError(f"Wedges.{name} must have shape ({e},), got {np.shape(getattr(self, name))}")

    def __len__(self) -> int:
        return int(len(self.length_m))

    @property
    def end_m(self) -> np.ndarray:
        """``(E, 3)`` end point of each edge segment."""
        return self.origin_m + self.length_m[:, None] * self.edge

    @property
    def exterior_angle_rad(self) -> np.ndarray:
        """``(E,)`` exterior (air) angle nπ of each wedge."""
        return self.n * np.pi

    def select(self, mask: np.ndarray) -> "Wedges":
        """The wedges where ``mask`` (boolean or integer index over E) holds."""
        idx = np.asarray(mask)
        return Wedges(**{name: getattr(self, name)[idx] for name in self.__dataclass_fields__})


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perp(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Component of ``v`` perpendicular to the unit ``axis``, normalised."""
    return _unit(v - np.einsum("ij,ij->i", v, axis)[:, None] * axis)


def _third_vertex(faces: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The vertex id of each face that is neither ``a`` nor ``b``."""
    other = (faces != a[:, None]) & (faces != b[:, None])
    return faces[np.arange(len(faces)), np.argmax(other, axis=1)]


def extract_wedges(scene: TraceScene, coplanar_tol_rad: float = COPLANAR_TOL_RAD) -> Wedges:
    """All diffracting wedges of the scene's building (see the module docstring).

    Parameters
    ----------
    scene : TraceScene
    coplanar_tol_rad : float
        Faces closer than this to coplanar form no wedge.

    Returns
    -------
    Wedges
    """
    b = scene.building
    verts = np.asarray(b.mesh.vertices, dtype=np.float64)
    faces = np.asarray(b.mesh.faces, dtype=np.int64)
    fs = scene.face_surface
    surf = b.surfaces
    table = edge_table(faces)
    count, ev = table["count"], table["vertices"]
    # The faces of every edge, in edge order (each edge's uses are consecutive after the sort).
    order = np.argsort(table["edge"], kind="stable")
    edge_sorted, face_sorted = table["edge"][order], table["face"][order]
    first = np.searchsorted(edge_sorted, np.arange(len(count)))
    two = np.flatnonzero(count == 2)
    one = np.flatnonzero(count == 1)
    fa, fb = face_sorted[first[two]], face_sorted[first[two] + 1]
    p0, p1 = verts[ev[two, 0]], verts[ev[two, 1]]
    u = _unit(p1 - p0)
    ta = _perp(verts[_third_vertex(faces[fa], ev[two, 0], ev[two, 1])] - p0, u)
    tb = _perp(verts[_third_vertex(faces[fb], ev[two, 0], ev[two, 1])] - p0, u)
    sa, sb = fs[fa], fs[fb]
    cos_ab = np.clip(np.einsum("ij,ij->i", ta, tb), -1.0, 1.0)
    alpha = np.arccos(cos_ab)  # the smaller angle between the two half-planes, [0, π]
    flat = alpha > np.pi - coplanar_tol_rad  # coplanar seam: one flat wall
    solid_a, solid_b = scene.solid_surface[sa], scene.solid_surface[sb]
    # A solid face decides which sector is the material: the one behind its normal.
    swap = ~solid_a & solid_b
    s0, sn = np.where(swap, sb, sa), np.where(swap, sa, sb)
    t0, tn = np.where(swap[:, None], tb, ta), np.where(swap[:, None], ta, tb)
    n_face0 = _perp(scene.normal[s0], u)
    behind = np.einsum("ij,ij->i", tn, n_face0) < 0.0  # tn on the material side of face 0
    concave = (solid_a | solid_b) & ~behind
    fold = alpha < _FOLD_TOL
    keep = ~flat & ~concave & ~(fold & (solid_a | solid_b))
    # Exterior normals: away from the other face (the interior is the sector between t0 and tn).
    sin_safe = np.where(fold, 1.0, np.sin(alpha))[:, None]
    n0 = np.where(fold[:, None], n_face0, -(tn - cos_ab[:, None] * t0) / sin_safe)
    nn = np.where(fold[:, None], -n_face0, -(t0 - cos_ab[:, None] * tn) / sin_safe)
    n_ext = (2.0 * np.pi - alpha) / np.pi

    # Free edges of thin sheets: screens, both faces the sheet itself.
    fo = face_sorted[first[one]]
    so = fs[fo]
    thin = ~scene.solid_surface[so]
    one, fo, so = one[thin], fo[thin], so[thin]
    q0, q1 = verts[ev[one, 0]], verts[ev[one, 1]]
    uo = _unit(q1 - q0)
    to = _perp(verts[_third_vertex(faces[fo], ev[one, 0], ev[one, 1])] - q0, uo)
    no = _perp(scene.normal[so], uo)

    a_m = np.concatenate([p0[keep], q0])
    b_m = np.concatenate([p1[keep], q1])
    t0_all = np.concatenate([t0[keep], to])
    n0_all = _unit(np.concatenate([n0[keep], no]))
    nn_all = _unit(np.concatenate([nn[keep], -no]))
    n_all = np.concatenate([n_ext[keep], np.full(len(one), 2.0)])
    s0_all = np.concatenate([s0[keep], so])
    sn_all = np.concatenate([sn[keep], so])
    screen = np.concatenate([fold[keep], np.ones(len(one), dtype=bool)])
    e_hat = _unit(np.cross(t0_all, n0_all))  # ê = t̂₀ × n̂₀
    # Orient each piece along ê: it runs from its start point `a` to `b`.
    forward = np.einsum("ij,ij->i", b_m - a_m, e_hat) >= 0.0
    a_m, b_m = np.where(forward[:, None], a_m, b_m), np.where(forward[:, None], b_m, a_m)
    origin, length = _merge_collinear(a_m, b_m, e_hat, s0_all, sn_all, scene.scale_m)
    e_hat, t0_all, n0_all, nn_all = e_hat[origin[1]], t0_all[origin[1]], n0_all[origin[1]], nn_all[origin[1]]
    n_all, s0_all, sn_all, screen = n_all[origin[1]], s0_all[origin[1]], sn_all[origin[1]], screen[origin[1]]
    start = origin[0]
    junction = _inside_third_surface(scene, start, start + length[:, None] * e_hat, s0_all, sn_all)
    ok = ~junction & (length > 0.0)
    mat = surf.material_index
    return Wedges(
        origin_m=start[ok], edge=e_hat[ok], length_m=length[ok], tangent0=t0_all[ok], normal0=n0_all[ok],
        normaln=nn_all[ok], n=n_all[ok], surface0=s0_all[ok].astype(np.int64), surfacen=sn_all[ok].astype(np.int64),
        material0=np.asarray(mat[s0_all[ok]], dtype=np.int64), materialn=np.asarray(mat[sn_all[ok]], dtype=np.int64),
        screen=screen[ok],
    )


def _merge_collinear(a_m: np.ndarray, b_m: np.ndarray, e_hat: np.ndarray, s0: np.ndarray, sn: np.ndarray,
                     scale_m: float) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """Join touching collinear pieces of one surface pair into segments.

    Returns ``((start (K, 3), representative piece (K,)), length (K,))``.
    """
    m = len(a_m)
    if m == 0:
        return (np.zeros((0, 3)), np.zeros(0, dtype=np.int64)), np.zeros(0)
    tol = 1e-7 * scale_m
    # The line of each piece: canonical direction and foot point, quantised.
    first = np.argmax(np.abs(e_hat) > 1e-6, axis=1)
    sign = np.where(e_hat[np.arange(m), first] < 0.0, -1.0, 1.0)
    d = e_hat * sign[:, None]
    foot = a_m - np.einsum("ij,ij->i", a_m, d)[:, None] * d
    key = np.column_stack([s0, sn, np.round(d / 1e-6), np.round(foot / tol)]).astype(np.int64)
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = group.reshape(-1)
    ta = np.einsum("ij,ij->i", a_m, e_hat)  # pieces of one group share ê (same faces, same line)
    tb = np.einsum("ij,ij->i", b_m, e_hat)
    order = np.lexsort((ta, group))
    g, lo, hi = group[order], ta[order], tb[order]
    # Running end of the current run, reset per group by a per-group offset (groups never overlap).
    span = float(np.max(hi) - np.min(lo)) + 1.0
    offset = g * 4.0 * span
    run_end = np.maximum.accumulate(hi - np.min(lo) + offset) - offset + np.min(lo)
    new_run = np.ones(m, dtype=bool)
    new_run[1:] = (g[1:] != g[:-1]) | (lo[1:] > run_end[:-1] + tol)
    starts = np.flatnonzero(new_run)
    ends = np.append(starts[1:], m) - 1
    rep = order[starts]
    length = run_end[ends] - lo[starts]
    start_pt = a_m[rep]
    return (start_pt, rep), length


def _inside_third_surface(scene: TraceScene, a_m: np.ndarray, b_m: np.ndarray, s0: np.ndarray,
                          sn: np.ndarray) -> np.ndarray:
    """``(K,) bool``: the segment lies in the plane of, and on, a surface other than its two faces.

    Surfaces coplanar with a face count: a floor continuing past the foot of a wall is in the
    plane of the wall's bottom face. "On" includes the outline (within ``1e-6 · scale``), as a
    floor's boundary runs along the walls standing on it.
    """
    k = len(a_m)
    out = np.zeros(k, dtype=bool)
    if k == 0:
        return out
    tol = 1e-6 * scene.scale_m
    da = a_m @ scene.normal.T - scene.offset_m  # (K, S)
    db = b_m @ scene.normal.T - scene.offset_m
    surface = np.arange(scene.num_surfaces)[None, :]
    own = (surface == s0[:, None]) | (surface == sn[:, None])
    ki, si = np.nonzero((np.abs(da) < tol) & (np.abs(db) < tol) & ~own)
    if len(ki):
        surf = scene.building.surfaces
        mid = 0.5 * (a_m[ki] + b_m[ki]) - surf.origin_m[si]
        u = np.einsum("ij,ij->i", mid, surf.u_axis[si])
        v = np.einsum("ij,ij->i", mid, surf.v_axis[si])
        polygons = np.asarray(surf.polygons, dtype=object)[si]
        near = shapely.distance(polygons, shapely.points(u, v)) <= tol
        out[ki[near]] = True
    return out


_CACHE: "weakref.WeakKeyDictionary[TraceScene, Wedges]" = weakref.WeakKeyDictionary()


def wedges_of(scene: TraceScene) -> Wedges:
    """The scene's wedges, extracted once per scene (kept while the scene lives)."""
    w = _CACHE.get(scene)
    if w is None:
        w = extract_wedges(scene)
        _CACHE[scene] = w
    return w
