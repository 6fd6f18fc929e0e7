"""The builder of the traced first-arrival density (:class:`~raytrack.tracking.tracedmap.TracedBiasMap`).

For every cell of a raster over the free space, ``samples_per_cell`` points are drawn
uniformly inside the cell (in free space), each is traced with the anchor as
transmitter, and its first path is detected on the *noisy* band-limited CIR by the same
detector and link budget as the receiver (``raytrack.channel.toa``). The cell's bias
``b = τ̂ − d/c`` is then a set of samples — several positions and noise realisations, so
the spread within the cell and the detector's misses of weak through-wall paths are in
it; the share of samples detected is the cell's detection probability.
:func:`~raytrack.tracking.tracedmap.tabulate_traced_map` turns them into eq. (1) of
:mod:`raytrack.tracking.tracedmap`, the density the particle filter weighs with.

The walls' excess group delay (``Paths.excess_delay_s``, the slab term of a penetrated
wall) is the least certain part of the prediction: it scales with ``√ε_r`` and the
thickness, both known to tens of per cent at best, and a thin-wall simulator (Sionna RT)
leaves it out entirely. Each sample point therefore draws its own factor
``f ~ U(wall_delay_factor)`` on that delay — the density is marginalised over the
wall-delay uncertainty instead of trusting the nominal slab. :func:`traced_bias_maps`
builds one density per hypothesis about that delay from one trace, for a track to choose
among online (:mod:`raytrack.tracking.walldelay`); :func:`traced_band_maps` builds them for
the stated receiver bandwidth and its neighbours, again from the same trace
(:mod:`raytrack.tracking.receiverband`).

A wall's loss is as uncertain as its delay, and it decides more: where the through-wall
direct path falls more than the detector's search-back window below a reflection, the
receiver reports the reflection, nanoseconds late. A slab of the map's material is
homogeneous; a real wall holds studs, wiring and foil, and another simulator may not find
the refracted path at all (along the office's walk, Sionna RT finds no direct path from
anchor A1 on 65 of 300 epochs where raytrack traces one through plasterboard, a few dB
down). The thin-wall hypothesis therefore also draws an extra loss per penetrated wall for
each sample point (:data:`WALL_LOSS_DB`), so its density holds the late arrivals and the
misses a lossier wall makes; the marginal and the nominal hypotheses keep the slabs' loss.

What the receiver reports behind a wall is then often not the map's next path either. The
map's tracer lets only the direct segment through walls (``transmission="direct"``), so once
the direct path is lost its next arrival is a reflection inside the tag's own room; a world
whose walls pass every ray (Sionna RT's, a real building's) also delivers the reflections off
the walls of the anchor's room or the corridor *through* the partition, earlier than those.
The thin-wall hypothesis therefore also holds those paths, up to :data:`THROUGH_WALL_ORDER`
reflections through one wall, from a second trace of that order that lets every segment through
walls (without diffraction: the shadow's arrivals are already in the first trace), at the sample
points the anchor does not see.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from raytrack.channel.toa import measure_toa
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.geometry.building import Building
from raytrack.simulation.measurements import RadioConfig
from raytrack.tracing import Paths, Tracer
from raytrack.tracing.paths import concatenate
from raytrack.tracking.receiverband import BANDWIDTH_FACTORS, BandMaps
from raytrack.tracking.tracedkernels import NEIGHBOUR_STEPS
from raytrack.tracking.tracedmap import TracedBiasMap, check_kernel, tabulate_traced_map
from raytrack.tracking.walldelay import WallDelayMaps

__all__ = ["BandMaps", "TracedBiasMap", "WallDelayMaps", "traced_band_maps", "traced_bias_map", "traced_bias_maps"]


WALL_DELAY_HYPOTHESES = ((0.0, 0.0), (0.0, 1.5), (1.0, 1.0))
"""The walls' delay hypotheses of :func:`traced_bias_maps`: none (a thin-wall world), the marginal
over ``f ~ U(0, 1.5)`` (where a track starts), the nominal slab."""

WALL_LOSS_DB = ((0.0, 20.0), (0.0, 0.0), (0.0, 0.0))
"""Per hypothesis of :data:`WALL_DELAY_HYPOTHESES`, the range of the extra loss (dB) each sample point draws
per penetrated wall: the thin-wall world doubts the slabs' loss as well as their delay; the marginal (where a
track starts) and the nominal hypotheses keep the slabs' loss. A lossy start cost raytrack's own office, whose
walls are the map's, more than it gained elsewhere (``benchmarks/bench_mismatch.py``, seeds 0–2: with the
250 MHz receiver 0.124 m against 0.119 m)."""

THROUGH_WALL_ORDER = (2, 0, 0)
"""Per hypothesis of :data:`WALL_DELAY_HYPOTHESES`, the most reflections a path that penetrates a wall may
have besides the direct path (0: only the direct segment passes walls, the tracer's ``transmission="direct"``).
The thin-wall world also passes the reflections off the walls beyond a partition (see the module doc)."""


def traced_bias_maps(building: Building, floor_plan, rng: np.random.Generator, *,
                     hypotheses: tuple = WALL_DELAY_HYPOTHESES, start: int = 1,
                     wall_loss_db: tuple | None = WALL_LOSS_DB,
                     through_wall_order: tuple | None = THROUGH_WALL_ORDER, **options) -> WallDelayMaps:
    """:func:`traced_bias_map` for each wall-delay factor range of ``hypotheses``, from one trace.

    The sample points, their paths and the anchors are shared; each hypothesis has its own
    detections (its delays, its noise draws). ``wall_loss_db``: one extra-loss range per hypothesis
    (:data:`WALL_LOSS_DB`; None: none); ``through_wall_order``: one order per hypothesis
    (:data:`THROUGH_WALL_ORDER`; None: 0 for all). ``options`` are :func:`traced_bias_map`'s.
    """
    if "wall_delay_factor" in options:
        raise InputError("traced_bias_maps takes hypotheses=, not wall_delay_factor=")
    ranges = tuple((float(lo), float(hi)) for lo, hi in hypotheses)
    maps = _traced(building, floor_plan, rng, ranges, (1.0,), wall_loss_db=wall_loss_db,
                   through_wall_order=through_wall_order, **options)[0]
    return WallDelayMaps(maps=tuple(maps), factors=ranges, start=int(start))


def traced_band_maps(building: Building, floor_plan, rng: np.random.Generator, *,
                     bandwidth_factors: tuple = BANDWIDTH_FACTORS, bandwidth_start: int = 1,
                     hypotheses: tuple = WALL_DELAY_HYPOTHESES, start: int = 1,
                     wall_loss_db: tuple | None = WALL_LOSS_DB,
                     through_wall_order: tuple | None = THROUGH_WALL_ORDER, **options) -> BandMaps:
    """:func:`traced_bias_maps` at each of ``bandwidth_factors`` × the radio's bandwidth, from one trace.

    Each bandwidth detects the same traced paths with its own pulse and its own noise power
    (thermal noise scales with the bandwidth); the wall-delay factors each sample point
    draws are shared. ``bandwidth_start`` indexes the factor a track starts from (the
    stated receiver's, 1.0); the other arguments are :func:`traced_bias_maps`'.
    """
    if "wall_delay_factor" in options:
        raise InputError("traced_band_maps takes hypotheses=, not wall_delay_factor=")
    factors = tuple(float(f) for f in bandwidth_factors)
    if not factors or not all(np.isfinite(f) and f > 0 for f in factors) or list(factors) != sorted(set(factors)):
        raise InputError(f"bandwidth_factors must be distinct, finite, > 0 and increasing, got {bandwidth_factors}")
    ranges = tuple((float(lo), float(hi)) for lo, hi in hypotheses)
    radio = options.pop("radio", None) or RadioConfig()
    per_band = _traced(building, floor_plan, rng, ranges, factors, radio=radio,
                       wall_loss_db=wall_loss_db, through_wall_order=through_wall_order, **options)
    bands = tuple(WallDelayMaps(maps=tuple(maps), factors=ranges, start=int(start)) for maps in per_band)
    return BandMaps(bands=bands, bandwidths_hz=tuple(radio.bandwidth_hz * f for f in factors),
                    start=int(bandwidth_start))


def traced_bias_map(building: Building, floor_plan, rng: np.random.Generator, *,
                    wall_delay_factor: tuple[float, float] = (0.0, 1.5),
                    wall_loss_db: tuple[float, float] = (0.0, 0.0), through_wall_order: int = 0,
                    **options) -> TracedBiasMap:
    """Trace and detect ``samples_per_cell`` points per raster cell for every anchor.

    Parameters
    ----------
    building : Building
    floor_plan : FloorPlan
        Sample points lie in its free space, ``clearance_m`` from any wall.
    rng : numpy.random.Generator
        Sample positions and receiver noise.
    radio : RadioConfig
        The receiver's link budget and detector (the measurements' own); default
        ``RadioConfig()``. Its ``toa_jitter_s`` is not simulated: the kernel stands for it.
    cell_m : float
        Raster resolution.
    samples_per_cell : int
        Positions (each with its own noise draw) per cell.
    kernel_sigma_s : float
        σ_k of eq. (1): timing noise beyond the simulated detector.
    tracers : dict, optional
        ``{anchor_id: Tracer}`` to reuse (image trees are cached per anchor); only with
        the building's own anchors.
    outlier_weight : float
        ε of eq. (1), in (0, 1).
    min_samples : int
        Detected samples a cell needs for a density of its own.
    snr_db : float, optional
        Receiver noise relative to each link's strongest path (an AGC-normalised
        receiver, ``measure_toa(snr_db=...)``) instead of the radio's link budget.
    anchors_m : (M, 3) float64, optional
        Anchor positions (a log's own); default the building's anchors.
    progress : callable, optional
        ``progress(done, total)`` after each anchor.
    spatial_weight : float
        β of the neighbour blending, eq. (2) of :mod:`raytrack.tracking.tracedmap` (cells
        that a wall separates are not blended); 0 turns it off.
    wall_delay_factor : (float, float)
        Bounds of the uniform factor each sample point draws on its paths' wall excess delay
        (see the module doc); ``(1, 1)`` trusts the nominal slabs.
    wall_loss_db : (float, float)
        Bounds (dB) of the uniform extra loss each sample point draws per penetrated wall (see
        the module doc); ``(0, 0)`` trusts the slabs' loss.
    through_wall_order : int
        Most reflections a path that penetrates walls may have besides the direct path (see
        the module doc); 0 lets only the direct segment through walls.
    """
    return _traced(building, floor_plan, rng, (tuple(wall_delay_factor),), (1.0,),
                   wall_loss_db=(tuple(wall_loss_db),), through_wall_order=(through_wall_order,),
                   **options)[0][0]


def _traced(building: Building, floor_plan, rng: np.random.Generator, ranges: tuple, band_factors: tuple, *,
            radio: RadioConfig | None = None, cell_m: float = 0.5, samples_per_cell: int = 8,
            kernel_sigma_s: float = 1e-9, height_m: float | None = None, tracers: dict | None = None,
            clearance_m: float = 0.05, outlier_weight: float = 0.03, min_samples: int = 2,
            snr_db: float | None = None, anchors_m: np.ndarray | None = None, progress=None,
            spatial_weight: float = 0.5, wall_loss_db: tuple | None = None,
            through_wall_order: tuple | None = None) -> list[list[TracedBiasMap]]:
    """Per factor of ``band_factors`` on the radio's bandwidth, one traced map per wall-delay factor range
    of ``ranges``; the options and their defaults of :func:`traced_bias_map` and
    :func:`traced_bias_maps` (documented there) are these."""
    if not cell_m > 0:
        raise InputError(f"cell_m must be > 0, got {cell_m}")
    if samples_per_cell < 1:
        raise InputError(f"samples_per_cell must be >= 1, got {samples_per_cell}")
    check_kernel(kernel_sigma_s, outlier_weight)
    if not ranges:
        raise InputError("no wall-delay factor range given")
    for r in ranges:
        _checked_range("wall_delay_factor", r)
    losses = _loss_ranges(wall_loss_db, len(ranges))
    orders = _through_wall_orders(through_wall_order, len(ranges))
    if anchors_m is None:
        if not building.anchors:
            raise InputError(f"{building.name}: no anchors")
        keys: list = [a.id for a in building.anchors]
        positions = building.anchor_positions_m()
    else:
        positions = np.asarray(anchors_m, dtype=np.float64).reshape(-1, 3)
        keys = [None] * len(positions)  # not the building's anchors: no tracer to reuse
        if not len(positions) or not np.all(np.isfinite(positions)):
            raise InputError(f"anchors_m must be (M >= 1, 3) finite, got shape {np.shape(anchors_m)}")
    radio = radio or RadioConfig()
    h = building.tracking_height_m if height_m is None else float(height_m)
    minx, miny, maxx, maxy = floor_plan.free_space.bounds
    nx = max(int(np.ceil((maxx - minx) / cell_m)), 1)
    ny = max(int(np.ceil((maxy - miny) / cell_m)), 1)
    C, J = nx * ny, int(samples_per_cell)
    ix, iy = np.divmod(np.arange(C), ny)
    corner = np.column_stack([minx + ix * cell_m, miny + iy * cell_m])
    xy = (corner[:, None, :] + rng.uniform(0.0, cell_m, (C, J, 2))).reshape(-1, 2)
    ok = floor_plan.contains(xy) & (floor_plan.distance_to_wall(xy) > clearance_m)
    M, K, B = len(positions), len(ranges), len(band_factors)
    bias = np.full((B, K, M, C * J), np.nan)
    los = np.zeros((M, C * J), dtype=bool)
    tried = np.zeros((M, C * J), dtype=bool)
    cfg = radio.trace_config()
    reach = min(max(orders), cfg.max_order)  # a radio that traces no reflections gets none through walls
    receivers = [replace(radio, bandwidth_hz=radio.bandwidth_hz * f) for f in band_factors]
    # each receiver's noise level (thermal noise scales with its bandwidth), or the AGC's SNR
    levels = [{"noise_power": rx.noise_power_relative()} if snr_db is None else {"snr_db": float(snr_db)}
              for rx in receivers]
    pts = np.column_stack([xy, np.full(len(xy), h)])
    shared: Tracer | None = None  # one scene, an image tree cached per anchor
    # the extra losses draw from a stream of their own: the detections of hypotheses without one are those
    # of a map built without any
    loss_rng = rng.spawn(1)[0] if any(hi > 0 for _, hi in losses) else None
    for m, (key, anchor_m) in enumerate(zip(keys, positions)):
        use = ok & (np.linalg.norm(pts - anchor_m, axis=1) > 1e-2)  # the tracer rejects coincident points
        idx = np.flatnonzero(use)
        tracer = (tracers or {}).get(key) if key is not None else None
        if tracer is None:
            shared = shared or Tracer(building, cfg, cache_size=max(16, M))
            tracer = shared
        traced = tracer.trace(anchor_m, pts[idx], **radio.trace_fields())  # the radio decides, not the tracer
        beyond = _through_wall_reflections(tracer, anchor_m, pts[idx], reach, traced) if reach else None
        distance_s = np.linalg.norm(pts[idx] - anchor_m, axis=1) / SPEED_OF_LIGHT_M_S
        # one uniform draw per sample point, shared by the hypotheses' loss ranges
        u = loss_rng.uniform(0.0, 1.0, len(idx)) if loss_rng is not None else None
        for k, (f_lo, f_hi) in enumerate(ranges):
            paths = traced
            if orders[k] and beyond is not None:
                paths = concatenate([traced, beyond.select(beyond.order <= orders[k])])
            l_lo, l_hi = losses[k]
            if l_hi > 0:  # every penetrated wall of a path loses the sample point's extra loss
                extra_db = (l_lo + (l_hi - l_lo) * u[paths.rx_index]) * paths.num_transmissions
                paths = replace(paths, gain=paths.gain * 10.0 ** (-extra_db / 20.0))
            if (f_lo, f_hi) != (1.0, 1.0):
                f = rng.uniform(f_lo, f_hi, len(idx))[paths.rx_index]
                extra = (f - 1.0) * paths.excess_delay_s  # τ = L/c + f·Δτ_wall
                paths = replace(paths, delay_s=paths.delay_s + extra, excess_delay_s=paths.excess_delay_s + extra)
            for band, (rx, level) in enumerate(zip(receivers, levels)):
                toa = measure_toa(paths, len(idx), bandwidth_hz=rx.bandwidth_hz, rng=rng, method=rx.detection,  # type: ignore[arg-type]
                                  threshold_db=rx.threshold_db, **level)
                bias[band, k, m, idx] = toa.toa_s - distance_s
        los[m, idx] = toa.los  # geometry: a direct path exists, whatever the receiver
        tried[m, idx] = True
        if progress is not None:
            progress(m + 1, M)
    valid = ok.reshape(C, J)
    los_frac = np.sum(los.reshape(M, C, J) & valid, axis=2) / np.maximum(valid.sum(axis=1), 1)
    attempts = tried.reshape(M, C, J).sum(axis=2)
    links = neighbour_links(floor_plan, xy.reshape(C, J, 2), valid, nx, ny)
    return [[tabulate_traced_map(np.array([minx, miny]), float(cell_m), bias[band, k].reshape(M, C, J),
                                 (los_frac > 0.5).reshape(M, nx, ny), attempts.reshape(M, nx, ny),
                                 kernel_sigma_s, outlier_weight, min_samples=min_samples, connected=links,
                                 spatial_weight=spatial_weight) for k in range(K)] for band in range(B)]


def _loss_ranges(wall_loss_db, count: int) -> tuple:
    """``wall_loss_db`` as one checked ``(low, high)`` dB range per wall-delay hypothesis (None: no extra loss)."""
    if wall_loss_db is None:
        return ((0.0, 0.0),) * count
    ranges = tuple(_checked_range("wall_loss_db", r) for r in wall_loss_db)
    if len(ranges) != count:
        raise InputError(f"wall_loss_db needs one (low, high) range per wall-delay hypothesis ({count}), "
                         f"got {len(ranges)}")
    return ranges


def _through_wall_reflections(tracer: Tracer, anchor_m: np.ndarray, rx_m: np.ndarray, order: int,
                              first: Paths) -> Paths:
    """The paths of up to ``order`` reflections that penetrate a wall, with every segment free to pass walls
    (the direct path and the wall-free reflections are ``first``'s, the trace of ``rx_m``). Only the
    receivers ``first`` finds no line of sight to: behind the anchor's walls these paths come before the
    tag room's own reflections; with the direct path in sight they come after it, where the detector's
    first arrival is decided already (and tracing them would cost more than the first trace). One wall
    each: a second costs its loss again, and tracing it half as much again as the whole first trace
    (``raytrack track``'s map 25.6 s against 21.0 s; on Sionna RT's office no better: 0.99× and 0.98× the
    map-free PF against 0.91× and 1.02×, ``benchmarks/bench_sionna_logs.py``)."""
    blocked = np.ones(len(rx_m), dtype=bool)
    blocked[first.rx_index[first.los]] = False
    rows = np.flatnonzero(blocked)
    if len(rows) == 0:
        return first.select(np.zeros(len(first), dtype=bool))
    extra = tracer.trace(anchor_m, rx_m[rows], max_order=int(order), transmission="all", max_transmissions=1,
                         diffraction=False, scattering=False)
    return extra.select((extra.num_transmissions > 0) & (extra.order > 0)).on_receivers(rx_m, rows)


def _through_wall_orders(through_wall_order, count: int) -> tuple:
    """``through_wall_order`` as one checked non-negative int per wall-delay hypothesis (None: 0 for all)."""
    if through_wall_order is None:
        return (0,) * count
    orders = tuple(through_wall_order)
    if len(orders) != count or not all(isinstance(o, (int, np.integer)) and not isinstance(o, bool) and o >= 0
                                       for o in orders):
        raise InputError(f"through_wall_order needs one integer >= 0 per wall-delay hypothesis ({count}), "
                         f"got {through_wall_order!r}")
    return tuple(int(o) for o in orders)


def _checked_range(name: str, r) -> tuple[float, float]:
    """``r`` as a finite ``(low, high)`` with ``0 <= low <= high``, or an InputError naming ``name``."""
    values = tuple(float(v) for v in r)
    if len(values) != 2 or not (np.all(np.isfinite(values)) and 0.0 <= values[0] <= values[1]):
        raise InputError(f"{name} must be finite, 0 <= low <= high, got {r}")
    return values


def neighbour_links(floor_plan, xy: np.ndarray, valid: np.ndarray, nx: int, ny: int) -> np.ndarray:
    """``(4, nx, ny)`` bool: no wall between the free-space centroid of a cell and that of each
    neighbour in :data:`~raytrack.tracking.tracedkernels.NEIGHBOUR_STEPS` (False where either has no
    free sample)."""
    w = valid.astype(np.float64)
    count = w.sum(axis=1)
    centroid = np.where(count[:, None] > 0, (xy * w[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None], np.nan)
    centroid = centroid.reshape(nx, ny, 2)
    links = np.zeros((4, nx, ny), dtype=bool)
    for k, (dx, dy) in enumerate(NEIGHBOUR_STEPS):
        i0, i1 = 0, nx - dx
        j0, j1 = max(-dy, 0), ny - max(dy, 0)
        a = centroid[i0:i1, j0:j1].reshape(-1, 2)
        b = centroid[i0 + dx:i1 + dx, j0 + dy:j1 + dy].reshape(-1, 2)
        both = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
        ok = np.zeros(len(a), dtype=bool)
        if both.any():
            ok[both] = ~np.asarray(floor_plan.crosses_wall(a[both], b[both]), dtype=bool)
        links[k, i0:i1, j0:j1] = ok.reshape(i1 - i0, j1 - j0)
    return links
