"""The bundled maps: they load, are well formed, and their anchors and trajectories are in free space."""

from __future__ import annotations

import importlib.util
import json
import sys

import numpy as np
import pytest
import trimesh
from shapely.geometry import box

from raytrack.catalog import list_maps, maps_dir
from raytrack.cli import main
from raytrack.geometry.extrude import (
    Opening, layered_solid, split_t_junctions, vertical_panel, wall_strip, walls_with_openings,
)
from raytrack.io import load_building

NAMES = ("shoebox", "office", "mall", "lcorridor")
CLEARANCE_M = 0.25  # a walker's half-width: trajectories keep this far from any face
DIRECTIONS = np.array([[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 16, endpoint=False)])


@pytest.fixture(scope="module", params=NAMES)
def bundled(request):
    return load_building(request.param)


def first_hit_m(mesh: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Distance along each unit ray to the first face (inf if none)."""
    loc, ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
    out = np.full(len(origins), np.inf)
    out[ray] = np.linalg.norm(loc - origins[ray], axis=1)
    return out


def solid_parts(b):
    """The watertight parts as their own meshes."""
    out = []
    for p, name in enumerate(b.part_names):
        m = trimesh.Trimesh(b.mesh.vertices, b.mesh.faces[b.face_part == p], process=False)
        m.remove_unreferenced_vertices()
        if m.is_watertight:
            out.append((name, m))
    return out


def test_catalog_lists_every_map():
    maps = list_maps()
    assert set(NAMES) <= set(maps), f"bundled maps: {sorted(maps)}"
    assert maps["shoebox"].suffix == ".xml" and maps["office"].suffix == ".glb"
    assert maps["mall"].suffix == ".glb" and maps["lcorridor"].suffix == ".obj"


def test_map_defaults(bundled):
    b = bundled
    assert 4 <= len(b.anchors) <= 8, f"{b.name}: {len(b.anchors)} anchors"
    assert b.frequency_hz == 6.5e9 and b.tracking_height_m == pytest.approx(1.2)
    for m in b.materials:
        m.check_frequency(b.frequency_hz)  # UWB channel 5 inside every model's range
    assert b.default_trajectory in b.trajectories
    assert np.allclose(b.trajectories[b.default_trajectory].waypoints_m[:, 2], b.tracking_height_m)
    assert 10 <= len(b.mesh.faces) <= 5000, f"{b.name}: {len(b.mesh.faces)} triangles"


def test_anchors_in_free_space(bundled):
    b = bundled
    pos = b.anchor_positions_m()
    lo, hi = b.bounds_m
    assert np.all(np.abs(pos[:, 2] - 2.5) <= 0.31), f"{b.name}: anchors should hang ~2.5 m high: {pos[:, 2]}"
    for name, part in solid_parts(b):
        inside = part.contains(pos)
        assert not inside.any(), f"{b.name}: anchor {b.anchors[int(np.argmax(inside))].id} inside {name}"
    for d in DIRECTIONS:
        gap = first_hit_m(b.mesh, pos, np.tile(d, (len(pos), 1)))
        assert np.all(gap >= CLEARANCE_M), f"{b.name}: anchor {np.argmin(gap)} is {gap.min():.2f} m from a face"
    up = first_hit_m(b.mesh, pos, np.tile([0, 0, 1.0], (len(pos), 1)))
    down = first_hit_m(b.mesh, pos, np.tile([0, 0, -1.0], (len(pos), 1)))
    assert np.all(np.isfinite(up)) and np.all(np.isfinite(down)), f"{b.name}: an anchor is outside the building"
    np.testing.assert_allclose(pos[:, 2] - down, 0.0, atol=1e-9, err_msg="the face below an anchor is the floor")


def test_trajectory_crosses_no_wall_and_keeps_clear(bundled):
    b = bundled
    t = b.trajectories[b.default_trajectory]
    pts = np.vstack([t.waypoints_m, t.waypoints_m[:1]]) if t.loop else t.waypoints_m
    a, c = pts[:-1], pts[1:]
    seg = c - a
    length = np.linalg.norm(seg, axis=1)
    hit = first_hit_m(b.mesh, a, seg / length[:, None])
    assert np.all(hit > length), f"{b.name}: leg {int(np.argmin(hit - length))} of {t.name} crosses a face"
    # sample every 0.1 m and look around horizontally
    samples = np.concatenate([a[i] + np.linspace(0, 1, max(int(length[i] / 0.1), 2))[:, None] * seg[i]
                              for i in range(len(seg))])
    for d in DIRECTIONS:
        gap = first_hit_m(b.mesh, samples, np.tile(d, (len(samples), 1)))
        assert gap.min() >= CLEARANCE_M, f"{b.name}: {t.name} passes {gap.min():.2f} m from a face near " \
                                         f"{samples[np.argmin(gap)].round(2).tolist()}"
    for name, part in solid_parts(b):
        assert not part.contains(samples).any(), f"{b.name}: {t.name} goes through {name}"


def test_solid_parts_are_closed_and_outward(bundled):
    b = bundled
    s = b.surfaces
    for p, name in enumerate(b.part_names):
        m = trimesh.Trimesh(b.mesh.vertices, b.mesh.faces[b.face_part == p], process=False)
        m.remove_unreferenced_vertices()
        solid = not s.two_sided[s.part_index == p].any()
        if solid:
            assert m.is_watertight and m.is_winding_consistent and m.volume > 0, f"{b.name}: {name}"


def test_shoebox():
    b = load_building("shoebox")
    assert b.source.suffix == ".xml" and b.wall_model == "thin"
    assert len(b.surfaces) == 6, f"{len(b.surfaces)} surfaces"
    np.testing.assert_allclose(b.bounds_m, [[0, 0, 0], [10, 8, 3]], atol=1e-12)
    s = b.surfaces
    centre = np.array([5.0, 4.0, 1.5])
    inward = np.einsum("ij,ij->i", s.normal, centre - s.origin_m)
    assert np.all(inward > 0), "every plane's normal points into the room"
    np.testing.assert_allclose(s.thickness_m, 0.2)
    np.testing.assert_allclose(np.sort(s.area_m2), [24, 24, 30, 30, 80, 80], atol=1e-9)
    assert {b.materials[int(m)].name for m in s.material_index} == {"concrete"}


def _parts_with(b, prefix):
    return [n for n in b.part_names if n.startswith(prefix)]


def test_office_layout():
    b = load_building("office")
    assert b.source.suffix == ".glb" and b.wall_model == "mixed" and len(b.mesh.faces) >= 300
    for prefix in ("outer_wall_", "partition_", "glass_", "cabinet_", "floor", "ceiling"):
        assert _parts_with(b, prefix), f"no {prefix}* part in {b.part_names}"
    mat = {b.part_names[int(p)]: b.materials[int(m)].name for p, m in zip(b.face_part, b.face_material)}
    assert {mat[n] for n in _parts_with(b, "outer_wall_")} == {"concrete"}
    assert {mat[n] for n in _parts_with(b, "partition_")} == {"plasterboard"}
    assert {mat[n] for n in _parts_with(b, "glass_")} == {"glass"}
    assert {mat[n] for n in _parts_with(b, "cabinet_")} == {"metal"}
    lo, hi = b.bounds_m
    assert 18 <= hi[0] - lo[0] <= 22 and 10 <= hi[1] - lo[1] <= 14
    # rooms: the ceiling is cut by full-height walls into one piece per room (corridor + glass room joined)
    ceiling = b.part_names.index("ceiling")
    assert np.sum(b.surfaces.part_index == ceiling) >= 5
    # solid walls measure their own thickness: outer 0.25 m, partitions 0.1 m
    s = b.surfaces
    outer = np.isin(s.part_index, [b.part_names.index(n) for n in _parts_with(b, "outer_wall_")])
    assert np.isclose(s.thickness_m[outer], 0.25).sum() >= 4


def test_mall_layout():
    b = load_building("mall")
    lo, hi = b.bounds_m
    assert hi[0] - lo[0] >= 30 and hi[1] - lo[1] >= 20
    assert len(_parts_with(b, "pillar_")) >= 4 and _parts_with(b, "kiosk") and len(_parts_with(b, "glass_front_")) >= 4
    kiosk = b.part_names.index(_parts_with(b, "kiosk")[0])
    assert not b.surfaces.two_sided[b.surfaces.part_index == kiosk].any(), "the kiosk is a solid box"


def test_lcorridor_is_non_convex():
    b = load_building("lcorridor")
    assert b.source.suffix == ".obj"
    floor = b.part_names.index("floor")
    tri = b.mesh.vertices[b.mesh.faces[b.face_part == floor]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    hull = _hull_area(tri.reshape(-1, 3)[:, :2])
    assert area < 0.6 * hull, f"floor {area:.1f} m² vs convex hull {hull:.1f} m²: not L-shaped"
    # the corner blocks the line of sight between the ends of the two arms
    a, c = np.array([1.0, 1.25, 1.5]), np.array([18.75, 14.0, 1.5])
    d = c - a
    assert first_hit_m(b.mesh, a[None], (d / np.linalg.norm(d))[None])[0] < np.linalg.norm(d)


def _hull_area(xy):
    from scipy.spatial import ConvexHull
    return ConvexHull(xy).volume  # in 2D, "volume" is the area


def test_build_maps_regenerates_the_files_byte_for_byte(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("build_maps", maps_dir() / "build_maps.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "build_maps", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    written = module.build_all(tmp_path)
    assert {p.stem for p in written} == set(NAMES)
    for path in sorted(tmp_path.rglob("*")):
        if path.is_file():
            rel = path.relative_to(tmp_path)
            assert path.read_bytes() == (maps_dir() / rel).read_bytes(), f"maps/{rel} is stale: run build_maps.py"


# --------------------------------------------------------------------------- extrusion

def test_wall_with_door_and_window_is_closed_with_the_right_volume():
    t, h = 0.2, 3.0
    door = Opening(box(1, -1, 2, 1), 0.0, 2.1)
    window = Opening(box(3, -1, 4.5, 1), 0.9, 2.1)
    [(v, f)] = walls_with_openings(wall_strip((0, 0), (6, 0), t), [door, window], height_m=h)
    m = trimesh.Trimesh(v, f, process=False)
    expected = t * (6 * h - 1 * 2.1 - 1.5 * 1.2)  # slab minus the two openings
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume == pytest.approx(expected, abs=1e-9), f"volume {m.volume} vs {expected}"
    m.merge_vertices()
    long_sides = [i for i, n in enumerate(m.facets_normal) if abs(n[1]) > 0.99]
    side_faces = int(np.sum(np.abs(m.face_normals[:, 1]) > 0.99))
    assert len(long_sides) == 2, "each long side of the wall is one coplanar surface despite the openings"
    assert sum(len(m.facets[i]) for i in long_sides) == side_faces


def test_full_height_opening_splits_a_wall_into_bodies():
    bodies = walls_with_openings(wall_strip((0, 0), (6, 0), 0.1), [Opening(box(2, -1, 3, 1), 0.0, 3.0)], height_m=3.0)
    assert len(bodies) == 2
    vols = sorted(trimesh.Trimesh(v, f, process=False).volume for v, f in bodies)
    np.testing.assert_allclose(vols, [0.1 * 2 * 3, 0.1 * 3 * 3])


def test_layered_solid_rejects_bad_levels():
    from raytrack.errors import GeometryError
    with pytest.raises(GeometryError, match="levels_m must increase"):
        layered_solid([0.0, 0.0], [box(0, 0, 1, 1)])


def test_split_t_junctions_inserts_the_vertex():
    v = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [1, 0, 0]], dtype=float)  # vertex 3 on edge 0-1
    f = split_t_junctions(v, np.array([[0, 1, 2]]))
    canon = sorted(tuple(int(x) for x in np.roll(t, -int(np.argmin(t)))) for t in f)  # same winding, any start
    assert canon == [(0, 3, 2), (1, 2, 3)]


def test_vertical_panel_normal_is_right_of_the_walk():
    v, f = vertical_panel((0, 0), (0, 4), box(0, 0, 4, 3))  # walking +y: right is +x
    n = trimesh.Trimesh(v, f, process=False).face_normals
    np.testing.assert_allclose(n, np.tile([1, 0, 0], (len(n), 1)), atol=1e-12)


# --------------------------------------------------------------------------- CLI

def test_cli_maps_list(capsys):
    assert main(["maps", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split() for line in out[1:]}
    assert set(NAMES) <= set(rows)
    b = load_building("office")
    assert rows["office"][1:5] == ["office.glb", str(len(b.mesh.faces)), str(len(b.surfaces)), str(len(b.anchors))]


def test_cli_maps_show(capsys):
    assert main(["maps", "show", "office", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["name"] == "office" and len(s["anchors"]) == 6 and s["default_trajectory"] == "tour"
    assert main(["maps", "show", "shoebox"]) == 0
    text = capsys.readouterr().out
    assert "surfaces 6" in text and "concrete" in text and "rectangle" in text


def test_cli_maps_check_exit_codes(capsys, tmp_path):
    assert main(["maps", "check", "office"]) == 0
    assert "OK" in capsys.readouterr().out
    bad = tmp_path / "bad.obj"
    bad.write_text("o wall\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n")  # no material anywhere
    assert main(["maps", "check", str(bad), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert not report["ok"] and any(i["severity"] == "error" for i in report["issues"])


def test_cli_maps_errors_are_one_line(capsys):
    assert main(["maps", "show", "atlantis"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown map 'atlantis'" in err[0]


def test_maps_show_prints_and_exports_the_surface_table(capsys):
    import json

    from raytrack.cli import main
    from raytrack.io import load_building
    from raytrack.tracing import trace

    assert main(["maps", "show", "shoebox", "--json"]) == 0
    table = json.loads(capsys.readouterr().out)["surface_table"]
    assert [r["id"] for r in table] == list(range(6))
    np.testing.assert_allclose(sorted(r["area_m2"] for r in table), [24, 24, 30, 30, 80, 80])
    np.testing.assert_allclose([np.linalg.norm(r["normal"]) for r in table], 1.0, atol=1e-9)
    # a first-order path's surface id names the row whose plane holds its reflection point
    b = load_building("shoebox")
    paths = trace(b, [2.0, 3.0, 1.5], np.array([[7.0, 5.0, 1.2]]), max_order=1)
    for k in np.flatnonzero(paths.order == 1):
        row = table[int(paths.surface[k, 0])]
        p = paths.vertices_m[k, 0]
        normal = np.asarray(row["normal"])
        on_plane = [abs(normal @ (p - v)) < 1e-6 for v in b.mesh.vertices[b.mesh.faces[b.face_surface == row["id"]][:, 0]]]
        assert all(on_plane), (row, p)
    assert main(["maps", "show", "shoebox"]) == 0
    assert "surfaces (id, part, material, area, normal):" in capsys.readouterr().out
