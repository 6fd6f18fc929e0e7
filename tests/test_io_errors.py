"""Malformed inputs give a MapError/MaterialError that names the file (and part), never a traceback."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from raytrack.catalog import maps_dir
from raytrack.errors import FrequencyRangeError, MapError, MaterialError
from raytrack.io import load_building


def _quad_ply(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    q = np.array([[0, 0, 0], [4, 0, 0], [4, 0, 3], [0, 0, 3]], dtype=np.float64)
    path.write_bytes(trimesh.Trimesh(q, [[0, 1, 2], [0, 2, 3]], process=False).export(file_type="ply"))


XML = """<scene version="2.1.0">
  <bsdf type="itu-radio-material" id="mat-itu_concrete">
    <string name="type" value="concrete"/>
    <float name="thickness" value="0.2"/>
  </bsdf>
  <shape type="ply" id="mesh-wall">
    <string name="filename" value="meshes/wall.ply"/>
    <transform name="to_world"><translate x="1" y="2" z="0"/></transform>
    <ref id="mat-itu_concrete" name="bsdf"/>
  </shape>
</scene>
"""


@pytest.fixture
def scene(tmp_path):
    _quad_ply(tmp_path / "meshes" / "wall.ply")
    path = tmp_path / "scene.xml"
    path.write_text(XML)
    return path


def test_the_reference_scene_loads(scene):
    b = load_building(scene)
    assert b.part_names == ("wall",) and len(b.surfaces) == 1


def test_missing_file_and_unsupported_suffix(tmp_path):
    with pytest.raises(MapError, match="map file not found"):
        load_building(tmp_path / "nowhere.glb")
    with pytest.raises(MapError, match="unknown map 'nowhere'"):
        load_building("nowhere")
    fbx = tmp_path / "plan.fbx"
    fbx.write_bytes(b"Kaydara FBX Binary")
    with pytest.raises(MapError, match=r"plan.fbx: unsupported mesh format '.fbx'; raytrack reads .glb, .gltf"):
        load_building(fbx)


@pytest.mark.parametrize("source", ["office.glb", "shoebox.xml", "meshes/floor.ply"])
def test_truncated_bundled_files(tmp_path, source):
    data = (maps_dir() / source).read_bytes()
    path = tmp_path / f"cut{source[-4:]}"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(MapError, match="cut"):
        load_building(path)


def test_truncated_binary_stl(tmp_path):
    mesh = trimesh.creation.box((1, 2, 3))
    path = tmp_path / "cut.stl"
    path.write_bytes(mesh.export(file_type="stl")[:300])
    with pytest.raises(MapError, match="cut.stl"):
        load_building(path)


def test_malformed_xml_names_the_file(scene):
    scene.write_text(XML.replace("</shape>", "</shap>"))
    with pytest.raises(MapError, match=r"scene.xml: malformed XML"):
        load_building(scene)
    scene.write_text("<mesh/>")
    with pytest.raises(MapError, match=r"has a <scene> root, got <mesh>"):
        load_building(scene)


def test_missing_shape_file_is_named(scene):
    scene.write_text(XML.replace("meshes/wall.ply", "meshes/gone.ply"))
    with pytest.raises(MapError, match=r"scene.xml: shape 'mesh-wall' references 'meshes/gone.ply', which does not"):
        load_building(scene)


def test_corrupt_shape_file_is_named(scene):
    (scene.parent / "meshes" / "wall.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n")
    with pytest.raises(MapError, match=r"scene.xml: shape 'mesh-wall': .*wall.ply"):
        load_building(scene)


@pytest.mark.parametrize("old,new,error,match", [
    ('value="concrete"', 'value="unobtainium"', MaterialError,
     r"bsdf 'mat-itu_concrete' \(used by shape 'mesh-wall'\): unknown material 'unobtainium'"),
    ('<float name="thickness" value="0.2"/>', '<float name="thickness" value="thick"/>', MapError,
     r"<float name='thickness'> has value 'thick', not a number"),
    ('id="mat-itu_concrete" name="bsdf"', 'id="mat-nothing" name="bsdf"', MapError,
     r"refers to bsdf 'mat-nothing', which is not defined"),
    ('<shape type="ply"', '<shape type="rectangle"', MapError, r"has type 'rectangle'; raytrack reads shapes of type"),
    ('<translate x="1" y="2" z="0"/>', '<lookat origin="0,0,0" target="1,0,0" up="0,0,1"/>', MapError,
     r"transform <lookat> is not supported"),
    ('<translate x="1" y="2" z="0"/>', '<scale value="0"/>', MapError, "singular"),
    ('<translate x="1" y="2" z="0"/>', '<matrix value="1 2 3"/>', MapError, "matrix needs 9 or 16 numbers"),
    ('<string name="filename" value="meshes/wall.ply"/>', "", MapError, r"has no <string name=\"filename\">"),
    ('<ref id="mat-itu_concrete" name="bsdf"/>', "", MapError,
     r"part 'wall' in .*scene.xml has no radio material; name it after an ITU-R P.2040 material or map it "
     r"under \[materials\] in scene.toml"),
])
def test_xml_errors_name_file_and_part(scene, old, new, error, match):
    assert old in XML
    scene.write_text(XML.replace(old, new))
    with pytest.raises(error, match=match):
        load_building(scene)


def test_obj_errors_give_the_line(tmp_path):
    path = tmp_path / "bad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 4\n")
    with pytest.raises(MapError, match=r"bad.obj: line 4: face vertex 4 is outside the 3 vertices"):
        load_building(path)
    path.write_text("v 0 0 zero\n")
    with pytest.raises(MapError, match=r"bad.obj: line 1: bad vertex"):
        load_building(path)
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n")
    with pytest.raises(MapError, match=r"part 'bad' in .*bad.obj has no radio material"):
        load_building(path)
    path.write_text("o wall\nusemtl Material.001\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n")
    with pytest.raises(MapError, match=r"its material 'Material.001' is not an ITU-R P.2040 name"):
        load_building(path)


def test_frequency_outside_a_material_names_material_and_part(tmp_path):
    path = tmp_path / "wall.ply"
    _quad_ply(path)
    (tmp_path / "wall.toml").write_text('default_material = "floorboard"\n')
    with pytest.raises(FrequencyRangeError, match=r"wall.ply: part 'wall': material 'floorboard' is modelled for 50 GHz–100 GHz"):
        load_building(path)  # the default carrier, 6.5 GHz
    assert load_building(path, frequency_hz=60e9).materials[0].name == "floorboard"
    (tmp_path / "wall.toml").write_text('default_material = "brick"\n')
    with pytest.raises(FrequencyRangeError, match=r"part 'wall': material 'brick' is modelled for 1 GHz–40 GHz"):
        load_building(path, frequency_hz=60e9)


def test_unknown_sidecar_material_names_file_and_key(tmp_path):
    path = tmp_path / "wall.ply"
    _quad_ply(path)
    (tmp_path / "wall.toml").write_text('[materials]\n"wall" = "adamantium"\n')
    with pytest.raises(MaterialError, match=r"wall.toml: materials.wall: unknown material 'adamantium'"):
        load_building(path)


def test_nan_vertices_and_all_degenerate_faces(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("usemtl concrete\nv 0 0 nan\nv 1 0 0\nv 1 1 0\nf 1 2 3\n")
    with pytest.raises(MapError, match="NaN or infinite"):
        load_building(path)
    path.write_text("usemtl concrete\nv 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    with pytest.raises(MapError, match="zero area"):
        load_building(path)


def test_a_directory_is_said_to_be_one(tmp_path):
    with pytest.raises(MapError, match=r"is a directory, not a map file; give a mesh file in it"):
        load_building(tmp_path)
    (tmp_path / "plan.glb").mkdir()
    with pytest.raises(MapError, match=r"plan.glb is a directory, not a map file"):
        load_building(tmp_path / "plan.glb")


# A bug of raytrack's is not a corrupt file: the loaders convert only what parsers raise on bad input
# (tests/test_fuzz_readers.py feeds them that), and let anything raised in raytrack's own code through.

def test_a_bug_while_building_surfaces_is_not_called_a_bad_file(scene, monkeypatch):
    import importlib

    assemble = importlib.import_module("raytrack.io.assemble")  # the package exports a function of that name

    def broken(*args, **kwargs):
        raise TypeError("a bug in make_building")

    monkeypatch.setattr(assemble, "make_building", broken)
    with pytest.raises(TypeError, match="a bug in make_building"):
        load_building(scene)


def test_a_bug_in_the_gltf_resolver_is_not_called_a_bad_file(tmp_path, monkeypatch):
    import json

    import raytrack.io.meshes as meshes
    from raytrack.io.safepath import referenced_path

    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1]], dtype=np.float32).tobytes()
    (tmp_path / "tri.bin").write_bytes(tri)
    (tmp_path / "tri.gltf").write_text(json.dumps({
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
        "bufferViews": [{"buffer": 0, "byteLength": len(tri)}], "buffers": [{"byteLength": len(tri), "uri": "tri.bin"}],
    }))
    from raytrack.io import read_raw

    assert read_raw(tmp_path / "tri.gltf").faces.shape == (1, 3)
    monkeypatch.setattr(meshes, "read_referenced", referenced_path)  # wrong signature: a TypeError in raytrack
    with pytest.raises(TypeError, match="unexpected keyword argument 'access'"):
        read_raw(tmp_path / "tri.gltf")


def test_a_bug_in_check_mesh_is_not_called_a_bad_file(tmp_path, monkeypatch):
    import raytrack.io.check as check

    path = tmp_path / "wall.ply"
    _quad_ply(path)
    assert check.check_mesh(path) is not None
    from raytrack.io.safepath import referenced_path

    monkeypatch.setattr(check, "_Source", referenced_path)  # wrong signature: a TypeError in check.py itself
    with pytest.raises(TypeError, match=r"referenced_path\(\) got"):
        check.check_mesh(path)


def test_trimesh_failures_stay_map_errors(tmp_path):
    from raytrack.io.check import check_mesh

    path = tmp_path / "bad.glb"
    path.write_bytes(b"glTF\x01\x00\x00\x00" + bytes(12))  # glTF 1: trimesh raises NotImplementedError
    with pytest.raises(MapError, match=r"bad.glb: not a readable GLB file \(NotImplementedError") as loading:
        load_building(path)
    with pytest.raises(MapError) as checking:
        check_mesh(path)
    assert str(checking.value) == str(loading.value), "maps check reads with the loader's reader"


def test_a_mesh_in_millimetres_is_named_with_its_likely_unit(tmp_path):
    import trimesh

    from raytrack.errors import RaytrackWarning
    from raytrack.io import load_building

    box = trimesh.creation.box(extents=(20_000.0, 12_000.0, 3_000.0))  # a 20 × 12 m room, in mm
    (tmp_path / "mm").mkdir()
    (tmp_path / "m").mkdir()
    path = tmp_path / "mm" / "room.stl"
    box.export(path)
    for folder in ("mm", "m"):
        (tmp_path / folder / "room.toml").write_text('default_material = "concrete"\n')
    with pytest.warns(RaytrackWarning, match=r"if it is in millimetres, it is 20 m across"):
        load_building(path)
    metres = tmp_path / "m" / "room.stl"
    trimesh.creation.box(extents=(20.0, 12.0, 3.0)).export(metres)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RaytrackWarning)
        load_building(metres)
