"""The generated furnished office (maps/build_maps.py --furnished, raytrack.geometry.furnish)."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from raytrack.catalog import maps_dir
from raytrack.cli import main
from raytrack.errors import GeometryError
from raytrack.geometry.furnish import OFFICE_FURNITURE, FurnitureKind, cylinder_footprint, furnish
from raytrack.io import load_building


@pytest.fixture(scope="module")
def build_maps():
    spec = importlib.util.spec_from_file_location("build_maps", maps_dir() / "build_maps.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["build_maps"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop("build_maps", None)


@pytest.fixture(scope="module")
def plan0(build_maps):
    return build_maps.office_furnished(0)


@pytest.fixture(scope="module")
def furnished(build_maps, tmp_path_factory):
    path = build_maps.build_furnished(tmp_path_factory.mktemp("furnished"), seed=0)
    return path, load_building(path)


def _items(plan):
    names = {k.name for k in OFFICE_FURNITURE}
    return [(n, fp, z0, z1) for n, fp, z0, z1 in plan.boxes if n.rsplit("_", 1)[0] in names]


def test_same_seed_same_furniture_other_seed_other(build_maps, plan0):
    a, _ = plan0
    b, _ = build_maps.office_furnished(0)
    c, _ = build_maps.office_furnished(1)
    wkb = [[fp.wkb for _, fp, _, _ in _items(p)] for p in (a, b, c)]
    assert wkb[0] == wkb[1]
    assert wkb[0] != wkb[2]
    assert len(wkb[0]) == sum(k.count for k in OFFICE_FURNITURE)


def test_every_item_in_free_space_and_clear_of_path_and_others(plan0):
    plan, spec = plan0
    walls = shapely.union_all([fp for _, fp, _ in plan.walls])
    panes = [shapely.LineString([s, e]) for _, s, e, _ in plan.panes]
    _, waypoints, _ = spec["trajectory"]
    tour = shapely.LineString(list(waypoints) + [waypoints[0]])
    items = _items(plan)
    for name, fp, z0, z1 in items:
        assert plan.outline.contains(fp), name
        assert fp.distance(walls) >= 0.05 - 1e-9, f"{name} {fp.distance(walls):.3f} m from a wall"
        assert min(fp.distance(p) for p in panes) >= 0.1 - 1e-9, f"{name} touches a glass pane"
        assert fp.distance(tour) >= 0.3, f"{name} {fp.distance(tour):.3f} m from the trajectory"
        assert z0 == 0.0 and 0 < z1 < plan.height_m
    fps = [fp for _, fp, _, _ in items]
    tree = shapely.STRtree(fps)
    for i, j in np.array(tree.query(fps, predicate="dwithin", distance=0.1 - 1e-9)).T:
        assert i == j, f"{items[i][0]} and {items[j][0]} closer than 0.1 m"


def test_furnished_map_loads_with_the_office_anchors(furnished):
    path, b = furnished
    office = load_building("office")
    assert len(b.mesh.faces) >= 20_000, f"{len(b.mesh.faces)} triangles"
    assert [a.id for a in b.anchors] == [a.id for a in office.anchors]
    np.testing.assert_array_equal(b.anchor_positions_m(), office.anchor_positions_m())
    np.testing.assert_array_equal(b.trajectories["tour"].waypoints_m, office.trajectories["tour"].waypoints_m)
    materials = {m.name for m in b.materials}
    assert {"wood", "metal", "chipboard", "wet_ground", "concrete", "glass"} <= materials
    people = [i for i, n in enumerate(b.part_names) if n.startswith("person_")]
    assert len(people) == 36
    # a 64-sided person: 64 side facets and two caps, each its own surface
    assert int(np.sum(b.surfaces.part_index == people[0])) == 66


def test_maps_check_passes_it(furnished, capsys):
    path, _ = furnished
    assert main(["maps", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.strip().endswith(": OK") and "triangles" in out, out


def test_furnish_says_when_the_room_is_too_small():
    kinds = (FurnitureKind("desk", "box", (1.6, 0.8), 0.75, 3, "wood", 0.03),)
    with pytest.raises(GeometryError, match="placed 1 of 3 'desk'"):
        furnish(box(0, 0, 2.0, 2.0), kinds, np.random.default_rng(0), tries_per_item=50)


def test_cylinder_footprint_is_a_regular_polygon():
    fp = cylinder_footprint(np.array([1.0, 2.0]), 0.5, 64)
    xy = np.asarray(fp.exterior.coords)[:-1]
    np.testing.assert_allclose(np.hypot(xy[:, 0] - 1.0, xy[:, 1] - 2.0), 0.5, atol=1e-12)
    assert len(xy) == 64 and fp.exterior.is_ccw
    assert fp.area == pytest.approx(0.5 * 64 * 0.25 * np.sin(2 * np.pi / 64), rel=1e-12)
