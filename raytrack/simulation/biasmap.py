"""A map-aware TOA likelihood from the ray tracer: per anchor and raster cell, the density
of the first-arrival bias the receiver would report there.

For every cell of a raster over the free space, ``samples_per_cell`` points are drawn
uniformly inside the cell (in free space), each is traced with the anchor as
transmitter, and its first path is detected on the *noisy* band-limited CIR by the same
detector and link budget as the receiver (``raytrack.channel.toa``). The cell's bias
``b = τ̂ − d/c`` is then a set of samples — several positions and noise realisations, so
the spread within the cell and the detector's misses of weak through-wall paths are in
it — turned into a density by a Gaussian kernel of the timing noise the simulation does
not model (clock jitter; the trackers' LOS σ):

    p(r | cell) = (1 − ε) · (1/J) Σ_j N(r; b_j, σ_k²) + ε · p_free(r)              (1)

with ``p_free`` the map-free LOS/NLOS mixture as a floor for what the map misses
(people, furniture, a wrong map). Tabulated on a residual grid, eq. (1) costs one
gather per particle and anchor: :meth:`TracedBiasMap.toa_logpdf` is the hook that
:class:`raytrack.tracking.measurement.MeasurementModel` uses instead of its generic
mixture. The LOS state per cell (majority of the samples) is kept for the LOS-hook
interface (``expected_bias_all``), used by the RSS term and by plots.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from raytrack.channel.toa import measure_toa
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.geometry.building import Building
from raytrack.simulation.measurements import RadioConfig
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracking.measurement import ToaModel, gaussian_logpdf, mixture_logpdf

MAX_GRID = 512
"""Residual grid points per density (bounds memory: anchors × cells × grid float32)."""
GRID_QUANTILE = 5e-4
"""The residual grid spans the samples' quantiles ``[q, 1 − q]`` ± 6 kernels."""


@dataclass(frozen=True, eq=False)
class TracedBiasMap:
    """Rasterised first-arrival bias densities per anchor (a LOS hook with a TOA density).

    Attributes
    ----------
    origin_xy_m : (2,) float64 — lower-left corner of the raster
    cell_m : float
    bias_s : (M, nx, ny) float64 — median detected bias per cell (NaN: unknown cell)
    los : (M, nx, ny) bool — most samples of the cell were in line of sight
    grid_start_s, grid_step_s : float
        Residual grid of ``log_density``: ``start + step · arange(G)``.
    log_density : (M, nx·ny, G) float32
        Eq. (1) in log form on the grid; rows of unknown cells hold ``log p_free``.
    known : (M, nx, ny) bool
        The cell has enough detected samples for eq. (1); elsewhere ``fallback`` alone.
    fallback : ToaModel
        The map-free mixture ``p_free`` (its σ is the kernel σ).
    outlier_weight : float
        ε of eq. (1).
    samples : (M, nx, ny) int64 — detected samples behind each cell's density
    bias_samples_s : (M, nx·ny, J) float64 — the detected biases themselves (NaN: none)
    p_los_clear, p_los_blocked : float
        LOS probability reported by the LOS-hook interface for LOS / NLOS cells.
    min_bias_s : float
        Floor on the NLOS mean reported by the LOS-hook interface.
    """

    origin_xy_m: np.ndarray
    cell_m: float
    bias_s: np.ndarray
    los: np.ndarray
    grid_start_s: float
    grid_step_s: float
    log_density: np.ndarray
    known: np.ndarray
    fallback: ToaModel
    outlier_weight: float
    samples: np.ndarray
    bias_samples_s: np.ndarray
    p_los_clear: float = 0.95
    p_los_blocked: float = 0.05
    min_bias_s: float = 0.3e-9

    @property
    def num_anchors(self) -> int:
        return int(self.bias_s.shape[0])

    def with_kernel(self, kernel_sigma_s: float, outlier_weight: float | None = None) -> "TracedBiasMap":
        """The same traced samples with another kernel σ (and ε): no tracing."""
        eps = self.outlier_weight if outlier_weight is None else float(outlier_weight)
        _check_kernel(kernel_sigma_s, eps)
        return _assemble(self.origin_xy_m, self.cell_m, self.bias_samples_s, self.los, self.known, self.bias_s,
                         self.samples, kernel_sigma_s, eps)

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell index ``(n,)`` of ``(n, 2)`` points and whether each is on the raster."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        nx, ny = self.bias_s.shape[1:]
        ix = np.floor((xy[:, 0] - self.origin_xy_m[0]) / self.cell_m).astype(np.int64)
        iy = np.floor((xy[:, 1] - self.origin_xy_m[1]) / self.cell_m).astype(np.int64)
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        return np.clip(ix, 0, nx - 1) * ny + np.clip(iy, 0, ny - 1), inside

    def lookup(self, xy: np.ndarray, anchor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest-cell ``(median bias_s, los, known)`` of one anchor for ``(n, 2)`` points."""
        flat, inside = self.cell_index(xy)
        known = inside & self.known[anchor].ravel().take(flat)
        return self.bias_s[anchor].ravel().take(flat), self.los[anchor].ravel().take(flat), known

    # -- LOS-hook interface (``MeasurementModel.los_hook``) ----------------------------
    def _hook_values(self, bias, los, known):
        p_los = np.where(known, np.where(los, self.p_los_clear, self.p_los_blocked), 0.5)
        mean = np.where(known & ~los, np.maximum(np.nan_to_num(bias), self.min_bias_s), 3 * self.min_bias_s)
        return mean, p_los

    def __call__(self, xy: np.ndarray, anchor: int) -> tuple[np.ndarray, np.ndarray]:
        return self._hook_values(*self.lookup(xy, anchor))

    def expected_bias_all(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All anchors at once: ``(mean_bias_s (n, M), p_los (n, M))``."""
        flat, inside = self.cell_index(xy)
        M = self.num_anchors
        bias = self.bias_s.reshape(M, -1)[:, flat].T
        los = self.los.reshape(M, -1)[:, flat].T
        known = inside[:, None] & self.known.reshape(M, -1)[:, flat].T
        return self._hook_values(bias, los, known)

    # -- the TOA density, eq. (1) ------------------------------------------------------
    def toa_logpdf(self, xy: np.ndarray, residual_s: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        """``log p(r | x)`` of TOA residuals ``r = τ̂ − d(x)/c``.

        Parameters
        ----------
        xy : (n, 2) float64 — hypotheses
        residual_s : (n, K) float64
        anchors : (K,) int — anchor index of each column

        Returns
        -------
        (n, K) float64; linear interpolation of the tabulated eq. (1), the fallback
        mixture in unknown cells, ``log ε + log p_free`` beyond the grid.
        """
        anchors = np.asarray(anchors, dtype=np.int64).reshape(-1)
        r = np.asarray(residual_s, dtype=np.float64)
        flat, inside = self.cell_index(xy)
        M, C, G = self.log_density.shape
        pos = (r - self.grid_start_s) / self.grid_step_s
        i0 = np.clip(pos, 0, G - 2).astype(np.int64)  # truncation is floor for the non-negative
        w = np.clip(pos - i0, 0.0, 1.0)
        base = (anchors[None, :] * C + flat[:, None]) * G + i0
        table = self.log_density.reshape(-1)
        lo = table.take(base).astype(np.float64)
        out = lo + w * (table.take(base + 1) - lo)  # unknown cells' rows hold p_free itself
        odd = np.flatnonzero(~(inside[:, None] & (pos >= 0.0) & (pos <= G - 1)))  # off the raster or the grid
        if len(odd):
            f = self.fallback
            rows, cols = np.divmod(odd, len(anchors))
            free = mixture_logpdf(r.reshape(-1)[odd], f.sigma_s, f.p_los, f.nlos_bias_mean_s, f.nlos_shape)
            known = inside[rows] & self.known.reshape(M, -1)[anchors[cols], flat[rows]]
            out.reshape(-1)[odd] = np.where(known, np.log(self.outlier_weight) + free, free)
        return out


def _kde_log_density(samples: np.ndarray, grid: np.ndarray, sigma: float, eps: float, fallback: ToaModel) -> np.ndarray:
    """Eq. (1) on ``grid`` for ``(C, J)`` samples (NaN = none): ``(C, G)`` float32.

    Summed in the log domain: far from every sample (a rare false alarm stretches the
    grid) both terms underflow in linear form.
    """
    n = np.sum(np.isfinite(samples), axis=1)
    log_acc = np.full((len(samples), len(grid)), -np.inf)
    for j in range(samples.shape[1]):  # J is a handful: one (C, G) pass per sample slot
        b = samples[:, j]
        ok = np.isfinite(b)
        log_acc[ok] = np.logaddexp(log_acc[ok], gaussian_logpdf(grid[None, :] - b[ok, None], sigma))
    with np.errstate(divide="ignore"):
        log_acc -= np.log(np.maximum(n, 1))[:, None]
    free = mixture_logpdf(grid, sigma, fallback.p_los, fallback.nlos_bias_mean_s, fallback.nlos_shape)
    return np.logaddexp(np.log1p(-eps) + log_acc, np.log(eps) + free[None, :]).astype(np.float32)


def traced_bias_map(
    building: Building,
    floor_plan,
    rng: np.random.Generator,
    *,
    radio: RadioConfig | None = None,
    cell_m: float = 0.5,
    samples_per_cell: int = 8,
    kernel_sigma_s: float = 1e-9,
    height_m: float | None = None,
    tracers: dict | None = None,
    clearance_m: float = 0.05,
    outlier_weight: float = 0.03,
    min_samples: int = 2,
    snr_db: float | None = None,
) -> TracedBiasMap:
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
        ``{anchor_id: Tracer}`` to reuse (image trees are cached per anchor).
    outlier_weight : float
        ε of eq. (1), in (0, 1).
    min_samples : int
        Detected samples a cell needs for a density of its own.
    snr_db : float, optional
        Receiver noise relative to each link's strongest path (an AGC-normalised
        receiver, ``measure_toa(snr_db=...)``) instead of the radio's link budget.
    """
    if not cell_m > 0:
        raise InputError(f"cell_m must be > 0, got {cell_m}")
    if samples_per_cell < 1:
        raise InputError(f"samples_per_cell must be >= 1, got {samples_per_cell}")
    _check_kernel(kernel_sigma_s, outlier_weight)
    if not building.anchors:
        raise InputError(f"{building.name}: no anchors")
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
    M = len(building.anchors)
    bias = np.full((M, C * J), np.nan)
    los = np.zeros((M, C * J), dtype=bool)
    cfg = TraceConfig(max_order=radio.max_order, frequency_hz=radio.frequency_hz, transmission=radio.transmission)
    noise = radio.noise_power_relative()
    pts = np.column_stack([xy, np.full(len(xy), h)])
    for m, anchor in enumerate(building.anchors):
        use = ok & (np.linalg.norm(pts - anchor.position_m, axis=1) > 1e-2)  # the tracer rejects coincident points
        idx = np.flatnonzero(use)
        tracer = (tracers or {}).get(anchor.id) or Tracer(building, cfg)
        paths = tracer.trace(anchor.position_m, pts[idx])
        level = {"noise_power": noise} if snr_db is None else {"snr_db": float(snr_db)}
        toa = measure_toa(paths, len(idx), bandwidth_hz=radio.bandwidth_hz, rng=rng, method=radio.detection,  # type: ignore[arg-type]
                          threshold_db=radio.threshold_db, **level)
        bias[m, idx] = toa.toa_s - np.linalg.norm(pts[idx] - anchor.position_m, axis=1) / SPEED_OF_LIGHT_M_S
        los[m, idx] = toa.los
    bias = bias.reshape(M, C, J)
    los = los.reshape(M, C, J)
    valid = ok.reshape(C, J)
    count = np.sum(np.isfinite(bias), axis=2)
    known = count >= min_samples
    los_frac = np.sum(los & valid, axis=2) / np.maximum(valid.sum(axis=1), 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN cells: NaN median, flagged unknown
        median = np.nanmedian(bias, axis=2)
    median = np.where(known, median, np.nan)

    return _assemble(np.array([minx, miny]), float(cell_m), bias, (los_frac > 0.5).reshape(M, nx, ny),
                     known.reshape(M, nx, ny), median.reshape(M, nx, ny), count.reshape(M, nx, ny).astype(np.int64),
                     kernel_sigma_s, outlier_weight)


def _check_kernel(kernel_sigma_s: float, eps: float) -> None:
    if not (kernel_sigma_s > 0 and np.isfinite(kernel_sigma_s)):
        raise InputError(f"kernel_sigma_s must be finite and > 0, got {kernel_sigma_s}")
    if not 0.0 < eps < 1.0:
        raise InputError(f"outlier_weight must be in (0, 1), got {eps}")


def _assemble(origin, cell_m, bias, los, known, median, count, kernel_sigma_s, eps) -> TracedBiasMap:
    """Tabulate eq. (1) from ``(M, C, J)`` bias samples on a residual grid spanning them ± 6 kernels."""
    finite = bias[np.isfinite(bias)]
    # Quantiles, not extremes: one false alarm tens of ns early must not coarsen the grid
    # (residuals beyond it get ε · p_free, as they would under eq. (1)).
    q_lo, q_hi = np.quantile(finite, [GRID_QUANTILE, 1.0 - GRID_QUANTILE]) if len(finite) else (0.0, 0.0)
    lo = float(q_lo) - 6 * kernel_sigma_s
    hi = float(q_hi) + 6 * kernel_sigma_s
    step = max(kernel_sigma_s / 5.0, (hi - lo) / (MAX_GRID - 1))
    G = int(np.ceil((hi - lo) / step)) + 1
    grid = lo + step * np.arange(G)
    fallback = ToaModel(sigma_s=kernel_sigma_s)
    log_density = np.stack([_kde_log_density(b, grid, kernel_sigma_s, eps, fallback) for b in bias])
    free = mixture_logpdf(grid, kernel_sigma_s, fallback.p_los, fallback.nlos_bias_mean_s, fallback.nlos_shape)
    log_density[~known.reshape(len(bias), -1)] = free.astype(np.float32)  # no density of its own: p_free alone
    return TracedBiasMap(
        origin_xy_m=origin, cell_m=cell_m, bias_s=median, los=los, grid_start_s=float(lo), grid_step_s=float(step),
        log_density=log_density, known=known, fallback=fallback, outlier_weight=float(eps), samples=count,
        bias_samples_s=bias,
    )
