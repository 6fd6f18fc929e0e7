"""Mesh checks and repair (raytrack.geometry.check, raytrack.io.check)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from raytrack.errors import InputError, MapError, RaytrackWarning
from raytrack.geometry.building import make_building
from raytrack.geometry.check import CheckReport
from raytrack.io.check import check_mesh, repair
from raytrack.materials import itu_material

CONCRETE = itu_material("concrete", 0.2)


def box(lo=(0, 0, 0), hi=(4, 0.3, 3)) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    b = trimesh.creation.box(extents=hi - lo)
    b.apply_translation((lo + hi) / 2)
    return trimesh.Trimesh(b.vertices, b.faces, process=False)


def glb(path: Path, parts: dict, materials: dict | None = None) -> Path:
    """Write ``{name: trimesh}`` as a GLB, one node per part, optional glTF material names."""
    scene = trimesh.Scene()
    for name, mesh in parts.items():
        mesh = mesh.copy()
        if materials and name in materials:
            mesh.visual = trimesh.visual.TextureVisuals(
                material=trimesh.visual.material.PBRMaterial(name=materials[name]))
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    path.write_bytes(scene.export(file_type="glb"))
    return path


def issue(report: CheckReport, code: str):
    found = [i for i in report.issues if i.code == code]
    assert found, f"expected a {code!r} issue, got {[i.code for i in report.issues]}"
    return found[0]


def test_clean_meshes_have_no_issues(tmp_path):
    solid = check_mesh(box())
    assert solid.ok and solid.issues == (), solid.lines()
    # touching solid boxes (a partition against an outer wall) are no double wall
    path = glb(tmp_path / "two.glb", {"outer_wall": box((0, 0, 0), (6, 0.2, 3)),
                                      "partition": box((2, 0.2, 0), (2.1, 4, 3))},
               {"outer_wall": "concrete", "partition": "plasterboard"})
    report = check_mesh(path)
    assert report.ok and report.issues == (), report.lines()
    assert set(report.parts) == {"outer_wall", "partition"} and report.faces == 24
    json.dumps(report.to_dict())


def test_empty_and_nan():
    empty = check_mesh(trimesh.Trimesh(np.zeros((3, 3)), np.zeros((0, 3), dtype=int), process=False))
    assert not empty.ok and issue(empty, "empty-mesh").severity == "error"
    m = box()
    v = m.vertices.copy()
    v[5] = np.nan
    r = check_mesh(trimesh.Trimesh(v, m.faces, process=False, validate=False))
    nan = issue(r, "nan-vertex")
    assert not r.ok and nan.severity == "error" and nan.vertex == 5 and nan.count == 1


def test_invalid_face_index():
    m = box()
    faces = np.vstack([m.faces, [[0, 1, 99]]])
    r = check_mesh(trimesh.Trimesh(m.vertices, faces, process=False, validate=False))
    bad = issue(r, "invalid-face")
    assert not r.ok and bad.face == 12


def test_degenerate_and_duplicate_faces_located():
    m = box()
    v = np.vstack([m.vertices, [[2.0, 0.0, 0.0]]])  # on the edge (0,0,0)-(4,0,0): collinear
    corner = [int(np.flatnonzero(np.all(m.vertices == p, axis=1))[0]) for p in ([0, 0, 0], [4, 0, 0])]
    faces = np.vstack([m.faces, [[corner[0], 8, corner[1]]], m.faces[7:8]])
    r = check_mesh(trimesh.Trimesh(v, faces, process=False, validate=False))
    deg, dup = issue(r, "degenerate-face"), issue(r, "duplicate-face")
    assert r.ok, "degenerate and duplicate faces are warnings"
    assert (deg.face, deg.count, dup.face, dup.count) == (12, 1, 13, 1)
    np.testing.assert_allclose(deg.point_m, [2.0, 0.0, 0.0], atol=1e-12)
    assert deg.severity == dup.severity == "warning"


def test_inconsistent_normals_located():
    m = box()
    faces = m.faces.copy()
    faces[4] = faces[4][::-1]
    r = check_mesh(trimesh.Trimesh(m.vertices, faces, process=False))
    bad = issue(r, "inconsistent-normals")
    assert bad.part == "mesh" and bad.count == 3, bad  # a flipped triangle disagrees across its 3 edges
    corners = m.vertices[faces[4]]
    assert min(np.linalg.norm(corners - bad.point_m, axis=1)) < 2.6, "located on the flipped face"
    tri = m.vertices[faces[4]]
    # the point is the midpoint of one of the flipped face's edges
    mids = (tri + np.roll(tri, -1, axis=0)) / 2
    assert np.min(np.linalg.norm(mids - bad.point_m, axis=1)) < 1e-9


def test_two_faced_wall():
    quad = trimesh.Trimesh([[0, 0, 0], [4, 0, 0], [4, 0, 3], [0, 0, 3]], [[0, 1, 2], [0, 2, 3]], process=False)
    back = trimesh.Trimesh(quad.vertices + [0, 0.0004, 0], quad.faces[:, ::-1], process=False)  # 0.4 mm behind
    r = check_mesh(trimesh.Scene({"front": quad, "back": back}))
    w = issue(r, "two-faced-wall")
    assert w.severity == "warning" and w.count >= 2 and w.part in ("front", "back")
    apart = trimesh.Trimesh(quad.vertices + [0, 0.05, 0], quad.faces[:, ::-1], process=False)  # 5 cm: a real slab
    assert "two-faced-wall" not in check_mesh(trimesh.Scene({"front": quad, "back": apart})).codes()
    # a solid cabinet standing on a thin floor: its bottom is met only from inside the cabinet
    floor = trimesh.Trimesh([[-5, -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    assert check_mesh(trimesh.Scene({"floor": floor, "cabinet": box((0, 0, 0), (1, 0.5, 2))})).issues == ()
    # the same floor under an open (thin) crate bottom is a double sheet
    crate = trimesh.Trimesh([[0, 0, 0], [0, 1, 0], [1, 1, 0], [1, 0, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    assert issue(check_mesh(trimesh.Scene({"floor": floor, "crate": crate})), "two-faced-wall").count == 2


def test_gap_boundary_edges_and_cracks():
    m = box()
    open_box = trimesh.Trimesh(m.vertices, np.delete(m.faces, 3, axis=0), process=False)
    r = check_mesh(open_box)
    json.dumps(r.to_dict())
    assert any("gap" in line for line in r.lines())
    gap = issue(r, "gap")
    assert gap.count == 3 and gap.face is not None
    missing = m.vertices[m.faces[3]]
    mids = (missing + np.roll(missing, -1, axis=0)) / 2
    assert np.min(np.linalg.norm(mids - gap.point_m, axis=1)) < 1e-9, "at an edge of the missing triangle"
    # two panels 0.5 mm apart along a seam: a crack
    a = trimesh.Trimesh([[0, 0, 0], [2, 0, 0], [2, 0, 3], [0, 0, 3]], [[0, 1, 2], [0, 2, 3]], process=False)
    b = trimesh.Trimesh(a.vertices + [2.0005, 0, 0], a.faces, process=False)
    crack = issue(check_mesh(trimesh.Scene({"a": a, "b": b})), "gap")
    assert crack.count == 2 and "0.5 mm" in crack.message and abs(crack.point_m[0] - 2.0) < 1e-3
    flush = trimesh.Trimesh(a.vertices + [2.0, 0, 0], a.faces, process=False)
    assert check_mesh(trimesh.Scene({"a": a, "b": flush})).issues == ()


def test_frequency_range_of_a_building():
    brick = itu_material("brick")  # 1–40 GHz
    m = box()
    b = make_building(m.vertices, m.faces, np.zeros(12, int), ["wall"], [brick], name="b", frequency_hz=60e9)
    r = check_mesh(b)
    f = issue(r, "frequency-range")
    assert not r.ok and f.part == "wall" and "brick" in f.message


def test_material_problems_of_a_file(tmp_path):
    pytest.importorskip("raytrack.io")
    plain = glb(tmp_path / "plain.glb", {"wall": box()})
    assert issue(check_mesh(plain), "no-material").part == "wall"
    named = glb(tmp_path / "named.glb", {"wall": box()}, {"wall": "brick"})
    assert check_mesh(named).ok
    (tmp_path / "named.toml").write_text('frequency_hz = 60e9\n')
    f = issue(check_mesh(named), "frequency-range")
    assert f.part == "wall"
    (tmp_path / "named.toml").write_text('[materials]\n"wall" = "unobtainium"\n')
    assert issue(check_mesh(named), "unknown-material").severity == "error"


def test_repair_fixes_each_defect(tmp_path):
    m = box()
    v = np.vstack([m.vertices, [[2.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]])
    faces = m.faces.copy()
    faces[4] = faces[4][::-1]
    corner = [int(np.flatnonzero(np.all(m.vertices == p, axis=1))[0]) for p in ([0, 0, 0], [4, 0, 0])]
    faces = np.vstack([faces, [[corner[0], 8, corner[1]]], m.faces[7:8], [[0, 1, 9]]])
    shell = box((10, 0, 0), (15, 4, 3))
    shell.invert()
    sf = shell.faces.copy()
    sf[2] = sf[2][::-1]
    src = glb(tmp_path / "broken.glb", {"wall": trimesh.Trimesh(v, faces, process=False),
                                        "room": trimesh.Trimesh(shell.vertices, sf, process=False)},
              {"wall": "concrete", "room": "plasterboard"})
    before = check_mesh(src)
    assert {"nan-vertex", "degenerate-face", "duplicate-face", "inconsistent-normals"} <= before.codes()
    assert not before.ok
    out = tmp_path / "fixed" / "repaired.glb"
    after = repair(src, out)
    assert out.is_file() and after.ok and after.issues == (), after.lines()
    done = " | ".join(after.repairs)
    assert "removed 1 faces with invalid indices or NaN" in done and "1 faces degenerate" in done, done
    assert "1 faces duplicate" in done and "flipped the winding of 2 faces" in done, done
    assert "wound inward outward: 'room' (12 faces)" in done, done
    assert set(after.parts) == {"wall", "room"} and after.faces == 24
    assert not list(out.parent.glob("*.tmp")), "no temporary file left behind"
    # the repaired wall is a solid box again; the closed room shell is turned outward, as the loader would
    scene = trimesh.load_scene(out, process=False)
    assert scene.geometry["wall"].visual.material.name == "concrete"
    wall, room = scene.geometry["wall"], scene.geometry["room"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RaytrackWarning)
        b = make_building(wall.vertices, wall.faces, np.zeros(len(wall.faces), int), ["wall"], [CONCRETE], name="w")
    assert b.wall_model == "solid" and len(b.surfaces) == 6
    assert room.volume > 0, f"a closed shell is wound outward, volume {room.volume:.3g}"


def test_check_and_loader_name_obj_parts_alike(tmp_path):
    """maps check reads with the loader's reader: a part has one name in both (not 'broken.obj')."""
    from raytrack.io import load_building

    path = tmp_path / "broken.obj"  # no o/g statement: one part named after the file stem
    path.write_text("v 0 0 0\nv 4 0 0\nv 4 0 3\nv 0 0 3\nv 2 0 0\nf 1 2 3\nf 1 3 4\nf 1 5 2\n")  # last: zero area
    report = check_mesh(path)
    assert report.parts == ("broken",), report.parts
    assert issue(report, "degenerate-face").part == issue(report, "no-material").part == "broken"
    with pytest.raises(MapError, match=r"part 'broken' in \S*broken\.obj has no radio material"):
        load_building(path)
    # one group under two materials, and a crate wound inward: the check and the load warning agree
    crate = box((1, 1, 0), (2, 2, 1))
    crate.invert()
    lines = [f"v {x:g} {y:g} {z:g}" for x, y, z in crate.vertices] + ["v 0 5 0", "v 4 5 0", "v 4 5 3", "v 0 5 3"]
    lines += ["g crate", "usemtl concrete"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in crate.faces]
    lines += ["g wall", "usemtl concrete", "f 9 10 11", "usemtl glass", "f 9 11 12"]
    odd = tmp_path / "odd.obj"
    odd.write_text("\n".join(lines) + "\n")
    report = check_mesh(odd)
    with pytest.warns(RaytrackWarning, match=r"odd\.obj: part 'crate' is a closed body wound inward") as caught:
        b = load_building(odd)
    assert report.parts == b.part_names == ("crate", "wall:concrete", "wall:glass"), (report.parts, b.part_names)
    assert issue(report, "wound-inward").part == "crate" and report.ok, report.lines()
    assert sum("wound inward" in str(w.message) for w in caught) == 1


def test_repair_writes_glb_only(tmp_path):
    with pytest.raises(InputError, match=".glb"):
        repair(box(), tmp_path / "x.obj")


def test_bundled_office_is_clean():
    from raytrack.catalog import list_maps

    if "office" not in list_maps():
        pytest.skip("bundled office map not built yet")
    r = check_mesh("office")
    assert r.ok and not [i for i in r.issues if i.severity == "error"], r.lines()
