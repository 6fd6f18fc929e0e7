"""Two exact-tracer edge cases: coplanar overlapping mirrors, and a blocker next to an interaction point.

Oracles: the mirror-image path length |TX' − RX| of a floor reflection, and which legs of
it a small plate stands across.
"""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.materials import itu_material
from raytrack.tracing import REFLECTION, TRANSMISSION, trace
from tests.scenes import quads_building

CONCRETE = itu_material("concrete", 0.2)
METAL = itu_material("metal", 0.002)
TX = np.array([0.0, 0.0, 1.0])
RX = np.array([[2.0, 0.0, 1.0]])  # the floor reflection is at (1, 0, 0), at 45°
FLOOR = np.array([[-3.0, -3.0, 0.0], [3.0, -3.0, 0.0], [3.0, 3.0, 0.0], [-3.0, 3.0, 0.0]])


def _quad_xz(x: float, y0: float, y1: float, z0: float, z1: float) -> np.ndarray:
    """A vertical plate in the plane x = const."""
    return np.array([[x, y0, z0], [x, y1, z0], [x, y1, z1], [x, y0, z1]])


def _floor_paths(paths):
    """Rows of the first-order paths reflecting on the floor (surface of part 0)."""
    return np.flatnonzero((paths.order == 1) & (paths.interaction[:, 0] == REFLECTION)
                          & (np.abs(paths.vertices_m[:, 0, 2]) < 1e-9))


# ------------------------------------------------------------------ coplanar mirrors


def test_coplanar_overlapping_faces_give_one_path():
    """A building's bottom lying in the ground: one mirror where the two overlap, one path."""
    bottom = np.array([[0.5, -0.5, 0.0], [2.0, -0.5, 0.0], [2.0, 0.5, 0.0], [0.5, 0.5, 0.0]])  # holds (1, 0, 0)
    wall = _quad_xz(2.8, -3.0, 3.0, 0.0, 3.0)
    b = quads_building([FLOOR, bottom, wall], [CONCRETE, CONCRETE, CONCRETE], names=["ground", "bottom", "wall"])
    rx = np.vstack([RX, [[-1.5, 1.0, 0.5]]])  # rx 1's floor reflection is on the ground only
    paths = trace(b, TX, rx, max_order=2, transmission="none", allow_outside=True)
    image = TX * [1, 1, -1]
    for r in range(2):
        mine = paths.rx_index == r
        floor = np.flatnonzero(mine & (paths.order == 1) & (np.abs(paths.vertices_m[:, 0, 2]) < 1e-9))
        assert len(floor) == 1, f"rx {r}: {len(floor)} floor reflections, one expected"
        np.testing.assert_allclose(paths.length_m[floor[0]], np.linalg.norm(image - rx[r]), rtol=0, atol=1e-12)
        # every path once: no two paths of one receiver with the same length and order
        keys = np.round(paths.length_m[mine], 9) * 10 + paths.order[mine]
        assert len(np.unique(keys)) == mine.sum(), f"rx {r}: repeated paths {np.sort(paths.length_m[mine])}"
    # floor then wall, its floor point (1.8, 0, 0) in the overlap too, once (wall then floor misses the floor)
    second = (paths.rx_index == 0) & (paths.order == 2)
    wall_image = np.array([5.6, 0.0, -1.0])  # TX mirrored in the floor, then in x = 2.8
    expect = np.linalg.norm(wall_image - RX[0])
    assert np.sum(np.abs(paths.length_m[second] - expect) < 1e-9) == 1, np.sort(paths.length_m[second])
    # the kept path names one of the two coplanar surfaces
    floor_row = _floor_paths(paths.select(np.flatnonzero(paths.rx_index == 0)))
    assert len(floor_row) == 1


def test_coplanar_twins_are_the_surfaces_that_meet():
    from raytrack.tracing.scene import build_trace_scene

    bottom = np.array([[0.5, -0.5, 0.0], [2.0, -0.5, 0.0], [2.0, 0.5, 0.0], [0.5, 0.5, 0.0]])
    apart = [_quad_xz(2.8, -3.0, -1.0, 0.0, 3.0), _quad_xz(2.8, 1.0, 3.0, 0.0, 3.0)]  # one plane, a gap between
    touching = [_quad_xz(-2.8, -3.0, 0.0, 0.0, 3.0), _quad_xz(-2.8, 0.0, 3.0, 0.0, 3.0)[::-1]]  # share an edge
    b = quads_building([FLOOR, bottom, *apart, *touching], [CONCRETE] * 6)
    twin = build_trace_scene(b).coplanar_twin
    assert twin.tolist() == [True, True, False, False, True, True], twin


# ------------------------------------------------------------------ blockers next to interaction points


@pytest.mark.parametrize("offset_m", [5e-5, -5e-5, 3e-5])
def test_blocker_within_1e4_m_of_a_reflection_point_is_seen(offset_m):
    """A metal plate standing on the floor a few micrometres from the reflection point blocks its leg.

    At +offset it stands across the RX leg (which rises at 45°: 5e-5 m up at 5e-5 m out),
    at −offset across the TX leg. Either way the floor reflection is gone, the direct path
    stays. (The walk used to start and stop 1e-4 m from the point, 7e-5 m in x here; it
    now starts past the plane's round-off band, 4e-6 of the scene's 6 m over sin 45°.)
    """
    plate = _quad_xz(1.0 + offset_m, -0.5, 0.5, 1e-6, 0.01)
    b = quads_building([FLOOR, plate], [CONCRETE, METAL], names=["floor", "plate"])
    free = trace(quads_building([FLOOR], [CONCRETE], names=["floor"]), TX, RX, max_order=1, transmission="none",
                 allow_outside=True)
    assert len(_floor_paths(free)) == 1
    paths = trace(b, TX, RX, max_order=1, transmission="none", allow_outside=True)
    assert len(_floor_paths(paths)) == 0, f"plate at {offset_m:+g} m: the floor reflection should be blocked"
    assert np.any(paths.order == 0), "the direct path passes over the plate"
    # a path may pass through walls: the floor reflection is there, through the plate once
    through = trace(b, TX, RX, max_order=1, transmission="all", allow_outside=True)
    rows = np.flatnonzero((through.order == 1) & np.any(through.interaction == REFLECTION, axis=1))
    refl = [i for i in rows if abs(through.length_m[i] - free.length_m[_floor_paths(free)[0]]) < 1e-9]
    assert len(refl) == 1 and through.num_transmissions[refl[0]] == 1, \
        [(through.length_m[i], through.num_transmissions[i]) for i in rows]
    k = int(np.flatnonzero(through.interaction[refl[0]] == TRANSMISSION)[0])
    np.testing.assert_allclose(through.vertices_m[refl[0], k, 0], 1.0 + offset_m, atol=1e-12)


def test_paths_do_not_occlude_themselves_at_their_own_points():
    """Reflections on a floor and a wall meeting it, at angles from steep to grazing, all survive."""
    wall = _quad_xz(3.0, -3.0, 3.0, 0.0, 3.0)
    b = quads_building([FLOOR, wall], [CONCRETE, CONCRETE], names=["floor", "wall"])
    rx = np.array([[2.9, 0.3, 0.01], [2.5, -1.0, 2.9], [0.2, 2.0, 0.002], [2.99, 0.0, 1.5]])
    paths = trace(b, np.array([0.5, -0.5, 1.2]), rx, max_order=2, transmission="none")
    tx_img_floor = np.array([0.5, -0.5, -1.2])
    tx_img_wall = np.array([5.5, -0.5, 1.2])
    for r, p in enumerate(rx):
        mine = paths.rx_index == r
        lengths = np.sort(paths.length_m[mine])
        for image in (tx_img_floor, tx_img_wall, tx_img_wall * [1, 1, -1]):  # floor, wall, floor+wall
            expect = np.linalg.norm(image - p)
            assert np.sum(np.abs(lengths - expect) < 1e-9) >= 1, f"rx {r}: no path of length {expect:.6f}: {lengths}"
