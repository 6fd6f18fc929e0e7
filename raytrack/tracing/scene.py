"""What the tracer precomputes once per building: planes, polygons, ray-query scene.

Everything here depends only on the building, never on the transmitter, so one
:class:`TraceScene` serves every trace on a map.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import shapely
import trimesh
from numba import njit

from raytrack.errors import GeometryError
from raytrack.geometry.building import Building
from raytrack.tracing.cells import FreeCells, build_free_cells
from raytrack.tracing.polygon import PolygonIndex, index_polygons, intersects_xy

try:  # embree through embreex: ~3–9 M rays/s instead of ~1 k/s for the numpy fallback
    from embreex import mesh_construction as _embree_mesh
    from embreex import rtcore_scene as _embree_scene

    HAS_EMBREE = True
except ImportError:  # pragma: no cover - embreex is a core dependency
    HAS_EMBREE = False

PLANE_EPS_M = 1e-9
"""Points closer than this to a plane count as on it (geometry is float64)."""


@dataclass(frozen=True, eq=False)
class TraceScene:
    """Building-dependent data of the image-source tracer.

    Attributes
    ----------
    building : Building
    normal : (S, 3) float64
    offset_m : (S,) float64
    two_sided : (S,) bool
    uv_min, uv_max : (S, 2) float64
        Bounding box of each surface polygon in its local frame.
    is_rectangle : (S,) bool
        Polygon equals its bounding box, so the box test is exact.
    front_has : (S, S) bool
        ``front_has[a, b]``: some vertex of surface b is strictly on the normal side of a.
    back_has : (S, S) bool
        The same for the back side.
    face_surface : (F,) int64
    solid_surface : (S,) bool
        Face of a closed solid body (reflects on its normal side only).
    plane_id : (S,) int64
        Surfaces on one geometric plane (either orientation) share an id: a straight
        segment leaving a plane cannot meet it again, so ray hits there are round-off.
    coplanar_twin : (S,) bool
        The surface shares a plane with another whose outline meets its own (overlapping
        or touching) and which reflects on a common side: one mirror found twice where
        they meet (a building's bottom lying in the ground).
    polygon_index : PolygonIndex
        Grids and edges of the surface polygons, for the compiled point-in-polygon test.
    cells : FreeCells
        Empty axis-aligned cells of the building: segments inside one skip the ray query.
    """

    building: Building
    normal: np.ndarray
    offset_m: np.ndarray
    two_sided: np.ndarray
    uv_min: np.ndarray
    uv_max: np.ndarray
    is_rectangle: np.ndarray
    front_has: np.ndarray
    back_has: np.ndarray
    face_surface: np.ndarray
    solid_surface: np.ndarray
    plane_id: np.ndarray
    coplanar_twin: np.ndarray
    polygon_index: PolygonIndex
    cells: FreeCells
    scale_m: float
    _center: np.ndarray
    _embree: object
    _solid_mesh: trimesh.Trimesh | None

    @property
    def num_surfaces(self) -> int:
        return int(len(self.offset_m))

    # -- point-in-surface -------------------------------------------------------------
    def contains(self, surface: np.ndarray, points_m: np.ndarray) -> np.ndarray:
        """Whether each point (on its surface's plane) lies inside that surface's polygon.

        Parameters
        ----------
        surface : (n,) int
        points_m : (n, 3) float64

        Returns
        -------
        (n,) bool — boundary points count as inside.
        """
        s = self.building.surfaces
        d = points_m - s.origin_m[surface]
        u = np.einsum("ij,ij->i", d, s.u_axis[surface])
        v = np.einsum("ij,ij->i", d, s.v_axis[surface])
        return self.contains_uv(surface, u, v, self.in_box(surface, u, v))

    def in_box(self, surface: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Local coordinates inside each surface's bounding box (exact for rectangles)."""
        tol = 1e-9 * self.scale_m
        lo, hi = self.uv_min[surface], self.uv_max[surface]
        return (u >= lo[..., 0] - tol) & (u <= hi[..., 0] + tol) & (v >= lo[..., 1] - tol) & (v <= hi[..., 1] + tol)

    def contains_uv(self, surface: np.ndarray, u: np.ndarray, v: np.ndarray, in_box: np.ndarray) -> np.ndarray:
        """Refine a bounding-box test with the exact polygon test where the polygon is not its box."""
        inside = in_box.copy()
        todo = np.flatnonzero(inside & ~self.is_rectangle[surface])
        if len(todo):
            inside[todo] = intersects_xy(self.polygon_index, surface[todo], u[todo], v[todo])  # boundary included
        return inside

    # -- ray queries ---------------------------------------------------------------------
    def first_hits(self, origins_m: np.ndarray, directions: np.ndarray, max_t_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First face hit along each ray within ``max_t_m``.

        Parameters
        ----------
        origins_m : (n, 3) float64
        directions : (n, 3) float64 unit vectors
        max_t_m : (n,) float64

        Returns
        -------
        face : (n,) int64, −1 where nothing is hit
        t_m : (n,) float64, distance to the hit (inf where none)
        """
        n = len(origins_m)
        face = np.full(n, -1, dtype=np.int64)
        t = np.full(n, np.inf)
        live = max_t_m > 0
        if not live.any():
            return face, t
        o = (origins_m[live] - self._center).astype(np.float32)
        d = directions[live].astype(np.float32)
        out = self._embree.run(o, d, dists=max_t_m[live].astype(np.float32), output=1)
        prim = np.asarray(out["primID"], dtype=np.int64)
        hit = prim >= 0
        idx = np.flatnonzero(live)
        face[idx[hit]] = prim[hit]
        t[idx[hit]] = np.asarray(out["tfar"], dtype=np.float64)[hit]
        return face, t

    def first_faces(self, origins_m: np.ndarray, directions: np.ndarray, max_t_m: np.ndarray) -> np.ndarray:
        """``(n,) int64``: the first face hit along each ray within ``max_t_m`` (−1: none).

        The face of :meth:`first_hits` without the hit record (embree's cheaper query).
        """
        face = np.full(len(origins_m), -1, dtype=np.int64)
        live = max_t_m > 0
        if live.any():
            o = (origins_m[live] - self._center).astype(np.float32)
            d = directions[live].astype(np.float32)
            face[live] = self._embree.run(o, d, dists=max_t_m[live].astype(np.float32))
        return face

    def inside_solid(self, points_m: np.ndarray) -> np.ndarray:
        """``(n,) bool``: the point is inside a closed solid body (inside a wall, a pillar ...)."""
        if self._solid_mesh is None or len(points_m) == 0:
            return np.zeros(len(points_m), dtype=bool)
        return np.asarray(self._solid_mesh.contains(points_m), dtype=bool)

    def solid_face_containing(self, point_m: np.ndarray) -> int:
        """A face (index into the building's mesh) of the solid body holding ``point_m`` (−1: none).

        The first solid face a ray from the point meets: for a point inside a closed body, a
        face of that body (for error messages naming the part).
        """
        if self._solid_mesh is None:
            return -1
        hit = self._solid_mesh.ray.intersects_first(np.asarray(point_m, dtype=np.float64).reshape(1, 3),
                                                    np.array([[0.0, 0.0, 1.0]]))
        solid_faces = np.flatnonzero(self.solid_surface[self.face_surface])
        return int(solid_faces[hit[0]]) if hit[0] >= 0 else -1

    def on_surface(self, points_m: np.ndarray, tol_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Points within ``tol_m`` of a surface polygon: ``(mask (n,), surface (n,) or -1)``."""
        n = len(points_m)
        dist = points_m @ self.normal.T - self.offset_m  # (n, S)
        pi, si = np.nonzero(np.abs(dist) < tol_m)
        surface = np.full(n, -1, dtype=np.int64)
        if len(pi):
            proj = points_m[pi] - dist[pi, si][:, None] * self.normal[si]
            ok = self.contains(si, proj)
            surface[pi[ok]] = si[ok]
        return surface >= 0, surface


@njit(cache=True, nogil=True)
def _sides_of_planes(points, run_start, run_surface, normal, offset, tol, front, back):  # pragma: no cover
    """``front[a, s]`` / ``back[a, s]``: a corner of surface s lies beyond ``tol`` in front of / behind plane a."""
    for a in range(normal.shape[0]):
        nx, ny, nz, off = normal[a, 0], normal[a, 1], normal[a, 2], offset[a]
        for r in range(run_surface.shape[0]):
            hi, lo = -np.inf, np.inf
            for p in range(run_start[r], run_start[r + 1]):
                d = points[p, 0] * nx + points[p, 1] * ny + points[p, 2] * nz - off
                hi = max(hi, d)
                lo = min(lo, d)
            front[a, run_surface[r]] = hi > tol
            back[a, run_surface[r]] = lo < -tol


def occlusion_parts(building: Building) -> tuple[np.ndarray, object, trimesh.Trimesh | None]:
    """``(center, embree scene, solid mesh)``: the per-process parts of a :class:`TraceScene`
    (Embree's scene cannot be stored; :mod:`raytrack.tracing.scenecache` rebuilds them)."""
    mesh = building.mesh
    verts = mesh.vertices
    center = mesh.bounds.mean(axis=0)
    if not HAS_EMBREE:  # pragma: no cover
        raise GeometryError("embreex is required for occlusion queries (pip install embreex)")
    scene = _embree_scene.EmbreeScene()
    tris = (verts - center)[mesh.faces].astype(np.float32)
    _embree_mesh.TriangleMesh(scene, tris)
    solid = ~np.asarray(building.surfaces.two_sided, dtype=bool)
    solid_faces = solid[np.asarray(building.face_surface, dtype=np.int64)]
    solid_mesh = None
    if solid_faces.any():
        solid_mesh = trimesh.Trimesh(verts, mesh.faces[solid_faces], process=False, validate=False)
        if not solid_mesh.is_watertight:
            warnings.warn(
                f"{building.name}: solid surfaces do not form closed bodies; inside-wall checks may be unreliable",
                stacklevel=3,
            )
    return center, scene, solid_mesh


def build_trace_scene(building: Building) -> TraceScene:
    """Precompute the tracer's building-dependent data (planes, polygons, embree scene)."""
    s = building.surfaces
    if len(s) == 0:
        raise GeometryError(f"{building.name}: the building has no surfaces to trace")
    mesh = building.mesh
    scale = float(np.max(np.ptp(mesh.vertices, axis=0))) or 1.0
    S = len(s)
    uv_min = np.zeros((S, 2))
    uv_max = np.zeros((S, 2))
    is_rect = np.zeros(S, dtype=bool)
    for i, poly in enumerate(s.polygons):
        x0, y0, x1, y1 = poly.bounds
        uv_min[i] = (x0, y0)
        uv_max[i] = (x1, y1)
        box_area = (x1 - x0) * (y1 - y0)
        is_rect[i] = box_area > 0 and abs(poly.area - box_area) <= 1e-9 * box_area

    # Which surfaces have vertices in front of / behind each surface's plane: prunes image
    # sequences whose next mirror cannot be reached (independent of TX and RX).
    verts = mesh.vertices
    face_surface = np.asarray(building.face_surface, dtype=np.int64)
    # Distinct (surface, vertex) incidences: each surface's corner points.
    pairs = np.unique(np.column_stack([np.repeat(face_surface, 3), mesh.faces.reshape(-1)]), axis=0)
    pair_surface, pair_points = pairs[:, 0], verts[pairs[:, 1]]
    tol = 1e-7 * scale
    front = np.zeros((S, S), dtype=bool)
    back = np.zeros((S, S), dtype=bool)
    # Each surface's farthest corner on either side of every plane, in one compiled pass
    # (pairs are sorted by surface, so a surface's corners are one run).
    starts = np.flatnonzero(np.r_[True, pair_surface[1:] != pair_surface[:-1]])
    _sides_of_planes(np.ascontiguousarray(pair_points, dtype=np.float64), np.r_[starts, len(pair_points)],
                     pair_surface[starts], np.ascontiguousarray(s.normal, dtype=np.float64),
                     np.asarray(s.offset_m, dtype=np.float64), tol, front, back)

    # Canonical orientation (first non-zero normal component positive) then quantise.
    first = np.argmax(np.abs(s.normal) > 1e-9, axis=1)
    flip = np.where(s.normal[np.arange(S), first] < 0, -1.0, 1.0)
    key = np.column_stack([s.normal * flip[:, None] / 1e-7, s.offset_m * flip / (1e-7 * scale)])
    _, plane_id = np.unique(np.round(key).astype(np.int64), axis=0, return_inverse=True)

    center, scene, solid_mesh = occlusion_parts(building)
    solid = ~np.asarray(s.two_sided, dtype=bool)
    return TraceScene(
        building=building, normal=s.normal, offset_m=s.offset_m, two_sided=np.asarray(s.two_sided, dtype=bool),
        uv_min=uv_min, uv_max=uv_max, is_rectangle=is_rect, front_has=front, back_has=back,
        face_surface=face_surface, solid_surface=solid, plane_id=plane_id.reshape(-1),
        coplanar_twin=_coplanar_twins(s, plane_id.reshape(-1), flip),
        polygon_index=index_polygons(s.polygons, plain=is_rect),
        cells=build_free_cells(verts[mesh.faces], face_surface, s.normal, s.offset_m,
                               plane_id.reshape(-1), np.asarray(building.bounds_m), scale),
        scale_m=scale, _center=center, _embree=scene,
        _solid_mesh=solid_mesh,
    )


def _coplanar_twins(surfaces, plane_id: np.ndarray, flip: np.ndarray) -> np.ndarray:
    """``(S,) bool``: surfaces with a coplanar partner meeting their outline on a common reflecting side.

    ``flip`` (+1/−1) turns each normal into its plane's canonical orientation; a thin
    surface reflects on both sides, a solid face on its normal side only.
    """
    S = len(plane_id)
    twin = np.zeros(S, dtype=bool)
    counts = np.bincount(plane_id)
    for pid in np.flatnonzero(counts > 1):
        members = np.flatnonzero(plane_id == pid)
        a0 = members[0]
        rings = []
        for m in members:  # every outline in the frame of the group's first surface
            coords = shapely.get_coordinates(surfaces.polygons[m].exterior)
            world = surfaces.origin_m[m] + coords[:, :1] * surfaces.u_axis[m] + coords[:, 1:] * surfaces.v_axis[m]
            rel = world - surfaces.origin_m[a0]
            rings.append(shapely.Polygon(np.column_stack([rel @ surfaces.u_axis[a0], rel @ surfaces.v_axis[a0]])))
        side = np.where(surfaces.two_sided[members], 0, flip[members])  # 0: both sides
        i, j = shapely.STRtree(rings).query(rings, predicate="intersects")  # boundary contact included
        common = (i != j) & ((side[i] == 0) | (side[j] == 0) | (side[i] == side[j]))
        twin[members[i[common]]] = True
    return twin
