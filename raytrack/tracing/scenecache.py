"""The tracer's building-dependent data cached on disk, keyed by a digest of the geometry.

:func:`~raytrack.tracing.scene.build_trace_scene` costs a fraction of a second for a floor
(most of it loading its compiled kernels) and seconds for a furnished one; it depends only
on the mesh and its surfaces. :func:`cached_trace_scene` keeps its arrays in one ``.npz``
per geometry under ``cache_dir("scenes")`` (see :mod:`raytrack.cachedir`), written
atomically; Embree's scene and the solid mesh are rebuilt in each process
(:func:`~raytrack.tracing.scene.occlusion_parts`). The key is the SHA-256 of this file
format, raytrack's version and every array the scene is built from (vertices, faces,
their surfaces, planes, two-sidedness, the surface polygons and the bounds), so any change
to the geometry or to raytrack builds afresh. A file that does not load, or whose key
differs, is rebuilt with a warning, never trusted.
"""

from __future__ import annotations

import hashlib
import warnings
import zipfile
from dataclasses import fields
from pathlib import Path

import numpy as np
import shapely

from raytrack import __version__
from raytrack.atomic import atomic_file
from raytrack.cachedir import cache_dir
from raytrack.errors import RaytrackWarning
from raytrack.geometry.building import Building
from raytrack.tracing.cells import FreeCells
from raytrack.tracing.polygon import PolygonIndex
from raytrack.tracing.scene import TraceScene, build_trace_scene, occlusion_parts

SCENE_FORMAT = 2
"""Version of the ``.npz`` layout; part of the key (2: boolean arrays stored as bits)."""
_BITS, _BITS_SHAPE = "~bits", "~bits_shape"  # a boolean array packed eight to a byte, and its shape
_PARTS = {"polygon_index": PolygonIndex, "cells": FreeCells}
_PER_PROCESS = ("building", "_center", "_embree", "_solid_mesh")


def scene_key(building: Building) -> str:
    """SHA-256 hex digest of everything :func:`build_trace_scene` reads from ``building``."""
    h = hashlib.sha256(f"raytrack-scene {SCENE_FORMAT} {__version__}".encode())
    s = building.surfaces
    for a in (building.mesh.vertices, building.mesh.faces, building.face_surface, s.normal, s.offset_m, s.two_sided,
              building.bounds_m):
        arr = np.ascontiguousarray(a)
        h.update(str((arr.dtype.str, arr.shape)).encode())
        h.update(arr.tobytes())
    for wkb in shapely.to_wkb(np.asarray(s.polygons, dtype=object)):
        h.update(len(wkb).to_bytes(8, "little"))
        h.update(wkb)
    return h.hexdigest()


def _columns(scene: TraceScene) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for f in fields(scene):
        if f.name in _PER_PROCESS:
            continue
        value = getattr(scene, f.name)
        if f.name in _PARTS:
            for g in fields(value):
                out[f"{f.name}.{g.name}"] = np.asarray(getattr(value, g.name))
        else:
            out[f.name] = np.asarray(value)
    return out


def _packed(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Boolean arrays as bits: a city's (S, S) side tables are 2 × 0.5 GB as bytes."""
    out: dict[str, np.ndarray] = {}
    for name, value in columns.items():
        if value.dtype == np.bool_:
            out[name + _BITS] = np.packbits(value.reshape(-1))
            out[name + _BITS_SHAPE] = np.asarray(value.shape, dtype=np.int64)
        else:
            out[name] = value
    return out


def _unpacked(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = {name: value for name, value in data.items() if not name.endswith((_BITS, _BITS_SHAPE))}
    for name in data:
        if name.endswith(_BITS):
            base = name[:-len(_BITS)]
            shape = tuple(int(n) for n in data[base + _BITS_SHAPE])
            out[base] = np.unpackbits(data[name], count=int(np.prod(shape))).view(np.bool_).reshape(shape)
    return out


def _write(path: Path, key: str, scene: TraceScene) -> None:
    with atomic_file(path, "wb") as fh:  # a cache, not a product: rebuilt if a crash loses it
        np.savez(fh, _format=np.int64(SCENE_FORMAT), _key=np.str_(key), **_packed(_columns(scene)))


def _read(path: Path, key: str, building: Building) -> TraceScene:
    """The scene stored at ``path``; ValueError if it is not the one ``key`` names."""
    with np.load(path, allow_pickle=False) as z:
        if int(z["_format"]) != SCENE_FORMAT or str(z["_key"]) != key:
            raise ValueError("written for another geometry or raytrack version")
        data = _unpacked({name: z[name] for name in z.files if not name.startswith("_")})
    kwargs: dict[str, object] = {}
    for f in fields(TraceScene):
        if f.name in _PER_PROCESS:
            continue
        if f.name in _PARTS:
            cls = _PARTS[f.name]
            kwargs[f.name] = cls(**{g.name: _scalar(data[f"{f.name}.{g.name}"]) for g in fields(cls)})
        else:
            kwargs[f.name] = _scalar(data[f.name])
    center, embree, solid_mesh = occlusion_parts(building)
    return TraceScene(building=building, _center=center, _embree=embree, _solid_mesh=solid_mesh, **kwargs)


def _scalar(value: np.ndarray) -> object:
    """A 0-d array back to the Python number it was stored from (``scale_m``, the cells' margins); arrays as stored."""
    return value.item() if value.ndim == 0 else value


def cached_trace_scene(building: Building, folder: str | Path | None = None) -> tuple[TraceScene, str]:
    """The building's :class:`TraceScene`, from the cache when it holds it.

    Returns
    -------
    scene : TraceScene
    status : {"cached", "built", "rebuilt"}
        ``"rebuilt"``: a cache file existed but could not be trusted (a warning says why).
    """
    key = scene_key(building)
    where = Path(folder) if folder is not None else cache_dir("scenes")
    path = where / f"{key}.npz"
    status = "built"
    if path.is_file():
        try:
            return _read(path, key, building), "cached"
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as exc:
            warnings.warn(f"{path}: unusable scene cache ({exc}); rebuilding it", RaytrackWarning, stacklevel=2)
            status = "rebuilt"
    scene = build_trace_scene(building)
    try:
        where.mkdir(parents=True, exist_ok=True)
        _write(path, key, scene)
    except OSError as exc:  # a read-only home still traces, just without the cache
        warnings.warn(f"{where}: cannot write the scene cache ({exc.strerror or exc})", RaytrackWarning, stacklevel=2)
    return scene, status
