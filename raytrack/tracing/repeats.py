"""One physical path once: repeats found through coplanar mirrors that overlap.

Two surfaces on one plane whose outlines meet (a building's bottom lying in the ground,
a wall's bottom face on the floor, two wall pieces sharing an edge) are one mirror where
they meet. Image sequences that differ only in which of them they name have the same
images, hence the same reflection points and the same path; the image tree cannot tell
them apart before a receiver is seen, so the repeats are merged after backtracking.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol, TypeVar

import numpy as np

from raytrack.tracing.scene import TraceScene


class _PathSet(Protocol):
    """What is read of the tracer's path sets (``tracer.PathSet``)."""

    rx_index: np.ndarray
    order: int
    interaction: np.ndarray
    surface: np.ndarray
    points_m: np.ndarray
    virtual_tx_m: np.ndarray


PathSetLike = TypeVar("PathSetLike", bound=_PathSet)


def merge_coplanar(scene: TraceScene, sets: list[PathSetLike]) -> list[PathSetLike]:
    """Paths of one order without repeats: one path per receiver and sequence of planes.

    Two coplanar surfaces that overlap (a building's bottom lying in the ground) are one
    mirror where they overlap: their image sequences are the same, so their reflection
    points are, and the same physical path would be found once per surface. The first
    found (the lowest surface indices) is kept.

    Only paths meeting a surface with such a twin (``TraceScene.coplanar_twin``) are
    compared; on a map without twins this costs nothing.

    Parameters
    ----------
    scene : TraceScene
    sets : list of the tracer's path sets of one order

    Returns
    -------
    list of path sets, the repeats left out
    """
    plane_id, shared = scene.plane_id, scene.coplanar_twin
    if not sets or not shared.any():
        return sets
    width = max(p.surface.shape[1] for p in sets)
    n = sum(len(p.rx_index) for p in sets)
    surface = np.full((n, width), -1, dtype=np.int64)
    kind = np.zeros((n, width), dtype=np.int64)
    rx = np.empty(n, dtype=np.int64)
    at = 0
    for p in sets:
        m, w = p.surface.shape
        surface[at:at + m, :w], kind[at:at + m, :w], rx[at:at + m] = p.surface, p.interaction, p.rx_index
        at += m
    # A repeat needs two twins of one plane among the paths: compare only paths meeting such a pair.
    met = np.zeros(len(shared), dtype=bool)
    met[surface[surface >= 0]] = True
    live = shared & met
    live &= np.bincount(plane_id[live], minlength=int(plane_id.max()) + 1)[plane_id] >= 2
    if not live.any():
        return sets
    rows = np.flatnonzero((live[np.maximum(surface, 0)] & (surface >= 0)).any(axis=1))
    if len(rows) < 2:
        return sets
    s = surface[rows]
    key = np.column_stack([rx[rows], np.where(s >= 0, plane_id[np.maximum(s, 0)] + 1, 0), kind[rows]])
    dims = key.max(axis=0) + 1
    if np.sum(np.log2(dims.astype(np.float64))) < 62:  # one int64 per row: a fast 1-D unique
        _, first = np.unique(np.ravel_multi_index(tuple(key.T), tuple(int(d) for d in dims)), return_index=True)
    else:
        _, first = np.unique(key, axis=0, return_index=True)
    if len(first) == len(rows):
        return sets
    keep = np.ones(n, dtype=bool)
    keep[rows] = False
    keep[rows[first]] = True  # np.unique's index is each key's first occurrence
    out, at = [], 0
    for p in sets:
        mine = np.flatnonzero(keep[at:at + len(p.rx_index)])
        at += len(p.rx_index)
        if len(mine):
            out.append(replace(p, rx_index=p.rx_index[mine], interaction=p.interaction[mine],
                               surface=p.surface[mine], points_m=p.points_m[mine],
                               virtual_tx_m=p.virtual_tx_m[mine]))
    return out
