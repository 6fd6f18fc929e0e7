"""Measurements drawn from a traced map's own detections: a world that is exactly one of the map's hypotheses."""

from __future__ import annotations

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.tracking.measurement import ranges_m


def world_toa(building, tm, xy: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``(T, M)`` TOA at ``xy``: a detected bias of ``tm`` (a TracedBiasMap) drawn from each position's
    cell, plus 0.1 ns of noise (NaN where the cell has no detection)."""
    flat, inside = tm.cell_index(xy)
    d = ranges_m(xy, building.anchor_positions_m(), building.tracking_height_m) / SPEED_OF_LIGHT_M_S
    toa = np.full(d.shape, np.nan)
    for k in range(len(xy)):
        for m in range(tm.num_anchors):
            samples = tm.bias_samples_s[m, flat[k]]
            samples = samples[np.isfinite(samples)]
            if inside[k] and len(samples):
                toa[k, m] = d[k, m] + rng.choice(samples) + rng.normal(0.0, 0.1e-9)
    return toa
