"""The traced first-arrival density as the trackers see it: per anchor and raster cell, eq. (1).

The ray tracer and the receiver's own detector (``raytrack.simulation.biasmap``, the
builder) give, for several points of every cell of a raster over the free space, the bias
``b = τ̂ − d/c`` the receiver would report there — or no report at all. This module turns
those samples into the map the particle filter weighs hypotheses with:

    p(r | cell) = (1 − ε) · (1/J) Σ_j N(r; b_j, σ_k²) + ε · p_free(r)              (1)

a Gaussian kernel density of the detected biases (σ_k: the timing noise the simulation
does not model) with ``p_free``, the map-free LOS/NLOS mixture, as a floor for what the map
misses. Tabulated on a residual grid, eq. (1) costs one gather per particle and anchor.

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
from numba import njit

from raytrack.errors import InputError
from raytrack.tracking.noise import ToaModel, mixture_logpdf

SCALED_TABLES = 4
"""Re-tabulated noise scales a map keeps (each as large as the map's own table)."""
MAX_GRID = 512
"""Residual grid points per density (bounds memory: anchors × cells × grid float32)."""
GRID_QUANTILE = 5e-4
"""The residual grid spans the samples' quantiles ``[q, 1 − q]`` ± 6 kernels."""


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

    def at_noise_scale(self, scale: float) -> "TracedBiasMap":
        """Eq. (1) with the kernel σ_k × ``scale`` (the same samples, no tracing); cached per scale."""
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

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell index ``(n,)`` of ``(n, 2)`` points and whether each is on the raster."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        nx, ny = self.bias_s.shape[1:]
        ix = np.floor((xy[:, 0] - self.origin_xy_m[0]) / self.cell_m).astype(np.int64)
        iy = np.floor((xy[:, 1] - self.origin_xy_m[1]) / self.cell_m).astype(np.int64)
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        return np.clip(ix, 0, nx - 1) * ny + np.clip(iy, 0, ny - 1), inside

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
        r = np.ascontiguousarray(residual_s, dtype=np.float64)
        flat, inside = self.cell_index(xy)
        M, C, G = self.log_density.shape
        out = np.empty(r.shape)
        off = np.empty(r.shape, dtype=np.bool_)
        # unknown cells' rows hold p_free itself; off the raster or the grid: below
        _interpolate(self.log_density.reshape(-1), flat, inside, anchors, r, self.grid_start_s, self.grid_step_s,
                     C, G, out, off)
        odd = np.flatnonzero(off)
        if len(odd):
            f = self.fallback
            rows, cols = np.divmod(odd, len(anchors))
            free = mixture_logpdf(r.reshape(-1)[odd], f.sigma_s, f.p_los, f.nlos_bias_mean_s, f.nlos_shape)
            known = inside[rows] & self.known.reshape(M, -1)[anchors[cols], flat[rows]]
            out.reshape(-1)[odd] = np.where(known, np.log(self.outlier_weight) + free, free)
        return out


@njit(cache=True, nogil=True)
def _interpolate(table, flat, inside, anchors, r, start, step, C, G, out, off):  # pragma: no cover - compiled
    """Linear interpolation of each ``(particle, anchor)`` residual in its cell's tabulated row.

    One pass with both grid neighbours read together: the numpy form gathered each of them
    from the whole (anchors × cells × grid) table separately, and the gathers dominated.
    ``off`` marks residuals off the raster or the grid (``out`` is left unset there).
    """
    n, K = r.shape
    for i in range(n):
        f = flat[i]
        on = inside[i]
        for k in range(K):
            p = (r[i, k] - start) / step
            if on and p >= 0.0 and p <= G - 1:
                i0 = min(int(p), G - 2)  # truncation is floor for the non-negative
                b = (anchors[k] * C + f) * G + i0
                lo = np.float64(table[b])
                out[i, k] = lo + (p - i0) * (np.float64(table[b + 1]) - lo)
                off[i, k] = False
            else:
                off[i, k] = True


def _kde_log_density(samples: np.ndarray, grid: np.ndarray, sigma: float, eps: float, fallback: ToaModel) -> np.ndarray:
    """Eq. (1) on ``grid`` for ``(C, J)`` samples (NaN = none): ``(C, G)`` float32.

    Summed relative to the nearest sample's kernel (a log-sum-exp per grid point): far
    from every sample (a rare false alarm stretches the grid) the kernels underflow in
    linear form. Rows without samples hold ``log ε + log p_free``.
    """
    free = mixture_logpdf(grid, sigma, fallback.p_los, fallback.nlos_bias_mean_s, fallback.nlos_shape)
    out = np.empty((len(samples), len(grid)), dtype=np.float32)
    out[:] = (np.log(eps) + free)[None, :]
    n = np.sum(np.isfinite(samples), axis=1)
    rows = np.flatnonzero(n > 0)
    if not len(rows):
        return out
    b = np.where(np.isfinite(samples[rows]), samples[rows], np.inf)  # no sample: an infinitely far kernel
    half_inv_var = 0.5 / sigma**2
    near = np.full((len(rows), len(grid)), np.inf)
    for k in range(b.shape[1]):  # J is a handful: a few (C, G) passes per sample slot
        np.minimum(near, np.square(grid[None, :] - b[:, k, None]), out=near)
    acc = np.zeros_like(near)
    for k in range(b.shape[1]):
        acc += np.exp((near - np.square(grid[None, :] - b[:, k, None])) * half_inv_var)
    log_kde = np.log(acc) - near * half_inv_var - np.log(sigma * np.sqrt(2 * np.pi)) - np.log(n[rows])[:, None]
    out[rows] = np.logaddexp(np.log1p(-eps) + log_kde, np.log(eps) + free[None, :])
    return out


NEIGHBOUR_STEPS = ((1, 0), (0, 1), (1, 1), (1, -1))
"""The four neighbour offsets of ``connected`` (the other four are their mirrors)."""


def _shifted(a: np.ndarray, dx: int, dy: int, fill) -> np.ndarray:
    """``out[i, j] = a[i + dx, j + dy]`` over the first two axes, ``fill`` beyond the raster."""
    nx, ny = a.shape[:2]
    out = np.full_like(a, fill)
    out[max(-dx, 0):nx - max(dx, 0), max(-dy, 0):ny - max(dy, 0)] = \
        a[max(dx, 0):nx - max(-dx, 0), max(dy, 0):ny - max(-dy, 0)]
    return out


def blend_neighbours(log_density: np.ndarray, known: np.ndarray, connected: np.ndarray | None,
                     weight: float) -> np.ndarray:
    """Eq. (2): ``(C, G)`` log-densities of one anchor's ``(nx, ny)`` raster blended with their neighbours'.

    Only cells with a density of their own (``known``) give or take; a wall between two
    cells (``connected`` False) keeps them apart.
    """
    nx, ny = known.shape
    L = log_density.reshape(nx, ny, -1).astype(np.float64)
    # linear sums relative to each cell's own peak: neighbours' peaks differ by a few nepers at most
    top = np.where(known, L.max(axis=2), 0.0)
    P = np.exp(L - top[..., None])
    acc = P.copy()
    total = np.ones((nx, ny))
    links = np.ones((4, nx, ny), dtype=bool) if connected is None else connected
    for k, (dx, dy) in enumerate(NEIGHBOUR_STEPS):
        w = weight * (1.0 if dx == 0 or dy == 0 else 0.5)
        for sign in (1, -1):  # the neighbour at +offset, then the one at −offset (its link is stored there)
            link = links[k] if sign == 1 else _shifted(links[k], -dx, -dy, False)
            ok = known & _shifted(known, sign * dx, sign * dy, False) & link
            if ok.any():
                gain = np.where(ok, w * np.exp(_shifted(top, sign * dx, sign * dy, 0.0) - top), 0.0)
                acc += gain[..., None] * _shifted(P, sign * dx, sign * dy, 0.0)
                total += w * ok
    out = np.log(acc) + (top - np.log(total))[..., None]
    return out.reshape(log_density.shape).astype(np.float32)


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
    """Eq. (1), blended by eq. (2), tabulated from traced samples on a residual grid spanning them ± 6 kernels.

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
    finite = bias[np.isfinite(bias)]
    # Quantiles, not extremes: one false alarm tens of ns early must not coarsen the grid
    # (residuals beyond it get ε · p_free, as they would under eq. (1)).
    q_lo, q_hi = np.quantile(finite, [GRID_QUANTILE, 1.0 - GRID_QUANTILE]) if len(finite) else (0.0, 0.0)
    lo = float(q_lo) - 6 * kernel_sigma_s
    hi = float(q_hi) + 6 * kernel_sigma_s
    # σ/10: linear interpolation of a log-Gaussian then loses < 0.1 % of the mass (h²/8σ² at worst)
    step = max(kernel_sigma_s / 10.0, (hi - lo) / (MAX_GRID - 1))
    G = int(np.ceil((hi - lo) / step)) + 1
    grid = lo + step * np.arange(G)
    fallback = ToaModel(sigma_s=kernel_sigma_s)
    log_density = np.stack([_kde_log_density(b, grid, kernel_sigma_s, eps, fallback) for b in bias])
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
