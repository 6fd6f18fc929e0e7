"""The traced first-arrival density as the trackers see it: per anchor and raster cell, eq. (1).

The ray tracer and the receiver's own detector (``raytrack.simulation.biasmap``, the
builder) give, for several points of every cell of a raster over the free space, the bias
``b = τ̂ − d/c`` the receiver would report there — or no report at all. This module turns
those samples into the map the particle filter weighs hypotheses with:

    p(r | cell) = (1 − ε) · (1/J) Σ_j t₅(r; b_j, σ_k²) + ε · p_free(r)              (1)

a kernel density of the detected biases (σ_k: the timing noise the simulation does not
model; the kernel is Student's t with 5 degrees of freedom and variance σ_k², see
:data:`~raytrack.tracking.tracedkernels.KERNEL_DOF`) with ``p_free``, the map-free
LOS/NLOS mixture, as a floor for what the map misses. Tabulated on a residual grid, eq. (1) costs one gather per particle and anchor.

The bias changes inside a cell faster than a 0.5 m raster resolves (a reflection a pulse
length behind the direct path moves the detected peak; a shadow edge crosses the cell), and
a handful of samples per cell under-represents that spread. Each cell's density is therefore
blended with its neighbours' (a kernel over position as well as over the residual):

    p̃(r | c) = [p(r | c) + β Σ_{c' ~ c} w_{cc'} p(r | c')] / (1 + β Σ_{c' ~ c} w_{cc'})   (2)

over the 8 neighbours with a density of their own that no wall separates from the cell
(``connected``), ``w`` = 1 for an edge neighbour and 1/2 for a corner one. Still a proper
density. The builder's β = 0.5 (``benchmarks/bench_mismatch.py``, seed 0): on the
lcorridor the PF's 95 % coverage went from 0.67–0.82 to 0.73–0.92 over the five cases, on
the office with everything wrong at once its RMSE from 0.24 to 0.16 m; 0.25 did about as
well on most cases and worse with another receiver (office coverage 0.86 against 0.90).
:class:`TracedBiasMap` implements the three protocols of
:mod:`~raytrack.tracking.likelihood`: the TOA density (:meth:`TracedBiasMap.log_pdf`), the LOS
prior (majority LOS state and median bias per cell) and the detection prior (share of a
cell's samples the detector found). It is a
:class:`~raytrack.tracking.likelihood.ScalableToaLikelihood`: at another noise scale the
kernel σ_k is scaled and eq. (1) re-tabulated from the same samples (kept for the few
levels a track visits).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from raytrack.errors import InputError
from raytrack.tracking.likelihood import ToaLikelihood
from raytrack.tracking.noise import ToaModel, mixture_logpdf
from raytrack.tracking.tracedkernels import blend_neighbours, kde_log_density, lookup, residual_grid

SCALED_TABLES = 4
"""Re-tabulated noise scales a map keeps (each as large as the map's own table)."""


@dataclass(frozen=True, eq=False)
class TracedBiasMap:
    """Rasterised first-arrival bias densities per anchor: a :class:`ToaLikelihood`, :class:`LosPrior` and :class:`DetectionPrior`.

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
    attempts : (M, nx, ny) int64 — sample points traced in the cell (detected or not)
    bias_samples_s : (M, nx·ny, J) float64 — the detected biases themselves (NaN: none)
    p_los_clear, p_los_blocked : float
        LOS probability :meth:`los_and_bias` reports for LOS / NLOS cells.
    min_samples : int
        Detected samples a cell needed to be ``known``.
    min_bias_s : float
        Floor on the NLOS mean :meth:`los_and_bias` reports.
    connected : (4, nx, ny) bool or None
        Whether cell ``(i, j)`` and its neighbour ``(i+1, j)``, ``(i, j+1)``, ``(i+1, j+1)``,
        ``(i+1, j−1)`` see each other without a wall between them (None: all do).
    spatial_weight : float
        β of eq. (2) (0: each cell alone).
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
    attempts: np.ndarray
    min_samples: int = 2
    p_los_clear: float = 0.95
    p_los_blocked: float = 0.05
    min_bias_s: float = 0.3e-9
    connected: np.ndarray | None = None
    spatial_weight: float = 0.0
    _scaled: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def num_anchors(self) -> int:
        return int(self.bias_s.shape[0])

    def with_kernel(self, kernel_sigma_s: float, outlier_weight: float | None = None) -> "TracedBiasMap":
        """The same traced samples with another kernel σ (and ε): no tracing."""
        eps = self.outlier_weight if outlier_weight is None else float(outlier_weight)
        check_kernel(kernel_sigma_s, eps)
        return tabulate_traced_map(self.origin_xy_m, self.cell_m, self.bias_samples_s, self.los, self.attempts,
                                   kernel_sigma_s, eps, min_samples=self.min_samples, connected=self.connected,
                                   spatial_weight=self.spatial_weight)

    def at_noise_scale(self, scale: float) -> ToaLikelihood:
        """Eq. (1)–(2) with the kernel σ_k × ``scale`` (the same samples, no tracing), cached per scale.

        A :class:`~raytrack.tracking.scaledmap.ScaledTracedDensity`: the same densities as
        :meth:`with_kernel`, tabulated only for the cells the hypotheses reach (a track
        visits a few dozen of a floor's cells between two moves of the noise level).
        """
        from raytrack.tracking.scaledmap import ScaledTracedDensity

        if scale == 1.0:
            return self
        key = round(float(scale), 9)
        hit = self._scaled.pop(key, None)
        if hit is None:
            hit = ScaledTracedDensity(self, self.fallback.sigma_s * key)
        self._scaled[key] = hit  # most recent last: the oldest goes first
        while len(self._scaled) > SCALED_TABLES:
            self._scaled.pop(next(iter(self._scaled)))
        return hit

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell index ``(n,)`` of ``(n, 2)`` points and whether each is on the raster."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        nx, ny = self.bias_s.shape[1:]
        ix = np.floor((xy[:, 0] - self.origin_xy_m[0]) / self.cell_m).astype(np.int64)
        iy = np.floor((xy[:, 1] - self.origin_xy_m[1]) / self.cell_m).astype(np.int64)
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        # minimum/maximum, not np.clip: clip's dtype checks cost more than the arithmetic here
        return np.minimum(np.maximum(ix, 0), nx - 1) * ny + np.minimum(np.maximum(iy, 0), ny - 1), inside

    # -- LosPrior and DetectionPrior --------------------------------------------------
    def los_and_bias(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mean_bias_s (n, M), p_los (n, M))``: the cell's LOS state and median NLOS bias (0.5 off the raster)."""
        flat, inside = self.cell_index(xy)
        M = self.num_anchors
        bias = self.bias_s.reshape(M, -1)[:, flat].T
        los = self.los.reshape(M, -1)[:, flat].T
        known = inside[:, None] & self.known.reshape(M, -1)[:, flat].T
        p_los = np.where(known, np.where(los, self.p_los_clear, self.p_los_blocked), 0.5)
        mean = np.where(known & ~los, np.maximum(np.nan_to_num(bias), self.min_bias_s), 3 * self.min_bias_s)
        return mean, p_los

    def detection_probability(self, xy: np.ndarray) -> np.ndarray:
        """``(n, M)``: share of the cell's traced samples the receiver detected (0.5 where nothing was traced)."""
        flat, inside = self.cell_index(xy)
        return np.where(inside[:, None], self._detection_by_cell[flat], 0.5)

    @cached_property
    def _detection_by_cell(self) -> np.ndarray:
        """``(cells, M)``: the detected share per cell, 0.5 where nothing was traced (one gather per query)."""
        M = self.num_anchors
        tried, found = self.attempts.reshape(M, -1).T, self.samples.reshape(M, -1).T
        return np.ascontiguousarray(np.where(tried > 0, found / np.maximum(tried, 1), 0.5))

    # -- the TOA density, eq. (1) ------------------------------------------------------
    def log_pdf(self, xy: np.ndarray, residual_s: np.ndarray, anchors: np.ndarray) -> np.ndarray:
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
        flat, inside = self.cell_index(xy)
        M, C, _ = self.log_density.shape
        return lookup(self.log_density, self._rows, flat, inside, anchors, residual_s, self.grid_start_s,
                      self.grid_step_s, C, self.known.reshape(-1), self.fallback, self.outlier_weight)

    @cached_property
    def _rows(self) -> np.ndarray:
        """Row of each ``anchor · C + cell`` in the table: itself."""
        return np.arange(self.log_density.shape[0] * self.log_density.shape[1], dtype=np.int64)


def check_kernel(kernel_sigma_s: float, eps: float) -> None:
    if not (kernel_sigma_s > 0 and np.isfinite(kernel_sigma_s)):
        raise InputError(f"kernel_sigma_s must be finite and > 0, got {kernel_sigma_s}")
    if not 0.0 < eps < 1.0:
        raise InputError(f"outlier_weight must be in (0, 1), got {eps}")


def tabulate_traced_map(
    origin_xy_m: np.ndarray,
    cell_m: float,
    bias_samples_s: np.ndarray,
    los: np.ndarray,
    attempts: np.ndarray,
    kernel_sigma_s: float,
    outlier_weight: float,
    *,
    min_samples: int = 2,
    connected: np.ndarray | None = None,
    spatial_weight: float = 0.0,
) -> TracedBiasMap:
    """Eq. (1), blended by eq. (2), tabulated from traced samples on a residual grid spanning them ± 8 kernels.

    Parameters
    ----------
    origin_xy_m : (2,) float64
    cell_m : float
    bias_samples_s : (M, C, J) float64
        Detected first-arrival biases per anchor, cell (``C = nx·ny``, row-major in x) and
        sample; NaN: not detected or not traced.
    los : (M, nx, ny) bool
        Majority LOS state of each cell.
    attempts : (M, nx, ny) int64
        Sample points traced per cell.
    kernel_sigma_s, outlier_weight : float
        σ_k and ε of eq. (1).
    min_samples : int
        Detected samples a cell needs for a density of its own.
    connected : (4, nx, ny) bool, optional
        Neighbour links of eq. (2) (see :class:`TracedBiasMap`); None: no wall anywhere.
    spatial_weight : float
        β of eq. (2), >= 0 (0: no blending).
    """
    check_kernel(kernel_sigma_s, outlier_weight)
    if not (np.isfinite(spatial_weight) and spatial_weight >= 0):
        raise InputError(f"spatial_weight must be finite and >= 0, got {spatial_weight}")
    bias = np.asarray(bias_samples_s, dtype=np.float64)
    M, _, nx, ny = (*bias.shape[:2], *np.shape(los)[1:])
    eps = float(outlier_weight)
    count = np.sum(np.isfinite(bias), axis=2)
    known = count >= min_samples
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN cells: NaN median, flagged unknown
        median = np.where(known, np.nanmedian(bias, axis=2), np.nan)
    lo, step, G = residual_grid(bias, kernel_sigma_s)
    grid = lo + step * np.arange(G)
    fallback = ToaModel(sigma_s=kernel_sigma_s)
    log_density = np.stack([kde_log_density(b, grid, kernel_sigma_s, eps, fallback) for b in bias])
    free = mixture_logpdf(grid, kernel_sigma_s, fallback.p_los, fallback.nlos_bias_mean_s, fallback.nlos_shape)
    log_density[~known.reshape(len(bias), -1)] = free.astype(np.float32)  # no density of its own: p_free alone
    links = None
    if connected is not None:
        links = np.asarray(connected, dtype=bool)
        if links.shape != (4, nx, ny):
            raise InputError(f"connected must be (4, {nx}, {ny}), got {links.shape}")
    if spatial_weight > 0:
        log_density = np.stack([blend_neighbours(ld, kn, links, float(spatial_weight))
                                for ld, kn in zip(log_density, known.reshape(M, nx, ny))])
    return TracedBiasMap(
        origin_xy_m=np.asarray(origin_xy_m, dtype=np.float64), cell_m=float(cell_m), bias_s=median.reshape(M, nx, ny),
        los=np.asarray(los, dtype=bool), grid_start_s=float(lo), grid_step_s=float(step), log_density=log_density,
        known=known.reshape(M, nx, ny), fallback=fallback, outlier_weight=eps,
        samples=count.reshape(M, nx, ny).astype(np.int64), bias_samples_s=bias,
        attempts=np.asarray(attempts, dtype=np.int64).reshape(M, nx, ny), min_samples=int(min_samples),
        connected=links, spatial_weight=float(spatial_weight),
    )
