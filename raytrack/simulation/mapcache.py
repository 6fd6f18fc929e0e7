"""The traced first-arrival map on disk: built once per mesh, anchors and receiver, then reused.

A traced map (:func:`~raytrack.simulation.biasmap.traced_bias_map`) takes seconds to tens
of seconds to trace, and depends only on the building, the anchors and the radio — not on
the log being tracked. :func:`load_or_build` keys it by a SHA-256 over

* the map's files (mesh, sidecar and everything the mesh references:
  :func:`~raytrack.catalog.map_digest`),
* the anchor positions, the tracking height and every :class:`TracedMapSpec` field (radio,
  raster, samples, kernel, seed),
* raytrack's version and this file format's,

and stores the traced *samples* (not the tabulated density, which is cheap to rebuild) as
one ``.npz`` written atomically. A file that does not load, is from another version, or
whose stored key differs is rebuilt, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from raytrack import __version__
from raytrack.atomic import atomic_file
from raytrack.cachedir import cache_dir
from raytrack.catalog import map_digest
from raytrack.errors import InputError
from raytrack.geometry.building import Building
from raytrack.simulation.biasmap import (
    THROUGH_WALL_ORDER,
    WALL_DELAY_HYPOTHESES,
    WALL_LOSS_DB,
    traced_band_maps,
)
from raytrack.simulation.measurements import RadioConfig
from raytrack.tracking.receiverband import BANDWIDTH_FACTORS, BandMaps
from raytrack.tracking.tracedmap import tabulate_traced_map
from raytrack.tracking.walldelay import WallDelayMaps

CACHE_FORMAT = 4
"""Version of the ``.npz`` layout; part of the key."""


@dataclass(frozen=True, slots=True)
class TracedMapSpec:
    """Everything besides the building and the anchors that decides a traced map.

    Parameters
    ----------
    radio : RadioConfig
        The receiver that made the log (carrier, bandwidth, detector, link budget).
    cell_m : float
    samples_per_cell : int
    kernel_sigma_s : float
        σ_k of eq. (1): the LOS timing noise the trackers assume.
    outlier_weight : float
        ε of eq. (1).
    snr_db : float or None
        An AGC receiver's SNR relative to the strongest path instead of the link budget.
    seed : int
        Sample positions and receiver noise of the trace.
    spatial_weight : float
        β of the neighbour blending (eq. 2 of :mod:`raytrack.tracking.tracedmap`).
    wall_delay_hypotheses : tuple of (float, float)
        The walls' delay hypotheses, each a uniform factor range on the slab delay per
        sample (:func:`~raytrack.simulation.biasmap.traced_bias_maps`); a track chooses
        among them online and starts from ``wall_delay_start``.
    wall_delay_start : int
    wall_loss_db : tuple of (float, float) or None
        Per wall-delay hypothesis, the range of the extra loss per penetrated wall each sample
        draws (:data:`~raytrack.simulation.biasmap.WALL_LOSS_DB`; None: none).
    through_wall_order : tuple of int or None
        Per wall-delay hypothesis, the most reflections a path through a wall may have
        (:data:`~raytrack.simulation.biasmap.THROUGH_WALL_ORDER`; None: 0, the direct path only).
    bandwidth_factors : tuple of float
        The receiver-bandwidth hypotheses, as factors on ``radio.bandwidth_hz``
        (:func:`~raytrack.simulation.biasmap.traced_band_maps`); a track starts from
        ``bandwidth_start``.
    bandwidth_start : int
    """

    radio: RadioConfig = field(default_factory=RadioConfig)
    cell_m: float = 0.5
    samples_per_cell: int = 8
    kernel_sigma_s: float = 0.5e-9
    outlier_weight: float = 0.03
    snr_db: float | None = None
    seed: int = 0
    spatial_weight: float = 0.5
    wall_delay_hypotheses: tuple = WALL_DELAY_HYPOTHESES
    wall_delay_start: int = 1
    wall_loss_db: tuple | None = WALL_LOSS_DB
    through_wall_order: tuple | None = THROUGH_WALL_ORDER
    bandwidth_factors: tuple = BANDWIDTH_FACTORS
    bandwidth_start: int = 1


def default_cache_dir() -> Path:
    """``$RAYTRACK_CACHE_DIR``, else ``$XDG_CACHE_HOME/raytrack``, else ``~/.cache/raytrack``; then ``traced-maps``."""
    return cache_dir("traced-maps")


def cache_key(mesh_path: str | Path, anchors_m: np.ndarray, height_m: float, spec: TracedMapSpec) -> str:
    """The SHA-256 hex key of a traced map (see the module doc)."""
    whole, _ = map_digest(Path(mesh_path))
    anchors = np.ascontiguousarray(np.asarray(anchors_m, dtype=np.float64).reshape(-1, 3))
    record = {
        "format": CACHE_FORMAT,
        "raytrack": __version__,
        "map_sha256": whole,
        "anchors_sha256": hashlib.sha256(anchors.tobytes()).hexdigest(),
        "height_m": float(height_m),
        "spec": asdict(spec),
    }
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=repr).encode()).hexdigest()


def _read(path: Path, key: str) -> BandMaps:
    """Load a cached map; any mismatch raises ValueError."""
    with np.load(path, allow_pickle=False) as z:
        if int(z["format"]) != CACHE_FORMAT or str(z["key"]) != key:
            raise ValueError("written for another map, receiver or raytrack version")
        samples = z["bias_samples_s"]  # (bandwidths, wall-delay hypotheses, M, C, J)
        factors = tuple((float(lo), float(hi)) for lo, hi in z["factors"])
        if samples.ndim != 5 or samples.shape[:2] != (len(z["bandwidths_hz"]), len(factors)):
            raise ValueError(f"bias samples of shape {samples.shape} for {len(z['bandwidths_hz'])} bandwidths "
                             f"and {len(factors)} wall-delay hypotheses")

        def tabulate(s: np.ndarray):  # noqa: ANN202
            return tabulate_traced_map(z["origin_xy_m"], float(z["cell_m"]), s, z["los"], z["attempts"],
                                       float(z["kernel_sigma_s"]), float(z["outlier_weight"]),
                                       min_samples=int(z["min_samples"]), connected=z["connected"],
                                       spatial_weight=float(z["spatial_weight"]))

        bands = tuple(WallDelayMaps(maps=tuple(tabulate(s) for s in band), factors=factors, start=int(z["start"]))
                      for band in samples)
        return BandMaps(bands=bands, bandwidths_hz=tuple(float(b) for b in z["bandwidths_hz"]),
                        start=int(z["band_start"]))


def _write(path: Path, key: str, maps: BandMaps) -> None:
    # durable: the cache is the product of seconds of tracing, keep it across a power loss
    tm = maps.walls.maps[0]  # the hypotheses share the raster, the detections' LOS and the blending
    with atomic_file(path, "wb", durable=True) as fh:
        np.savez_compressed(
            fh, format=np.int64(CACHE_FORMAT), key=np.str_(key), origin_xy_m=tm.origin_xy_m, cell_m=np.float64(tm.cell_m),
            bias_samples_s=np.stack([np.stack([m.bias_samples_s.astype(np.float64) for m in band.maps])
                                     for band in maps.bands]), los=tm.los,
            attempts=tm.attempts, kernel_sigma_s=np.float64(tm.fallback.sigma_s),
            outlier_weight=np.float64(tm.outlier_weight), min_samples=np.int64(tm.min_samples),
            spatial_weight=np.float64(tm.spatial_weight),
            connected=tm.connected if tm.connected is not None else np.ones((4, *tm.known.shape[1:]), dtype=bool),
            factors=np.asarray(maps.walls.factors, dtype=np.float64), start=np.int64(maps.walls.start),
            bandwidths_hz=np.asarray(maps.bandwidths_hz, dtype=np.float64), band_start=np.int64(maps.start),
        )


def load_or_build(
    building: Building,
    floor_plan,
    mesh_path: str | Path,
    anchors_m: np.ndarray,
    spec: TracedMapSpec,
    *,
    height_m: float | None = None,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[BandMaps, str]:
    """The traced maps (per bandwidth, one per wall-delay hypothesis) of ``building`` for ``anchors_m``, from the cache when it holds them.

    Parameters
    ----------
    building, floor_plan
        The loaded map and its floor plan at the tracking height.
    mesh_path : path
        The file ``building`` was loaded from (its files are hashed).
    anchors_m : (M, 3) float64
    spec : TracedMapSpec
    height_m : float, optional
        Tracking height (default the building's).
    cache_dir : path, optional
        Default :func:`default_cache_dir`.
    use_cache : bool
        False: trace and neither read nor write the cache.
    progress : callable, optional
        ``progress(done, total)`` per anchor while tracing.

    Returns
    -------
    traced_maps : BandMaps
    status : {"cached", "built", "rebuilt", "uncached"}
        ``"rebuilt"``: a cache file existed but could not be trusted (a warning says why).
    """
    h = float(building.tracking_height_m if height_m is None else height_m)
    anchors = np.asarray(anchors_m, dtype=np.float64).reshape(-1, 3)

    def build() -> BandMaps:
        return traced_band_maps(building, floor_plan, np.random.default_rng(spec.seed), radio=spec.radio,
                                cell_m=spec.cell_m, samples_per_cell=spec.samples_per_cell,
                                kernel_sigma_s=spec.kernel_sigma_s, height_m=h, outlier_weight=spec.outlier_weight,
                                snr_db=spec.snr_db, anchors_m=anchors, progress=progress,
                                spatial_weight=spec.spatial_weight, hypotheses=spec.wall_delay_hypotheses,
                                start=spec.wall_delay_start, wall_loss_db=spec.wall_loss_db,
                                through_wall_order=spec.through_wall_order,
                                bandwidth_factors=spec.bandwidth_factors,
                                bandwidth_start=spec.bandwidth_start)

    if not use_cache:
        return build(), "uncached"
    key = cache_key(mesh_path, anchors, h, spec)
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / f"{key}.npz"
    status = "built"
    if path.is_file():
        try:
            return _read(path, key), "cached"
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError, InputError) as exc:
            warnings.warn(f"traced-map cache {path} is unusable ({exc}); rebuilding it", RuntimeWarning, stacklevel=2)
            status = "rebuilt"
    elif path.exists():
        raise InputError(f"traced-map cache {path} exists but is not a regular file")
    tm = build()
    try:
        _write(path, key, tm)
    except (InputError, OSError) as exc:  # a read-only cache folder costs the reuse, not the run
        warnings.warn(f"could not write the traced-map cache ({exc}); the map is used uncached", RuntimeWarning,
                      stacklevel=2)
    return tm, status
