"""The arithmetic behind the traced map: eq. (1) tabulated per cell, eq. (2) blended, looked up per hypothesis.

Kept apart from :mod:`raytrack.tracking.tracedmap` (the map and its protocols) and
:mod:`raytrack.tracking.celltable` (the table filled cell by cell as hypotheses reach them):
the map's whole table (:attr:`~raytrack.tracking.tracedmap.TracedBiasMap.log_density`) and
the cell table compute with these functions, so the two give the same densities.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.special import gammaln

from raytrack.tracking.noise import ToaModel, mixture_logpdf

MAX_GRID = 512
"""Residual grid points per density (bounds memory: anchors × cells × grid float32)."""
GRID_QUANTILE = 5e-4
"""The residual grid spans the samples' quantiles ``[q, 1 − q]`` ± :data:`GRID_MARGIN` kernels."""
GRID_MARGIN = 8.0
"""Kernel σs of grid beyond the samples' quantiles (a t₅ kernel of variance σ² has under 1e-4 of its mass past 8 σ)."""


def residual_grid(bias_samples_s: np.ndarray, kernel_sigma_s: float) -> tuple[float, float, int]:
    """``(start_s, step_s, G)`` of the residual grid eq. (1) is tabulated on.

    Every sample ± :data:`GRID_MARGIN` kernels when that span fits :data:`MAX_GRID` points at
    σ/10 (linear interpolation of a log-Gaussian then loses < 0.1 % of the mass), so that each
    cell's density, and its neighbours' blended into it, keeps its mass on the grid: a
    diffracted arrival detected 25 ns late in one cell of the office had fallen past the
    quantiles and taken 5–16 % of its neighbours' mass with it. Otherwise the quantiles
    ``[q, 1 − q]``: one false alarm tens of ns early must not coarsen the grid (residuals
    beyond it get ε · p_free, as they would under eq. (1)).
    """
    finite = bias_samples_s[np.isfinite(bias_samples_s)]
    if not len(finite):
        finite = np.zeros(1)
    lo = float(finite.min()) - GRID_MARGIN * kernel_sigma_s
    hi = float(finite.max()) + GRID_MARGIN * kernel_sigma_s
    if (hi - lo) / (kernel_sigma_s / 10.0) > MAX_GRID - 1:
        q_lo, q_hi = np.quantile(finite, [GRID_QUANTILE, 1.0 - GRID_QUANTILE])
        lo = float(q_lo) - GRID_MARGIN * kernel_sigma_s
        hi = float(q_hi) + GRID_MARGIN * kernel_sigma_s
    step = max(kernel_sigma_s / 10.0, (hi - lo) / (MAX_GRID - 1))
    return lo, float(step), int(np.ceil((hi - lo) / step)) + 1


def lookup(table: np.ndarray, row_of: np.ndarray, flat: np.ndarray, inside: np.ndarray, anchors: np.ndarray,
           residual_s: np.ndarray, start_s: float, step_s: float, num_cells: int, known: np.ndarray,
           fallback: ToaModel, outlier_weight: float) -> np.ndarray | None:
    """``(n, K)`` log-density of residuals: eq. (1) interpolated in each hypothesis' row, the
    fallback mixture off the raster or the grid (weighted by ε where the cell has a density).

    ``table`` holds rows of ``G`` values, ``row_of[anchor · C + cell]`` says which (−1: not
    tabulated yet); ``known`` is ``(M · C,)``. None when a residual on the grid needs a row
    that is not tabulated: the caller tabulates and looks up again (the test costs nothing in
    the pass, where a numpy pre-check of every ``(hypothesis, anchor)`` key cost 0.35 ms at 10 k
    hypotheses × 6 anchors).
    """
    r = np.ascontiguousarray(residual_s, dtype=np.float64)
    out = np.empty(r.shape)
    off = np.empty(r.shape, dtype=np.bool_)
    if _interpolate(table.reshape(-1), row_of, flat, inside, anchors, r, start_s, step_s, num_cells,
                    table.shape[-1], out, off):
        return None
    odd = np.flatnonzero(off)
    if len(odd):
        f = fallback
        rows, cols = np.divmod(odd, len(anchors))
        free = mixture_logpdf(r.reshape(-1)[odd], f.sigma_s, f.p_los, f.nlos_bias_mean_s, f.nlos_shape)
        has = inside[rows] & known[anchors[cols] * num_cells + flat[rows]]
        out.reshape(-1)[odd] = np.where(has, np.log(outlier_weight) + free, free)
    return out


@njit(cache=True, nogil=True)
def _interpolate(table, row_of, flat, inside, anchors, r, start, step, C, G, out, off):  # pragma: no cover - compiled
    """Linear interpolation of each ``(particle, anchor)`` residual in its cell's tabulated row
    (``row_of[anchor · C + cell]`` in ``table``, rows of ``G``); returns how many residuals on
    the grid found no row tabulated.

    One pass with both grid neighbours read together: the numpy form gathered each of them
    from the whole (anchors × cells × grid) table separately, and the gathers dominated.
    ``off`` marks residuals off the raster or the grid; ``out`` is left unset there and
    where the row is missing.
    """
    n, K = r.shape
    missing = 0
    for i in range(n):
        f = flat[i]
        on = inside[i]
        for k in range(K):
            p = (r[i, k] - start) / step
            if on and p >= 0.0 and p <= G - 1:
                off[i, k] = False
                row = row_of[anchors[k] * C + f]
                if row < 0:
                    missing += 1
                    continue
                i0 = min(int(p), G - 2)  # truncation is floor for the non-negative
                b = row * G + i0
                lo = np.float64(table[b])
                out[i, k] = lo + (p - i0) * (np.float64(table[b + 1]) - lo)
            else:
                off[i, k] = True
    return missing


def cell_index(xy: np.ndarray, origin_xy_m: np.ndarray, cell_m: float, nx: int,
               ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat cell index ``(n,)`` of ``(n, 2)`` points on an ``nx × ny`` raster (clamped to its
    edge) and whether each is on it."""
    p = np.ascontiguousarray(xy, dtype=np.float64)
    flat, inside = np.empty(len(p), dtype=np.int64), np.empty(len(p), dtype=np.bool_)
    _cell_index(p, float(origin_xy_m[0]), float(origin_xy_m[1]), float(cell_m), int(nx), int(ny), flat, inside)
    return flat, inside


@njit(cache=True, nogil=True)
def _cell_index(xy, ox, oy, cell, nx, ny, flat, inside):  # pragma: no cover - compiled
    """:func:`cell_index` point by point (the numpy form's floor, casts, masks and clamps cost
    0.09 ms at 10 k points, and a step asks three times)."""
    for i in range(len(xy)):
        fx = np.floor((xy[i, 0] - ox) / cell)
        fy = np.floor((xy[i, 1] - oy) / cell)
        ix = int(fx) if fx >= 0.0 and fx < nx else (nx - 1 if fx >= nx else 0)  # NaN: 0, as numpy's cast
        iy = int(fy) if fy >= 0.0 and fy < ny else (ny - 1 if fy >= ny else 0)
        inside[i] = fx >= 0.0 and fx < nx and fy >= 0.0 and fy < ny
        flat[i] = ix * ny + iy


def gather_cells(by_cell: np.ndarray, flat: np.ndarray, inside: np.ndarray, fill: float) -> np.ndarray:
    """``(n, M)``: row ``flat[i]`` of the ``(cells, M)`` table for points ``inside`` the raster, ``fill`` elsewhere."""
    out = np.empty((len(flat), by_cell.shape[1]))
    _gather_cells(np.ascontiguousarray(by_cell, dtype=np.float64), flat, inside, float(fill), out)
    return out


@njit(cache=True, nogil=True)
def _gather_cells(by_cell, flat, inside, fill, out):  # pragma: no cover - compiled
    M = by_cell.shape[1]
    for i in range(len(flat)):
        if inside[i]:
            for m in range(M):
                out[i, m] = by_cell[flat[i], m]
        else:
            for m in range(M):
                out[i, m] = fill


KERNEL_DOF = 5.0
"""Degrees of freedom of eq. (1)'s Student-t kernel (scaled to the variance σ_k²).

A cell's handful of samples under-represents how its bias spreads (the detected peak moves
within a cell as a reflection slides past the direct path): a kernel with heavier tails
than a Gaussian keeps a residual between or beyond the samples plausible, as robust kernel
density estimates do. Against the Gaussian kernel on ``benchmarks/bench_mismatch.py``
(seed 0) it was better on 12 of the 16 cases and worse by up to 7 % RMSE on three (the
250 MHz receiver); on the L-corridor with the map exact its RMSE went from 0.27 to 0.22 m
and its 95 % coverage from 0.86 to 0.90.
"""


def kde_log_density(samples: np.ndarray, grid: np.ndarray, sigma: float, eps: float, fallback: ToaModel) -> np.ndarray:
    """Eq. (1) on ``grid`` for ``(C, J)`` samples (NaN = none): ``(C, G)`` float32.

    The kernel is Student's t with :data:`KERNEL_DOF` degrees of freedom and variance
    ``sigma²`` (:func:`kde_linear`). Rows without samples hold ``log ε + log p_free``, in log
    form: ``p_free``'s Gaussian side underflows tens of σ early.
    """
    free = mixture_logpdf(grid, sigma, fallback.p_los, fallback.nlos_bias_mean_s, fallback.nlos_shape)
    out = np.empty((len(samples), len(grid)), dtype=np.float32)
    out[:] = (np.log(eps) + free)[None, :]
    rows = np.flatnonzero(np.isfinite(samples).any(axis=1))
    if len(rows):
        out[rows] = np.log(kde_linear(samples[rows], grid, sigma, eps, fallback))
    return out


def kde_linear(samples: np.ndarray, grid: np.ndarray, sigma: float, eps: float, fallback: ToaModel) -> np.ndarray:
    """Eq. (1) on ``grid`` for ``(R, J)`` samples, each row with at least one (NaN = none): ``(R, G)`` float64, linear.

    In linear form without a log-sum-exp: the t₅ kernel's tails fall as ``d⁻⁶``, so a
    grid point even 10⁵ kernel scales from every sample keeps a kernel sum of 10⁻³⁰ or
    more (a Gaussian kernel would underflow there), and eq. (1) costs no ``exp`` or ``log``
    per sample or grid point.
    """
    nu = KERNEL_DOF
    scale = sigma * np.sqrt((nu - 2.0) / nu)  # the t's variance ν s²/(ν − 2) equals σ²
    log_norm = float(gammaln(0.5 * (nu + 1)) - gammaln(0.5 * nu) - 0.5 * np.log(nu * np.pi) - np.log(scale))
    g = np.ascontiguousarray(grid, dtype=np.float64)
    floor = eps * np.exp(mixture_logpdf(g, sigma, fallback.p_los, fallback.nlos_bias_mean_s, fallback.nlos_shape))
    out = np.empty((len(samples), len(g)))
    _kde_rows(np.ascontiguousarray(samples, dtype=np.float64), g, 1.0 / (nu * scale**2), 0.5 * (nu + 1),
              (1.0 - eps) * np.exp(log_norm), floor, out)
    return out


@njit(cache=True, nogil=True)
def _kde_rows(b, grid, inv_nu_scale2, half_nu1, keep_norm, floor, out):  # pragma: no cover - compiled
    """Eq. (1) per row of samples ``b (R, J)`` (NaN: none; at least one per row) into ``out``:
    ``(1 − ε) · norm / n · Σ_k (1 + d_k² / (ν s²))^(−(ν+1)/2) + ε p_free``."""
    R, J = b.shape
    G = len(grid)
    mine = np.empty(J)
    for i in range(R):
        n = 0
        for k in range(J):
            if np.isfinite(b[i, k]):
                mine[n] = b[i, k]
                n += 1
        keep = keep_norm / n
        for g in range(G):
            x = grid[g]
            acc = 0.0
            for k in range(n):
                inv = 1.0 / (1.0 + (x - mine[k]) ** 2 * inv_nu_scale2)
                acc += inv * inv * inv if half_nu1 == 3.0 else inv ** half_nu1
            out[i, g] = keep * acc + floor[g]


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


def neighbour_slots(keys: np.ndarray, C: int, nx: int, ny: int, links: np.ndarray, known: np.ndarray,
                    weight: float) -> tuple[np.ndarray, np.ndarray]:
    """The cells eq. (2) blends into each of ``keys`` (``anchor · C + cell``): ``slots (R, 9)``
    (slot 0 the cell itself) and ``weights (R, 9)`` (0 for an absent, unknown or walled-off
    neighbour, whose slot repeats the cell), over :data:`NEIGHBOUR_STEPS` with
    :func:`blend_neighbours`' weights.

    ``links`` is :class:`~raytrack.tracking.tracedmap.TracedBiasMap`'s ``connected``: the link
    of a pair is stored at its cell with the smaller step (the +offset one).
    """
    return _neighbour_slots(keys, C, nx, ny, links, known, weight, _STEPS)


_STEPS = np.array(NEIGHBOUR_STEPS, dtype=np.int64)


@njit(cache=True, nogil=True)
def _neighbour_slots(keys, C, nx, ny, links, known, weight, steps):  # pragma: no cover - compiled
    """:func:`neighbour_slots` for the offsets ``steps (4, 2)``."""
    R = len(keys)
    slots = np.empty((R, 9), dtype=np.int64)
    weights = np.zeros((R, 9))
    for r in range(R):
        key = keys[r]
        m, c = key // C, key % C
        i, j = c // ny, c % ny
        slots[r, :] = key
        weights[r, 0] = 1.0
        s = 1
        for k in range(len(steps)):
            dx, dy = steps[k, 0], steps[k, 1]
            w = weight * (1.0 if dx == 0 or dy == 0 else 0.5)  # as blend_neighbours: a corner counts half
            for sign in (1, -1):
                a, b = i + sign * dx, j + sign * dy
                if 0 <= a < nx and 0 <= b < ny:
                    li, lj = (i, j) if sign == 1 else (a, b)
                    other = m * C + a * ny + b
                    if links[k, li, lj] and known[other]:
                        slots[r, s] = other
                        weights[r, s] = w
                s += 1
    return slots, weights


@njit(cache=True, nogil=True)
def blend_linear(slots, weights, row_of, linear, top, out):  # pragma: no cover - compiled
    """Eq. (2) for a batch of cells from eq. (1)'s rows in linear form: ``linear[row]`` holds
    ``exp(L − top[row])`` (each row relative to its own peak), ``row_of[key]`` the row of a cell.

    The same sums as :func:`blend_neighbours`, relative to each cell's own peak; in linear
    form a neighbour costs one multiply-add per grid point instead of an ``exp``.
    """
    R, G = out.shape
    acc = np.empty(G)
    for r in range(R):
        own = row_of[slots[r, 0]]
        top0 = top[own]
        total = 0.0
        acc[:] = 0.0
        for s in range(9):
            w = weights[r, s]
            if w > 0.0:
                row = row_of[slots[r, s]]
                gain = w * np.exp(top[row] - top0)
                total += w
                for g in range(G):
                    acc[g] += gain * linear[row, g]
        shift = top0 - np.log(total)
        for g in range(G):
            out[r, g] = np.log(acc[g]) + shift
