"""Writers and readers agree: building → file → building keeps triangles, materials and surfaces."""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from shapely.geometry import box

from raytrack.geometry.building import Anchor, Trajectory
from raytrack.geometry.extrude import (
    MeshPart, Opening, concatenate_parts, horizontal_sheet, prism, vertical_panel, walls_with_openings, wall_strip,
)
from raytrack.io import (
    RawMesh, Sidecar, assemble, load_building, save_glb, save_mitsuba_xml, save_obj, save_ply, save_sidecar,
    save_stl,
)
from raytrack.io.sidecar import MaterialRule
from raytrack.materials import custom_material, itu_material

TOL_M = 1e-6  # float64 formats; STL stores float32: 20 m × 2^-24 ≈ 1.2e-6 m
STL_TOL_M = 5e-6


def triangle_set(building, tol_m=TOL_M):
    """Triangles as sorted keys: vertices rounded to ``tol_m``, rotated to start at the smallest
    (winding kept), with the face's material."""
    tri = np.round(building.mesh.vertices[building.mesh.faces] / tol_m).astype(np.int64)
    keys = []
    for t, m in zip(tri, building.face_material):
        k = min(range(3), key=lambda i: tuple(t[i]))
        t = np.roll(t, -k, axis=0)
        mat = building.materials[int(m)]
        keys.append((tuple(t.ravel()), mat.name, round(mat.a, 9), round(mat.c, 9), round(mat.thickness_m, 9)))
    return sorted(keys)


def assert_same_building(a, b, tol_m=TOL_M):
    ta, tb = triangle_set(a, tol_m), triangle_set(b, tol_m)
    assert len(ta) == len(tb), f"{len(ta)} triangles became {len(tb)}"
    if tol_m > TOL_M:  # float32 files: compare geometry with a tolerance, not by rounding
        va = np.sort(a.mesh.vertices[a.mesh.faces].reshape(-1, 9), axis=0)
        vb = np.sort(b.mesh.vertices[b.mesh.faces].reshape(-1, 9), axis=0)
        np.testing.assert_allclose(va, vb, atol=tol_m)
        assert sorted(k[1:] for k in ta) == sorted(k[1:] for k in tb)
    else:
        assert ta == tb, "triangles or their materials differ"
    assert len(a.surfaces) == len(b.surfaces), f"{len(a.surfaces)} surfaces became {len(b.surfaces)}"
    assert a.wall_model == b.wall_model
    np.testing.assert_allclose(np.sort(a.surfaces.area_m2), np.sort(b.surfaces.area_m2), atol=1e-6)


@pytest.fixture(scope="module")
def mixed_building():
    """A solid concrete wall with a doorway, a thin glass pane, a custom-material door leaf and a floor."""
    wall = walls_with_openings(wall_strip((0, 0), (6, 0), 0.25), [Opening(box(2, -0.2, 3, 0.2), 0.0, 2.1)],
                               height_m=3.0)
    parts = [MeshPart("outer_wall_0", *wall[0]),
             MeshPart("glass_0", *vertical_panel((0, 3), (6, 3), box(0, 0.5, 6, 2.5))),
             MeshPart("door_0", *prism(box(4, 1, 4.9, 1.04), 0.0, 2.0)),
             MeshPart("floor", *horizontal_sheet(box(0, 0.125, 6, 3), 0.0))]
    v, f, fp, names = concatenate_parts(parts)
    side = Sidecar(
        name="mixed", frequency_hz=6.5e9, tracking_height_m=1.2,
        materials=(MaterialRule("outer*", itu_material("concrete", 0.25)),
                   MaterialRule("glass*", itu_material("glass", 0.012)),
                   MaterialRule("door*", custom_material("door_wood", 2.0, 0.01, 0.04)),
                   MaterialRule("floor", itu_material("concrete", 0.2))),
        anchors=(Anchor("A1", np.array([1.0, 1.5, 2.5])), Anchor("A2", np.array([5.0, 2.0, 2.5]))),
        trajectories={"walk": Trajectory("walk", np.array([[0.5, 1.5, 1.2], [5.5, 1.5, 1.2]]), 1.0, False)},
        default_trajectory="walk",
    )
    return assemble(RawMesh(v, f, fp, names, (None,) * len(names), Path("mixed.glb")), side)


@pytest.mark.parametrize("writer,suffix", [(save_glb, ".glb"), (save_obj, ".obj"), (save_mitsuba_xml, ".xml")])
def test_multi_part_writers_round_trip(mixed_building, tmp_path, writer, suffix):
    path = writer(mixed_building, tmp_path / f"mixed{suffix}")
    save_sidecar(mixed_building, tmp_path / "mixed.toml")
    back = load_building(path)
    assert back.wall_model == "mixed", "solid wall, door leaf and thin sheets should be detected as mixed"
    assert_same_building(mixed_building, back)
    assert set(back.part_names) == set(mixed_building.part_names)
    assert [a.id for a in back.anchors] == ["A1", "A2"]
    np.testing.assert_allclose(back.anchor_positions_m(), mixed_building.anchor_positions_m())
    np.testing.assert_allclose(back.trajectories["walk"].waypoints_m, mixed_building.trajectories["walk"].waypoints_m)
    assert back.default_trajectory == "walk" and back.tracking_height_m == 1.2 and back.name == "mixed"


def test_mitsuba_xml_alone_keeps_materials(mixed_building, tmp_path):
    """Mitsuba XML carries thickness and custom ε_r/σ itself: no sidecar needed."""
    back = load_building(save_mitsuba_xml(mixed_building, tmp_path / "scene.xml"))
    assert_same_building(mixed_building, back)


def test_glb_alone_resolves_itu_material_names(tmp_path):
    """Without a sidecar, glTF material names that are ITU names give the material (default thickness)."""
    v, f = prism(box(0, 0, 4, 0.2), 0.0, 3.0)
    raw = RawMesh(v, f, np.zeros(len(f), dtype=np.int64), ("wall",), (itu_material("brick"),), Path("w.glb"))
    building = assemble(raw)
    back = load_building(save_glb(building, tmp_path / "w.glb"))
    assert_same_building(building, back)
    assert back.materials[0] == itu_material("brick") and back.wall_model == "solid"


@pytest.mark.parametrize("writer,suffix,tol", [(save_ply, ".ply", TOL_M), (save_stl, ".stl", STL_TOL_M)])
def test_single_part_writers_round_trip(tmp_path, writer, suffix, tol):
    v, f = prism(box(0.3, 0.1, 7.7, 0.35), 0.0, 2.9)
    raw = RawMesh(v, f, np.zeros(len(f), dtype=np.int64), ("slab",), (itu_material("concrete", 0.25),), Path("s"))
    building = assemble(raw)
    path = writer(building, tmp_path / f"slab{suffix}")
    save_sidecar(building, tmp_path / "slab.toml")
    back = load_building(path)
    assert back.part_names == ("slab",)
    assert_same_building(building, back, tol)


def test_single_part_writers_refuse_many_parts(mixed_building, tmp_path):
    from raytrack.errors import MapError
    with pytest.raises(MapError, match="holds one part"):
        save_ply(mixed_building, tmp_path / "x.ply")
    merged = load_building(save_stl(mixed_building, tmp_path / "x.stl", merge_parts=True),
                           sidecar=Sidecar(default_material=MaterialRule("*", itu_material("concrete"))))
    assert len(merged.mesh.faces) == len(mixed_building.mesh.faces)


def test_writers_are_atomic_and_leave_no_temporary_files(mixed_building, tmp_path):
    save_glb(mixed_building, tmp_path / "a.glb")
    save_glb(mixed_building, tmp_path / "a.glb")  # overwrite in place
    save_mitsuba_xml(mixed_building, tmp_path / "a.xml")
    leftovers = [p.name for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
    assert leftovers == []
    assert len(list((tmp_path / "meshes").glob("*.ply"))) == len(mixed_building.part_names)


# --------------------------------------------------------------------------- Sionna-style scenes

def _ply(path: Path, quad) -> None:
    q = np.asarray(quad, dtype=np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(trimesh.Trimesh(q, [[0, 1, 2], [0, 2, 3]], process=False).export(file_type="ply"))


SIONNA_XML = """<?xml version="1.0" encoding="utf-8"?>
<scene version="2.1.0">
  <default name="spp" value="4096"/>
  <integrator type="path"/>
  <bsdf type="itu-radio-material" id="mat-itu_concrete">
    <string name="type" value="concrete"/>
    <float name="thickness" value="0.2"/>
  </bsdf>
  <bsdf type="itu-radio-material" id="itu_glass"/>
  <bsdf type="twosided" id="mat-itu_metal">
    <bsdf type="diffuse"><rgb value="0.2 0.2 0.2" name="reflectance"/></bsdf>
  </bsdf>
  <bsdf type="radio-material" id="mat-door">
    <float name="relative_permittivity" value="2.5"/>
    <float name="conductivity" value="0.02"/>
    <float name="thickness" value="0.05"/>
  </bsdf>
  <shape type="ply" id="mesh-floor">
    <string name="filename" value="meshes/unit.ply"/>
    <transform name="to_world"><scale x="10" y="8" z="1"/></transform>
    <ref id="mat-itu_concrete" name="bsdf"/>
  </shape>
  <shape type="ply" id="mesh-wall_west">
    <string name="filename" value="meshes/wall.ply"/>
    <ref id="mat-itu_concrete"/>
  </shape>
  <shape type="ply" id="mesh-window">
    <string name="filename" value="meshes/wall.ply"/>
    <transform name="to_world">
      <scale value="0.5"/>
      <translate x="10" y="1" z="1"/>
    </transform>
    <ref id="itu_glass"/>
  </shape>
  <shape type="ply" id="mesh-plate">
    <string name="filename" value="meshes/unit.ply"/>
    <transform name="to_world"><matrix value="1 0 0 2  0 1 0 3  0 0 1 2.5  0 0 0 1"/></transform>
    <ref id="mat-itu_metal" name="bsdf"/>
  </shape>
  <shape type="ply" id="mesh-door">
    <string name="filename" value="meshes/wall.ply"/>
    <transform name="to_world"><rotate z="1" angle="90"/><translate x="5"/></transform>
    <ref id="mat-door" name="bsdf"/>
  </shape>
</scene>
"""


@pytest.fixture
def sionna_scene(tmp_path):
    _ply(tmp_path / "meshes" / "unit.ply", [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])  # normal +z
    _ply(tmp_path / "meshes" / "wall.ply", [[0, 0, 0], [0, 0, 3], [0, 8, 3], [0, 8, 0]])  # x = 0, normal -x
    path = tmp_path / "scene.xml"
    path.write_text(SIONNA_XML)
    return path


def test_sionna_xml_thin_walls_materials_and_transforms(sionna_scene):
    b = load_building(sionna_scene)
    assert b.part_names == ("floor", "wall_west", "window", "plate", "door")
    assert b.wall_model == "thin" and len(b.surfaces) == 5
    by_part = {b.part_names[int(p)]: b.materials[int(m)] for p, m in zip(b.face_part, b.face_material)}
    assert by_part["floor"] == itu_material("concrete", 0.2)
    assert by_part["wall_west"] == itu_material("concrete", 0.2)
    assert by_part["window"] == itu_material("glass")  # id "itu_glass", no type string: default 0.1 m
    assert by_part["plate"] == itu_material("metal")  # Sionna 0.x twosided bsdf: the id names the material
    assert by_part["door"] == custom_material("door", 2.5, 0.02, 0.05)

    def corners(part):
        sel = b.face_part == b.part_names.index(part)
        return np.unique(np.round(b.mesh.vertices[b.mesh.faces[sel]].reshape(-1, 3), 9), axis=0)

    np.testing.assert_allclose(corners("floor"), [[0, 0, 0], [0, 8, 0], [10, 0, 0], [10, 8, 0]], atol=1e-12)
    # scale 0.5 then translate (10, 1, 1), in document order
    np.testing.assert_allclose(corners("window"), [[10, 1, 1], [10, 1, 2.5], [10, 5, 1], [10, 5, 2.5]], atol=1e-12)
    np.testing.assert_allclose(corners("plate"), [[2, 3, 2.5], [2, 4, 2.5], [3, 3, 2.5], [3, 4, 2.5]], atol=1e-12)
    # rotate +90° about z: (0, y, z) -> (-y, 0, z); then translate x by 5
    np.testing.assert_allclose(corners("door"), [[-3, 0, 0], [-3, 0, 3], [5, 0, 0], [5, 0, 3]], atol=1e-9)
    s = b.surfaces
    door_normal = s.normal[s.part_index == b.part_names.index("door")][0]
    np.testing.assert_allclose(np.abs(door_normal), [0, 1, 0], atol=1e-12)
    assert np.all(s.two_sided) and np.allclose(s.thickness_m[s.part_index == 0], 0.2)
    np.testing.assert_allclose(s.normal[s.part_index == b.part_names.index("wall_west")][0], [-1, 0, 0], atol=1e-12)


def test_sionna_xml_sidecar_overrides_and_inherits_thickness(sionna_scene):
    sidecar = sionna_scene.with_suffix(".toml")
    sidecar.write_text('[materials]\n"wall_*" = "brick"\n"plate" = { itu = "wood", thickness_m = 0.03 }\n')
    b = load_building(sionna_scene)
    by_part = {b.part_names[int(p)]: b.materials[int(m)] for p, m in zip(b.face_part, b.face_material)}
    assert by_part["wall_west"] == itu_material("brick", 0.2), "a sidecar name without thickness keeps the bsdf's"
    assert by_part["plate"] == itu_material("wood", 0.03)
    assert by_part["floor"] == itu_material("concrete", 0.2)


def test_sionna_xml_flip_normals(sionna_scene):
    text = SIONNA_XML.replace('<string name="filename" value="meshes/wall.ply"/>\n    <ref id="mat-itu_concrete"/>',
                              '<string name="filename" value="meshes/wall.ply"/>\n    '
                              '<boolean name="flip_normals" value="true"/>\n    <ref id="mat-itu_concrete"/>')
    sionna_scene.write_text(text)
    b = load_building(sionna_scene)
    s = b.surfaces
    np.testing.assert_allclose(s.normal[s.part_index == b.part_names.index("wall_west")][0], [1, 0, 0], atol=1e-12)


# --------------------------------------------------------------------------- glTF node hierarchy

def test_gltf_world_transforms_node_names_and_primitives(tmp_path):
    pos = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    idx2 = np.array([0, 2, 1], np.uint16)
    buf = pos.tobytes() + idx.tobytes() + idx2.tobytes()
    gltf = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 2, 3]}],
        "nodes": [{"name": "storey", "translation": [10, 0, 0], "children": [1]},
                  {"name": "slab", "mesh": 1, "scale": [2, 2, 2]},
                  {"name": "mirrored", "mesh": 1, "scale": [-1, 1, 1]},
                  {"mesh": 0}],
        "meshes": [{"name": "two_materials", "primitives": [
            {"attributes": {"POSITION": 0}, "indices": 1, "material": 0},
            {"attributes": {"POSITION": 0}, "indices": 2, "material": 1}]},
            {"name": "quad", "primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}],
        "materials": [{"name": "concrete"}, {"name": "itu_glass"}],
        "buffers": [{"byteLength": len(buf),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(buf).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48},
                        {"buffer": 0, "byteOffset": 48, "byteLength": 12},
                        {"buffer": 0, "byteOffset": 60, "byteLength": 6}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 0]},
                      {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"},
                      {"bufferView": 2, "componentType": 5123, "count": 3, "type": "SCALAR"}],
    }
    path = tmp_path / "scene.gltf"
    path.write_text(json.dumps(gltf))
    b = load_building(path)
    names = set(b.part_names)
    assert "slab" in names and "mirrored" in names
    assert {"two_materials", "two_materials_1"} <= names, f"unnamed node should take the geometry names: {names}"
    slab = b.face_part == b.part_names.index("slab")
    pts = b.mesh.vertices[np.unique(b.mesh.faces[slab])]
    np.testing.assert_allclose(np.sort(pts[:, 0]), [10, 10, 12, 12])  # scale 2 inside translation 10
    mat = {b.part_names[int(p)]: b.materials[int(m)].name for p, m in zip(b.face_part, b.face_material)}
    assert mat["two_materials"] == "concrete" and mat["two_materials_1"] == "glass"
    s = b.surfaces
    # a mirroring transform flips the winding back (glTF 2.0): the quad still faces +z
    np.testing.assert_allclose(s.normal[s.part_index == b.part_names.index("mirrored")][0], [0, 0, 1])


# --------------------------------------------------------------------------- OBJ specifics

def test_obj_groups_usemtl_polygons_and_negative_indices(tmp_path):
    path = tmp_path / "plan.obj"
    path.write_text(
        "# two quads and a triangle\n"
        "v 0 0 0\nv 4 0 0\nv 4 0 3\nv 0 0 3\n"
        "o wall_a\nusemtl itu_concrete\nf 1 2 3 4\n"
        "v 0 2 0\nv 4 2 0\nv 4 2 3\n"
        "g pane\nusemtl mat-itu_glass\nf -3/1/1 -1//2 -2\n"
        "o wall_a\nusemtl metal\nf 1 4 3\n"
    )
    b = load_building(path)
    assert set(b.part_names) == {"wall_a:itu_concrete", "pane", "wall_a:metal"}
    mat = {b.part_names[int(p)]: b.materials[int(m)].name for p, m in zip(b.face_part, b.face_material)}
    assert mat == {"wall_a:itu_concrete": "concrete", "pane": "glass", "wall_a:metal": "metal"}
    assert len(b.mesh.faces) == 4  # quad fan-triangulated into 2, plus 2 triangles
    pane = b.mesh.faces[b.face_part == b.part_names.index("pane")][0]
    np.testing.assert_allclose(b.mesh.vertices[pane], [[0, 2, 0], [4, 2, 3], [4, 2, 0]])


def test_default_material_and_frequency_from_sidecar(tmp_path, mixed_building):
    path = save_obj(mixed_building, tmp_path / "m.obj")
    (tmp_path / "m.toml").write_text('frequency_hz = 3.5e9\ndefault_material = "concrete"\n'
                                     '[materials]\n"door*" = { name = "door_wood", relative_permittivity = 2.0, '
                                     'conductivity_s_m = 0.01, thickness_m = 0.04 }\n')
    b = load_building(path)
    assert b.frequency_hz == 3.5e9
    names = {m.name for m in b.materials}
    assert names == {"concrete", "glass", "door_wood"}, "usemtl ITU names resolve, the custom one via the sidecar"
    assert math.isclose(load_building(path, frequency_hz=9e9).frequency_hz, 9e9)


def test_open_scene_flag_survives_the_sidecar_and_a_perturbed_world(tmp_path):
    """An open scene (a single reflector) keeps allow_outside through save_sidecar and perturb_materials."""
    from raytrack.simulation.world import perturb_materials

    v, f = prism(box(0.0, 0.0, 4.0, 0.2), 0.0, 3.0)
    raw = RawMesh(v, f, np.zeros(len(f), dtype=np.int64), ("reflector",), (itu_material("concrete", 0.2),), Path("r"))
    building = assemble(raw, Sidecar(allow_outside=True))
    assert building.allow_outside
    path = save_ply(building, tmp_path / "reflector.ply")
    save_sidecar(building, tmp_path / "reflector.toml")
    assert "allow_outside = true" in (tmp_path / "reflector.toml").read_text()
    assert load_building(path).allow_outside
    world = perturb_materials(building, np.random.default_rng(0))
    assert world.allow_outside and world.wall_model == building.wall_model
