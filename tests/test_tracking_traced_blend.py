"""Eq. (2) of the traced map: each cell's density blended with its neighbours', never across a wall."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from raytrack.errors import InputError
from raytrack.geometry.floorplan import FloorPlan
from raytrack.simulation.biasmap import neighbour_links
from raytrack.tracking.tracedkernels import blend_neighbours, lookup
from raytrack.tracking.tracedmap import tabulate_traced_map

NS = 1e-9
SIGMA_S = 0.3 * NS


def _row_map(biases_ns, connected=None, weight=0.25):
    """A 1-anchor raster of ``len(biases_ns)`` cells in x (ny = 1), 4 samples per cell about each bias."""
    nx = len(biases_ns)
    jitter = np.array([-0.1, 0.0, 0.05, 0.1]) * NS
    samples = (np.asarray(biases_ns, dtype=np.float64)[:, None] * NS + jitter)[None]  # (1, C, J)
    los = np.zeros((1, nx, 1), dtype=bool)
    attempts = np.full((1, nx, 1), 4)
    return tabulate_traced_map(np.zeros(2), 0.5, samples, los, attempts, SIGMA_S, 0.03, connected=connected,
                               spatial_weight=weight)


def _mass_near(tm, cell: int, bias_ns: float) -> float:
    grid = tm.grid_start_s + tm.grid_step_s * np.arange(tm.log_density.shape[2])
    p = np.exp(tm.log_density[0, cell].astype(np.float64))
    return float(p[np.abs(grid - bias_ns * NS) < 4 * SIGMA_S].sum() * tm.grid_step_s)


def test_a_cell_takes_its_neighbours_biases_with_weight_beta():
    alone, blended = _row_map([0.0, 5.0, 10.0], weight=0.0), _row_map([0.0, 5.0, 10.0], weight=0.25)
    m = {(c, b): _mass_near(alone, c, b) for c in range(3) for b in (0.0, 5.0, 10.0)}
    assert m[(1, 0.0)] < 0.05 and m[(1, 10.0)] < 0.05 and m[(1, 5.0)] > 0.95  # only ε · p_free elsewhere
    # the middle cell: itself and two edge neighbours at 0.25 each; an end cell: one neighbour
    for b in (0.0, 5.0, 10.0):
        assert _mass_near(blended, 1, b) == pytest.approx((m[(1, b)] + 0.25 * (m[(0, b)] + m[(2, b)])) / 1.5, rel=1e-3)
        assert _mass_near(blended, 0, b) == pytest.approx((m[(0, b)] + 0.25 * m[(1, b)]) / 1.25, rel=1e-3)
    assert _mass_near(blended, 1, 0.0) > 0.15  # a bias seen half a metre away is now plausible here
    for tm in (alone, blended):  # still a proper density in every cell
        mass = np.exp(tm.log_density.astype(np.float64)).sum(axis=2) * tm.grid_step_s
        np.testing.assert_allclose(mass, 1.0, atol=0.03)  # ε's far tail lies beyond the grid


def test_no_blending_across_a_wall():
    links = np.ones((4, 3, 1), dtype=bool)
    links[0, 0, 0] = False  # a wall between cells 0 and 1 (the +x link of cell 0)
    alone = _row_map([0.0, 5.0, 10.0], weight=0.0)
    tm = _row_map([0.0, 5.0, 10.0], connected=links)
    assert _mass_near(tm, 1, 0.0) == pytest.approx(_mass_near(alone, 1, 0.0), rel=1e-3)
    assert _mass_near(tm, 0, 5.0) == pytest.approx(_mass_near(alone, 0, 5.0), rel=1e-3)
    want = (_mass_near(alone, 1, 10.0) + 0.25 * _mass_near(alone, 2, 10.0)) / 1.25
    assert _mass_near(tm, 1, 10.0) == pytest.approx(want, rel=1e-3)
    assert tm.with_kernel(2 * SIGMA_S).connected is tm.connected  # re-tabulation keeps the links


@pytest.mark.parametrize("weight", [0.0, 0.5])
def test_the_map_at_another_noise_scale_equals_its_re_tabulation(weight):
    """The map tabulates cells as hypotheses reach them, at any noise scale: the values of the whole table."""
    rng = np.random.default_rng(4)
    nx, ny, M, J = 6, 5, 2, 5
    samples = rng.exponential(2e-9, (M, nx * ny, J))
    samples[:, 7] = np.nan  # a cell without a density of its own
    samples[0, 12, 2:] = np.nan
    links = rng.random((4, nx, ny)) > 0.3  # walls here and there
    tm = tabulate_traced_map(np.zeros(2), 0.5, samples, np.zeros((M, nx, ny), bool), np.full((M, nx, ny), J),
                             SIGMA_S, 0.03, connected=links, spatial_weight=weight)
    xy = rng.uniform(-0.5, 3.5, (400, 2))  # some off the raster
    r = rng.uniform(-5e-9, 30e-9, (400, 2))  # some off the grid
    for scale in (1.0, 0.6, 1.7):
        lazy = tm.at_noise_scale(scale)
        eager = tm.with_kernel(SIGMA_S * scale)

        def whole_table(xy, r, anchors):  # eq. (1)–(2) of every cell at once, interpolated
            flat, inside = eager.cell_index(xy)
            rows = np.arange(M * nx * ny)
            return lookup(eager.log_density, rows, flat, inside, anchors, r, eager.grid_start_s, eager.grid_step_s,
                          nx * ny, eager.known.reshape(-1), eager.fallback, eager.outlier_weight)

        first = lazy.log_pdf(xy[:50], r[:50], np.array([1, 0]))  # a few cells first, the rest later
        np.testing.assert_allclose(first, whole_table(xy[:50], r[:50], np.array([1, 0])), rtol=1e-6, atol=1e-6)
        assert 0 < lazy.table.cells_tabulated < M * nx * ny
        np.testing.assert_allclose(lazy.log_pdf(xy, r, np.array([0, 1])), whole_table(xy, r, np.array([0, 1])),
                                   rtol=1e-6, atol=1e-6)


def test_corner_neighbours_count_half():
    known = np.ones((2, 2), dtype=bool)
    grid = np.linspace(-3, 13, 801) * NS
    dens = []
    for b in (0.0, 4.0, 8.0, 12.0):  # cells (0,0), (0,1), (1,0), (1,1) row-major in x
        dens.append(-0.5 * ((grid - b * NS) / SIGMA_S) ** 2 - np.log(SIGMA_S * np.sqrt(2 * np.pi)))
    out = np.exp(blend_neighbours(np.array(dens, dtype=np.float32), known, None, 0.5).astype(np.float64))
    step = grid[1] - grid[0]
    # cell (0,0): edge neighbours (0,1) and (1,0) at 0.5 each, the corner (1,1) at 0.25: total 2.25
    near = lambda b: out[0][np.abs(grid - b * NS) < 4 * SIGMA_S].sum() * step  # noqa: E731
    assert near(0.0) == pytest.approx(1 / 2.25, rel=1e-3)
    assert near(4.0) == pytest.approx(0.5 / 2.25, rel=1e-3)
    assert near(12.0) == pytest.approx(0.25 / 2.25, rel=1e-3)


def _plan(walls):
    free = shapely.box(0.0, 0.0, 2.0, 1.0)
    w = np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2)
    return FloorPlan(height_m=1.0, walls_m=w, wall_surface=np.zeros(len(w), dtype=np.int64),
                     wall_index=np.zeros(len(w), dtype=np.int64), obstacles=shapely.Polygon(), free_space=free,
                     rooms=(free,), room_height_m=1.0)


def test_links_follow_the_walls_between_cell_centroids():
    # 2 × 2 cells of 1 m × 0.5 m; samples at each cell's middle
    centres = np.array([[[0.5, 0.25]], [[0.5, 0.75]], [[1.5, 0.25]], [[1.5, 0.75]]])
    valid = np.ones((4, 1), dtype=bool)
    open_links = neighbour_links(_plan(np.zeros((0, 2, 2))), centres, valid, 2, 2)
    # +x, +y and +x+y exist from (0, 0); +x−y from (0, 1); none leave the raster
    expected = np.zeros((4, 2, 2), dtype=bool)
    expected[0, 0, :] = True
    expected[1, :, 0] = True
    expected[2, 0, 0] = True
    expected[3, 0, 1] = True
    np.testing.assert_array_equal(open_links, expected)
    walled = neighbour_links(_plan([[[1.0, -1.0], [1.0, 2.0]]]), centres, valid, 2, 2)  # a wall at x = 1
    np.testing.assert_array_equal(walled[1], expected[1])  # same side: still linked
    assert not walled[0].any() and not walled[2].any() and not walled[3].any()  # across x = 1: never
    valid[1] = False  # a cell without a free sample links to nothing
    lonely = neighbour_links(_plan(np.zeros((0, 2, 2))), centres, valid, 2, 2)
    assert not lonely[1, 0, 0] and not lonely[3, 0, 1] and lonely[0, 0, 0]


def test_bad_blending_settings_are_refused():
    with pytest.raises(InputError, match="spatial_weight"):
        _row_map([0.0, 1.0], weight=-0.1)
    with pytest.raises(InputError, match="connected"):
        _row_map([0.0, 1.0], connected=np.ones((4, 3, 1), dtype=bool))


def test_the_kernel_is_student_t_with_the_kernel_variance():
    """Eq. (1) against scipy's t distribution: 5 degrees of freedom, variance sigma_k^2."""
    from scipy import stats

    from raytrack.tracking.noise import mixture_logpdf
    from raytrack.tracking.tracedkernels import KERNEL_DOF

    bias = np.array([[[1e-9, 3e-9]]])  # one anchor, one cell, two samples
    tm = tabulate_traced_map(np.zeros(2), 0.5, bias, np.zeros((1, 1, 1), bool), np.full((1, 1, 1), 2), SIGMA_S, 0.03)
    grid = tm.grid_start_s + tm.grid_step_s * np.arange(tm.log_density.shape[2])
    scale = SIGMA_S * np.sqrt((KERNEL_DOF - 2) / KERNEL_DOF)
    kde = 0.5 * sum(stats.t.pdf(grid, KERNEL_DOF, loc=b, scale=scale) for b in (1e-9, 3e-9))
    f = tm.fallback
    free = np.exp(mixture_logpdf(grid, f.sigma_s, f.p_los, f.nlos_bias_mean_s, f.nlos_shape))
    np.testing.assert_allclose(np.exp(tm.log_density[0, 0].astype(np.float64)), 0.97 * kde + 0.03 * free, rtol=1e-5)
    assert stats.t.var(KERNEL_DOF, scale=scale) == pytest.approx(SIGMA_S**2)
