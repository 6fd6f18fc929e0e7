"""Summaries of a weighted particle cloud: moments about a point and the dominant mode."""

from __future__ import annotations

import numpy as np


def weighted_moments(states: np.ndarray, weights: np.ndarray, about: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean ``(d,)`` and second moment ``(d, d)`` about ``about`` (default: the mean)."""
    mean = weights @ states
    centre = mean if about is None else about
    D = states - centre
    cov = (weights[:, None] * D).T @ D
    return mean, 0.5 * (cov + cov.T)


def position_spread_m2(states: np.ndarray, weights: np.ndarray) -> float:
    """``tr`` of the weighted position covariance (m²) of ``(n, ≥2)`` states: ``E[x²] − E[x]²`` per
    axis, four dot products (:func:`weighted_moments` forms the whole ``(d, d)`` matrix)."""
    x, y = np.ascontiguousarray(states[:, 0]), np.ascontiguousarray(states[:, 1])
    mx, my = weights @ x, weights @ y
    return float(max(weights @ (x * x) - mx * mx, 0.0) + max(weights @ (y * y) - my * my, 0.0))


def dominant_mode(xy: np.ndarray, weights: np.ndarray, bandwidth_m: float, iterations: int = 5) -> tuple[np.ndarray, float]:
    """Centre ``(2,)`` and weight share of the heaviest cluster of particles.

    A weighted 2-D histogram with ``bandwidth_m`` cells, smoothed 3×3, picks the heaviest
    region; a few flat-kernel mean-shift iterations (radius 1.5 bandwidths) centre it.
    """
    bw = max(float(bandwidth_m), 1e-6)
    x, y = xy[:, 0], xy[:, 1]
    lo = np.array([x.min(), y.min()])  # per column: much faster than min(axis=0) on (n, 2)
    extent = np.array([x.max(), y.max()]) - lo
    cell = max(bw, float(extent.max()) / 512.0)  # cap the histogram at 512² cells
    ix = ((x - lo[0]) / cell).astype(np.int64)  # non-negative: truncation is floor
    iy = ((y - lo[1]) / cell).astype(np.int64)
    shape = (int(ix.max()) + 1, int(iy.max()) + 1)
    hist = np.bincount(ix * shape[1] + iy, weights=weights, minlength=shape[0] * shape[1])
    padded = np.pad(hist.reshape(shape), 1)
    smooth = sum(padded[i : i + shape[0], j : j + shape[1]] for i in range(3) for j in range(3))
    peak = np.array(np.unravel_index(int(np.argmax(smooth)), shape))
    centre = lo + (peak + 0.5) * cell
    radius2 = (1.5 * max(bw, cell)) ** 2
    share = 0.0
    for _ in range(iterations):
        sel = (x - centre[0]) ** 2 + (y - centre[1]) ** 2 <= radius2
        ws = weights * sel
        share = float(ws.sum())
        if share <= 0:
            break
        new = np.array([ws @ x, ws @ y]) / share
        done = bool(np.all(np.abs(new - centre) <= 1e-3 * bw))
        centre = new
        if done:
            break
    return centre, share
