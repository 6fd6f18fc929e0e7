"""A closed part wound inward is the solid it is when wound outward: loaded, traced and checked alike."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from raytrack.cli import main
from raytrack.errors import GeometryError, RaytrackWarning
from raytrack.io import load_building
from raytrack.io.check import check_mesh
from raytrack.materials import itu_material
from raytrack.tracing.tracer import trace
from tests.scenes import box_quads, quads_building

CONCRETE = itu_material("concrete", 0.2)
ROOM = box_quads((0, 0, 0), (10, 8, 3))  # six open sheets, one part each: thin
PILLAR_LO, PILLAR_HI = (4, 3, 0.5), (5, 4, 2.5)
TX, RX = np.array([2.0, 3.5, 1.5]), np.array([[8.0, 3.6, 1.4], [7.0, 6.5, 1.2]])  # the first RX behind the pillar


def pillar_quads(inward: bool) -> list[np.ndarray]:
    return box_quads(PILLAR_LO, PILLAR_HI, inward=inward)


def in_code(inward: bool):
    return quads_building(ROOM + pillar_quads(inward), [CONCRETE] * 7, wall_model="auto",
                          parts=[0, 1, 2, 3, 4, 5] + [6] * 6, names=[f"wall_{i}" for i in range(6)] + ["pillar"])


def glb(path, inward: bool):
    """The room and the pillar as a GLB, one node per part, materials named in the file."""
    scene = trimesh.Scene()
    quads = ROOM + pillar_quads(inward)
    for name, group in [(f"wall_{i}", [q]) for i, q in enumerate(ROOM)] + [("pillar", quads[6:])]:
        v = np.vstack(group)
        f = np.vstack([[[4 * k, 4 * k + 1, 4 * k + 2], [4 * k, 4 * k + 2, 4 * k + 3]] for k in range(len(group))])
        mesh = trimesh.Trimesh(v, f, process=False)
        mesh.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(name="concrete"))
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    path.write_bytes(scene.export(file_type="glb"))
    return path


def assert_same_building(a, b):
    assert a.wall_model == b.wall_model == "mixed", (a.wall_model, b.wall_model)
    sa, sb = a.surfaces, b.surfaces
    assert len(sa) == len(sb) == 12, (len(sa), len(sb))
    np.testing.assert_array_equal(sa.two_sided, sb.two_sided)
    np.testing.assert_array_equal(sa.wall_index, sb.wall_index)
    np.testing.assert_allclose(sa.normal, sb.normal, atol=1e-12)
    np.testing.assert_allclose(sa.offset_m, sb.offset_m, atol=1e-12)
    np.testing.assert_allclose(sa.thickness_m, sb.thickness_m, atol=1e-9)
    np.testing.assert_allclose(sa.area_m2, sb.area_m2, rtol=1e-12)


def assert_same_paths(a, b):
    pa, pb = trace(a, TX, RX), trace(b, TX, RX)
    assert len(pa.length_m) == len(pb.length_m) > 0, (len(pa.length_m), len(pb.length_m))
    np.testing.assert_array_equal(pa.interaction, pb.interaction)
    np.testing.assert_array_equal(pa.surface, pb.surface)
    np.testing.assert_allclose(pa.length_m, pb.length_m, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pa.gain, pb.gain, rtol=1e-12, atol=0)
    through = (pa.rx_index == 0) & (pa.order == 0)
    assert pa.num_transmissions[through].tolist() == [1], "the direct path to RX 0 crosses the pillar once"


def test_inward_cube_in_code_is_the_outward_solid():
    with warnings.catch_warnings():
        warnings.simplefilter("error", RaytrackWarning)
        outward = in_code(inward=False)
    with pytest.warns(RaytrackWarning, match=r"part 'pillar' is a closed body wound inward.*repaired, its 12 faces"):
        inward = in_code(inward=True)
    assert_same_building(inward, outward)
    assert not inward.surfaces.two_sided[inward.surfaces.part_index == 6].any(), "the pillar is solid"
    assert_same_paths(inward, outward)
    for b in (inward, outward):  # a transmitter inside the pillar is refused either way
        with pytest.raises(GeometryError, match="inside a wall or solid"):
            trace(b, [4.5, 3.5, 1.5], RX)


def test_loaded_inward_cube_is_repaired_with_a_warning_naming_file_and_part(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RaytrackWarning)
        outward = load_building(glb(tmp_path / "outward.glb", inward=False))
    with pytest.warns(RaytrackWarning, match=r"inward\.glb: part 'pillar' is a closed body wound inward.*repaired"):
        inward = load_building(glb(tmp_path / "inward.glb", inward=True))
    assert_same_building(inward, outward)
    assert_same_paths(inward, outward)


def test_maps_check_reports_the_inward_part(tmp_path, capsys):
    path = glb(tmp_path / "inward.glb", inward=True)
    report = check_mesh(path)
    found = [i for i in report.issues if i.code == "wound-inward"]
    assert report.ok and len(found) == 1, report.lines()
    assert found[0].part == "pillar" and found[0].count == 12 and found[0].severity == "warning", found[0]
    assert "wound inward" in found[0].message and "repaired" in found[0].message, found[0].message
    np.testing.assert_allclose(found[0].point_m, [4.5, 3.5, 1.5], atol=1e-9)
    assert main(["maps", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "warning: wound-inward" in out and "part 'pillar'" in out, out
    assert "wound-inward" not in check_mesh(glb(tmp_path / "outward.glb", inward=False)).codes()


def test_thin_model_leaves_the_winding_alone(tmp_path):
    path = glb(tmp_path / "shell.glb", inward=True)
    (tmp_path / "shell.toml").write_text('wall_model = "thin"\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error", RaytrackWarning)  # nothing repaired, nothing to say
        b = load_building(path)
    assert b.wall_model == "thin" and b.surfaces.two_sided.all()
    assert "wound-inward" not in check_mesh(path).codes()


def test_maps_check_reads_the_mesh_with_the_wall_model_asked_for(tmp_path, capsys):
    """`maps check --wall-model thin` checks the file as `trace --wall-model thin` would load it."""
    path = glb(tmp_path / "inward.glb", inward=True)
    assert "wound-inward" in check_mesh(path).codes()
    assert "wound-inward" not in check_mesh(path, wall_model="thin").codes()
    assert main(["maps", "check", str(path), "--wall-model", "thin"]) == 0
    assert "wound-inward" not in capsys.readouterr().out

