"""The traced bias map: a calibrated per-cell density of the receiver's first-arrival bias."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.geometry.floorplan import floor_plan, free_space_points
from raytrack.io import load_building
from raytrack.simulation.biasmap import _through_wall_reflections, traced_bias_map
from raytrack.simulation.measurements import RadioConfig, simulate_measurements
from raytrack.tracing import TraceConfig, Tracer
from raytrack.tracing.paths import concatenate
from raytrack.tracking.noise import mixture_logpdf

SIGMA_S = 1e-9


def _case(name: str, cell_m: float, samples_per_cell: int):
    building = load_building(name)
    plan = floor_plan(building)
    radio = RadioConfig()
    tracers = {a.id: Tracer(building, TraceConfig(max_order=radio.max_order)) for a in building.anchors}
    bm = traced_bias_map(building, plan, np.random.default_rng(3), radio=radio, cell_m=cell_m,
                         samples_per_cell=samples_per_cell, kernel_sigma_s=SIGMA_S, tracers=tracers)
    return building, plan, radio, tracers, bm


@pytest.fixture(scope="module")
def office():
    return _case("office", 1.0, 6)


@pytest.fixture(scope="module")
def mall():
    return _case("mall", 1.5, 4)


def _fresh_links(case, rng: np.random.Generator, n: int):
    """New positions measured by the receiver (with the kernel's jitter): ``xy (n, 2)``, residuals and LOS ``(n, M)``."""
    building, plan, radio, tracers, _ = case
    xy = free_space_points(plan, n, rng, clearance_m=0.1)
    pts = np.column_stack([xy, np.full(n, building.tracking_height_m)])
    meas = simulate_measurements(building, 0.1 * np.arange(n), pts, rng, radio=replace(radio, toa_jitter_s=SIGMA_S),
                                 tracers=tracers)
    return xy, meas.toa_s - meas.distance_m / SPEED_OF_LIGHT_M_S, meas.los


def _grid(bm):
    return bm.grid_start_s + bm.grid_step_s * np.arange(bm.log_density.shape[2])


def test_densities_integrate_to_one(office):
    *_, bm = office
    M = bm.num_anchors
    known = bm.known.reshape(M, -1)
    mass = np.exp(bm.log_density.astype(np.float64)).sum(axis=2) * bm.grid_step_s
    # Only the fallback's far tail (weight ε) lies beyond the grid.
    assert np.all(np.abs(mass[known] - 1.0) < 0.02), f"mass range {mass[known].min():.4f}..{mass[known].max():.4f}"


def test_lookup_interpolates_the_table_and_falls_back_outside(office):
    _, plan, _, _, bm = office
    m, cell = 2, int(np.flatnonzero(bm.known[2].ravel())[5])
    nx, ny = bm.bias_s.shape[1:]
    ix, iy = divmod(cell, ny)
    xy = bm.origin_xy_m + (np.array([ix, iy]) + 0.5) * bm.cell_m
    grid = _grid(bm)
    k = 40
    r = np.array([[grid[k]], [0.5 * (grid[k] + grid[k + 1])]])
    got = bm.log_pdf(np.vstack([xy, xy]), r, np.array([m]))[:, 0]
    row = bm.log_density[m, cell].astype(np.float64)
    np.testing.assert_allclose(got, [row[k], 0.5 * (row[k] + row[k + 1])], rtol=0, atol=1e-6)
    # Off the raster: the map-free mixture alone.
    far = np.array([[-50.0, -50.0]])
    f = bm.fallback
    np.testing.assert_allclose(bm.log_pdf(far, np.array([[2e-9]]), np.array([m]))[0, 0],
                               mixture_logpdf(np.array(2e-9), f.sigma_s, f.p_los, f.nlos_bias_mean_s, f.nlos_shape))


def test_lookup_refuses_columns_it_cannot_index(office):
    """The compiled lookup reads rows by anchor index without bounds checks: a residual matrix that
    does not match the anchor indices, or an index past the map's anchors, is an error, not a crash."""
    bm = office[-1]
    xy = np.zeros((4, 2))
    M = bm.num_anchors
    with pytest.raises(InputError, match="residual_s must be"):
        bm.log_pdf(xy, np.zeros((4, M)), np.arange(3 * M))  # e.g. anchor positions passed as indices
    with pytest.raises(InputError, match="residual_s must be"):
        bm.log_pdf(xy, np.zeros(4), np.array([0]))
    with pytest.raises(InputError, match="anchor indices"):
        bm.log_pdf(xy, np.zeros((4, 1)), np.array([M]))
    with pytest.raises(InputError, match="anchor indices"):
        bm.log_pdf(xy, np.zeros((4, 1)), np.array([-1]))
    assert bm.log_pdf(xy, np.zeros((4, 1)), np.array([M - 1])).shape == (4, 1)


def test_los_cells_are_unbiased_and_nlos_cells_late(office):
    *_, bm = office
    known = bm.known
    los_bias = bm.bias_s[known & bm.los]
    nlos_bias = bm.bias_s[known & ~bm.los]
    assert len(los_bias) > 50 and len(nlos_bias) > 20
    # A clear link's detected first path is the direct one: |median| well under a pulse period.
    assert abs(np.median(los_bias)) < 0.3e-9, f"LOS median bias {np.median(los_bias) * 1e9:.2f} ns"
    # Office walls are drywall: the through-wall direct path is detected, late by its slab
    # excess delay (a few tenths of a ns), and later still where it is too weak.
    assert np.median(nlos_bias) > np.median(los_bias) + 0.15e-9, f"NLOS median bias {np.median(nlos_bias) * 1e9:.2f} ns"
    assert np.percentile(nlos_bias, 99) > 1e-9, f"NLOS p99 bias {np.percentile(nlos_bias, 99) * 1e9:.2f} ns"


def test_density_is_calibrated_on_fresh_measurements(office):
    """Fresh receiver draws at new positions: the map's central 90 % intervals cover ~90 %."""
    bm = office[-1]
    xy, residual, _ = _fresh_links(office, np.random.default_rng(11), 300)
    grid = _grid(bm)
    flat, inside = bm.cell_index(xy)
    pit = []
    for m in range(bm.num_anchors):
        r = residual[:, m]
        use = np.isfinite(r) & inside & bm.known[m].ravel()[flat]
        dens = np.exp(bm.log_density[m, flat[use]].astype(np.float64))
        cdf = np.cumsum(dens, axis=1) * bm.grid_step_s
        idx = np.clip(np.searchsorted(grid, r[use]), 0, len(grid) - 1)
        pit.append(cdf[np.arange(use.sum()), idx])
    pit = np.concatenate(pit)
    inside90 = np.mean((pit > 0.05) & (pit < 0.95))
    assert len(pit) > 1000
    assert 0.82 <= inside90 <= 0.97, f"central 90 % intervals cover {inside90:.3f} of {len(pit)} links"


def test_map_density_beats_the_mixture_on_nlos_links(mall):
    """Per blocked link, the map's density explains the fresh measurement better than the generic mixture.

    The mall's concrete and glass give biases of nanoseconds (the office's drywall, tenths).
    """
    bm = mall[-1]
    xy, residual, link_los = _fresh_links(mall, np.random.default_rng(5), 300)
    f = bm.fallback
    gain = {True: [], False: []}
    for m in range(bm.num_anchors):
        r = residual[:, m]
        ok = np.isfinite(r)
        ll_map = bm.log_pdf(xy[ok], r[ok, None], np.array([m]))[:, 0]
        ll_free = mixture_logpdf(r[ok], f.sigma_s, f.p_los, f.nlos_bias_mean_s, f.nlos_shape)
        for los in (True, False):
            gain[los].append((ll_map - ll_free)[link_los[ok, m] == los])
    g_nlos, g_los = np.mean(np.concatenate(gain[False])), np.mean(np.concatenate(gain[True]))
    assert g_nlos > 0.4, f"mean log-likelihood gain on NLOS links {g_nlos:.3f} nats"
    # 1.5 m cells mix clear and blocked samples near shadow edges: a small loss on clear links
    assert g_los > -0.3, f"mean log-likelihood change on LOS links {g_los:.3f} nats"


def test_seeded_and_validated(office):
    building, plan, radio, tracers, _ = office
    kw = dict(radio=radio, cell_m=2.0, samples_per_cell=2, tracers=tracers)
    a = traced_bias_map(building, plan, np.random.default_rng(1), **kw)
    b = traced_bias_map(building, plan, np.random.default_rng(1), **kw)
    np.testing.assert_array_equal(a.log_density, b.log_density)
    for bad in (dict(cell_m=0.0), dict(samples_per_cell=0), dict(outlier_weight=1.0), dict(kernel_sigma_s=-1.0)):
        with pytest.raises(InputError):
            traced_bias_map(building, plan, np.random.default_rng(1), **{**kw, **bad})
    with pytest.raises(InputError, match="no anchors"):
        traced_bias_map(replace(building, anchors=()), plan, np.random.default_rng(1), **kw)


def test_wall_delay_is_marginalised(office):
    """Each sample draws its factor on the walls' excess delay: 0 removes it, 1 is the nominal slab."""
    building, plan, radio, tracers, _ = office
    kw = dict(radio=radio, cell_m=1.0, samples_per_cell=4, tracers=tracers)
    maps = {f: traced_bias_map(building, plan, np.random.default_rng(2), wall_delay_factor=f, **kw)
            for f in ((0.0, 0.0), (1.0, 1.0), (0.0, 1.5))}

    def nlos_median(bm):
        blocked = (bm.known & ~bm.los).reshape(bm.num_anchors, -1)
        return float(np.nanmedian(bm.bias_samples_s[blocked]))

    none, nominal, mixed = (nlos_median(maps[f]) for f in ((0.0, 0.0), (1.0, 1.0), (0.0, 1.5)))
    # drywall: a few tenths of a ns per penetrated wall, and nothing of it without the slab term
    assert nominal > none + 0.15e-9, f"NLOS median bias {none * 1e9:.2f} ns without, {nominal * 1e9:.2f} ns with"
    assert none < mixed < nominal, f"marginal median {mixed * 1e9:.2f} ns outside [{none * 1e9:.2f}, {nominal * 1e9:.2f}]"
    for bad in ((-0.1, 1.0), (1.5, 1.0), (0.0, np.inf)):
        with pytest.raises(InputError, match="wall_delay_factor"):
            traced_bias_map(building, plan, np.random.default_rng(1), wall_delay_factor=bad, **kw)


def test_wall_loss_is_marginalised(office):
    """Each sample draws an extra loss per penetrated wall: where it buries the through-wall direct path
    the detector takes a later arrival (or nothing), so NLOS cells detect less and later; LOS cells keep
    their unbiased first path."""
    building, plan, radio, tracers, _ = office
    kw = dict(radio=radio, cell_m=1.0, samples_per_cell=4, tracers=tracers, wall_delay_factor=(1.0, 1.0))
    nominal = traced_bias_map(building, plan, np.random.default_rng(2), wall_loss_db=(0.0, 0.0), **kw)
    lossy = traced_bias_map(building, plan, np.random.default_rng(2), wall_loss_db=(40.0, 40.0), **kw)
    blocked = (nominal.known & ~nominal.los).reshape(nominal.num_anchors, -1)
    clear = (nominal.known & nominal.los).reshape(nominal.num_anchors, -1)
    late = lambda bm, sel: float(np.nanpercentile(bm.bias_samples_s[sel], 75))
    found = lambda bm, sel: float(np.mean(np.isfinite(bm.bias_samples_s[sel])))
    assert late(lossy, blocked) > late(nominal, blocked) + 1e-9, (late(nominal, blocked), late(lossy, blocked))
    assert found(lossy, blocked) < found(nominal, blocked)
    assert abs(np.nanmedian(lossy.bias_samples_s[clear]) - np.nanmedian(nominal.bias_samples_s[clear])) < 0.05e-9
    for bad in ((-1.0, 10.0), (20.0, 10.0), (0.0, np.inf)):
        with pytest.raises(InputError, match="wall_loss_db"):
            traced_bias_map(building, plan, np.random.default_rng(1), wall_loss_db=bad, **kw)


def test_through_wall_reflections_complete_the_thin_wall_world(office):
    """The thin-wall hypothesis's second trace adds exactly the reflections that pass a wall: with the first
    trace's paths they are the tracer's ``transmission="all"`` set, nothing twice, nothing missing, at every
    point the anchor does not see (where it does, the second trace is skipped), one wall per path."""
    building, plan, radio, tracers, _ = office
    anchor = building.anchors[0]
    xy = free_space_points(plan, 300, np.random.default_rng(4), clearance_m=0.1)
    pts = np.column_stack([xy, np.full(len(xy), building.tracking_height_m)])
    tracer = tracers[anchor.id]
    a = anchor.position_m
    first = tracer.trace(a, pts, max_order=1, transmission="direct", diffraction=False)
    extra = _through_wall_reflections(tracer, a, pts, 1, first)
    whole = tracer.trace(a, pts, max_order=1, transmission="all", max_transmissions=1, diffraction=False)
    assert len(extra) > 0 and np.all(extra.num_transmissions == 1) and np.all(extra.order == 1)
    seen = np.zeros(len(pts), dtype=bool)
    seen[first.rx_index[first.los]] = True
    assert 0 < seen.sum() < len(pts) and not np.any(seen[extra.rx_index])
    blind = lambda p: p.select(~seen[p.rx_index]).sorted()
    both = concatenate([first, extra])
    both = blind(both.select(both.num_transmissions <= 1))  # the "all" trace's one wall per path
    want = blind(whole)
    assert len(both) == len(want)
    np.testing.assert_array_equal(both.rx_index, want.rx_index)
    np.testing.assert_allclose(both.delay_s, want.delay_s, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.abs(both.gain), np.abs(want.gain), rtol=1e-12)

    # behind a wall the reflections through it overlap the through-wall direct path's pulse (they trail it by
    # less than a pulse off the anchor room's walls) and pull its detection late; the points the anchor
    # sees keep their unbiased first path
    kw = {"radio": radio, "cell_m": 1.0, "samples_per_cell": 4, "tracers": tracers, "wall_delay_factor": (0.0, 0.0)}
    direct = traced_bias_map(building, plan, np.random.default_rng(2), **kw)
    same = traced_bias_map(building, plan, np.random.default_rng(2), through_wall_order=0, **kw)
    np.testing.assert_array_equal(direct.bias_samples_s, same.bias_samples_s)
    beyond = traced_bias_map(building, plan, np.random.default_rng(2), through_wall_order=1, **kw)
    blocked = (direct.known & ~direct.los).reshape(direct.num_anchors, -1)
    clear = (direct.known & direct.los).reshape(direct.num_anchors, -1)
    late = lambda bm: float(np.nanpercentile(bm.bias_samples_s[blocked], 75))
    assert late(beyond) > late(direct) + 0.1e-9, (late(direct), late(beyond))
    assert abs(np.nanmedian(beyond.bias_samples_s[clear]) - np.nanmedian(direct.bias_samples_s[clear])) < 0.05e-9
    for bad in (-1, 1.5, True):
        with pytest.raises(InputError, match="through_wall_order"):
            traced_bias_map(building, plan, np.random.default_rng(1), through_wall_order=bad, **kw)
