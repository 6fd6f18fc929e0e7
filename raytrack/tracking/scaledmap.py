"""The traced map's density at another noise scale, tabulated cell by cell as the hypotheses reach them.

The noise-scale adaptation (:class:`~raytrack.tracking.likelihood.NoiseScaleModel`) asks
for the traced density with its kernel σ scaled each time the level moves, and scores the
two neighbouring levels every epoch. Re-tabulating eq. (1)–(2) for every cell of a floor at
each move cost more than the filter itself (0.5 s for the office, most of a 60 s log's
run), while a track's particles sit in a few dozen cells at a time. This density computes
a cell's row on first use and keeps it: the values are those of
:meth:`TracedBiasMap.with_kernel <raytrack.tracking.tracedmap.TracedBiasMap.with_kernel>`,
with memory in proportion to the cells visited.
"""

from __future__ import annotations

import numpy as np

from raytrack.tracking.noise import ToaModel, mixture_logpdf
from raytrack.tracking.tracedkernels import NEIGHBOUR_STEPS, blend_rows, kde_log_density, lookup, residual_grid
from raytrack.tracking.tracedmap import TracedBiasMap

_ROWS0 = 64
"""Rows allocated at first (the pools double when full)."""


class _RowPool:
    """Rows of ``G`` float32 values appended on demand, and which ``anchor · C + cell`` each serves."""

    def __init__(self, keys: int, width: int) -> None:
        self.row_of = np.full(keys, -1, dtype=np.int64)
        self.table = np.empty((_ROWS0, width), dtype=np.float32)
        self.used = 0

    def add(self, keys: np.ndarray, rows: np.ndarray) -> None:
        need = self.used + len(rows)
        if need > len(self.table):
            grown = np.empty((max(need, 2 * len(self.table)), self.table.shape[1]), dtype=np.float32)
            grown[:self.used] = self.table[:self.used]
            self.table = grown
        self.table[self.used:need] = rows
        self.row_of[keys] = np.arange(self.used, need)
        self.used = need


class ScaledTracedDensity:
    """Eq. (1)–(2) of ``base`` with kernel σ ``kernel_sigma_s``: a :class:`~raytrack.tracking.likelihood.ToaLikelihood`.

    Parameters
    ----------
    base : TracedBiasMap
        Its samples, LOS/detection priors, raster, neighbour links and blending weight.
    kernel_sigma_s : float
        σ_k of eq. (1) at this noise scale.
    """

    def __init__(self, base: TracedBiasMap, kernel_sigma_s: float) -> None:
        self.base = base
        self.fallback = ToaModel(sigma_s=float(kernel_sigma_s))
        M, C, _ = base.bias_samples_s.shape
        self._shape = (M, C)
        self.grid_start_s, self.grid_step_s, G = residual_grid(base.bias_samples_s, self.fallback.sigma_s)
        self._grid = self.grid_start_s + self.grid_step_s * np.arange(G)
        f = self.fallback
        self._free = mixture_logpdf(self._grid, f.sigma_s, f.p_los, f.nlos_bias_mean_s, f.nlos_shape)
        self._known = base.known.reshape(-1)
        self._raw = _RowPool(M * C, G)  # eq. (1) alone
        self._rows = _RowPool(M * C + 1, G)  # eq. (2); the last key is p_free, the row of every unknown cell
        self._rows.add(np.array([M * C]), self._free[None].astype(np.float32))
        self._rows.row_of[:M * C][~self._known] = 0

    def log_pdf(self, xy: np.ndarray, residual_s: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        """``log p(r | x)``, ``(n, K)``: as :meth:`TracedBiasMap.log_pdf` at this kernel σ."""
        anchors = np.asarray(anchors, dtype=np.int64).reshape(-1)
        flat, inside = self.base.cell_index(xy)
        M, C = self._shape
        keys = (anchors[None, :] * C + flat[:, None])[inside]
        missing = keys[self._rows.row_of[keys] < 0]
        if len(missing):
            self._tabulate(np.unique(missing))
        return lookup(self._rows.table[:self._rows.used], self._rows.row_of, flat, inside, anchors, residual_s,
                      self.grid_start_s, self.grid_step_s, C, self._known, self.fallback, self.base.outlier_weight)

    @property
    def cells_tabulated(self) -> int:
        """``(anchor, cell)`` rows computed so far (unknown cells share one)."""
        return self._rows.used - 1

    def _raw_rows(self, keys: np.ndarray) -> None:
        """Eq. (1) for the known ``keys`` not computed yet."""
        todo = np.unique(keys[self._raw.row_of[keys] < 0])
        if not len(todo):
            return
        M, C = self._shape
        samples = self.base.bias_samples_s.reshape(M * C, -1)[todo]
        rows = kde_log_density(samples, self._grid, self.fallback.sigma_s, self.base.outlier_weight, self.fallback)
        self._raw.add(todo, rows)

    def _tabulate(self, keys: np.ndarray) -> None:
        """Eq. (2) for known ``keys`` (``anchor · C + cell``) from their own and their neighbours' eq. (1)."""
        base = self.base
        M, C = self._shape
        weight = float(base.spatial_weight)
        if weight == 0.0:
            self._raw_rows(keys)
            self._rows.add(keys, self._raw.table[self._raw.row_of[keys]])
            return
        nx, ny = base.known.shape[1:]
        m, c = np.divmod(keys, C)
        i, j = np.divmod(c, ny)
        links = np.ones((4, nx, ny), dtype=bool) if base.connected is None else base.connected
        slots = [keys]
        weights = [np.ones(len(keys))]
        for k, (dx, dy) in enumerate(NEIGHBOUR_STEPS):
            w = weight * (1.0 if dx == 0 or dy == 0 else 0.5)
            for sign in (1, -1):
                a, b = i + sign * dx, j + sign * dy
                on = (a >= 0) & (a < nx) & (b >= 0) & (b < ny)
                a_c, b_c = np.clip(a, 0, nx - 1), np.clip(b, 0, ny - 1)
                # the link of a pair is stored at its cell with the smaller step (the +offset one)
                li, lj = (i, j) if sign == 1 else (a_c, b_c)
                ok = on & links[k, np.clip(li, 0, nx - 1), np.clip(lj, 0, ny - 1)]
                other = m * C + a_c * ny + b_c
                ok &= self._known[other]
                slots.append(np.where(ok, other, keys))
                weights.append(np.where(ok, w, 0.0))
        slots_a, weights_a = np.stack(slots, axis=1), np.stack(weights, axis=1)
        self._raw_rows(slots_a[weights_a > 0])
        raw = self._raw.table[self._raw.row_of[slots_a]]  # (R, 9, G); weight-0 slots repeat the cell itself
        self._rows.add(keys, blend_rows(raw, weights_a))
