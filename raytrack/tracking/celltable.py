"""The traced map's eq. (1)–(2), tabulated cell by cell as the hypotheses reach them.

A floor's raster has thousands of ``(anchor, cell)`` densities, and a map holds one set per
wall-delay hypothesis and bandwidth, at each noise scale the adaptation visits
(:class:`~raytrack.tracking.likelihood.NoiseScaleModel`). Tabulating them all up front cost
more than the filter: 0.5 s per noise-scale move on the office, and 1.8 s of every
``raytrack track --map`` start for the six maps read from the cache. A track's particles sit
in a few dozen cells at a time, so :class:`CellTable` computes a cell's row on first use and
keeps it: the values of the whole table (:func:`~raytrack.tracking.tracedkernels.kde_log_density`
blended by :func:`~raytrack.tracking.tracedkernels.blend_neighbours`), with memory in
proportion to the cells visited.
"""

from __future__ import annotations

import numpy as np

from raytrack.tracking.noise import ToaModel, mixture_logpdf
from raytrack.tracking.tracedkernels import blend_linear, kde_linear, lookup, neighbour_slots

_ROWS0 = 64
"""Rows allocated at first (the pools double when full)."""


class _RowPool:
    """Rows of ``G`` values appended on demand, and which ``anchor · C + cell`` each serves."""

    def __init__(self, keys: int, width: int, dtype=np.float32) -> None:  # noqa: ANN001
        self.row_of = np.full(keys, -1, dtype=np.int64)
        self.table = np.empty((_ROWS0, width), dtype=dtype)
        self.used = 0

    def add(self, keys: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Append ``rows`` for ``keys``; returns their row numbers."""
        need = self.used + len(rows)
        if need > len(self.table):
            grown = np.empty((max(need, 2 * len(self.table)), self.table.shape[1]), dtype=self.table.dtype)
            grown[:self.used] = self.table[:self.used]
            self.table = grown
        self.table[self.used:need] = rows
        at = np.arange(self.used, need)
        self.row_of[keys] = at
        self.used = need
        return at


class CellTable:
    """Eq. (1)–(2) of traced samples on a residual grid, one ``(anchor, cell)`` row at a time.

    Parameters
    ----------
    bias_samples_s : (M, C, J) float64 — detected biases per anchor and cell (NaN: none)
    known : (M, C) bool — cells with a density of their own (the others get ``p_free``)
    raster : (nx, ny) — ``C = nx · ny``, row-major in x
    connected : (4, nx, ny) bool or None — eq. (2)'s neighbour links (None: no wall)
    spatial_weight : float — β of eq. (2)
    outlier_weight : float — ε of eq. (1)
    fallback : ToaModel — ``p_free``; its σ is the kernel σ
    grid_start_s, grid_step_s : float — the residual grid ``start + step · arange(G)``
    grid_points : int — ``G``
    """

    def __init__(self, bias_samples_s: np.ndarray, known: np.ndarray, raster: tuple[int, int],
                 connected: np.ndarray | None, spatial_weight: float, outlier_weight: float, fallback: ToaModel,
                 grid_start_s: float, grid_step_s: float, grid_points: int) -> None:
        M, C, _ = bias_samples_s.shape
        self._samples = bias_samples_s.reshape(M * C, -1)
        self._shape = (M, C)
        self._raster = (int(raster[0]), int(raster[1]))
        self._links = np.ones((4, *self._raster), dtype=bool) if connected is None else connected
        self._weight = float(spatial_weight)
        self._eps = float(outlier_weight)
        self.fallback = fallback
        self._start, self._step = float(grid_start_s), float(grid_step_s)
        grid = self._start + self._step * np.arange(int(grid_points))
        self._grid = grid
        self._known = np.ascontiguousarray(known.reshape(-1))
        f = fallback
        free = mixture_logpdf(grid, f.sigma_s, f.p_los, f.nlos_bias_mean_s, f.nlos_shape)
        # eq. (1) alone, each row as exp(L − its peak) with the peaks apart: eq. (2) sums linearly
        self._raw = _RowPool(M * C, len(grid), np.float64)
        self._raw_top = np.empty(_ROWS0)
        self._rows = _RowPool(M * C + 1, len(grid))  # eq. (2); the last key is p_free, the row of every unknown cell
        self._rows.add(np.array([M * C]), free[None].astype(np.float32))
        self._rows.row_of[:M * C][~self._known] = 0

    def log_pdf(self, flat: np.ndarray, inside: np.ndarray, anchors: np.ndarray, residual_s: np.ndarray) -> np.ndarray:
        """``(n, K)`` log-density of residuals of hypotheses in cells ``flat`` (``inside`` the raster)."""
        C = self._shape[1]
        out = self._lookup(flat, inside, anchors, residual_s)
        if out is None:  # hypotheses in cells not tabulated yet
            keys = (anchors[None, :] * C + flat[:, None])[inside]
            self._tabulate(np.unique(keys[self._rows.row_of[keys] < 0]))
            out = self._lookup(flat, inside, anchors, residual_s)
            assert out is not None
        return out

    def _lookup(self, flat: np.ndarray, inside: np.ndarray, anchors: np.ndarray,
                residual_s: np.ndarray) -> np.ndarray | None:
        return lookup(self._rows.table[:self._rows.used], self._rows.row_of, flat, inside, anchors, residual_s,
                      self._start, self._step, self._shape[1], self._known, self.fallback, self._eps)

    @property
    def cells_tabulated(self) -> int:
        """``(anchor, cell)`` rows computed so far (unknown cells share one)."""
        return self._rows.used - 1

    def _raw_rows(self, keys: np.ndarray) -> None:
        """Eq. (1) for the known ``keys`` not computed yet."""
        todo = np.unique(keys[self._raw.row_of[keys] < 0])
        if not len(todo):
            return
        linear = kde_linear(self._samples[todo], self._grid, self.fallback.sigma_s, self._eps, self.fallback)
        peak = linear.max(axis=1)
        at = self._raw.add(todo, linear / peak[:, None])
        top = np.log(peak)
        if len(self._raw_top) < self._raw.used:
            self._raw_top = np.resize(self._raw_top, len(self._raw.table))
        self._raw_top[at] = top

    def _tabulate(self, keys: np.ndarray) -> None:
        """Eq. (2) for known ``keys`` (``anchor · C + cell``) from their own and their neighbours' eq. (1)."""
        nx, ny = self._raster
        slots, weights = neighbour_slots(keys.astype(np.int64), self._shape[1], nx, ny, self._links, self._known,
                                         self._weight)
        self._raw_rows(slots[weights > 0])
        out = np.empty((len(keys), len(self._grid)), dtype=np.float32)
        blend_linear(slots, weights, self._raw.row_of, self._raw.table, self._raw_top, out)
        self._rows.add(keys, out)
