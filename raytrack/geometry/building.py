"""The building: a triangle mesh with a radio material per face and its planar reflectors.

A :class:`Building` is frozen data produced by the loaders (``raytrack.io``) and consumed
by the tracer, the floor plan and the trackers. The image-source method reflects on
**surfaces** — maximal sets of adjacent coplanar triangles of one material — not on
triangles, so a wall split into many triangles is still one mirror.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import shapely
import trimesh

from raytrack.errors import MapError, RaytrackWarning
from raytrack.materials import Material

WallModel = Literal["auto", "thin", "solid"]


@dataclass(frozen=True, slots=True)
class Anchor:
    """A fixed radio (UWB anchor, access point) of the building.

    Parameters
    ----------
    id : str
        Identifier used in measurement files.
    position_m : (3,) float64
        Antenna position in world coordinates.
    """

    id: str
    position_m: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.position_m, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise MapError(f"anchor {self.id!r}: position_m must be 3 finite numbers, got {self.position_m!r}")
        object.__setattr__(self, "position_m", p)


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A named walk through the building: waypoints traversed at a constant speed.

    Parameters
    ----------
    name : str
    waypoints_m : (n, 3) float64
        Corner points of the polyline (n >= 2).
    speed_m_s : float
        Walking speed along the polyline.
    loop : bool
        Close the polyline back to the first waypoint.
    """

    name: str
    waypoints_m: np.ndarray
    speed_m_s: float = 1.2
    loop: bool = False

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints_m, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] not in (2, 3) or len(w) < 2 or not np.all(np.isfinite(w)):
            raise MapError(f"trajectory {self.name!r}: waypoints_m must be (n>=2, 3) finite, got shape {w.shape}")
        if w.shape[1] == 2:
            w = np.column_stack([w, np.zeros(len(w))])
        if not (self.speed_m_s > 0):
            raise MapError(f"trajectory {self.name!r}: speed_m_s must be > 0, got {self.speed_m_s}")
        object.__setattr__(self, "waypoints_m", w)


@dataclass(frozen=True, slots=True)
class Surfaces:
    """The planar reflectors of a building, as flat arrays over S surfaces.

    A surface is a maximal set of edge-adjacent, coplanar triangles with one material
    (and one part). Its plane is ``normal · x = offset_m``.

    Attributes
    ----------
    normal : (S, 3) float64
        Unit normal. For a face of a solid (closed, outward-oriented) body it points out
        of the material, into the air; for a thin surface it is the mesh's face normal.
    offset_m : (S,) float64
        Plane offset, ``normal · x`` for any point x of the surface.
    origin_m, u_axis, v_axis : (S, 3) float64
        A local frame on the plane (``u × v = normal``); polygons are in (u, v).
    polygons : tuple of shapely.Polygon, length S
        The surface outline in its local (u, v) frame, holes included.
    area_m2 : (S,) float64
    material_index : (S,) int64
        Index into :attr:`Building.materials`.
    part_index : (S,) int64
        Index into :attr:`Building.part_names`.
    thickness_m : (S,) float64
        Thickness of the physical wall behind the surface: the material's (or sidecar's)
        for a thin surface, the measured distance to the opposite face for a solid.
    two_sided : (S,) bool
        True for thin surfaces (they reflect on both sides); a face of a solid reflects
        only on its normal side.
    wall_index : (S,) int64
        The physical wall a surface belongs to. Both faces of a solid wall share one
        index, so a ray through a box wall counts one wall crossing, not two.
    """

    normal: np.ndarray
    offset_m: np.ndarray
    origin_m: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    polygons: tuple
    area_m2: np.ndarray
    material_index: np.ndarray
    part_index: np.ndarray
    thickness_m: np.ndarray
    two_sided: np.ndarray
    wall_index: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.offset_m)
        for name in ("normal", "origin_m", "u_axis", "v_axis"):
            if np.shape(getattr(self, name)) != (n, 3):
                raise MapError(f"Surfaces.{name} must be ({n}, 3), got {np.shape(getattr(self, name))}")
        for name in ("area_m2", "material_index", "part_index", "thickness_m", "two_sided", "wall_index"):
            if np.shape(getattr(self, name)) != (n,):
                raise MapError(f"Surfaces.{name} must be ({n},), got {np.shape(getattr(self, name))}")
        if len(self.polygons) != n:
            raise MapError(f"Surfaces.polygons must have {n} entries, got {len(self.polygons)}")

    def __len__(self) -> int:
        return len(self.offset_m)

    def to_world(self, index: int, uv: np.ndarray) -> np.ndarray:
        """Map ``(k, 2)`` local coordinates of surface ``index`` to ``(k, 3)`` world points."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        return self.origin_m[index] + uv[:, :1] * self.u_axis[index] + uv[:, 1:] * self.v_axis[index]

    def to_local(self, index: int, points_m: np.ndarray) -> np.ndarray:
        """Map ``(k, 3)`` world points to ``(k, 2)`` local coordinates of surface ``index``."""
        d = np.asarray(points_m, dtype=np.float64).reshape(-1, 3) - self.origin_m[index]
        return np.column_stack([d @ self.u_axis[index], d @ self.v_axis[index]])


@dataclass(frozen=True)
class Building:
    """A building ready for tracing and tracking.

    Attributes
    ----------
    name : str
    mesh : trimesh.Trimesh
        Triangle mesh with merged vertices; face i has material ``face_material[i]``.
    face_material : (F,) int64
        Index into :attr:`materials` per face.
    face_part : (F,) int64
        Index into :attr:`part_names` per face (glTF node, OBJ object, XML shape, ...).
    face_surface : (F,) int64
        Index into :attr:`surfaces` per face.
    part_names : tuple of str
    materials : tuple of Material
    surfaces : Surfaces
    anchors : tuple of Anchor
    trajectories : Mapping[str, Trajectory]
    default_trajectory : str or None
    floor_height_m : float
        z of the walkable floor.
    tracking_height_m : float
        Height of the targets' antennas above world z = 0; the floor plan is cut there.
    frequency_hz : float
        Default carrier for this map.
    wall_model : {"thin", "solid", "mixed"}
        What the loader detected (or the sidecar forced).
    source : Path or None
        File the building was loaded from.
    allow_outside : bool
        An open scene (a reflector, a floor and a wall, a street): transmitters and
        receivers outside the mesh's bounding box are meant, not a unit mistake.
    """

    name: str
    mesh: trimesh.Trimesh
    face_material: np.ndarray
    face_part: np.ndarray
    face_surface: np.ndarray
    part_names: tuple[str, ...]
    materials: tuple[Material, ...]
    surfaces: Surfaces
    anchors: tuple[Anchor, ...] = ()
    trajectories: Mapping[str, Trajectory] = field(default_factory=dict)
    default_trajectory: str | None = None
    floor_height_m: float = 0.0
    tracking_height_m: float = 1.0
    frequency_hz: float = 6.5e9
    wall_model: str = "thin"
    source: Path | None = None
    allow_outside: bool = False

    def __post_init__(self) -> None:
        f = len(self.mesh.faces)
        for name in ("face_material", "face_part", "face_surface"):
            arr = getattr(self, name)
            if np.shape(arr) != (f,):
                raise MapError(f"{self.name}: {name} must have one entry per face ({f}), got {np.shape(arr)}")
        if f and (self.face_material.min() < 0 or self.face_material.max() >= len(self.materials)):
            raise MapError(f"{self.name}: face_material indexes outside the {len(self.materials)} materials")
        if self.default_trajectory is not None and self.default_trajectory not in self.trajectories:
            raise MapError(f"{self.name}: default trajectory {self.default_trajectory!r} is not defined")

    @property
    def bounds_m(self) -> np.ndarray:
        """``(2, 3)`` axis-aligned bounds ``[min, max]`` of the mesh."""
        return np.asarray(self.mesh.bounds, dtype=np.float64)

    def anchor_positions_m(self) -> np.ndarray:
        """``(M, 3)`` anchor positions in the order of :attr:`anchors`."""
        if not self.anchors:
            return np.zeros((0, 3))
        return np.stack([a.position_m for a in self.anchors])

    def surface_material(self, surface: int) -> Material:
        """The material of surface ``surface``."""
        return self.materials[int(self.surfaces.material_index[surface])]

    def surface_table(self) -> list[dict[str, object]]:
        """One row per surface (the ids of ``Paths.surface`` and ``trace --json``): part, material, area, normal."""
        s = self.surfaces
        return [
            {"id": i, "part": self.part_names[int(s.part_index[i])],
             "material": self.materials[int(s.material_index[i])].name,
             "area_m2": round(float(s.polygons[i].area), 6), "normal": [round(float(v), 6) for v in s.normal[i]]}
            for i in range(len(s))
        ]

    def summary(self) -> dict[str, object]:
        """Counts and bounds, JSON-friendly (``raytrack maps show``), with the surface table."""
        s = self.surfaces
        per_material: dict[str, int] = {}
        for m in s.material_index:
            key = self.materials[int(m)].name
            per_material[key] = per_material.get(key, 0) + 1
        return {
            "name": self.name,
            "source": str(self.source) if self.source else None,
            "triangles": int(len(self.mesh.faces)),
            "vertices": int(len(self.mesh.vertices)),
            "surfaces": int(len(s)),
            "walls": int(len(np.unique(s.wall_index))) if len(s) else 0,
            "wall_model": self.wall_model,
            "allow_outside": self.allow_outside,
            "bounds_m": self.bounds_m.tolist(),
            "parts": list(self.part_names),
            "materials": {m.name: m.to_dict() for m in self.materials},
            "surfaces_per_material": per_material,
            "anchors": {a.id: a.position_m.tolist() for a in self.anchors},
            "trajectories": sorted(self.trajectories),
            "default_trajectory": self.default_trajectory,
            "floor_height_m": self.floor_height_m,
            "tracking_height_m": self.tracking_height_m,
            "frequency_hz": self.frequency_hz,
            "surface_table": self.surface_table(),
        }


def make_building(
    vertices: np.ndarray,
    faces: np.ndarray,
    face_part: np.ndarray,
    part_names: Sequence[str],
    part_materials: Sequence[Material],
    *,
    name: str,
    wall_model: WallModel = "auto",
    part_wall_models: Sequence[WallModel | None] | None = None,
    declared_thickness_m: Sequence[float] | None = None,
    allow_outside: bool = False,
    anchors: Sequence[Anchor] = (),
    trajectories: Mapping[str, Trajectory] | None = None,
    default_trajectory: str | None = None,
    floor_height_m: float = 0.0,
    tracking_height_m: float = 1.0,
    frequency_hz: float = 6.5e9,
    source: Path | None = None,
) -> Building:
    """Assemble a :class:`Building` from raw triangles and one material per part.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
    face_part : (F,) int
        Part of each face, indexing ``part_names`` / ``part_materials``.
    part_names : sequence of str, length P
    part_materials : sequence of Material, length P
    wall_model : {"auto", "thin", "solid"}
        ``"auto"`` detects closed bodies (solid walls) per connected part; a closed body
        at least :data:`~raytrack.geometry.shells.ROOM_DEPTH_M` deep from every face is a
        room shell, thin (:mod:`raytrack.geometry.shells`). A solid body wound inward is
        flipped first, with a warning naming its part, so it is the same solid as when
        wound outward.
    part_wall_models : sequence of {"auto", "thin", "solid"} or None, optional
        Per part, overriding ``wall_model`` where not None (a sidecar's ``[wall_models]``).
    declared_thickness_m : (P,) float, optional
        Per part, the wall thickness the scene declares, NaN where none: solid surfaces
        take it for their slab instead of the depth measured through the body.
    allow_outside : bool
        See :attr:`Building.allow_outside`.

    Raises
    ------
    MapError
        Empty, non-finite or inconsistent geometry, with the offending index.
    """
    from raytrack.geometry.surfaces import degenerate_faces, duplicate_faces, merge_surfaces

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    face_part = np.asarray(face_part, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MapError(f"{name}: vertices must be (V, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise MapError(f"{name}: the mesh has no triangles (faces shape {faces.shape})")
    bad = np.flatnonzero(~np.all(np.isfinite(vertices), axis=1))
    if len(bad):
        raise MapError(f"{name}: {len(bad)} vertices are NaN/inf, first at index {int(bad[0])}: {vertices[bad[0]]}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MapError(f"{name}: faces reference vertices outside 0..{len(vertices) - 1}")
    if face_part.shape != (len(faces),):
        raise MapError(f"{name}: face_part must have one entry per face")
    if len(part_names) != len(part_materials):
        raise MapError(f"{name}: {len(part_names)} part names but {len(part_materials)} part materials")
    if face_part.min() < 0 or face_part.max() >= len(part_names):
        raise MapError(f"{name}: face_part indexes outside the {len(part_names)} parts")

    # One Material object per distinct (name, coefficients, thickness).
    materials: list[Material] = []
    part_to_material = np.empty(len(part_materials), dtype=np.int64)
    for i, m in enumerate(part_materials):
        if m not in materials:
            materials.append(m)
        part_to_material[i] = materials.index(m)
    face_material = part_to_material[face_part]

    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    # Zero-area and repeated triangles are no reflectors: drop them (merging keeps face order).
    degenerate = degenerate_faces(mesh.vertices, mesh.faces)
    duplicate = duplicate_faces(mesh.faces) & ~degenerate
    for mask, what in ((degenerate, "degenerate (zero-area)"), (duplicate, "exactly duplicate")):
        if mask.any():
            warnings.warn(
                f"{name}: dropped {int(mask.sum())} {what} faces, first at input face index "
                f"{int(np.flatnonzero(mask)[0])}",
                RaytrackWarning,
                stacklevel=2,
            )
    keep = ~(degenerate | duplicate)
    if not keep.any():
        raise MapError(f"{name}: all {len(faces)} triangles are degenerate (zero-area)")
    if not keep.all():
        mesh = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces[keep], process=False, validate=False)
        mesh.remove_unreferenced_vertices()
        face_part = face_part[keep]
        face_material = face_material[keep]
    models = [wall_model] * len(part_names) if part_wall_models is None else \
        [m or wall_model for m in part_wall_models]
    if len(models) != len(part_names):
        raise MapError(f"{name}: {len(part_names)} parts but {len(models)} part wall models")
    if any(m != "thin" for m in models):  # two-sided sheets do not care how they are wound
        mesh = _wind_outward(mesh, face_part, part_names, str(source) if source else name, models)
    face_surface, surfaces, detected = merge_surfaces(
        mesh, face_material, face_part, tuple(materials), wall_model=wall_model, part_wall_models=models,
        part_names=tuple(part_names), declared_thickness_m=declared_thickness_m,
    )
    if len(surfaces) and not all(isinstance(p, shapely.Polygon) for p in surfaces.polygons):
        raise MapError(f"{name}: surface polygons must be shapely Polygons")
    return Building(
        name=name,
        mesh=mesh,
        face_material=face_material,
        face_part=face_part,
        face_surface=face_surface,
        part_names=tuple(part_names),
        materials=tuple(materials),
        surfaces=surfaces,
        anchors=tuple(anchors),
        trajectories=dict(trajectories or {}),
        default_trajectory=default_trajectory,
        floor_height_m=float(floor_height_m),
        tracking_height_m=float(tracking_height_m),
        frequency_hz=float(frequency_hz),
        wall_model=detected,
        source=source,
        allow_outside=bool(allow_outside),
    )


def _wind_outward(mesh: trimesh.Trimesh, face_part: np.ndarray, part_names: Sequence[str],
                  where: str, part_wall_models: Sequence[str]) -> trimesh.Trimesh:
    """Flip the solid bodies wound inward (a solid exported with reversed normals), warning per part."""
    from raytrack.geometry.shells import ROOM_DEPTH_M, inward_faces

    flip = inward_faces(mesh.vertices, mesh.faces, face_part, part_wall_models)
    if not flip.any():
        return mesh
    for part in np.unique(face_part[flip]):
        n = int(np.count_nonzero(flip & (face_part == part)))
        warnings.warn(f"{where}: part {part_names[int(part)]!r} is a closed body wound inward (normals into the "
                      f"material): repaired, its {n} faces flipped so it is a solid as if wound outward "
                      f"(a room shell less than {ROOM_DEPTH_M:g} m deep needs wall_model 'thin')", RaytrackWarning,
                      stacklevel=3)
    faces = np.asarray(mesh.faces).copy()
    faces[flip] = faces[flip][:, ::-1]
    return trimesh.Trimesh(vertices=mesh.vertices, faces=faces, process=False, validate=False)
