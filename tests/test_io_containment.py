"""A scene file reads only its own folder, only regular files, only up to the size limit.

The attacks of the issue: a Mitsuba ``filename`` of ``../../../../etc/passwd``, an absolute
path, a sibling folder, a symlink leading out, ``/dev/zero``, a FIFO, a directory; the same
through a glTF buffer ``uri``. None is opened unless ``allow_outside_files=True``, and no
message quotes an outside file.
"""

from __future__ import annotations

import base64
import json
import os
import sys

import numpy as np
import pytest
import trimesh

from raytrack.errors import MapError
from raytrack.io import load_building, read_raw
from raytrack.io.safepath import MAX_FILE_BYTES, FileAccess, read_capped, referenced_path

SECRET = "SECRET-7f3a"


def _xml(filename: str, shape_type: str = "ply") -> str:
    return (f'<scene version="2.1.0"><shape type="{shape_type}" id="mesh-wall">'
            f'<string name="filename" value="{filename}"/>'
            '<bsdf type="itu-radio-material"><string name="type" value="concrete"/></bsdf></shape></scene>')


def _ply_bytes() -> bytes:
    q = np.array([[0, 0, 0], [4, 0, 0], [4, 0, 3], [0, 0, 3]], dtype=np.float64)
    return trimesh.Trimesh(q, [[0, 1, 2], [0, 2, 3]], process=False).export(file_type="ply")


@pytest.fixture
def layout(tmp_path):
    """scene/ (the scene's folder), sibling/wall.ply and a secret OBJ-looking file outside it."""
    (tmp_path / "scene").mkdir()
    (tmp_path / "sibling").mkdir()
    (tmp_path / "sibling" / "wall.ply").write_bytes(_ply_bytes())
    (tmp_path / "secret.obj").write_text(f"v 1 2 {SECRET}\nf 1 2 {SECRET}\n")
    return tmp_path


def _scene(layout, filename: str, shape_type: str = "ply"):
    path = layout / "scene" / "scene.xml"
    path.write_text(_xml(filename, shape_type))
    return path


@pytest.mark.parametrize("filename,shape_type", [
    ("../../../../../../../../etc/passwd", "ply"),
    ("../../../../../../../../etc/passwd", "obj"),
    ("/etc/passwd", "obj"),
    ("../sibling/wall.ply", "ply"),
    ("../secret.obj", "obj"),
    ("..\\secret.obj", "obj"),  # a Windows separator is a separator too
    ("/dev/zero", "ply"),
    ("sub/../../secret.obj", "obj"),
])
def test_a_file_outside_the_scene_folder_is_refused(layout, filename, shape_type):
    scene = _scene(layout, filename, shape_type)
    with pytest.raises(MapError, match=r"scene.xml: shape 'mesh-wall' references .*, which lies outside the "
                                       r"scene's folder .*allow_outside_files=True") as info:
        load_building(scene)
    assert SECRET not in str(info.value) and "root:" not in str(info.value)


def test_refusal_does_not_tell_whether_the_outside_file_exists(layout):
    a = pytest.raises(MapError, load_building, _scene(layout, "../secret.obj", "obj"))
    b = pytest.raises(MapError, load_building, _scene(layout, "../nothing-here.obj", "obj"))
    assert str(a.value).replace("secret", "X") == str(b.value).replace("nothing-here", "X")


def test_a_symlink_leading_out_is_refused(layout):
    if not hasattr(os, "symlink") or sys.platform == "win32":
        pytest.skip("symlinks")
    (layout / "scene" / "wall.ply").symlink_to(layout / "sibling" / "wall.ply")
    with pytest.raises(MapError, match="lies outside the scene's folder"):
        load_building(_scene(layout, "wall.ply"))
    assert load_building(_scene(layout, "wall.ply"), allow_outside_files=True).part_names == ("wall",)


def test_a_symlink_inside_the_folder_is_fine(layout):
    (layout / "scene" / "meshes").mkdir()
    (layout / "scene" / "meshes" / "real.ply").write_bytes(_ply_bytes())
    (layout / "scene" / "wall.ply").symlink_to(layout / "scene" / "meshes" / "real.ply")
    assert load_building(_scene(layout, "wall.ply")).part_names == ("wall",)


def test_allow_outside_files_reads_the_sibling(layout):
    b = load_building(_scene(layout, "../sibling/wall.ply"), allow_outside_files=True)
    assert b.part_names == ("wall",) and len(b.surfaces) == 1
    raw = read_raw(_scene(layout, "../sibling/wall.ply"), allow_outside_files=True)
    assert raw.part_names == ("wall",)


def test_an_allowed_outside_file_is_never_quoted(layout):
    with pytest.raises(MapError, match=r"secret.obj: line 1: bad vertex \(text not shown") as info:
        load_building(_scene(layout, "../secret.obj", "obj"), allow_outside_files=True)
    assert SECRET not in str(info.value)
    (layout / "secret.obj").write_text(f"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 {SECRET}\n")
    with pytest.raises(MapError, match=r"line 4: bad face vertex \(text not shown") as info:
        load_building(_scene(layout, "../secret.obj", "obj"), allow_outside_files=True)
    assert SECRET not in str(info.value)
    (layout / "secret.obj").write_bytes(f"ply\nformat ascii 1.0\nelement vertex {SECRET}\n".encode())
    with pytest.raises(MapError, match=r"not a readable PLY file \(\w+\)$") as info:
        load_building(_scene(layout, "../secret.obj", "ply"), allow_outside_files=True)
    assert SECRET not in str(info.value)


def test_a_file_the_user_names_is_still_quoted(tmp_path):
    path = tmp_path / "mine.obj"
    path.write_text("v 0 0 zero\n")
    with pytest.raises(MapError, match=r"mine.obj: line 1: bad vertex 'v 0 0 zero'"):
        load_building(path)


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_a_device_is_not_read_even_when_allowed(layout):
    with pytest.raises(MapError, match=r"/dev/zero: not a regular file \(a device, FIFO or socket\)"):
        load_building(_scene(layout, "/dev/zero"), allow_outside_files=True)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_is_not_opened_for_reading(layout):
    os.mkfifo(layout / "scene" / "pipe.ply")  # nobody writes to it: a blocking open would hang the test
    with pytest.raises(MapError, match=r"pipe.ply: not a regular file"):
        load_building(_scene(layout, "pipe.ply"))
    with pytest.raises(MapError, match=r"pipe.ply: not a regular file"):
        read_capped(layout / "scene" / "pipe.ply")
    with pytest.raises(MapError, match=r"pipe.ply: not a regular file"):
        load_building(layout / "scene" / "pipe.ply")


def test_a_directory_is_named_a_directory(layout):
    (layout / "scene" / "wall.ply").mkdir()
    with pytest.raises(MapError, match=r"shape 'mesh-wall': .*wall.ply is a directory, not a mesh file"):
        load_building(_scene(layout, "wall.ply"))
    with pytest.raises(MapError, match=r"scene is a directory, not a map file"):
        load_building(layout / "scene")
    with pytest.raises(MapError, match=r"wall.ply is a directory, not a map file"):
        load_building(layout / "scene" / "wall.ply")


def test_the_size_limit_is_clear_and_can_be_raised(layout):
    (layout / "scene" / "wall.ply").write_bytes(_ply_bytes())
    scene = _scene(layout, "wall.ply")
    size = (layout / "scene" / "wall.ply").stat().st_size
    with pytest.raises(MapError, match=rf"wall.ply: {size} bytes, over the {size - 1} bytes limit of a mesh file "
                                       r"\(pass a larger max_file_bytes"):
        load_building(scene, max_file_bytes=size - 1)
    with pytest.raises(MapError, match=r"scene.xml: .* over the 10 bytes limit of a scene file"):
        load_building(scene, max_file_bytes=10)
    assert load_building(scene, max_file_bytes=size + 1000).part_names == ("wall",)
    assert MAX_FILE_BYTES == 2 * 1024**3
    with pytest.raises(ValueError, match="max_file_bytes must be a positive integer"):
        FileAccess(max_file_bytes=0)


def test_the_limit_covers_every_format_and_the_sidecar(tmp_path):
    box = trimesh.creation.box((1, 2, 3))
    for suffix, data in ((".glb", box.export(file_type="glb")), (".stl", box.export(file_type="stl")),
                         (".obj", b"usemtl concrete\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n" + b"#" * 200)):
        path = tmp_path / f"m{suffix}"
        path.write_bytes(data)
        with pytest.raises(MapError, match=rf"m{suffix}: .*over the 100 bytes limit of a mesh file"):
            load_building(path, max_file_bytes=100)
    (tmp_path / "m.toml").write_text('default_material = "concrete"\n' + "#" * 200 + "\n")
    with pytest.raises(MapError, match=r"m.toml: .*over the 100 bytes limit of a sidecar"):
        load_building(tmp_path / "m.obj", max_file_bytes=100)


def _gltf_with_buffer_uri(uri: str) -> dict:
    """A one-triangle glTF whose single buffer is the file ``uri``."""
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1]], dtype=np.float32).tobytes()
    return {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "wall"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 0, 1]}],
        "bufferViews": [{"buffer": 0, "byteLength": len(positions)}],
        "buffers": [{"byteLength": len(positions), "uri": uri}],
    }, positions


def test_a_gltf_buffer_outside_the_folder_is_refused(layout):
    tree, positions = _gltf_with_buffer_uri("../sibling/tri.bin")
    (layout / "sibling" / "tri.bin").write_bytes(positions)
    path = layout / "scene" / "tri.gltf"
    path.write_text(json.dumps(tree))
    with pytest.raises(MapError, match=r"tri.gltf references '../sibling/tri.bin', which lies outside the scene's"):
        read_raw(path)
    assert read_raw(path, allow_outside_files=True).faces.shape == (1, 3)
    tree["buffers"][0]["uri"] = "tri.bin"  # beside it: fine
    (layout / "scene" / "tri.bin").write_bytes(positions)
    path.write_text(json.dumps(tree))
    assert read_raw(path).faces.shape == (1, 3)
    tree["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(positions).decode()
    path.write_text(json.dumps(tree))
    assert read_raw(path).faces.shape == (1, 3)


def test_referenced_path_rejects_unusable_names(tmp_path):
    with pytest.raises(MapError, match=r"s.xml: x references 'a\\x00b', which is not a usable file name"):
        referenced_path(tmp_path, "a\x00b", allow_outside=False, where="s.xml: x")
    assert referenced_path(tmp_path, "a/b.ply", allow_outside=False, where="") == (tmp_path / "a/b.ply").resolve()


def test_a_ply_texture_is_not_opened(tmp_path, monkeypatch):
    opened = []
    import raytrack.io.meshes as meshes

    monkeypatch.setattr(meshes, "read_referenced", lambda *a, **k: opened.append(a) or b"")
    path = tmp_path / "tex.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\ncomment TextureFile ../../../../etc/passwd\nelement vertex 3\n"
                     b"property float x\nproperty float y\nproperty float z\nproperty float s\nproperty float t\n"
                     b"element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                     b"0 0 0 0 0\n1 0 0 1 0\n0 0 1 0 1\n3 0 1 2\n")
    assert read_raw(path).faces.shape == (1, 3) and opened == []


def test_resolve_map_names_a_folder_or_special_file(tmp_path):
    import os

    from raytrack.catalog import resolve_map
    from raytrack.errors import MapError

    with pytest.raises(MapError, match="is a folder, not a map file"):
        resolve_map(tmp_path)
    fifo = tmp_path / "pipe.obj"
    os.mkfifo(fifo)
    with pytest.raises(MapError, match="not a regular file"):
        resolve_map(fifo)
    with pytest.raises(MapError, match="map file not found"):
        resolve_map(tmp_path / "missing.obj")
