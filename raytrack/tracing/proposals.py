"""Surface sequences proposed by rays shot from the transmitter, for orders too large to enumerate.

A city has 10^4–10^5 surfaces: the image tree of order k holds up to S^k sequences, nearly
all of which no path follows (the surfaces hide one another). Where enumerating an order
would cost too much (:func:`raytrack.tracing.images.build_image_tree` decides), its
sequences are taken from rays instead, the way NVIDIA Sionna RT finds its specular
candidates: a Fibonacci lattice of directions from the TX, each ray reflected specularly
on every surface it hits, the surfaces met in order recorded. Each distinct sequence of
length k is an order-k candidate that the exact image method then solves and validates
for every receiver, so each path found is exact and every receiver gets the same
candidates; what is sampled is which sequences are tried. A path is missed only if no ray
of the lattice follows its sequence of surfaces (its ray tube falls between the lattice's
directions, ~√(4π/N) rad apart): the trace's :class:`~raytrack.tracing.completeness.Completeness`
marks such an order as proposed by rays, never as complete.

Memory: the rays are shot in batches of :data:`BATCH`; a batch holds about ``K + 12``
eight-byte numbers per ray (its sequence, origin, direction, their compacted copies and
Embree's float32 inputs: ~65 MB for 2^19 rays at K = 3), the result only the distinct
sequences (a few thousand in a city).
"""

from __future__ import annotations

import threading

import numpy as np
from numba import njit

from raytrack.tracing.scene import TraceScene

RAYS = 1 << 21
"""Rays shot per transmitter (Sionna RT's default ``samples_per_src`` is 10^6)."""
BATCH = 1 << 19
"""Rays traced together (bounds the memory of one pass)."""


def fibonacci_directions(n: int) -> np.ndarray:
    """``(n, 3) float64`` unit vectors of the spherical Fibonacci lattice (near-uniform, deterministic).

    Point i has z = 1 − (2i + 1)/n and azimuth 2π i / φ (φ the golden ratio).
    """
    return _lattice_slice(0, n, n)


def ray_sequences(scene: TraceScene, tx_m: np.ndarray, max_order: int, num_rays: int = RAYS,
                  stop: threading.Event | None = None) -> tuple[np.ndarray, ...] | None:
    """Distinct surface sequences that rays from ``tx_m`` follow, by reflection order.

    Parameters
    ----------
    scene : TraceScene
    tx_m : (3,) float64
    max_order : int
        Reflections each ray is followed through.
    num_rays : int
    stop : threading.Event, optional
        Set by another thread to give up (checked between batches of :data:`BATCH` rays).

    Returns
    -------
    tuple of (N_k, k) int64, k = 1..max_order, or None if stopped
        Surface indices in the order a ray meets them, each sequence once, sorted.
    """
    tx_m = np.asarray(tx_m, dtype=np.float64)
    found: list[list[np.ndarray]] = [[] for _ in range(max_order)]
    for start in range(0, num_rays, BATCH):
        if stop is not None and stop.is_set():
            return None
        dirs = _lattice_slice(start, min(start + BATCH, num_rays), num_rays)
        seq = _bounce(scene, tx_m, dirs, max_order, stop)
        if stop is not None and stop.is_set():
            return None
        for k in range(1, max_order + 1):
            rows = seq[seq[:, k - 1] >= 0, :k]
            if len(rows):
                found[k - 1].append(_unique_rows(rows, scene.num_surfaces))
    return tuple(_unique_rows(np.concatenate(f), scene.num_surfaces) if f else np.zeros((0, k + 1), dtype=np.int64)
                 for k, f in enumerate(found))


@njit(cache=True, nogil=True)
def _lattice(lo, hi, n, out):  # pragma: no cover - compiled
    """Points ``lo:hi`` of the n-point spherical Fibonacci lattice into ``out (hi − lo, 3)``."""
    golden = (1.0 + np.sqrt(5.0)) / 2.0
    for j in range(hi - lo):
        i = float(lo + j)
        z = 1.0 - (2.0 * i + 1.0) / n
        r = np.sqrt(max(0.0, 1.0 - z * z))
        phi = 2.0 * np.pi * i / golden
        out[j, 0], out[j, 1], out[j, 2] = r * np.cos(phi), r * np.sin(phi), z


def _lattice_slice(lo: int, hi: int, n: int) -> np.ndarray:
    out = np.empty((hi - lo, 3))
    _lattice(lo, hi, n, out)
    return out


@njit(cache=True, nogil=True)
def _reflect(face, ray, o, d, face_surface, plane_id, normal, offset, step, seq, depth):  # pragma: no cover
    """The rays that hit ``face`` (≥ 0), compacted: their surface recorded in ``seq[:, depth]``,
    origin moved to the exact crossing of that surface's plane (n·(o + t d) = δ) and a
    ``step`` on, direction reflected (d' = d − 2 (d·n) n). Returns ``(ray, o, d, plane)``."""
    m = 0
    for i in range(face.shape[0]):
        m += face[i] >= 0
    ray2 = np.empty(m, dtype=np.int64)
    o2 = np.empty((m, 3))
    d2 = np.empty((m, 3))
    plane = np.empty(m, dtype=np.int64)
    j = 0
    for i in range(face.shape[0]):
        if face[i] < 0:
            continue
        s = face_surface[face[i]]
        seq[ray[i], depth] = s
        n0, n1, n2 = normal[s, 0], normal[s, 1], normal[s, 2]
        dn = d[i, 0] * n0 + d[i, 1] * n1 + d[i, 2] * n2
        t = (offset[s] - (o[i, 0] * n0 + o[i, 1] * n1 + o[i, 2] * n2)) / (dn if dn != 0.0 else 1.0)
        t = max(t, 0.0)
        for a in range(3):
            na = n0 if a == 0 else (n1 if a == 1 else n2)
            da = d[i, a] - 2.0 * dn * na
            o2[j, a] = o[i, a] + t * d[i, a] + step * da
            d2[j, a] = da
        ray2[j] = ray[i]
        plane[j] = plane_id[s]
        j += 1
    return ray2, o2, d2, plane


def _bounce(scene: TraceScene, tx_m: np.ndarray, dirs: np.ndarray, max_order: int,
            stop: threading.Event | None = None) -> np.ndarray:
    """``(n, K) int64``: the surfaces each ray meets, −1 once it leaves the scene (or ``stop`` is set)."""
    n = len(dirs)
    seq = np.full((n, max_order), -1, dtype=np.int64)
    # The ray query is float32 about the scene's centre: a ray starts this far along its
    # direction, and a hit on the plane it leaves (round-off) is stepped over.
    step = 1e-6 * scene.scale_m
    ray = np.arange(n)  # the rays still in the scene, compacted after every bounce
    d = np.ascontiguousarray(dirs, dtype=np.float64)
    o = tx_m + step * d
    plane = np.full(n, -1, dtype=np.int64)
    reach = np.full(n, 4.0 * scene.scale_m)
    for depth in range(max_order):
        if stop is not None and stop.is_set():
            break
        # Embree's cheapest query (the face only); the hit point is then the exact crossing
        # of the ray with that face's plane, in float64.
        face = scene.first_faces(o, d, reach[:len(ray)])
        for _ in range(2):  # step over self-hits on the plane just left
            again = np.flatnonzero(face >= 0)
            again = again[scene.plane_id[scene.face_surface[face[again]]] == plane[again]]
            if len(again) == 0:
                break
            o[again] += 10.0 * step * d[again]
            face[again] = scene.first_faces(o[again], d[again], reach[:len(again)])
        ray, o, d, plane = _reflect(face, ray, o, d, scene.face_surface, scene.plane_id, scene.normal,
                                    scene.offset_m, step, seq, depth)
        if len(ray) == 0:
            break
    return seq


def _unique_rows(rows: np.ndarray, num_surfaces: int) -> np.ndarray:
    """Distinct rows of ``(m, k)`` surface indices, sorted (one int64 key per row where it fits)."""
    k = rows.shape[1]
    if k * np.log2(max(num_surfaces, 2)) < 62:
        key = np.zeros(len(rows), dtype=np.int64)
        for j in range(k):
            key = key * num_surfaces + rows[:, j]
        _, first = np.unique(key, return_index=True)
        return rows[first]
    return np.unique(rows, axis=0)
