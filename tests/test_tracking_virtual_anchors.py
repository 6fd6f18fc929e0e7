"""Virtual anchors: the shoebox image lattice, the tracer's order-1 paths on every map, the segment check."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import shoebox
from test_floorplan import solid_two_rooms, thin_two_rooms
from tracking_walls import SegmentWalls

from raytrack import io
from raytrack.catalog import list_maps
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.geometry.floorplan import floor_plan
from raytrack.tracing.paths import REFLECTION
from raytrack.tracing.tracer import TraceConfig, Tracer
from raytrack.tracking.constraints import snell_residual_rad
from raytrack.tracking.virtual_anchors import (
    reflection_softness,
    reflectors,
    reflectors_of,
    virtual_anchors,
    visibility,
)

LX, LY = 10.0, 8.0
BOX = np.array([[[0, 0], [0, LY]], [[LX, 0], [LX, LY]], [[0, 0], [4.0, 0]], [[4.0, 0], [LX, 0]], [[0, LY], [LX, LY]]])
BOX_ID = np.array([0, 1, 2, 2, 3])  # the y = 0 wall in two collinear pieces: one reflector


def lattice(x: float, y: float, order: int) -> np.ndarray:
    """Closed-form images of (x, y) in the rectangle [0, LX] × [0, LY] after ``order`` distinct-wall mirrors."""
    mirrors = [lambda p: (-p[0], p[1]), lambda p: (2 * LX - p[0], p[1]), lambda p: (p[0], -p[1]),
               lambda p: (p[0], 2 * LY - p[1])]
    if order == 1:
        return np.array([m((x, y)) for m in mirrors])
    return np.array([mirrors[j](mirrors[i]((x, y))) for i in range(4) for j in range(4) if i != j])


def sort_rows(a: np.ndarray) -> np.ndarray:
    return a[np.lexsort(a.T[::-1])]


def test_shoebox_images_are_the_image_lattice():
    refl = reflectors(BOX, BOX_ID)
    assert len(refl) == 4
    anchor = np.array([[2.0, 3.0, 2.5]])
    va = virtual_anchors(refl, anchor, max_order=2)
    for order in (1, 2):
        got = sort_rows(va.position_m[va.order == order])
        np.testing.assert_allclose(got, sort_rows(lattice(2.0, 3.0, order)), atol=1e-12)
    # parents and walls: an order-2 image is the mirror of its order-1 image across its second wall
    two = np.flatnonzero(va.order == 2)
    one = va.images_m[two, 0]
    w = va.reflector[two, 1]
    again = one - 2 * np.einsum("ni,ni->n", one - refl.origin_m[w], refl.normal[w])[:, None] * refl.normal[w]
    np.testing.assert_allclose(again, va.position_m[two], atol=1e-12)
    assert np.all(va.anchor_index == 0) and np.all(va.wall_id[va.order == 1, 1] == -1)


def test_shoebox_delays_and_visibility_match_the_tracer_to_order_two(rng):
    building = shoebox()
    plan = floor_plan(building, 1.5)
    refl = reflectors_of(plan)
    tx = np.array([2.0, 3.0, 2.5])
    rx = np.column_stack([rng.uniform(0.3, 9.7, 40), rng.uniform(0.3, 7.7, 40), np.full(40, 1.0)])
    va = virtual_anchors(refl, tx[None], max_order=2)
    view = visibility(va, refl, rx[:, :2], tag_height_m=1.0, wall_map=plan)
    # in a rectangle every order-1 image is seen from every inside point; of the order-2
    # ones, both across two parallel walls and one of each corner's two (the line from
    # the image meets one of the corner's walls first)
    np.testing.assert_array_equal(view.visible[:, va.order == 1].sum(axis=1), 4)
    np.testing.assert_array_equal(view.visible[:, va.order == 2].sum(axis=1), 8)
    paths = Tracer(building, TraceConfig(max_order=2, transmission="none")).trace(tx, rx)
    vertical = np.abs(building.surfaces.normal[:, 2]) < 1e-9
    walls_only = (paths.order >= 1) & np.all((paths.interaction != REFLECTION) | vertical[paths.surface], axis=1)
    for r in range(len(rx)):
        traced = np.sort(paths.delay_s[walls_only & (paths.rx_index == r)])
        np.testing.assert_allclose(np.sort(view.delay_s[r, view.visible[r]]), traced, rtol=0, atol=1e-15)


def grid_points(plan, spacing_m: float) -> np.ndarray:
    """A grid over the plan's free space, offset off the round coordinates maps are drawn on."""
    lo, hi = np.array(plan.free_space.bounds).reshape(2, 2)
    gx, gy = np.meshgrid(np.arange(lo[0] + 0.0137, hi[0], spacing_m), np.arange(lo[1] + 0.0097, hi[1], spacing_m))
    p = np.column_stack([gx.ravel(), gy.ravel()])
    return p[plan.contains(p) & (plan.distance_to_wall(p) > 0.01)]


def two_rooms(kind: str):
    """The floor-plan tests' two rooms with a doorway (solid or thin walls) and three anchors, one by the door."""
    building = solid_two_rooms() if kind == "solid" else thin_two_rooms()
    return building, np.array([[2.0, 1.5, 2.5], [8.0, 4.5, 2.5], [4.6, 3.1, 2.5]]), 0.5


@pytest.mark.filterwarnings("ignore:.*solid surfaces do not form closed bodies")  # the abutting boxes of two_rooms
@pytest.mark.parametrize("name", sorted(list_maps()) + ["two_rooms_solid", "two_rooms_thin"])
def test_order1_visibility_agrees_with_the_tracer_on_every_map(name):
    if name.startswith("two_rooms"):
        building, anchors, spacing = two_rooms(name.rsplit("_", 1)[1])
    else:
        building, spacing = io.load_building(name), 1.0
        anchors = building.anchor_positions_m()
    plan = floor_plan(building)
    z = plan.height_m
    refl = reflectors_of(plan)
    points = grid_points(plan, spacing)
    va = virtual_anchors(refl, anchors)
    view = visibility(va, refl, points)
    tracer = Tracer(building, TraceConfig(max_order=1, transmission="none"))
    disagree = total = seen = 0
    for m, a in enumerate(anchors):
        paths = tracer.trace(np.array([a[0], a[1], z]), np.column_stack([points, np.full(len(points), z)]))
        one = (paths.order == 1) & np.isin(paths.surface[:, 0], refl.wall_id)  # floor and ceiling are not walls
        traced = np.zeros((len(points), len(refl)), bool)
        traced[paths.rx_index[one], np.searchsorted(refl.wall_id, paths.surface[one, 0])] = True
        mine = np.zeros_like(traced)
        sel = va.anchor_index == m
        mine[:, va.reflector[sel, 0]] = view.visible[:, sel]
        disagree += int(np.sum(traced != mine))
        total += traced.size
        seen += int(traced.sum())
        # the visible ones have the tracer's delays
        rows, cols = np.nonzero(traced & mine)
        lookup = {(int(r), int(s)): d for r, s, d in zip(paths.rx_index[one], paths.surface[one, 0], paths.delay_s[one])}
        vcol = np.flatnonzero(sel)[np.argsort(va.reflector[sel, 0])]
        got = view.delay_s[rows, vcol[np.searchsorted(np.sort(va.reflector[sel, 0]), cols)]]
        want = np.array([lookup[(int(r), int(refl.wall_id[c]))] for r, c in zip(rows, cols)])
        # the plan's walls are the mesh's planes to its snapping grid (1e-6 × extent, 36 µm on the mall)
        np.testing.assert_allclose(got * C, want * C, rtol=0, atol=3e-5)
    agreement = 1 - disagree / total
    assert seen > 0.02 * len(points) * len(anchors), f"{name}: only {seen} traced reflections"
    assert agreement >= 0.999, f"{name}: {disagree} of {total} (point, anchor, wall) verdicts differ"


def test_tables_equal_the_exact_leg_tests(rng):
    building = io.load_building("office")
    plan = floor_plan(building)
    refl = reflectors_of(plan)
    va = virtual_anchors(refl, building.anchor_positions_m())
    lo, hi = np.array(plan.free_space.bounds).reshape(2, 2)
    p = rng.uniform(lo, hi, size=(3000, 2))
    p = p[plan.contains(p)][:1000]
    fast = visibility(va, refl, p)
    exact = visibility(va, refl, p, wall_map=plan, exact=True)
    assert fast.visible.sum() > 1000
    np.testing.assert_array_equal(fast.visible, exact.visible)
    np.testing.assert_array_equal(fast.delay_s, exact.delay_s)


def test_segment_check_a_specular_point_off_the_wall_end_is_not_seen():
    walls = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    refl = reflectors(walls, np.array([7]))
    wall_map = SegmentWalls(walls, np.array([[-10.0, -10.0], [10.0, 10.0]]))
    va = virtual_anchors(refl, np.array([[0.5, 1.0]]))
    np.testing.assert_allclose(va.position_m, [[0.5, -1.0]])
    # (0.5, 2): specular point (0.5, 0) on the wall; (3, 1): (1.75, 0), 0.75 m past its end;
    # (0.5, -2): behind the wall
    p = np.array([[0.5, 2.0], [3.0, 1.0], [0.5, -2.0]])
    for exact in (False, True):
        view = visibility(va, refl, p, wall_map=wall_map, exact=exact)
        np.testing.assert_array_equal(view.visible[:, 0], [True, False, False])
    np.testing.assert_allclose(view.delay_s[:, 0], np.linalg.norm(p - [0.5, -1.0], axis=1) / C)
    off, snell = reflection_softness(va, refl, p)
    np.testing.assert_allclose(off[:2, 0], [0.0, 0.75], atol=1e-12)
    assert np.isinf(off[2, 0]) and np.isinf(snell[2, 0])
    np.testing.assert_allclose(snell[:2, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(snell_residual_rad([0.5, 1.0], [[1.75, 0.0]], [[3.0, 1.0]], walls[0, 0], walls[0, 1]), 0,
                               atol=1e-12)
    # a doorway: one reflector in two pieces, the specular point (1.5, 0) in the gap between them
    door = np.array([[[0.0, 0.0], [1.0, 0.0]], [[2.0, 0.0], [3.0, 0.0]]])
    refl_door = reflectors(door, np.array([7, 7]))
    va_door = virtual_anchors(refl_door, np.array([[1.5, 1.0]]))
    q = np.array([[1.5, 2.0], [0.3, 1.0], [2.7, 1.0]])  # gap, first piece (0.9, 0), second (2.1, 0)
    for exact in (False, True):
        got = visibility(va_door, refl_door, q, wall_map=SegmentWalls(door, np.array([[-9.0, -9.0], [9.0, 9.0]])),
                         exact=exact)
        np.testing.assert_array_equal(got.visible[:, 0], [False, True, True])
    np.testing.assert_allclose(reflection_softness(va_door, refl_door, q)[0][:, 0], [0.5, 0.0, 0.0], atol=1e-12)
    # a longer wall catches the same reflection
    longer = reflectors(np.array([[[0.0, 0.0], [2.0, 0.0]]]), np.array([7]))
    assert visibility(virtual_anchors(longer, np.array([[0.5, 1.0]])), longer, p[1:2]).visible[0, 0]


@pytest.mark.parametrize("blocker, seen", [
    ([[2.0, 0.1], [2.0, 0.8]], False),  # across the leg from the specular point (1.75, 0) to (3, 1)
    ([[1.0, 0.5], [1.2, 0.9]], False),  # across the leg from the anchor (0.5, 1) to it
    ([[2.5, 0.0], [2.5, -1.0]], True),  # behind the wall's line: blocks nothing
])
def test_each_leg_is_tested(blocker, seen):
    walls = np.array([[[0.0, 0.0], [2.0, 0.0]], blocker])
    refl = reflectors(walls, np.array([0, 1]))
    wall_map = SegmentWalls(walls, np.array([[-10.0, -10.0], [10.0, 10.0]]))
    va = virtual_anchors(refl, np.array([[0.5, 1.0]]))
    col = int(np.flatnonzero(va.reflector[:, 0] == 0)[0])
    for exact in (False, True):
        assert visibility(va, refl, np.array([[3.0, 1.0]]), wall_map=wall_map, exact=exact).visible[0, col] == seen


def test_images_are_cached_per_anchor():
    refl = reflectors(BOX, BOX_ID)
    a = virtual_anchors(refl, np.array([[1.0, 2.0], [3.0, 4.0]]))
    b = virtual_anchors(refl, np.array([[3.0, 4.0]]))
    np.testing.assert_array_equal(a.position_m[a.anchor_index == 1], b.position_m)
    from raytrack.tracking.virtual_anchors import _anchor_images

    assert _anchor_images.cache_info().hits >= 1


def test_bad_input_is_refused():
    refl = reflectors(BOX, BOX_ID)
    with pytest.raises(InputError, match="anchors_m"):
        virtual_anchors(refl, np.zeros((2, 4)))
    with pytest.raises(InputError, match="max_order"):
        virtual_anchors(refl, np.zeros((1, 2)) + 1, max_order=3)
    with pytest.raises(InputError, match="not collinear"):
        reflectors(np.array([[[0, 0], [1, 0]], [[1, 0], [2, 1]]]), np.array([0, 0]))
    with pytest.raises(InputError, match="wall_id"):
        reflectors(BOX, BOX_ID[:2])
    va2 = virtual_anchors(refl, np.array([[1.0, 2.0]]), max_order=2)
    with pytest.raises(InputError, match="wall_map"):
        visibility(va2, refl, np.array([[1.0, 1.0]]))
    with pytest.raises(InputError, match="points_xy"):
        visibility(virtual_anchors(refl, np.array([[1.0, 2.0]])), refl, np.array([[np.nan, 1.0]]))
