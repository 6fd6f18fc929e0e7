"""The compiled point-in-polygon test against shapely, boundary and holes included."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from raytrack.catalog import list_maps
from raytrack.io import load_building
from raytrack.tracing.polygon import index_polygons, intersects_xy, orientation


def _probe_points(poly: Polygon, rng: np.random.Generator, n: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    """Random points around the polygon plus points exactly on its boundary.

    Vertices, points along edges (on the segment up to rounding, so either answer is
    decided by the exact predicate), vertex coordinates crossed with random ones (points
    level with a vertex, the ray-crossing rule's delicate case) and the bounding box.
    """
    x0, y0, x1, y1 = poly.bounds
    pad = 0.1 * max(x1 - x0, y1 - y0)
    u = [rng.uniform(x0 - pad, x1 + pad, n)]
    v = [rng.uniform(y0 - pad, y1 + pad, n)]
    for ring in (poly.exterior, *poly.interiors):
        xy = shapely.get_coordinates(ring)
        k = rng.integers(0, len(xy) - 1, 300)
        f = rng.uniform(0, 1, 300)
        on = xy[k] + f[:, None] * (xy[k + 1] - xy[k])
        mid = 0.5 * (xy[:-1] + xy[1:])
        u += [xy[:, 0], on[:, 0], mid[:, 0], xy[:, 0], rng.uniform(x0 - pad, x1 + pad, len(xy))]
        v += [xy[:, 1], on[:, 1], mid[:, 1], rng.uniform(y0 - pad, y1 + pad, len(xy)), xy[:, 1]]
    u += [np.array([x0, x1, x0, x1])]
    v += [np.array([y0, y0, y1, y1])]
    return np.concatenate(u), np.concatenate(v)


def _assert_matches_shapely(polys: list, rng: np.random.Generator, plain: bool = False) -> int:
    index = index_polygons(polys, plain=np.full(len(polys), plain))
    total = 0
    for i, poly in enumerate(polys):
        u, v = _probe_points(poly, rng)
        want = shapely.intersects_xy(poly, u, v)
        got = intersects_xy(index, np.full(len(u), i), u, v)
        bad = np.flatnonzero(want != got)
        assert len(bad) == 0, (
            f"polygon {i}: {len(bad)} of {len(u)} points disagree with shapely, e.g. "
            f"({u[bad[0]]!r}, {v[bad[0]]!r}) shapely={want[bad[0]]} kernel={got[bad[0]]}"
        )
        total += len(u)
    return total


def test_orientation_is_exact_near_collinear(rng):
    """The sign of the orientation determinant equals the exact rational one."""
    wrong = 0
    for _ in range(3000):
        p1, p2 = rng.uniform(-10, 10, 2), rng.uniform(-10, 10, 2)
        q = p1 + rng.uniform(-1, 2) * (p2 - p1) + rng.normal(size=2) * 10.0 ** rng.integers(-18, -12)
        exact = (Fraction(p2[0]) - Fraction(p1[0])) * (Fraction(q[1]) - Fraction(p2[1])) \
            - (Fraction(p2[1]) - Fraction(p1[1])) * (Fraction(q[0]) - Fraction(p2[0]))
        wrong += orientation(p1[0], p1[1], p2[0], p2[1], q[0], q[1]) != (exact > 0) - (exact < 0)
    assert wrong == 0, f"{wrong} of 3000 near-collinear orientations have the wrong sign"
    assert orientation(0.1, 0.1, 0.3, 0.3, 0.2, 0.2) == 0  # collinear in doubles


def test_synthetic_polygons_with_holes_and_slanted_edges(rng):
    ring_hole = box(0, 0, 10, 8).difference(box(2, 2, 4, 6)).difference(box(6, 1, 9, 3))
    l_shape = Polygon([(0, 0), (6, 0), (6, 2), (2, 2), (2, 5), (0, 5)])
    slanted = Polygon([(0, 0), (5, 1), (4, 4), (1, 3)], holes=[[(2, 1.5), (3, 1.8), (2.5, 2.6)]])
    thin = box(0.0, 0.0, 20.0, 0.05)  # a sliver: one grid row
    polys = [ring_hole, l_shape, slanted, thin, box(-1, -1, 1, 1)]
    assert _assert_matches_shapely(polys, rng) > 5000
    assert _assert_matches_shapely(polys, rng, plain=True) > 5000  # one cell each: all by edge counting


@pytest.mark.parametrize("name", sorted(list_maps()))
def test_bundled_surface_outlines(name, rng):
    polys = list(load_building(name).surfaces.polygons)
    assert _assert_matches_shapely(polys, rng) > 1000 * len(polys)


def test_scene_contains_agrees_with_shapely(rng):
    """``TraceScene.contains`` (box, then the compiled polygon test) on world points."""
    from raytrack.tracing.scene import build_trace_scene

    b = load_building("office")
    scene = build_trace_scene(b)
    s = b.surfaces
    sid = np.repeat(np.flatnonzero(~scene.is_rectangle), 200)
    lo, hi = scene.uv_min[sid], scene.uv_max[sid]
    uv = lo + rng.uniform(-0.05, 1.05, (len(sid), 2)) * (hi - lo)
    pts = s.origin_m[sid] + uv[:, :1] * s.u_axis[sid] + uv[:, 1:] * s.v_axis[sid]
    got = scene.contains(sid, pts)
    d = pts - s.origin_m[sid]
    u, v = np.einsum("ij,ij->i", d, s.u_axis[sid]), np.einsum("ij,ij->i", d, s.v_axis[sid])
    want = np.array([shapely.intersects_xy(s.polygons[i], a, c) for i, a, c in zip(sid, u, v)])
    want &= scene.in_box(sid, u, v)
    assert np.array_equal(got, want), f"{int((got != want).sum())} of {len(sid)} points differ"
