"""Floor plan: cut, free space, rooms and segment queries (raytrack.geometry.floorplan)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh

from raytrack.errors import GeometryError, InputError
from raytrack.geometry.building import make_building
from raytrack.geometry.floorplan import FloorPlan, floor_plan, segments_touch
from raytrack.materials import itu_material

CONCRETE = itu_material("concrete", 0.2)
PLASTER = itu_material("plasterboard", 0.1)
T, H = 0.2, 3.0  # wall thickness and storey height, m


def box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    b = trimesh.creation.box(extents=hi - lo)
    b.apply_translation((lo + hi) / 2)
    return b


def building(parts: dict, **kw):
    v, f, fp, off = [], [], [], 0
    for i, (m, _) in enumerate(parts.values()):
        v.append(m.vertices)
        f.append(m.faces + off)
        fp.append(np.full(len(m.faces), i))
        off += len(m.vertices)
    return make_building(np.vstack(v), np.vstack(f), np.concatenate(fp), list(parts),
                         [m for _, m in parts.values()], name="test", tracking_height_m=1.0, **kw)


def solid_two_rooms():
    """10 × 6 m, box walls 0.2 m thick, a partition at x = 5 with a 1 × 2.1 m door at y ∈ [2.5, 3.5]."""
    return building({
        "outer_wall_s": (box([0, 0, 0], [10, T, H]), CONCRETE),
        "outer_wall_n": (box([0, 6 - T, 0], [10, 6, H]), CONCRETE),
        "outer_wall_w": (box([0, T, 0], [T, 6 - T, H]), CONCRETE),
        "outer_wall_e": (box([10 - T, T, 0], [10, 6 - T, H]), CONCRETE),
        "partition_a": (box([5 - T / 2, T, 0], [5 + T / 2, 2.5, H]), CONCRETE),
        "partition_b": (box([5 - T / 2, 3.5, 0], [5 + T / 2, 6 - T, H]), CONCRETE),
        "partition_lintel": (box([5 - T / 2, 2.5, 2.1], [5 + T / 2, 3.5, H]), CONCRETE),
    })


def thin_two_rooms():
    """Shoebox shell (thin, inward) 10 × 6 × 3 m with a thin partition at x = 5, door y ∈ [2.5, 3.5]."""
    shell = box([0, 0, 0], [10, 6, H])
    shell.invert()
    # partition: a vertical sheet at x = 5 around the door, as quads
    ys, zs = [0.0, 2.5, 3.5, 6.0], [0.0, 2.1, H]
    grid = np.array([[5.0, y, z] for y in ys for z in zs])
    idx = lambda i, j: i * len(zs) + j  # noqa: E731
    quads = [(0, 0), (0, 1), (1, 1), (2, 0), (2, 1)]  # (y cell, z cell); (1, 0) is the door
    faces = []
    for i, j in quads:
        a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
        faces += [[a, b, c], [a, c, d]]
    sheet = trimesh.Trimesh(grid, np.array(faces), process=False)
    # a closed shell is a room only as thin sheets: "auto" would take it for a solid block
    return building({"shell": (shell, CONCRETE), "partition": (sheet, PLASTER)}, wall_model="thin")


@pytest.mark.parametrize("make", [solid_two_rooms, thin_two_rooms], ids=["solid", "thin"])
def test_two_rooms_with_a_doorway(make):
    b = make()
    fp = floor_plan(b)
    assert fp.height_m == 1.0
    assert len(fp.rooms) == 2, f"expected 2 rooms, got {len(fp.rooms)} (cut at {fp.room_height_m} m)"
    assert fp.room_height_m > 2.1, "rooms come from a cut above the door head"
    centres = np.array([[2.5, 3.0], [7.5, 3.0]])
    assert fp.contains(centres).all()
    rooms = fp.room_of(centres)
    assert sorted(rooms.tolist()) == [0, 1], f"each centre in its own room, got {rooms}"
    doorway = np.array([[5.0, 3.0]])
    assert fp.contains(doorway).all(), "the doorway is walkable"
    assert fp.room_of(doorway)[0] == -1, "the doorway belongs to no room"
    assert isinstance(fp.free_space, shapely.Polygon), "one connected free space through the door"
    if make is solid_two_rooms:
        wall_points = np.array([[5.0, 1.0], [0.1, 3.0], [5.0, 5.0], [3.0, 5.9]])
        assert not fp.contains(wall_points).any(), "wall interiors are not free space"
        inner = (10 - 2 * T) * (6 - 2 * T)
        np.testing.assert_allclose(fp.free_space.area, inner - T * (6 - 2 * T - 1.0), rtol=1e-9)
        np.testing.assert_allclose(sorted(r.area for r in fp.rooms), [(5 - T / 2 - T) * (6 - 2 * T)] * 2,
                                   rtol=1e-9)
    else:
        near_wall = np.array([[5.02, 1.0], [0.03, 3.0]])  # within half the thickness of a thin wall
        assert not fp.contains(near_wall).any()
        np.testing.assert_allclose(sorted(r.area for r in fp.rooms), [(5 - 0.05 - 0.1) * (6 - 0.2)] * 2,
                                   rtol=1e-9)
    assert not fp.contains([[11.0, 3.0], [-1, -1]]).any(), "outside is not free space"


def test_wall_segments_lie_on_their_surfaces():
    b = solid_two_rooms()
    fp = floor_plan(b, 1.3)
    s = b.surfaces
    pts = np.concatenate([fp.walls_m[:, 0], fp.walls_m[:, 1]])
    surf = np.concatenate([fp.wall_surface, fp.wall_surface])
    p3 = np.column_stack([pts, np.full(len(pts), 1.3)])
    resid = np.einsum("ij,ij->i", s.normal[surf], p3) - s.offset_m[surf]
    assert np.abs(resid).max() < 1e-6, f"segment end points off their planes by {np.abs(resid).max():.3g} m"
    assert np.all(np.abs(s.normal[fp.wall_surface][:, 2]) < 1e-9), "cut only vertical faces"
    np.testing.assert_array_equal(fp.wall_index, s.wall_index[fp.wall_surface])


def test_heights_outside_or_on_faces():
    b = solid_two_rooms()
    for z in (-0.5, 3.0, 7.0, float("nan")):
        with pytest.raises(GeometryError, match=r"z range \[0, 3\] m"):
            floor_plan(b, z)
    at_lintel = floor_plan(b, 2.1)  # a vertex height: the cut moves off it by an epsilon
    assert len(at_lintel.walls_m) > 0 and np.isfinite(at_lintel.walls_m).all()
    assert len(at_lintel.rooms) == 2


def single_wall_plan(walls, wall_index=None) -> FloorPlan:
    walls = np.asarray(walls, dtype=np.float64)
    index = np.arange(len(walls)) if wall_index is None else np.asarray(wall_index)
    return FloorPlan(1.0, walls, np.arange(len(walls)), index, shapely.Polygon(), shapely.box(-10, -10, 20, 20),
                     (), 1.0)


def test_crosses_wall_degenerate_semantics():
    fp = single_wall_plan([[[5.0, 0.0], [5.0, 6.0]]])
    cases = {  # name: (a, b, crosses)
        "proper": ((4, 3), (6, 3), True),
        "parallel apart": ((4, 1), (4, 5), False),
        "zero length on the wall": ((5, 3), (5, 3), False),
        "zero length on the extended line": ((5, 10), (5, 10), False),
        "ends on the wall": ((4, 3), (5, 3), True),
        "starts on the wall": ((5, 3), (6, 3), True),
        "through the end point": ((4, 6), (6, 6), True),
        "ends at the end point": ((4, 7), (5, 6), True),
        "slides along the wall": ((5, 1), (5, 2), True),
        "collinear beyond the end": ((5, 7), (5, 8), False),
        "near miss above the end": ((4, 6.000001), (6, 6.000001), False),
        "stops short": ((4, 3), (4.999999, 3), False),
    }
    a = np.array([c[0] for c in cases.values()], dtype=float)
    b = np.array([c[1] for c in cases.values()], dtype=float)
    want = np.array([c[2] for c in cases.values()])
    got = fp.crosses_wall(a, b)
    wrong = [name for name, g, w in zip(cases, got, want) if g != w]
    assert not wrong, f"wrong crossing verdicts: {wrong}"
    np.testing.assert_array_equal(fp.walls_crossed(a, b), want.astype(int))
    np.testing.assert_array_equal(segments_touch(a, b, np.tile([[5.0, 0.0]], (len(a), 1)),
                                                 np.tile([[5.0, 6.0]], (len(a), 1))) & np.any(a != b, axis=1), want)


def test_crosses_wall_matches_shapely(rng):
    """Random walls and moves of every length against GEOS's exact `intersects`."""
    p = rng.uniform([0, 0], [40, 25], (200, 2))
    ang = rng.uniform(0, np.pi, 200)
    length = rng.uniform(0.5, 6, 200)
    walls = np.stack([p, p + length[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])], axis=1)
    walls = np.concatenate([walls, [[[10, 0], [10, 25]], [[0, 12], [40, 12]]]])  # axis-aligned, exact touches
    fp = single_wall_plan(walls)
    tree = shapely.STRtree(shapely.linestrings(walls))
    for sigma in (0.05, 0.5, 30.0):  # 30 m moves span the whole grid
        a = rng.uniform([-5, -5], [45, 30], (5000, 2))
        b = a + rng.normal(0, sigma, a.shape)
        b[:200, 0] = 10.0  # end exactly on the x = 10 wall's line
        a[200:300] = walls[rng.integers(0, len(walls), 100), 0]  # start on a wall end point
        got = fp.crosses_wall(a, b)
        pairs = tree.query(shapely.linestrings(np.stack([a, b], axis=1)), predicate="intersects")
        want = np.zeros(len(a), dtype=bool)
        want[pairs[0]] = True
        assert np.array_equal(got, want), f"sigma {sigma}: {np.sum(got != want)} verdicts differ from GEOS"
        counts = np.bincount(pairs[0], minlength=len(a))
        assert np.array_equal(fp.walls_crossed(a, b), counts)


def test_walls_crossed_counts_physical_walls():
    b = solid_two_rooms()
    fp = floor_plan(b)
    a = np.array([[2.5, 1.0], [2.5, 1.0], [2.5, 3.0], [-1.0, 1.0], [2.5, 1.0]])
    e = np.array([[7.5, 1.0], [5.0, 1.0], [7.5, 3.0], [7.5, 1.0], [2.5, 1.0]])
    # through the partition (two faces, one wall); into it; through the door; through
    # the west wall and the partition; not moving
    np.testing.assert_array_equal(fp.walls_crossed(a, e), [1, 1, 0, 2, 0])
    np.testing.assert_array_equal(fp.crosses_wall(a, e), [True, True, False, True, False])


def test_distance_to_wall():
    fp = single_wall_plan([[[5.0, 0.0], [5.0, 6.0]], [[0.0, 8.0], [4.0, 8.0]]])
    d = fp.distance_to_wall(np.array([[3.0, 3.0], [5.0, 7.0], [2.0, 9.0], [5.0, 2.0]]))
    np.testing.assert_allclose(d, [2.0, 1.0, 1.0, 0.0], atol=1e-12)


def test_distance_to_wall_matches_shapely(rng):
    p = rng.uniform([0, 0], [30, 20], (150, 2))
    ang = rng.uniform(0, np.pi, 150)
    walls = np.stack([p, p + rng.uniform(0.3, 5, (150, 1)) * np.column_stack([np.cos(ang), np.sin(ang)])], axis=1)
    fp = single_wall_plan(walls)
    pts = np.concatenate([rng.uniform([0, 0], [30, 20], (5000, 2)), rng.uniform([-60, -60], [90, 80], (500, 2)),
                          walls[:50, 0]])  # inside, far outside, on walls
    want = shapely.distance(shapely.points(pts)[:, None], shapely.linestrings(walls)[None, :]).min(axis=1)
    np.testing.assert_allclose(fp.distance_to_wall(pts), want, rtol=0, atol=1e-12)


def test_input_shapes_are_checked():
    fp = single_wall_plan([[[5.0, 0.0], [5.0, 6.0]]])
    with pytest.raises(InputError, match="same length"):
        fp.crosses_wall(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(InputError, match=r"\(n, 2\)"):
        fp.contains(np.zeros((3, 4)))
    assert fp.contains(np.zeros((0, 2))).shape == (0,)
    assert fp.crosses_wall(np.zeros((0, 2)), np.zeros((0, 2))).shape == (0,)


def _office_path() -> Path | None:
    maps = Path(__file__).resolve().parent.parent / "maps"
    found = [p for p in maps.glob("office.*") if p.suffix in (".glb", ".gltf", ".obj", ".xml", ".ply")]
    return found[0] if found else None


@pytest.mark.skipif(_office_path() is None, reason="bundled office map not built yet")
def test_office_floor_plan():
    from raytrack.io import load_building

    b = load_building("office")
    fp = floor_plan(b)
    assert len(fp.rooms) >= 5, f"a corridor and at least 4 rooms, got {len(fp.rooms)}"
    assert isinstance(fp.free_space, shapely.Polygon), "every room is reachable through a doorway"
    reps = np.array([shapely.get_coordinates(r.point_on_surface())[0] for r in fp.rooms])
    assert fp.contains(reps).all()
    np.testing.assert_array_equal(fp.room_of(reps), np.arange(len(fp.rooms)))
    total = sum(r.area for r in fp.rooms)
    assert total < fp.free_space.area <= shapely.area(shapely.box(*b.bounds_m[:, :2].ravel()))
    solid = ~b.surfaces.two_sided[fp.wall_surface]
    inside = fp.walls_m[solid].mean(axis=1) - 1e-3 * b.surfaces.normal[fp.wall_surface[solid], :2]
    assert not fp.contains(inside).any(), "1 mm inside a solid wall is not free space"
    outside = fp.walls_m[solid].mean(axis=1) + 1e-3 * b.surfaces.normal[fp.wall_surface[solid], :2]
    assert fp.contains(outside).mean() > 0.5, "1 mm in front of most wall faces is free space"
