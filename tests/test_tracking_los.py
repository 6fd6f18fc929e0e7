"""Map-aware line of sight: segment queries, wall shadows and the raster agree."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.tracking.los import FloorPlanLos, shadow_region
from raytrack.tracking.measurement import MeasurementModel, ToaModel
from tests.tracking_walls import SegmentWalls


def test_floor_plan_los_exact_and_raster():
    walls = SegmentWalls([[[5.0, 2.0], [5.0, 6.0]]], [[-1.0, -1.0], [11.0, 9.0]])
    anchors = np.array([[0.0, 4.0, 2.5]])
    pts = np.array([[8.0, 4.0], [3.0, 4.0], [8.0, 8.5], [8.0, 3.0]])
    exact = FloorPlanLos(walls, anchors, use_shadows=False)
    np.testing.assert_array_equal(exact.line_of_sight(pts, 0), [False, True, True, False])
    bias, p = exact.los_and_bias(pts)
    np.testing.assert_allclose(p[:, 0], [exact.p_los_blocked, exact.p_los_clear, exact.p_los_clear, exact.p_los_blocked])
    np.testing.assert_allclose(bias, exact.nlos_bias_mean_s)
    raster = FloorPlanLos(walls, anchors, raster_m=0.05)  # bounds from walls.bounds_xy
    rng = np.random.default_rng(3)
    q = rng.uniform([-1, -1], [11, 9], (4000, 2))
    agree = np.mean(raster.line_of_sight(q, 0) == exact.line_of_sight(q, 0))
    assert agree > 0.99, f"raster LOS agrees with the exact test on {agree:.3%} of points"
    outside = np.array([[20.0, 4.0]])
    np.testing.assert_array_equal(raster.line_of_sight(outside, 0), exact.line_of_sight(outside, 0))
    with pytest.raises(InputError):
        FloorPlanLos(walls, anchors, raster_m=-1.0)


def test_map_aware_likelihood_prefers_consistent_hypothesis():
    # the anchor behind a wall reports a late TOA: the hypothesis the map says is NLOS explains it
    walls = SegmentWalls([[[5.0, 2.0], [5.0, 6.0]]], [[-1.0, -1.0], [11.0, 9.0]])
    anchors = np.array([[0.0, 4.0, 1.0]])
    hook = FloorPlanLos(walls, anchors, nlos_bias_mean_s=3e-9, p_los_clear=0.99, p_los_blocked=0.01)
    aware = MeasurementModel(anchors, 1.0, ToaModel(sigma_s=1e-9, p_los=0.5), los_prior=hook)
    blind = MeasurementModel(anchors, 1.0, ToaModel(sigma_s=1e-9, p_los=0.5))
    behind, front = np.array([[8.0, 4.0]]), np.array([[8.0, 8.5]])
    toa = aware.toa_s(behind)[0] + 2.0 / C  # 2 m of excess delay
    gain_behind = aware.log_likelihood(behind, toa)[0] - blind.log_likelihood(behind, toa)[0]
    gain_front = aware.log_likelihood(front, toa)[0] - blind.log_likelihood(front, toa)[0]
    assert gain_behind > 0 > gain_front, f"map gains {gain_behind:.2f} (behind wall), {gain_front:.2f} (clear)"




def test_shadows_agree_with_segment_queries(rng):
    centre, half = rng.uniform(1, 19, (15, 2)), rng.uniform(-2, 2, (15, 2))
    walls = SegmentWalls(np.stack([centre - half, centre + half], axis=1), [[0.0, 0.0], [20.0, 20.0]])
    anchors = np.column_stack([rng.uniform(0, 20, (4, 2)), np.full(4, 2.5)])
    shadow = FloorPlanLos(walls, anchors)
    query = FloorPlanLos(walls, anchors, use_shadows=False)
    pts = rng.uniform(0, 20, (5000, 2))
    for m in range(4):
        a, b = shadow.line_of_sight(pts, m), query.line_of_sight(pts, m)
        assert 0.05 < a.mean() < 0.95, "the scene must have both LOS and NLOS points"
        np.testing.assert_array_equal(a, b, err_msg=f"anchor {m}: {np.sum(a != b)} disagreements")


def test_wall_through_the_anchor_casts_no_shadow():
    region = shadow_region(np.array([0.0, 0.0]), np.array([[[-1.0, 0.0], [1.0, 0.0]], [[2.0, -1.0], [2.0, 1.0]]]), 100.0)
    assert region.area > 0
    assert not region.contains(shapely.Point(0.0, 5.0)), "the collinear wall must not hide (0, 5)"
    assert region.contains(shapely.Point(5.0, 0.1)), "the wall at x = 2 hides (5, 0.1)"


def test_shadows_on_a_bundled_floor_plan(rng):
    io = pytest.importorskip("raytrack.io")
    from raytrack.geometry.floorplan import floor_plan

    building = io.load_building("office")
    plan = floor_plan(building)
    anchors = building.anchor_positions_m()
    x0, y0, x1, y1 = plan.free_space.bounds
    pts = rng.uniform([x0, y0], [x1, y1], (1500, 2))
    shadow, query = FloorPlanLos(plan, anchors), FloorPlanLos(plan, anchors, use_shadows=False)
    for m in range(len(anchors)):
        agree = np.mean(shadow.line_of_sight(pts, m) == query.line_of_sight(pts, m))
        assert agree > 0.995, f"anchor {building.anchors[m].id}: shadows agree with crosses_wall on {agree:.2%}"


def test_batch_hook_matches_per_anchor_calls(rng):
    walls = SegmentWalls([[[5.0, 2.0], [5.0, 6.0]], [[2.0, 7.0], [8.0, 7.5]]], [[-1.0, -1.0], [11.0, 9.0]])
    anchors = np.array([[0.0, 4.0, 2.5], [10.0, 8.0, 2.5], [9.0, 0.0, 2.5]])
    pts = np.vstack([rng.uniform([-1, -1], [11, 9], (2000, 2)), [[30.0, 4.0], [-3.0, -3.0]]])  # two outside
    toa = MeasurementModel(anchors, 1.0).toa_s(np.array([[6.0, 4.0]]))[0] + 1e-9
    for raster in (None, 0.1):
        hook = FloorPlanLos(walls, anchors, raster_m=raster)
        all_clear = hook.line_of_sight_all(pts)
        for m in range(3):
            np.testing.assert_array_equal(all_clear[:, m], hook.line_of_sight(pts, m))

        class PerAnchor:  # the same prior assembled one anchor at a time from line_of_sight
            def los_and_bias(self, xy, hook=hook):
                clear = np.stack([hook.line_of_sight(xy, m) for m in range(3)], axis=1)
                return hook.nlos_bias_mean_s, np.where(clear, hook.p_los_clear, hook.p_los_blocked)

        a = MeasurementModel(anchors, 1.0, ToaModel(), los_prior=hook).log_likelihood(pts, toa)
        b = MeasurementModel(anchors, 1.0, ToaModel(), los_prior=PerAnchor()).log_likelihood(pts, toa)
        np.testing.assert_allclose(a, b, rtol=1e-12)
