"""Compiled wall-map queries against their references (raytrack.geometry.segments).

``SegmentGrid.crosses`` must give the moves ``SegmentGrid.hits`` lists (the numpy pair
path), and ``RegionRaster.contains`` must give GEOS's ``contains_xy``, bit for bit, on
every bundled map and on the inputs that sit exactly on the edge of a verdict.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from raytrack.catalog import list_maps
from raytrack.geometry.floorplan import FloorPlan, floor_plan
from raytrack.geometry.segments import BOUNDARY, INSIDE, OUTSIDE, RegionRaster, SegmentGrid
from raytrack.io import load_building

MAPS = sorted(list_maps())


def reference_crosses(plan: FloorPlan, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The numpy path: a move crosses when ``hits`` lists a pair for it."""
    with np.errstate(invalid="ignore"):  # the infinite moves
        move, _ = plan._grid.hits(a, b, plan.walls_m)
    out = np.zeros(len(a), dtype=bool)
    out[move] = True
    return out


def reference_contains(region, p: np.ndarray) -> np.ndarray:
    return shapely.contains_xy(region, p[:, 0], p[:, 1])


def assert_same(got: np.ndarray, want: np.ndarray, what: str) -> None:
    bad = np.flatnonzero(got != want)
    assert len(bad) == 0, f"{what}: {len(bad)} of {len(want)} verdicts differ (first rows {bad[:5].tolist()})"


@pytest.fixture(scope="module", params=MAPS)
def plan(request) -> FloorPlan:
    return floor_plan(load_building(request.param))


def on_walls(walls: np.ndarray, t: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Points p + t (q − p) on walls k (exactly on them for axis-aligned walls and t = 0, ½, 1)."""
    p, q = walls[k, 0], walls[k, 1]
    return p + t[:, None] * (q - p)


def adversarial_moves(walls: np.ndarray, lo: np.ndarray, hi: np.ndarray, rng) -> dict:
    """Moves that end, start, graze, slide or stand on walls, span the map or leave the grid."""
    n = 2000
    k = rng.integers(0, len(walls), n)
    p, q = walls[k, 0], walls[k, 1]
    d = q - p
    normal = np.column_stack([-d[:, 1], d[:, 0]]) / np.maximum(np.hypot(*d.T), 1e-300)[:, None]
    ends = np.where(rng.random(n)[:, None] < 0.5, p, q)
    half = on_walls(walls, np.full(n, 0.5), k)
    t = rng.choice([0.0, 0.25, 0.5, 1.0, -0.5, 1.5, 2.0], n)
    start = rng.uniform(lo - 1, hi + 1, (n, 2))
    step = rng.normal(0, 0.3, (n, 2))
    corner = rng.uniform(lo - 2, lo, (n, 2))  # below-left of the walls to above-right (every other: mirrored in x)
    across = lo + hi - corner + rng.uniform(-1, 1, (n, 2))
    corner[::2, 0], across[::2, 0] = lo[0] + hi[0] - corner[::2, 0], lo[0] + hi[0] - across[::2, 0]
    return {
        "end on a wall": (start, half),
        "end on a wall end": (start, ends),
        "start on a wall": (half, half + step),
        "start on a wall end": (ends, ends + step),
        "graze an end point": (ends + step, ends - step),
        "graze just past an end": (ends + step + 1e-12 * normal, ends - step + 1e-12 * normal),
        "stop short of a wall": (half + 0.05 * normal, half + 1e-9 * normal),
        "slide along a wall": (on_walls(walls, t, k), on_walls(walls, rng.choice([0.0, 0.5, 1.0, 3.0], n), k)),
        "collinear beyond the end": (q + 0.5 * d, q + 1.5 * d),
        "zero length on a wall": (half, half.copy()),
        "zero length at a wall end": (ends, ends.copy()),
        "zero length anywhere": (start, start.copy()),
        "longer than MAX_CELLS_PER_MOVE cells": (corner, across),
        "outside the grid": (rng.uniform(lo - 50, lo - 1, (n, 2)), rng.uniform(lo - 50, lo - 1, (n, 2))),
        "from outside the grid in": (rng.uniform(lo - 30, lo - 10, (n, 2)), start),
        "far outside, far across": (np.tile(lo - 1e6, (n, 1)), np.tile(hi + 1e6, (n, 1)) + step),
        "infinite end": (np.where(rng.random((n, 1)) < 0.5, [[-np.inf, 0.0]], [[0.0, -np.inf]]), start),
    }


def test_crosses_matches_hits_on_random_moves(plan, rng):
    lo, hi = plan.walls_m.reshape(-1, 2).min(axis=0), plan.walls_m.reshape(-1, 2).max(axis=0)
    for sigma in (0.02, 0.1, 0.5, 3.0, 30.0):
        a = rng.uniform(lo - 2, hi + 2, (4000, 2))
        b = a + rng.normal(0, sigma, a.shape)
        want = reference_crosses(plan, a, b)
        assert 0 < want.sum() < len(want), f"sigma {sigma}: {want.sum()} of {len(want)} cross, not a mixed sample"
        assert_same(plan.crosses_wall(a, b), want, f"sigma {sigma} m")


def test_crosses_matches_hits_on_adversarial_moves(plan, rng):
    lo, hi = plan.walls_m.reshape(-1, 2).min(axis=0), plan.walls_m.reshape(-1, 2).max(axis=0)
    verdicts = {}
    moves = adversarial_moves(plan.walls_m, lo, hi, rng)
    a, b = moves["longer than MAX_CELLS_PER_MOVE cells"]
    _, _, big = plan._grid._cells(a - plan._grid.origin, b - plan._grid.origin, SegmentGrid.MAX_CELLS_PER_MOVE)
    assert len(big) > 100, f"only {len(big)} moves over MAX_CELLS_PER_MOVE cells"
    for name, (a, b) in moves.items():
        want = reference_crosses(plan, a, b)
        assert_same(plan.crosses_wall(a, b), want, name)
        verdicts[name] = want.mean()
    # the cases reach the verdicts they are named for (diagonal walls' midpoints are off by rounding)
    assert verdicts["end on a wall"] > 0.9 and verdicts["graze an end point"] > 0.9, verdicts
    assert verdicts["zero length on a wall"] == 0.0 and verdicts["outside the grid"] == 0.0, verdicts
    assert verdicts["longer than MAX_CELLS_PER_MOVE cells"] > 0.9, verdicts
    assert 0.5 < verdicts["slide along a wall"] < 1.0 and verdicts["stop short of a wall"] < 0.5, verdicts


def test_crosses_on_synthetic_walls(rng):
    """Many random walls, so cells hold several segments and moves several cells."""
    p = rng.uniform([0, 0], [40, 25], (400, 2))
    ang = rng.uniform(0, np.pi, 400)
    walls = np.stack([p, p + rng.uniform(0.2, 6, (400, 1)) * np.column_stack([np.cos(ang), np.sin(ang)])], axis=1)
    walls = np.concatenate([walls, [[[10, 0], [10, 25]], [[0, 12], [40, 12]], [[3, 3], [3, 3]]]])  # and a point wall
    plan = FloorPlan(1.0, walls, np.arange(len(walls)), np.arange(len(walls)), shapely.Polygon(),
                     shapely.box(-1, -1, 41, 26), (), 1.0)
    for name, (a, b) in adversarial_moves(walls, np.array([0.0, 0.0]), np.array([40.0, 25.0]), rng).items():
        assert_same(plan.crosses_wall(a, b), reference_crosses(plan, a, b), name)
    grid = plan._grid
    a = rng.uniform([-5, -5], [45, 30], (20000, 2))
    b = a + rng.normal(0, 1.0, a.shape)
    b[:500, 0] = 10.0  # on the x = 10 wall's line
    assert_same(grid.crosses(a, b, walls), reference_crosses(plan, a, b), "random")


def test_crosses_degenerate_inputs():
    walls = np.array([[[5.0, 0.0], [5.0, 6.0]]])
    grid = SegmentGrid.build(walls)
    nan = np.array([[np.nan, 3.0], [4.0, 3.0], [4.0, np.nan]])
    assert not grid.crosses(nan, np.array([[6.0, 3.0], [np.nan, 3.0], [6.0, 3.0]]), walls).any()
    empty = SegmentGrid.build(np.zeros((0, 2, 2)))
    assert not empty.crosses(np.zeros((3, 2)), np.ones((3, 2)), np.zeros((0, 2, 2))).any()
    assert grid.crosses(np.zeros((0, 2)), np.zeros((0, 2)), walls).shape == (0,)
    three_d = np.array([[4.0, 3.0, 1.0], [4.0, 3.0, 1.0]])  # (n, 3): z ignored, strided view
    plan = FloorPlan(1.0, walls, [0], [0], shapely.Polygon(), shapely.box(0, 0, 10, 10), (), 1.0)
    np.testing.assert_array_equal(plan.crosses_wall(three_d, three_d + [[2.0, 0, 0], [0.5, 0, 0]]), [True, False])


def boundary_points(region, rng, n: int = 20000) -> np.ndarray:
    """Points on and within a few rounding steps, µm, mm and cells of the region's rings."""
    xy, ring = shapely.get_coordinates(shapely.get_rings(shapely.get_parts(region)), return_index=True)
    same = np.flatnonzero(ring[1:] == ring[:-1])
    k = rng.choice(same, n)
    p, q = xy[k], xy[k + 1]
    d = q - p
    normal = np.column_stack([-d[:, 1], d[:, 0]]) / np.maximum(np.hypot(*d.T), 1e-300)[:, None]
    t = np.where(rng.random(n) < 0.3, rng.choice([0.0, 0.5, 1.0], n), rng.random(n))
    on = p + t[:, None] * d
    off = rng.choice([0.0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-4, 1e-3, 0.01, 0.025, 0.05, 0.1], n) * rng.choice([-1, 1], n)
    pts = on + off[:, None] * normal
    ulp = np.spacing(np.abs(on)) * rng.integers(-3, 4, (n, 2))  # a few ulps off the segment
    return np.concatenate([pts, on + ulp, xy])


def region_points(region, rng) -> np.ndarray:
    lo, hi = np.array(region.bounds).reshape(2, 2)
    return np.concatenate([
        boundary_points(region, rng),
        rng.uniform(lo - 1, hi + 1, (20000, 2)),
        rng.uniform(lo - 1e3, hi + 1e3, (500, 2)),  # off the raster
        [[np.nan, lo[1]], [lo[0], np.nan], [np.inf, 0.0], [-np.inf, -np.inf], [1e300, 1e300]],
    ])


def test_contains_matches_geos_on_bundled_maps(plan, rng):
    p = region_points(plan.free_space, rng)
    want = reference_contains(plan.free_space, p)
    assert 0.2 < want.mean() < 0.8, f"{want.mean():.2f} of the sample inside: not a mixed sample"
    assert_same(plan.contains(p), want, "free space")
    r = plan._free
    assert r.state is not None and r.state.size <= 2_000_000
    assert (r.state == BOUNDARY).mean() < 0.1, f"{(r.state == BOUNDARY).mean():.3f} of the cells are boundary cells"


def test_raster_cells_off_the_boundary_have_one_verdict(plan, rng):
    """Every INSIDE / OUTSIDE cell: its corners (pulled in by 1e-6 cells) and random points agree with GEOS."""
    r = plan._free
    i, j = np.nonzero(r.state != BOUNDARY)
    verdict = r.state[i, j] == INSIDE
    for du, dv in ((0, 0), (1, 0), (0, 1), (1, 1), (0.5, 0.5)):
        u = i + 1e-6 + du * (1 - 2e-6)
        v = j + 1e-6 + dv * (1 - 2e-6)
        got = shapely.contains_xy(plan.free_space, r.origin[0] + u * r.cell_m, r.origin[1] + v * r.cell_m)
        assert_same(got, verdict, f"cell corner ({du}, {dv})")
    s = rng.integers(0, len(i), 20000)
    u, v = i[s] + rng.random(len(s)), j[s] + rng.random(len(s))
    got = shapely.contains_xy(plan.free_space, r.origin[0] + u * r.cell_m, r.origin[1] + v * r.cell_m)
    assert_same(got, verdict[s], "points in cells")
    xy, ring = shapely.get_coordinates(shapely.get_rings(shapely.get_parts(plan.free_space)), return_index=True)
    k = np.repeat(np.flatnonzero(ring[1:] == ring[:-1]), 200)
    t = np.tile(np.linspace(0.0, 1.0, 200), len(k) // 200)
    on = xy[k] + t[:, None] * (xy[k + 1] - xy[k])  # along every ring segment
    cell = np.floor((on - r.origin) / r.cell_m).astype(np.int64)
    assert (r.state[cell[:, 0], cell[:, 1]] == BOUNDARY).all(), "a point of the boundary is in a non-boundary cell"
    border = np.concatenate([r.state[0], r.state[-1], r.state[:, 0], r.state[:, -1]])
    assert not (border == INSIDE).any(), "the raster has a border beyond the region"


def test_a_wrong_raster_is_caught(rng):
    """The boundary sample above detects a raster that leaves out its boundary cells."""
    region = shapely.Polygon([(0, 0), (10, 0.3), (9.7, 8), (0.2, 7.1)], [[(3, 3), (5, 3.2), (4, 5)]])
    r = RegionRaster.build(region)
    i, j = np.nonzero(r.state == BOUNDARY)
    centre = shapely.contains_xy(region, r.origin[0] + (i + 0.5) * r.cell_m, r.origin[1] + (j + 0.5) * r.cell_m)
    wrong = r.state.copy()
    wrong[i, j] = np.where(centre, INSIDE, OUTSIDE)  # a raster that decides every cell by its centre
    p = boundary_points(region, rng)
    bad = np.sum(RegionRaster(region, r.origin, r.cell_m, wrong).contains(p) != reference_contains(region, p))
    assert bad > 100, f"only {bad} verdicts differ with the boundary cells decided by their centres"
    assert_same(r.contains(p), reference_contains(region, p), "the real raster")


@pytest.mark.parametrize("region", [
    shapely.box(0, 0, 10, 6),
    shapely.Polygon([(0, 0), (10, 0.3), (9.7, 8), (0.2, 7.1)],
                    [[(3, 3), (5, 3.2), (4, 5)], [(6, 6), (6.01, 6), (6, 6.01)]]),  # a hole smaller than a cell
    shapely.MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(1, 0, 2, 1), shapely.box(5, 5, 5.02, 9)]),
    shapely.Point(0, 0).buffer(3.0, quad_segs=64).difference(shapely.Point(0.5, 0).buffer(0.02)),
    shapely.Polygon([(0, 0), (1e-3, 0), (1e-3, 40), (0, 40)]),  # thinner than a cell
    shapely.box(-5e3, -3e3, 5e3, 3e3).difference(shapely.box(0, 0, 1, 1)),  # coarser cells, capped
    shapely.Polygon([(1e6, 5e6), (1e6 + 30, 5e6), (1e6 + 30, 5e6 + 20)]),  # far from the origin (UTM-like)
], ids=["box", "holes", "multi", "circle-hole", "sliver", "large", "utm"])
def test_contains_matches_geos_on_synthetic_regions(region, rng):
    r = RegionRaster.build(region)
    assert r.state is not None and r.state.size <= 2_000_000 + 10_000, r.state.shape
    p = region_points(region, rng)
    assert_same(r.contains(p), reference_contains(region, p), "region")


def test_contains_without_a_raster():
    empty = RegionRaster.build(shapely.Polygon())
    assert not empty.contains(np.array([[0.0, 0.0], [1.0, 1.0]])).any()
    mixed = shapely.GeometryCollection([shapely.box(0, 0, 2, 2), shapely.LineString([(3, 0), (3, 2)])])
    r = RegionRaster.build(mixed)
    assert r.state is None
    p = np.array([[1.0, 1.0], [3.0, 1.0], [5.0, 5.0], [2.0, 1.0]])
    np.testing.assert_array_equal(r.contains(p), reference_contains(mixed, p))
