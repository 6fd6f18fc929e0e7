"""Random and mutated input to every reader: each failure is a raytrack error, one line, naming the file.

Readers: the mesh files (GLB, glTF, OBJ, PLY, STL; loaded and through ``maps check``), a
Mitsuba scene and the meshes it names, the TOML sidecar, and the anchors and measurements CSV
files of ``raytrack track``. Any other exception (a traceback from deep inside trimesh, tomllib
or csv), or a message that does not name the file, fails the test and hypothesis shrinks it to
a small input.

Bounded for CI: derandomized (the same examples every run) and a few dozen examples per
test, so the file runs in a few seconds. To search longer, raise ``FUZZ_EXAMPLES`` (400
runs in about a minute) and set ``FUZZ_RANDOM=1`` for fresh examples each run.
"""

from __future__ import annotations

import json
import os
import warnings
from xml.sax.saxutils import quoteattr

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from raytrack.catalog import maps_dir
from raytrack.errors import InputError, RaytrackError, RaytrackWarning
from raytrack.geometry.building import Building
from raytrack.geometry.check import CheckReport
from raytrack.io import load_building, read_sidecar
from raytrack.io.check import check_mesh
from raytrack.tracking.csvio import CsvWarning, read_anchors, read_measurements

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "30"))


def fuzz(examples: int = EXAMPLES):
    return settings(max_examples=examples, deadline=None, derandomize="FUZZ_RANDOM" not in os.environ, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                           HealthCheck.data_too_large])


def outcome(read, path, errors=(RaytrackError,)):
    """``read(path)``, or the raytrack error it raised (checked to be one line naming the file)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RaytrackWarning)
        warnings.simplefilter("ignore", CsvWarning)
        try:
            return read(path)
        except errors as exc:
            text = str(exc)
            assert path.name in text, f"{type(exc).__name__} does not name {path.name}: {text[:300]}"
            assert "\n" not in text, f"not one line: {text[:300]}"
            assert len(text) < 1000, f"{len(text)} characters: {text[:300]}"
            return exc


# Edits of a byte string: (where, how many bytes to delete, what to insert there).
TOKENS = [b"nan", b"inf", b"-1", b"0", b"1e999", b"9" * 400, b"\xff\xfe", b"\x00", b'"', b"\r", b"\n", b",",
          b"}", b"]", b"null", b"-", b"../../../../etc/passwd", b"/dev/zero", b"<", b">", b"&amp;", b"&x;"]
edits = st.lists(st.tuples(st.integers(0, 2**31), st.integers(0, 48),
                           st.one_of(st.binary(max_size=12), st.sampled_from(TOKENS))), min_size=1, max_size=6)


def edit(data: bytes, changes) -> bytes:
    for where, cut, insert in changes:
        at = where % (len(data) + 1)
        data = data[:at] + insert + data[at + cut:]
    return data


# --- mesh files ------------------------------------------------------------------------------------------------------

def _mesh_seeds() -> dict[str, list[bytes]]:
    box = trimesh.creation.box((1, 2, 3))
    gltf = box.export(file_type="gltf", embed_buffers=True)["model.gltf"]
    return {
        ".glb": [(maps_dir() / "office.glb").read_bytes(), box.export(file_type="glb")],
        ".gltf": [gltf if isinstance(gltf, bytes) else gltf.encode()],
        ".ply": [(maps_dir() / "meshes" / "floor.ply").read_bytes(), box.export(file_type="ply", encoding="ascii")],
        ".stl": [box.export(file_type="stl"), box.export(file_type="stl_ascii").encode()],
        ".obj": [(maps_dir() / "lcorridor.obj").read_bytes()],
    }


SEEDS = _mesh_seeds()
MESH_SUFFIXES = sorted(SEEDS)


@fuzz()
@given(data=st.binary(max_size=2048), suffix=st.sampled_from([*MESH_SUFFIXES, ".xml"]))
def test_random_bytes(tmp_path, data, suffix):
    path = tmp_path / f"random{suffix}"
    path.write_bytes(data)
    assert isinstance(outcome(load_building, path), (Building, RaytrackError))


@fuzz()
@given(header=st.sampled_from([b"ply\nformat binary_little_endian 1.0\n", b"ply\nformat ascii 1.0\n",
                               b"glTF\x02\x00\x00\x00", b"solid x\n", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf ",
                               b'{"asset": {"version": "2.0"}, ', b"<scene version=\"2.1.0\">"]),
       tail=st.binary(max_size=512))
def test_plausible_headers_with_garbage(tmp_path, header, tail):
    suffix = {b"p": ".ply", b"g": ".glb", b"s": ".stl", b"v": ".obj", b"{": ".gltf", b"<": ".xml"}[header[:1]]
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(header + tail)
    assert isinstance(outcome(load_building, path), (Building, RaytrackError))


@fuzz(2 * EXAMPLES)
@given(suffix=st.sampled_from(MESH_SUFFIXES), which=st.integers(0, 1), changes=edits)
def test_mutated_valid_meshes(tmp_path, suffix, which, changes):
    seeds = SEEDS[suffix]
    path = tmp_path / f"mutated{suffix}"
    path.write_bytes(edit(seeds[which % len(seeds)], changes))
    if suffix == ".obj":  # give its parts a material, so more files get past the reader into assembly
        path.with_suffix(".toml").write_text('default_material = "concrete"\n')
    assert isinstance(outcome(load_building, path), (Building, RaytrackError))


@fuzz()
@given(suffix=st.sampled_from(MESH_SUFFIXES), which=st.integers(0, 1), changes=edits)
def test_maps_check_of_mutated_meshes(tmp_path, suffix, which, changes):
    """``maps check`` reads with the loader's readers: a broken file is a raytrack error there too."""
    seeds = SEEDS[suffix]
    path = tmp_path / f"checked{suffix}"
    path.write_bytes(edit(seeds[which % len(seeds)], changes))
    assert isinstance(outcome(check_mesh, path), (CheckReport, RaytrackError))


JSON_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-2**64, 2**64), st.floats(), st.text(max_size=6),
                        st.sampled_from(["../x.bin", "/etc/passwd", "data:application/octet-stream;base64,AAAA",
                                         "VEC3", "SCALAR"]),
                        st.lists(st.integers(-2, 5), max_size=4), st.just({}), st.just({"a": 1}))


def _json_paths(tree, prefix=()):
    yield prefix
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, list) else ()
    for key, value in items:
        yield from _json_paths(value, (*prefix, key))


@fuzz(2 * EXAMPLES)
@given(changes=st.lists(st.tuples(st.integers(0, 10**6), JSON_VALUES, st.booleans()), min_size=1, max_size=3))
def test_gltf_json_of_the_wrong_shape(tmp_path, changes):
    """A glTF whose JSON has a number where a list belongs: trimesh fails deep inside; raytrack says so."""
    tree = json.loads(SEEDS[".gltf"][0])
    for where, value, delete in changes:
        paths = list(_json_paths(tree))[1:]
        path = paths[where % len(paths)]
        parent = tree
        for key in path[:-1]:
            parent = parent[key]
        if delete and isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent[path[-1]] = value
    path = tmp_path / "shaped.gltf"
    path.write_text(json.dumps(tree))
    assert isinstance(outcome(load_building, path), (Building, RaytrackError))


# --- Mitsuba scenes --------------------------------------------------------------------------------------------------

XML = """<scene version="2.1.0">
  <default name="w" value="meshes/wall.ply"/>
  <bsdf type="itu-radio-material" id="mat-itu_concrete">
    <string name="type" value="concrete"/>
    <float name="thickness" value="0.2"/>
  </bsdf>
  <bsdf type="twosided" id="mat-custom"><bsdf type="radio-material">
    <float name="relative_permittivity" value="3.0"/><float name="conductivity" value="0.1"/>
  </bsdf></bsdf>
  <shape type="ply" id="mesh-wall">
    <string name="filename" value="$w"/>
    <transform name="to_world"><rotate x="0" y="0" z="1" angle="30"/><translate x="1" y="2" z="0"/></transform>
    <ref id="mat-itu_concrete" name="bsdf"/>
  </shape>
  <shape type="obj" id="mesh-floor">
    <string name="filename" value="meshes/floor.obj"/>
    <transform name="to_world"><matrix value="1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"/></transform>
    <ref id="mat-custom"/>
  </shape>
</scene>
"""
FLOOR_OBJ = b"v 0 0 0\nv 4 0 0\nv 4 4 0\nv 0 4 0\nf 1 2 3 4\n"


@pytest.fixture
def scene(tmp_path):
    (tmp_path / "meshes").mkdir()
    q = np.array([[0, 0, 0], [4, 0, 0], [4, 0, 3], [0, 0, 3]], dtype=np.float64)
    (tmp_path / "meshes" / "wall.ply").write_bytes(
        trimesh.Trimesh(q, [[0, 1, 2], [0, 2, 3]], process=False).export(file_type="ply"))
    (tmp_path / "meshes" / "floor.obj").write_bytes(FLOOR_OBJ)
    path = tmp_path / "scene.xml"
    path.write_text(XML)
    return path


def test_the_fuzzed_scene_loads(scene):
    assert load_building(scene).part_names == ("wall", "floor")


@fuzz(2 * EXAMPLES)
@given(changes=edits)
def test_mutated_scene_xml(scene, changes):
    scene.write_bytes(edit(XML.encode(), changes))
    assert isinstance(outcome(load_building, scene), (Building, RaytrackError))


ATTRIBUTE = st.one_of(st.text(max_size=10), st.sampled_from(
    ["../meshes/wall.ply", "/etc/passwd", "meshes", "meshes/", "$w", "$nothing", "nan", "inf", "1e999", "-0",
     "0 0 0", "1,2,3", "ply", "obj", "serialized", "itu-radio-material", "radio-material", "mat-itu_glass"]))


@fuzz(2 * EXAMPLES)
@given(values=st.lists(st.tuples(st.integers(0, 10**6), ATTRIBUTE), min_size=1, max_size=3))
def test_random_scene_attribute_values(scene, values):
    import re

    text = XML
    for which, value in values:
        spans = [m.span(1) for m in re.finditer(r'="([^"]*)"', text)]
        a, b = spans[which % len(spans)]
        text = text[:a - 1] + quoteattr(value) + text[b + 1:]
    scene.write_text(text)
    assert isinstance(outcome(load_building, scene), (Building, RaytrackError))


@fuzz()
@given(mesh=st.sampled_from(["wall.ply", "floor.obj"]), changes=edits)
def test_mutated_meshes_named_by_a_scene(scene, mesh, changes):
    target = scene.parent / "meshes" / mesh
    target.write_bytes(edit(target.read_bytes(), changes))
    assert isinstance(outcome(load_building, scene), (Building, RaytrackError))


# --- sidecars --------------------------------------------------------------------------------------------------------

SIDECAR_NUMBERS = {"@FREQ": "6.5e9", "@HEIGHT": "1.2", "@THICK": "0.1", "@EPS": "2.0", "@SIGMA": "0.01",
                   "@Z": "2.5", "@X": "5", "@SPEED": "1.2"}
SIDECAR_TEMPLATE = """name = "office"
frequency_hz = @FREQ
wall_model = "auto"
default_material = "concrete"
tracking_height_m = @HEIGHT
default_trajectory = "tour"
[materials]
"partition*" = { itu = "plasterboard", thickness_m = @THICK }
"door*" = { name = "door_wood", relative_permittivity = @EPS, conductivity_s_m = @SIGMA, thickness_m = 0.04 }
[[anchors]]
id = "A1"
position_m = [1.0, 1.0, @Z]
[trajectories.tour]
waypoints_m = [[1, 1], [@X, 1]]
speed_m_s = @SPEED
loop = true
"""


def sidecar_text(**numbers: str) -> bytes:
    text = SIDECAR_TEMPLATE
    for marker, default in SIDECAR_NUMBERS.items():
        text = text.replace(marker, numbers.get(marker[1:], default))
    return text.encode()


SIDECAR = sidecar_text()


def test_the_fuzzed_sidecar_reads(tmp_path):
    path = tmp_path / "plan.toml"
    path.write_bytes(SIDECAR)
    assert read_sidecar(path).name == "office"


@fuzz(2 * EXAMPLES)
@given(changes=edits)
def test_mutated_sidecar(tmp_path, changes):
    path = tmp_path / "plan.toml"
    path.write_bytes(edit(SIDECAR, changes))
    outcome(read_sidecar, path)


@fuzz()
@given(number=st.one_of(st.integers().map(str), st.floats().map(repr),
                        st.sampled_from(["9" * 400, "-" + "9" * 400, "9" * 5000, "0x" + "f" * 400, "1e999", "-inf",
                                         "nan", "1_000", "0o777", "0b1", "true", '"1"', "[1]"])),
       key=st.sampled_from([m[1:] for m in SIDECAR_NUMBERS]))
def test_any_number_in_any_numeric_key(tmp_path, number, key):
    path = tmp_path / "plan.toml"
    path.write_bytes(sidecar_text(**{key: number}))
    outcome(read_sidecar, path)


# --- CSV files -------------------------------------------------------------------------------------------------------

ANCHORS = b"anchor_id,x_m,y_m,z_m\nA1,0,0,2.5\nA2,5,0,2.5\nA3,0,5,\n"
MEAS = (b"time_s,anchor_id,toa_s,rss_dbm\n0.0,A1,1e-8,-60\n0.0,A2,2e-8,-62\n0.1,A1,1.1e-8,\n"
        b"0.1,A3,nan,-70\n0.2,A2,-1,-61\n")
CSV_TOKENS = st.sampled_from([b"\xff", b"\xe9", b"\x00", b'"', b"\r", b"\r\n", b",", b"inf", b"-inf", b"nan",
                              b"9" * 400, b"A9", b"", b"x" * 140_000, b"\xef\xbb\xbf"])
csv_edits = st.lists(st.tuples(st.integers(0, 2**31), st.integers(0, 12), st.one_of(st.binary(max_size=6), CSV_TOKENS)),
                     min_size=1, max_size=5)


@fuzz(2 * EXAMPLES)
@given(changes=csv_edits)
def test_mutated_anchors_csv(tmp_path, changes):
    path = tmp_path / "anchors.csv"
    path.write_bytes(edit(ANCHORS, changes))
    outcome(lambda p: read_anchors(p, default_z_m=1.0), path, errors=(InputError,))


@fuzz(2 * EXAMPLES)
@given(changes=csv_edits)
def test_mutated_measurements_csv(tmp_path, changes):
    path = tmp_path / "meas.csv"
    path.write_bytes(edit(MEAS, changes))
    outcome(lambda p: read_measurements(p, ("A1", "A2", "A3")), path, errors=(InputError,))
