"""Map-aware line of sight: which anchors each hypothesis sees, the LOS prior of the LOS/NLOS likelihood.

A link from anchor ``a`` to a point ``p`` is LOS iff the 2D segment ``a → p`` crosses no
wall (walls are full height, so the tracking height does not matter). Three evaluations,
all giving that answer:

* **segment queries**: ``WallMap.crosses_wall`` for every hypothesis (any wall map);
* **shadows**: when the wall map exposes its segments (``walls_m``, as
  :class:`~raytrack.geometry.floorplan.FloorPlan` does), each wall's shadow seen from the
  anchor is a quadrilateral; their union is built once per anchor and a hypothesis is
  NLOS iff it lies strictly inside it — one point-in-polygon test instead of a segment
  query (agrees with the segment test except on shadow boundaries, a set of measure zero);
* **raster**: LOS precomputed at the centres of ``raster_m`` cells over the map's bounds,
  looked up per hypothesis (wrong by at most one cell at shadow edges; fastest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from raytrack.errors import InputError
from raytrack.tracking.constraints import WallMap, wall_map_bounds

MAX_RASTER_CELLS = 4_000_000
"""Largest raster (cells per anchor); a finer request is coarsened to fit."""


def shadow_region(anchor_xy: np.ndarray, walls_m: np.ndarray, reach_m: float) -> object:
    """Union of the wall shadows cast from ``anchor_xy``: the region it does not see.

    Parameters
    ----------
    anchor_xy : (2,) float64
    walls_m : (W, 2, 2) float64
        Wall segments.
    reach_m : float
        How far beyond each wall end the shadow extends (larger than the map).

    Returns
    -------
    shapely geometry (prepared); empty when no wall casts a shadow. Walls collinear with
    the anchor (including one the anchor sits on) cast none.
    """
    a = np.asarray(anchor_xy, dtype=np.float64).reshape(2)
    w = np.asarray(walls_m, dtype=np.float64).reshape(-1, 2, 2)
    p, q = w[:, 0] - a, w[:, 1] - a
    cross = p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]
    scale = np.maximum(np.linalg.norm(p, axis=1) * np.linalg.norm(q, axis=1), 1e-300)
    keep = np.abs(cross) > 1e-12 * scale
    p, q = p[keep], q[keep]
    far_p = p + reach_m * p / np.linalg.norm(p, axis=1, keepdims=True)
    far_q = q + reach_m * q / np.linalg.norm(q, axis=1, keepdims=True)
    quads = shapely.polygons(np.stack([p, q, far_q, far_p], axis=1) + a)
    region = shapely.union_all(quads) if len(quads) else shapely.Polygon()
    shapely.prepare(region)
    return region


@dataclass(frozen=True, eq=False)
class FloorPlanLos:
    """A :class:`~raytrack.tracking.likelihood.LosPrior` from a floor plan: geometric line of sight per hypothesis.

    Parameters
    ----------
    wall_map : WallMap
    anchors_m : (M, 3) float64
    nlos_bias_mean_s : float
        Mean NLOS excess delay returned for every hypothesis.
    p_los_clear, p_los_blocked : float
        LOS probability of a geometrically clear / blocked link (people and furniture
        block clear links too; a blocked link's first arrival may still be near-direct).
    raster_m : float or None
        None: evaluate every hypothesis exactly. A cell size: precompute a raster over
        ``bounds_xy`` (hypotheses outside it are evaluated exactly).
    bounds_xy : (2, 2) float64 or None
        ``[[x_min, y_min], [x_max, y_max]]`` of the raster; default the wall map's
        (:func:`~raytrack.tracking.constraints.wall_map_bounds`).
    use_shadows : bool
        Use shadow polygons when the wall map has ``walls_m``; False forces segment queries.
    """

    wall_map: WallMap
    anchors_m: np.ndarray
    nlos_bias_mean_s: float = 3e-9
    p_los_clear: float = 0.95
    p_los_blocked: float = 0.1
    raster_m: float | None = None
    bounds_xy: np.ndarray | None = None
    use_shadows: bool = True

    def __post_init__(self) -> None:
        anchors = np.asarray(self.anchors_m, dtype=np.float64).reshape(-1, 3)
        object.__setattr__(self, "anchors_m", anchors)
        for name in ("p_los_clear", "p_los_blocked"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        walls = getattr(self.wall_map, "walls_m", None) if self.use_shadows else None
        shadows = None
        if walls is not None:
            walls = np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2)
            pts = np.vstack([walls.reshape(-1, 2), anchors[:, :2]])
            reach = 10.0 * float(np.ptp(pts, axis=0).max() + 1.0)
            shadows = tuple(shadow_region(a, walls, reach) for a in anchors[:, :2])
        object.__setattr__(self, "_shadows", shadows)
        object.__setattr__(self, "_raster", None)
        if self.raster_m is not None:
            object.__setattr__(self, "_raster", self._build_raster(float(self.raster_m)))

    def _build_raster(self, res: float) -> tuple[np.ndarray, float, np.ndarray]:
        if not res > 0:
            raise InputError(f"raster_m must be > 0, got {res}")
        bounds = self.bounds_xy if self.bounds_xy is not None else wall_map_bounds(self.wall_map)
        if bounds is None:
            raise InputError("FloorPlanLos with raster_m needs bounds_xy (or a wall map that knows its bounds)")
        bounds = np.asarray(bounds, dtype=np.float64).reshape(2, 2)
        extent = bounds[1] - bounds[0]
        res = max(res, float(np.sqrt(np.prod(extent) / MAX_RASTER_CELLS)))
        shape = np.maximum(np.ceil(extent / res).astype(int), 1)
        gx = bounds[0, 0] + (np.arange(shape[0]) + 0.5) * res
        gy = bounds[0, 1] + (np.arange(shape[1]) + 0.5) * res
        centres = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
        clear = np.stack([self._clear_exact(centres, m) for m in range(len(self.anchors_m))])
        return clear.reshape(len(self.anchors_m), *shape), res, bounds

    def _clear_exact(self, xy: np.ndarray, anchor: int) -> np.ndarray:
        shadows = self._shadows  # type: ignore[attr-defined]
        if shadows is not None:
            return ~shapely.contains_xy(shadows[anchor], xy[:, 0], xy[:, 1])
        a = np.broadcast_to(self.anchors_m[anchor, :2], xy.shape)
        return ~np.asarray(self.wall_map.crosses_wall(a, xy), dtype=bool)

    def line_of_sight(self, xy: np.ndarray, anchor: int) -> np.ndarray:
        """``(n,) bool``: the segment from anchor ``anchor`` to each ``(n, 2)`` point crosses no wall."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        raster = self._raster  # type: ignore[attr-defined]
        if raster is None:
            return self._clear_exact(xy, anchor)
        clear, res, bounds = raster
        nx, ny = clear.shape[1:]
        ix = np.floor((xy[:, 0] - bounds[0, 0]) / res).astype(np.int64)
        iy = np.floor((xy[:, 1] - bounds[0, 1]) / res).astype(np.int64)
        out = clear[anchor].ravel().take(np.clip(ix, 0, nx - 1) * ny + np.clip(iy, 0, ny - 1))
        outside = (ix < 0) | (ix >= nx) | (iy < 0) | (iy >= ny)
        if outside.any():
            out[outside] = self._clear_exact(xy[outside], anchor)
        return out

    def line_of_sight_all(self, xy: np.ndarray) -> np.ndarray:
        """``(n, M) bool``: :meth:`line_of_sight` for every anchor at once."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        raster = self._raster  # type: ignore[attr-defined]
        if raster is None:
            return np.stack([self._clear_exact(xy, m) for m in range(len(self.anchors_m))], axis=1)
        clear, res, bounds = raster
        nx, ny = clear.shape[1:]
        ix = np.floor((xy[:, 0] - bounds[0, 0]) / res).astype(np.int64)
        iy = np.floor((xy[:, 1] - bounds[0, 1]) / res).astype(np.int64)
        flat = np.clip(ix, 0, nx - 1) * ny + np.clip(iy, 0, ny - 1)  # one cell index for all anchors
        out = clear.reshape(len(clear), -1)[:, flat].T
        outside = np.flatnonzero((ix < 0) | (ix >= nx) | (iy < 0) | (iy >= ny))
        if len(outside):
            out[outside] = np.stack([self._clear_exact(xy[outside], m) for m in range(len(clear))], axis=1)
        return out

    def los_and_bias(self, xy: np.ndarray) -> tuple[float, np.ndarray]:
        """The :class:`~raytrack.tracking.likelihood.LosPrior`: ``(mean_bias_s, p_los (n, M))``."""
        p_los = np.where(self.line_of_sight_all(xy), self.p_los_clear, self.p_los_blocked)
        return self.nlos_bias_mean_s, p_los
