"""Building writers: GLB, OBJ (+MTL), PLY, STL, Mitsuba/Sionna RT XML (+PLY per part), TOML sidecar.

Every file is written atomically (a temporary file in the same folder, then
``os.replace``), so a reader never sees half a file. The mesh formats carry triangles,
part names and material names; thicknesses, custom materials, anchors and trajectories
travel in the sidecar (:func:`save_sidecar`), Mitsuba XML carries materials in full.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh
from trimesh.visual import TextureVisuals
from trimesh.visual.material import PBRMaterial

from raytrack.atomic import write_bytes
from raytrack.errors import MapError
from raytrack.geometry.building import Building
from raytrack.io.meshes import unique_names
from raytrack.io.sidecar import MaterialRule, Sidecar, dump_sidecar
from raytrack.materials import Material, is_itu_material, itu_material

# Display colours (RGB 0..1) for viewers; radio properties never depend on them.
_COLOURS = {
    "concrete": (0.54, 0.54, 0.54), "brick": (0.70, 0.35, 0.25), "plasterboard": (0.93, 0.90, 0.82),
    "wood": (0.55, 0.38, 0.20), "glass": (0.55, 0.80, 0.90), "ceiling_board": (0.95, 0.95, 0.95),
    "chipboard": (0.76, 0.63, 0.44), "plywood": (0.80, 0.66, 0.45), "marble": (0.88, 0.86, 0.84),
    "metal": (0.40, 0.42, 0.46),
}


def atomic_write(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder."""
    return write_bytes(path, data)


def part_meshes(building: Building) -> list[tuple[str, Material, np.ndarray, np.ndarray]]:
    """``(part name, material, vertices (V, 3), faces (F, 3))`` of every part with faces, in part order."""
    verts = np.asarray(building.mesh.vertices, dtype=np.float64)
    faces = np.asarray(building.mesh.faces, dtype=np.int64)
    out = []
    for p, name in enumerate(building.part_names):
        sel = np.flatnonzero(building.face_part == p)
        if not len(sel):
            continue
        mats = np.unique(building.face_material[sel])
        if len(mats) != 1:
            raise MapError(f"{building.name}: part {name!r} has {len(mats)} materials; a part has one")
        used, inverse = np.unique(faces[sel], return_inverse=True)
        out.append((name, building.materials[int(mats[0])], verts[used], inverse.reshape(-1, 3)))
    return out


def save_glb(building: Building, path: str | Path) -> Path:
    """Binary glTF: one node and mesh per part, named after the part; glTF material = material name."""
    scene = trimesh.Scene()
    for name, material, v, f in part_meshes(building):
        mesh = trimesh.Trimesh(vertices=v, faces=f, process=False, validate=False)
        rgb = _COLOURS.get(material.name, (0.7, 0.7, 0.7))
        mesh.visual = TextureVisuals(material=PBRMaterial(name=material.name, baseColorFactor=[*rgb, 1.0],
                                                          metallicFactor=0.0, roughnessFactor=1.0,
                                                          doubleSided=True))
        scene.add_geometry(mesh, node_name=name, geom_name=name)
    return atomic_write(path, scene.export(file_type="glb"))


def save_obj(building: Building, path: str | Path) -> Path:
    """Wavefront OBJ with ``o PART`` / ``usemtl MATERIAL`` per part, and ``NAME.mtl`` beside it."""
    p = Path(path)
    mtl = p.with_suffix(".mtl")
    n_parts = len(building.part_names)
    lines = [f"# {building.name}: {len(building.mesh.faces)} triangles, {n_parts} part{'' if n_parts == 1 else 's'}",
             f"mtllib {mtl.name}"]
    offset = 1
    names = []
    for name, material, v, f in part_meshes(building):
        lines.append(f"o {name}")
        lines.append(f"usemtl {material.name}")
        lines.extend(f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist())
        lines.extend(f"f {a + offset} {b + offset} {c + offset}" for a, b, c in f.tolist())
        offset += len(v)
        names.append(material.name)
    mtl_lines = []
    for name in dict.fromkeys(names):
        r, g, b = _COLOURS.get(name, (0.7, 0.7, 0.7))
        mtl_lines += [f"newmtl {name}", f"Kd {r} {g} {b}", ""]
    atomic_write(mtl, "\n".join(mtl_lines).encode())
    return atomic_write(p, ("\n".join(lines) + "\n").encode())


def save_ply(building: Building, path: str | Path, *, merge_parts: bool = False) -> Path:
    """Binary PLY of a one-part building (``merge_parts=True`` writes all parts as one, losing them)."""
    return atomic_write(path, _single_mesh(building, merge_parts, "PLY").export(file_type="ply", encoding="binary"))


def save_stl(building: Building, path: str | Path, *, merge_parts: bool = False) -> Path:
    """Binary STL (float32 coordinates) of a one-part building; see :func:`save_ply`."""
    return atomic_write(path, _single_mesh(building, merge_parts, "STL").export(file_type="stl"))


def save_mitsuba_xml(building: Building, path: str | Path, *, mesh_dir: str = "meshes") -> Path:
    """A Mitsuba 3 scene as Sionna RT reads it, with one binary PLY per part in ``mesh_dir``.

    ITU-R P.2040 materials become ``itu-radio-material`` bsdfs, others ``radio-material``
    bsdfs (ε_r and σ at the building's carrier); both carry the thickness.
    """
    p = Path(path)
    root = ET.Element("scene", version="2.1.0")
    bsdf_ids: dict[Material, str] = {}
    for material in building.materials:
        bid = _unique_id(f"mat-itu_{material.name}" if _is_itu(material) else f"mat-{material.name}", bsdf_ids)
        bsdf_ids[material] = bid
        if _is_itu(material):
            el = ET.SubElement(root, "bsdf", type="itu-radio-material", id=bid)
            ET.SubElement(el, "string", name="type", value=material.name)
        else:
            el = ET.SubElement(root, "bsdf", type="radio-material", id=bid)
            f = building.frequency_hz
            ET.SubElement(el, "float", name="relative_permittivity", value=repr(material.relative_permittivity(f)))
            ET.SubElement(el, "float", name="conductivity", value=repr(material.conductivity_s_m(f)))
        ET.SubElement(el, "float", name="thickness", value=repr(float(material.thickness_m)))
    parts = part_meshes(building)
    files = unique_names([re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "part" for name, *_ in parts])
    for (name, material, v, f), stem in zip(parts, files):
        rel = f"{mesh_dir}/{stem}.ply"
        mesh = trimesh.Trimesh(vertices=v, faces=f, process=False, validate=False)
        atomic_write(p.parent / rel, mesh.export(file_type="ply", encoding="binary"))
        shape = ET.SubElement(root, "shape", type="ply", id=f"mesh-{name}")
        ET.SubElement(shape, "string", name="filename", value=rel)
        ET.SubElement(shape, "boolean", name="face_normals", value="true")
        ET.SubElement(shape, "ref", id=bsdf_ids[material], name="bsdf")
    ET.indent(root)
    return atomic_write(p, ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n")


def sidecar_from_building(building: Building) -> Sidecar:
    """The sidecar that, beside any of the mesh files written here, loads ``building`` back.

    Every part gets an exact ``[materials]`` entry; a one-material building also gets it as
    ``default_material`` (PLY/STL rename the part after the file).
    """
    parts = part_meshes(building)
    rules = tuple(MaterialRule(name, material) for name, material, *_ in parts)
    distinct = list(dict.fromkeys(m for _, m, *_ in parts))
    default = MaterialRule("*", distinct[0]) if len(distinct) == 1 else None
    return Sidecar(
        name=building.name, frequency_hz=building.frequency_hz,
        wall_model=building.wall_model if building.wall_model in ("thin", "solid") else "auto",
        allow_outside=True if building.allow_outside else None, default_material=default, floor_height_m=building.floor_height_m,
        tracking_height_m=building.tracking_height_m, default_trajectory=building.default_trajectory,
        materials=rules, anchors=tuple(building.anchors), trajectories=dict(building.trajectories),
    )


def write_sidecar(sidecar: Sidecar, path: str | Path, *, comment: str | None = None) -> Path:
    """Write a :class:`Sidecar` as TOML, ``comment`` lines first."""
    return atomic_write(path, dump_sidecar(sidecar, comment).encode("utf-8"))


def save_sidecar(building: Building, path: str | Path) -> Path:
    """Write the sidecar of ``building`` (see :func:`sidecar_from_building`)."""
    return write_sidecar(sidecar_from_building(building), path)


def _single_mesh(building: Building, merge_parts: bool, kind: str) -> trimesh.Trimesh:
    if len(np.unique(building.face_part)) > 1 and not merge_parts:
        raise MapError(f"{building.name}: a {kind} file holds one part, the building has "
                       f"{len(building.part_names)}; use save_glb, save_obj or save_mitsuba_xml, "
                       "or pass merge_parts=True")
    return trimesh.Trimesh(vertices=np.asarray(building.mesh.vertices), faces=np.asarray(building.mesh.faces),
                           process=False, validate=False)


def _is_itu(material: Material) -> bool:
    return is_itu_material(material.name) and material == itu_material(material.name, material.thickness_m)


def _unique_id(base: str, taken: dict) -> str:
    ids = set(taken.values())
    cand, k = base, 1
    while cand in ids:
        k += 1
        cand = f"{base}-{k}"
    return cand
