"""The traced first-arrival density as the trackers see it: per anchor and raster cell, eq. (1).

The ray tracer and the receiver's own detector (``raytrack.simulation.biasmap``, the
builder) give, for several points of every cell of a raster over the free space, the bias
``b = τ̂ − d/c`` the receiver would report there — or no report at all. This module turns
those samples into the map the particle filter weighs hypotheses with:

    p(r | cell) = (1 − ε) · (1/J) Σ_j t₅(r; b_j, σ_k²) + ε · p_free(r)              (1)

a kernel density of the detected biases (σ_k: the timing noise the simulation does not
model; the kernel is Student's t with 5 degrees of freedom and variance σ_k², see
:data:`~raytrack.tracking.tracedkernels.KERNEL_DOF`) with ``p_free``, the map-free
LOS/NLOS mixture, as a floor for what the map misses. Tabulated on a residual grid (cell by
cell as hypotheses reach them, :mod:`~raytrack.tracking.celltable`), eq. (1) costs one
gather per particle and anchor.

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
kernel σ_k is scaled and eq. (1) tabulated anew from the same samples (kept for the few
levels a track visits).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from raytrack.errors import InputError
from raytrack.tracking.celltable import CellTable
from raytrack.tracking.likelihood import ToaLikelihood
from raytrack.tracking.noise import ToaModel, mixture_logpdf
from raytrack.tracking.tracedkernels import blend_neighbours, cell_index, gather_cells, kde_log_density, residual_grid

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
        Residual grid of eq. (1)'s table: ``start + step · arange(G)``.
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
    grid_points: int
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
        """The same traced samples with another kernel σ (and ε): no tracing, and nothing tabulated yet."""
        eps = self.outlier_weight if outlier_weight is None else float(outlier_weight)
        check_kernel(kernel_sigma_s, eps)
        lo, step, G = residual_grid(self.bias_samples_s, kernel_sigma_s)
        return replace(self, fallback=ToaModel(sigma_s=float(kernel_sigma_s)), outlier_weight=eps,
                       grid_start_s=lo, grid_step_s=step, grid_points=G)

    def at_noise_scale(self, scale: float) -> ToaLikelihood:
        """Eq. (1)–(2) with the kernel σ_k × ``scale`` (:meth:`with_kernel`), cached per scale."""
        if scale == 1.0:
            return self
        key = round(float(scale), 9)
        hit = self._scaled.pop(key, None)
        if hit is None:
            hit = self.with_kernel(self.fallback.sigma_s * key)
        self._scaled[key] = hit  # most recent last: the oldest goes first
        while len(self._scaled) > SCALED_TABLES:
            self._scaled.pop(next(iter(self._scaled)))
        return hit

    @property
    def grid_s(self) -> np.ndarray:
        """``(G,)`` the residual grid eq. (1) is tabulated on."""
        return self.grid_start_s + self.grid_step_s * np.arange(self.grid_points)

    @cached_property
    def table(self) -> CellTable:
        """Eq. (1)–(2) on the grid, tabulated as hypotheses reach the cells."""
        M, nx, ny = self.known.shape
        return CellTable(self.bias_samples_s, self.known.reshape(M, -1), (nx, ny), self.connected,
                         self.spatial_weight, self.outlier_weight, self.fallback, self.grid_start_s,
                         self.grid_step_s, self.grid_points)

    @cached_property
    def log_density(self) -> np.ndarray:
        """``(M, nx·ny, G)`` float32: eq. (1)–(2) in log form for every cell at once (rows of
        unknown cells hold ``log p_free``) — the whole table, for inspection; the filter
        reads :attr:`table`."""
        M, nx, ny = self.known.shape
        grid = self.grid_s
        f = self.fallback
        free = mixture_logpdf(grid, f.sigma_s, f.p_los, f.nlos_bias_mean_s, f.nlos_shape).astype(np.float32)
        out = np.stack([kde_log_density(b, grid, f.sigma_s, self.outlier_weight, f) for b in self.bias_samples_s])
        out[~self.known.reshape(M, -1)] = free  # no density of its own: p_free alone
        if self.spatial_weight > 0:
            out = np.stack([blend_neighbours(ld, kn, self.connected, self.spatial_weight)
                            for ld, kn in zip(out, self.known)])
        return out

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell index ``(n,)`` of ``(n, 2)`` points and whether each is on the raster."""
        nx, ny = self.bias_s.shape[1:]
        return cell_index(np.atleast_2d(xy), self.origin_xy_m, self.cell_m, nx, ny)

    # -- LosPrior and DetectionPrior --------------------------------------------------
    def los_and_bias(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mean_bias_s (n, M), p_los (n, M))``: the cell's LOS state and median NLOS bias (0.5 off the raster)."""
        flat, inside = self.cell_index(xy)
        mean, p_los = self._los_by_cell
        return gather_cells(mean, flat, inside, 3 * self.min_bias_s), gather_cells(p_los, flat, inside, 0.5)

    @cached_property
    def _los_by_cell(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cells, M)`` mean NLOS bias and LOS probability per cell (one gather per query)."""
        M = self.num_anchors
        bias, los, known = (np.ascontiguousarray(a.reshape(M, -1).T) for a in (self.bias_s, self.los, self.known))
        p_los = np.where(known, np.where(los, self.p_los_clear, self.p_los_blocked), 0.5)
        mean = np.where(known & ~los, np.maximum(np.nan_to_num(bias), self.min_bias_s), 3 * self.min_bias_s)
        return mean, p_los

    def detection_probability(self, xy: np.ndarray) -> np.ndarray:
        """``(n, M)``: share of the cell's traced samples the receiver detected (0.5 where nothing was traced)."""
        flat, inside = self.cell_index(xy)
        return gather_cells(self._detection_by_cell, flat, inside, 0.5)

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
        r = np.asarray(residual_s, dtype=np.float64)
        xy = np.atleast_2d(xy)
        # the compiled lookup indexes rows by anchor without bounds checks: a wrong shape must not reach it
        if r.ndim != 2 or r.shape != (len(xy), len(anchors)):
            raise InputError(f"residual_s must be (n, K) = ({len(xy)}, {len(anchors)}) for {len(xy)} hypotheses and "
                             f"{len(anchors)} anchor indices, got shape {r.shape}")
        if len(anchors) and (anchors.min() < 0 or anchors.max() >= self.num_anchors):
            raise InputError(f"anchor indices must be in [0, {self.num_anchors}), got {anchors.tolist()}")
        flat, inside = self.cell_index(xy)
        return self.table.log_pdf(flat, inside, anchors, r)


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
    """Eq. (1), blended by eq. (2), from traced samples on a residual grid spanning them ± 8 kernels.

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
    links = None
    if connected is not None:
        links = np.asarray(connected, dtype=bool)
        if links.shape != (4, nx, ny):
            raise InputError(f"connected must be (4, {nx}, {ny}), got {links.shape}")
    return TracedBiasMap(
        origin_xy_m=np.asarray(origin_xy_m, dtype=np.float64), cell_m=float(cell_m), bias_s=median.reshape(M, nx, ny),
        los=np.asarray(los, dtype=bool), grid_start_s=float(lo), grid_step_s=float(step), grid_points=int(G),
        known=known.reshape(M, nx, ny), fallback=ToaModel(sigma_s=kernel_sigma_s), outlier_weight=eps,
        samples=count.reshape(M, nx, ny).astype(np.int64), bias_samples_s=bias,
        attempts=np.asarray(attempts, dtype=np.int64).reshape(M, nx, ny), min_samples=int(min_samples),
        connected=links, spatial_weight=float(spatial_weight),
    )
