"""Where a particle filter may start: free-space samples from a uniform/Gaussian proposal.

Rejection against the wall map keeps every hypothesis out of walls and outside the
building (seed §7: initialisation in free space only); the proposal's log-density is
returned so the caller can importance-weight the draws.
"""

from __future__ import annotations

import numpy as np

from raytrack.errors import GeometryError
from raytrack.tracking import constraints as C


def sample_free_space(
    rng: np.random.Generator,
    n: int,
    wall_map: C.WallMap,
    box_xy: np.ndarray,
    centre_xy: np.ndarray | None = None,
    sigma_m: float = 1.0,
    uniform_fraction: float = 1.0,
    max_rounds: int = 100,
) -> tuple[np.ndarray, np.ndarray]:
    """Rejection-sample ``n`` free-space points from a uniform/Gaussian mixture proposal.

    Parameters
    ----------
    rng : numpy.random.Generator
    n : int
    wall_map : WallMap
        Points where ``contains`` is False are rejected.
    box_xy : (2, 2) float64
        ``[[x_min, y_min], [x_max, y_max]]`` of the uniform part.
    centre_xy : (2,) float64 or None
        Centre of the Gaussian part (None: uniform only).
    sigma_m : float
    uniform_fraction : float

    Returns
    -------
    xy : (n, 2) float64
    log_q : (n,) float64
        Log proposal density (up to the constant the rejection adds), for importance weights.

    Raises
    ------
    GeometryError
        No free space found (the box lies in walls or outside the building).
    """
    box = np.asarray(box_xy, dtype=np.float64).reshape(2, 2)
    area = float(np.prod(box[1] - box[0]))
    f = 1.0 if centre_xy is None else float(uniform_fraction)
    out: list[np.ndarray] = []
    have = 0
    for _ in range(max_rounds):
        m = max(2 * (n - have), 64)
        uni = rng.random(m) < f
        pts = np.empty((m, 2))
        pts[uni] = box[0] + rng.random((int(uni.sum()), 2)) * (box[1] - box[0])
        if centre_xy is not None:
            pts[~uni] = np.asarray(centre_xy, float) + sigma_m * rng.standard_normal((int((~uni).sum()), 2))
        keep = np.asarray(wall_map.contains(pts), dtype=bool)
        out.append(pts[keep])
        have += int(keep.sum())
        if have >= n:
            break
    if have < n:
        raise GeometryError(
            f"found only {have} of {n} free-space points in box {box.tolist()} after {max_rounds} rounds: "
            "is the box inside the building?"
        )
    xy = np.concatenate(out)[:n]
    in_box = np.all((xy >= box[0]) & (xy <= box[1]), axis=1)
    density = f * in_box / area
    if centre_xy is not None and f < 1.0:
        r2 = np.sum((xy - np.asarray(centre_xy, float)) ** 2, axis=1)
        density = density + (1.0 - f) * np.exp(-0.5 * r2 / sigma_m**2) / (2.0 * np.pi * sigma_m**2)
    with np.errstate(divide="ignore"):
        return xy, np.log(density)
