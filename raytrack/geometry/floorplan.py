"""The floor plan: a horizontal cut through the building at the targets' antenna height.

The cut (``mesh.section`` at height z, in world XY) gives wall **segments**; they are
what a moving target may not cross. From them:

* **obstacles** — material at z: cross-sections of solid bodies (faces of the planar
  arrangement of solid outlines with a non-zero winding number of the outward-oriented
  outline) and thin walls buffered by half their material thickness;
* **interior** — every bounded face of the arrangement of all segments, plus the part
  of the floor footprint (horizontal faces below z) covered by a roof (horizontal faces
  above z), plus the bounded faces of the room cut (below), so a front door in the
  outer wall does not lose the inside;
* **free_space** = interior − obstacles, less the pockets that touch no room (the
  recess of a window outside its pane);
* **rooms** — doors are openings below a lintel, so the plan is also cut at heights
  between z and the ceiling (one between each pair of consecutive vertex heights) and
  the height whose free space has the most regions of at least ``min_room_area_m2``
  wins (the lowest on a tie; z itself if nothing does better). Each room is a piece of
  the free space at z inside one region of that cut: doorways (under the lintel)
  belong to no room.

The cut is ``trimesh.intersections.mesh_plane`` (what ``mesh.section`` uses) in world
XY, moved by a few 1e-6 × extent off any vertex height. Region overlays snap-round to a
1e-6 × extent grid (a few 10 µm for a building), so polygon boundaries are exact to that.

Segment queries (:meth:`FloorPlan.crosses_wall`, :meth:`FloorPlan.walls_crossed`) use
orientation tests on candidate pairs from a uniform grid of cells; they agree with
GEOS's ``intersects`` on the segments. Semantics: a zero-length move crosses nothing; a
move that touches a wall (ends on it, starts on it, grazes an end point or slides along
it) crosses it. :meth:`FloorPlan.distance_to_wall` searches rings of the same grid.
:meth:`FloorPlan.contains` is GEOS's ``contains_xy`` on the free space, answered from a
raster of inside / outside / boundary cells (``RegionRaster``) where it can be.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from raytrack.errors import GeometryError, InputError
from raytrack.geometry.building import Building
from raytrack.geometry.segments import RegionRaster, SegmentGrid, segments_touch
from raytrack.geometry.surfaces import edge_table, part_vertex_ids

__all__ = ["FloorPlan", "floor_plan", "free_space_points", "segments_touch"]


MAX_ROOM_CUTS = 12
"""Most candidate heights evaluated for the room cut."""


@dataclass(frozen=True, slots=True, eq=False)
class FloorPlan:
    """Walls, obstacles, free space and rooms of one horizontal cut, in world XY metres.

    Attributes
    ----------
    height_m : float
        z of the cut (world).
    walls_m : (W, 2, 2) float64
        Wall segments ``[[x0, y0], [x1, y1]]``.
    wall_surface : (W,) int64
        Surface (``Building.surfaces``) each segment lies on.
    wall_index : (W,) int64
        Physical wall (``Surfaces.wall_index``) of each segment.
    obstacles : shapely.Polygon or shapely.MultiPolygon
        Material at the cut height.
    free_space : shapely.Polygon or shapely.MultiPolygon
        Walkable interior: inside the building, outside every obstacle.
    rooms : tuple of shapely.Polygon
        Free space split at the doorways, largest first.
    room_height_m : float
        z of the cut that closed the doorways (``height_m`` when none did better).
    """

    height_m: float
    walls_m: np.ndarray
    wall_surface: np.ndarray
    wall_index: np.ndarray
    obstacles: object
    free_space: object
    rooms: tuple
    room_height_m: float
    _grid: "SegmentGrid" = field(init=False, repr=False)
    _free: "RegionRaster" = field(init=False, repr=False)

    def __post_init__(self) -> None:
        walls = np.asarray(self.walls_m, dtype=np.float64).reshape(-1, 2, 2)
        object.__setattr__(self, "walls_m", walls)
        for name in ("wall_surface", "wall_index"):
            arr = np.asarray(getattr(self, name), dtype=np.int64)
            if arr.shape != (len(walls),):
                raise InputError(f"FloorPlan.{name} must be ({len(walls)},), got {arr.shape}")
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "_grid", SegmentGrid.build(walls))
        object.__setattr__(self, "_free", RegionRaster.build(self.free_space))  # prepares free_space

    def contains(self, points_xy: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: points ``(n, 2)`` strictly inside the free space."""
        return self._free.contains(_xy(points_xy, "points_xy"))

    def crosses_wall(self, a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: the move a→b touches or crosses a wall segment (zero-length: False)."""
        return self._grid.crosses(_xy(a_xy, "a_xy"), _xy(b_xy, "b_xy"), self.walls_m)

    def walls_crossed(self, a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
        """``(n,)`` int64: distinct physical walls (``wall_index``) the move a→b touches.

        The two faces of one solid wall, or the collinear pieces of one surface, count once.
        """
        a, b = _xy(a_xy, "a_xy"), _xy(b_xy, "b_xy")
        move, wall = self._grid.hits(a, b, self.walls_m)
        n_walls = int(self.wall_index.max(initial=-1)) + 1
        key = np.unique(move * n_walls + self.wall_index[wall])
        return np.bincount(key // max(n_walls, 1), minlength=len(a)).astype(np.int64)

    def distance_to_wall(self, points_xy: np.ndarray) -> np.ndarray:
        """``(n,)`` float64: distance in metres from each point to the nearest wall segment."""
        return self._grid.nearest(_xy(points_xy, "points_xy"), self.walls_m)

    def room_of(self, points_xy: np.ndarray) -> np.ndarray:
        """``(n,)`` int64: index into :attr:`rooms` of each point, −1 outside every room."""
        p = _xy(points_xy, "points_xy")
        out = np.full(len(p), -1, dtype=np.int64)
        for k, room in enumerate(self.rooms):
            out[(out < 0) & shapely.contains_xy(room, p[:, 0], p[:, 1])] = k
        return out


def floor_plan(building: Building, height_m: float | None = None, *, min_room_area_m2: float = 0.5) -> FloorPlan:
    """Cut ``building`` at ``height_m`` (default ``building.tracking_height_m``).

    Raises
    ------
    GeometryError
        The height is outside the mesh's z range, or nothing is cut there.
    """
    z = float(building.tracking_height_m if height_m is None else height_m)
    lo, hi = building.bounds_m[:, 2]
    if not (np.isfinite(z) and lo < z < hi):
        raise GeometryError(f"{building.name}: floor-plan height {z} m is outside the building's z range "
                            f"[{lo:g}, {hi:g}] m")
    ctx = _Context(building)
    cut = ctx.cut(z)
    if len(cut["seg"]) == 0:
        raise GeometryError(f"{building.name}: the cut at z = {z} m meets no wall")
    # Room cut: the height (z or above, below the ceiling) whose free space splits most.
    best_z, best_cut, best_parts = z, cut, _parts(cut["free"], min_room_area_m2)
    for zc in ctx.room_heights(z, cut):
        other = ctx.cut(zc)
        parts = _parts(other["free"], min_room_area_m2)
        if len(parts) > len(best_parts):
            best_z, best_cut, best_parts = zc, other, parts
    interior = shapely.union_all([cut["interior"], best_cut["bounded"]], grid_size=ctx.grid)
    free = shapely.difference(interior, cut["obstacles"], grid_size=ctx.grid)
    rooms: list[shapely.Polygon] = []
    for region in best_parts:
        rooms += _parts(shapely.intersection(free, region, grid_size=ctx.grid), min_room_area_m2)
    rooms.sort(key=lambda r: -r.area)
    if rooms:  # pockets reachable from no room (a window recess outside its pane) are not walkable
        pieces = shapely.get_parts(free)
        reach = shapely.intersects(pieces, shapely.union_all(rooms))
        free = shapely.union_all(pieces[reach])
    return FloorPlan(
        height_m=z, walls_m=cut["seg"], wall_surface=cut["surface"],
        wall_index=building.surfaces.wall_index[cut["surface"]], obstacles=cut["obstacles"],
        free_space=free, rooms=tuple(rooms), room_height_m=best_z,
    )


def _xy(points: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] in (2, 3):
        p = p[None]
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise InputError(f"{name} must be (n, 2) (or (n, 3), z ignored), got shape {p.shape}")
    return p[:, :2]


def _parts(geom, min_area: float) -> list:
    """Polygon pieces of ``geom`` with at least ``min_area`` m²."""
    return [g for g in shapely.get_parts(geom) if isinstance(g, shapely.Polygon) and g.area >= min_area]


class _Context:
    """Per-building data shared by the cuts at several heights."""

    def __init__(self, building: Building) -> None:
        mesh = building.mesh
        self.mesh = mesh
        self.surfaces = sf = building.surfaces
        self.face_surface = building.face_surface
        v = np.asarray(mesh.vertices, dtype=np.float64)
        self.vz = v[:, 2]
        extent = max(float(np.ptp(v, axis=0).max()), 1.0)
        self.eps = 1e-6 * extent  # keep the cut plane off vertices and horizontal faces
        self.grid = 1e-6 * extent  # snap-rounding precision of the 2-D overlay, metres
        # Horizontal surfaces (floors, ceilings, tops of walls) as world-XY polygons.
        fz = v[mesh.faces][:, :, 2]
        zlo = np.full(len(sf), np.inf)
        zhi = np.full(len(sf), -np.inf)
        np.minimum.at(zlo, self.face_surface, fz.min(axis=1))
        np.maximum.at(zhi, self.face_surface, fz.max(axis=1))
        self.h = np.flatnonzero(np.abs(sf.normal[:, 2]) > 0.9)
        self.h_lo, self.h_hi = zlo[self.h], zhi[self.h]
        self.h_polys = np.array([_world_xy(sf, int(k)) for k in self.h], dtype=object)
        self.h_area = sf.area_m2[self.h] * np.abs(sf.normal[self.h, 2])
        # Door heads: undersides of solid lintels, horizontal free edges of thin sheets.
        down = sf.normal[self.h, 2] < -0.9
        edges = edge_table(mesh.faces, part_vertex_ids(mesh.faces, building.face_part))
        free_edge = np.flatnonzero(edges["count"][edges["edge"]] == 1)
        corner = np.asarray(mesh.faces)[edges["face"][free_edge]]
        k = free_edge % 3
        z0, z1 = v[corner[np.arange(len(k)), k], 2], v[corner[np.arange(len(k)), (k + 1) % 3], 2]
        flat = np.abs(z0 - z1) < self.eps
        self.heads = np.unique(np.round(np.concatenate([self.h_lo[down], z0[flat]]), 9))
        self._covered: dict[bytes, object] = {}

    def plane_height(self, z: float) -> float:
        """``z`` moved off any vertex height by a few epsilons."""
        for k in (0, 1, -1, 2, -2, 3, -3):
            zc = z + 2.0 * k * self.eps
            if not np.any(np.abs(self.vz - zc) < self.eps):
                return zc
        return zc

    def covered(self, zc: float):
        """Footprint of horizontal surfaces below ``zc`` that horizontal surfaces above cover."""
        below, above = self.h_hi <= zc, self.h_lo >= zc
        key = np.packbits(np.concatenate([below, above])).tobytes()
        if key not in self._covered:
            self._covered[key] = shapely.intersection(
                shapely.union_all(self.h_polys[below], grid_size=self.grid),
                shapely.union_all(self.h_polys[above], grid_size=self.grid), grid_size=self.grid)
        return self._covered[key]

    def cut(self, z: float) -> dict:
        """Segments, obstacles, bounded region and free space of the cut at ``z``."""
        zc = self.plane_height(z)
        lines, fidx = trimesh.intersections.mesh_plane(self.mesh, [0.0, 0.0, 1.0], [0.0, 0.0, zc], return_faces=True)
        seg = np.asarray(lines, dtype=np.float64).reshape(-1, 2, 3)[:, :, :2]
        fidx = np.asarray(fidx, dtype=np.int64).reshape(-1)
        keep = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) > self.grid
        seg, fidx = _snap_endpoints(seg[keep], self.grid), fidx[keep]
        surface = self.face_surface[fidx]
        solid = ~self.surfaces.two_sided[surface]
        # Orient solid segments with the outward normal on their right: outlines turn
        # counter-clockwise around material, so the winding number is 1 inside it.
        d = seg[:, 1] - seg[:, 0]
        n = self.surfaces.normal[surface][:, :2]
        flip = (d[:, 1] * n[:, 0] - d[:, 0] * n[:, 1]) < 0
        seg[flip] = seg[flip][:, ::-1]
        lines = shapely.linestrings(seg)
        # Faces of a polygonized arrangement tile the plane: a coverage union suffices.
        bounded = shapely.coverage_union_all(_polygonize_faces(lines, self.grid))
        material = shapely.Polygon()
        if solid.any():
            faces = _polygonize_faces(lines[solid], self.grid)
            if len(faces):
                rep = shapely.get_coordinates(shapely.point_on_surface(faces))
                material = shapely.coverage_union_all(faces[_winding(rep, seg[solid]) != 0])
        half = np.maximum(0.5 * self.surfaces.thickness_m[surface[~solid]], 1e-3)
        band = shapely.union_all(shapely.buffer(lines[~solid], half, cap_style="flat"), grid_size=self.grid)
        obstacles = shapely.union_all([material, band], grid_size=self.grid)
        interior = shapely.union_all([bounded, self.covered(zc)], grid_size=self.grid)
        free = shapely.difference(interior, obstacles, grid_size=self.grid)
        return {"z": zc, "seg": seg, "surface": surface, "obstacles": obstacles, "bounded": bounded,
                "interior": interior, "free": free}

    def room_heights(self, z: float, cut: dict) -> list[float]:
        """Candidate heights just above each door head between ``z`` and the ceiling.

        The ceiling is the lowest level above z whose horizontal surfaces cover a quarter
        of the interior; a candidate lies halfway from its head to the next vertex height.
        """
        top = float(self.vz.max())
        above = self.h_lo >= cut["z"]
        if above.any():
            lv, inv = np.unique(np.round(self.h_lo[above], 6), return_inverse=True)
            cover = np.bincount(inv, weights=self.h_area[above])
            ceil = lv[cover >= 0.25 * max(shapely.area(cut["interior"]), 1e-9)]
            if len(ceil):
                top = float(ceil[0])
        heads = self.heads[(self.heads > z + self.eps) & (self.heads < top - self.eps)]
        levels = np.unique(self.vz)
        nxt = np.minimum(levels[np.minimum(np.searchsorted(levels, heads + self.eps), len(levels) - 1)], top)
        mids = np.unique(0.5 * (heads + np.where(nxt > heads, nxt, top)))
        if len(mids) > MAX_ROOM_CUTS:
            mids = mids[np.linspace(0, len(mids) - 1, MAX_ROOM_CUTS).round().astype(int)]
        return [float(m) for m in mids]


def _world_xy(surfaces, k: int) -> shapely.Polygon:
    """Surface ``k``'s outline projected on world XY."""
    poly = surfaces.polygons[k]
    rings = [surfaces.to_world(k, np.asarray(r.coords))[:, :2] for r in (poly.exterior, *poly.interiors)]
    return shapely.make_valid(shapely.Polygon(rings[0], rings[1:]))


def _snap_endpoints(seg: np.ndarray, tol: float) -> np.ndarray:
    """Give end points closer than ``tol`` one coordinate, so outlines close exactly."""
    pts = seg.reshape(-1, 2)
    if len(pts) == 0:
        return seg
    pairs = cKDTree(pts).query_pairs(tol, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
    label = connected_components(g, directed=False)[1]
    _, first = np.unique(label, return_index=True)
    return pts[first[label]].reshape(-1, 2, 2).copy()


def _polygonize_faces(lines: np.ndarray, grid: float) -> np.ndarray:
    """The bounded faces (array of Polygons) of the arrangement of ``lines``, noded by snap-rounding."""
    if len(lines) == 0:
        return np.array([], dtype=object)
    noded = shapely.union_all(lines, grid_size=grid)
    return shapely.get_parts(shapely.polygonize(shapely.get_parts(noded)))


def _winding(points: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """``(n,)`` winding number of the directed segments around each point (Sunday's crossing rule)."""
    p = points[:, None, :]
    a, b = seg[None, :, 0], seg[None, :, 1]
    left = (b[..., 0] - a[..., 0]) * (p[..., 1] - a[..., 1]) - (p[..., 0] - a[..., 0]) * (b[..., 1] - a[..., 1])
    up = (a[..., 1] <= p[..., 1]) & (b[..., 1] > p[..., 1]) & (left > 0)
    down = (a[..., 1] > p[..., 1]) & (b[..., 1] <= p[..., 1]) & (left < 0)
    return up.sum(axis=1) - down.sum(axis=1)


def free_space_points(plan, n: int, rng: np.random.Generator, *, clearance_m: float = 0.2) -> np.ndarray:
    """``(n, 2)`` points uniform over the free space of a floor plan, ``clearance_m`` from any wall."""
    if n < 1:
        raise InputError(f"need n >= 1 points, got {n}")
    minx, miny, maxx, maxy = plan.free_space.bounds
    got: list[np.ndarray] = []
    have = 0
    for _ in range(200):
        p = rng.uniform([minx, miny], [maxx, maxy], size=(max(2 * (n - have), 256), 2))
        p = p[plan.contains(p) & (plan.distance_to_wall(p) > clearance_m)]
        got.append(p)
        have += len(p)
        if have >= n:
            return np.concatenate(got)[:n]
    raise GeometryError(f"found only {have} of {n} free-space points {clearance_m} m from the walls")
