"""Worlds that are not the map: the building a log was recorded in differs from the mesh a tracker has.

A real building's materials are not the mesh's nominal ITU-R P.2040 values, it holds
furniture and people the mesh lacks, and its doors stand open or shut. These functions
derive such a *world* from a map (or a *map* from a world) so that a benchmark measures
trackers on data their own model did not make:

* :func:`perturb_materials` — every part's permittivity scaled by ``1 ± δ_ε`` and its slab
  thickness by ``1 ± δ_t`` (uniform draws per part);
* :func:`with_boxes` — closed boxes (metal cabinets, people-sized absorbers, a door
  panel) added as parts of their own.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import trimesh

from raytrack.geometry.building import Building, make_building
from raytrack.materials import Material

BODY = Material("body", a=45.0, b=0.0, c=4.0, d=0.0, thickness_m=0.3)
"""A person as a lossy dielectric (muscle-like tissue near 6 GHz: ε_r ≈ 45, σ ≈ 4 S/m)."""
METAL = Material("metal", a=1.0, b=0.0, c=1e7, d=0.0)
"""ITU-R P.2040 metal."""
WOOD = Material("wood", a=1.99, b=0.0, c=0.0047, d=1.0718, thickness_m=0.04)
"""ITU-R P.2040 wood, a 4 cm door leaf."""


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned closed box standing on the floor.

    Parameters
    ----------
    min_xy_m, max_xy_m : (2,) float
    height_m : float
    material : Material
    name : str
    """

    min_xy_m: tuple[float, float]
    max_xy_m: tuple[float, float]
    height_m: float
    material: Material
    name: str


def _parts(building: Building) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str], list[Material]]:
    mesh = building.mesh
    part_materials = []
    for p in range(len(building.part_names)):
        faces = np.flatnonzero(building.face_part == p)
        part_materials.append(building.materials[int(building.face_material[faces[0]])] if len(faces) else METAL)
    return (np.asarray(mesh.vertices), np.asarray(mesh.faces), np.asarray(building.face_part),
            list(building.part_names), part_materials)


def _rebuild(building: Building, vertices, faces, face_part, names, materials, name: str) -> Building:
    # the world keeps the map's reading of its bodies and its open-scene flag
    model = building.wall_model if building.wall_model in ("thin", "solid") else "auto"
    return make_building(vertices, faces, face_part, names, materials, name=name, wall_model=model,
                         allow_outside=building.allow_outside, anchors=building.anchors, trajectories=building.trajectories,
                         default_trajectory=building.default_trajectory, floor_height_m=building.floor_height_m,
                         tracking_height_m=building.tracking_height_m, frequency_hz=building.frequency_hz,
                         source=building.source)


def perturb_materials(building: Building, rng: np.random.Generator, *, permittivity_rel: float = 0.3,
                      thickness_rel: float = 0.5, name: str | None = None) -> Building:
    """The building with each part's ``ε_r`` scaled by ``U(1 − δ_ε, 1 + δ_ε)`` (≥ 1) and thickness by ``U(1 ± δ_t)``."""
    vertices, faces, face_part, names, materials = _parts(building)
    out = []
    for m in materials:
        a = max(1.0, m.a * rng.uniform(1.0 - permittivity_rel, 1.0 + permittivity_rel))
        out.append(replace(m, name=f"{m.name}~", a=a,
                           thickness_m=m.thickness_m * rng.uniform(1.0 - thickness_rel, 1.0 + thickness_rel)))
    return _rebuild(building, vertices, faces, face_part, names, out, name or f"{building.name}-materials")


def with_boxes(building: Building, boxes: list[Box], *, name: str | None = None) -> Building:
    """The building with ``boxes`` added, each a closed outward-wound part of its own."""
    vertices, faces, face_part, names, materials = _parts(building)
    v_all, f_all, p_all = [vertices], [faces], [face_part]
    offset = len(vertices)
    for b in boxes:
        lo = np.array([*b.min_xy_m, building.floor_height_m])
        hi = np.array([*b.max_xy_m, building.floor_height_m + b.height_m])
        box = trimesh.creation.box(bounds=np.stack([lo, hi]))
        v_all.append(np.asarray(box.vertices))
        f_all.append(np.asarray(box.faces) + offset)
        p_all.append(np.full(len(box.faces), len(names)))
        offset += len(box.vertices)
        names.append(b.name)
        materials.append(b.material)
    return _rebuild(building, np.vstack(v_all), np.vstack(f_all), np.concatenate(p_all), names, materials,
                    name or f"{building.name}-boxes")
