"""Which closed bodies are rooms (a shell around air) and which are solids (material inside).

A closed, consistently wound body says nothing by its winding about which side is air:
an outward-wound box is a pillar from outside and a room from inside (NVIDIA Sionna RT's
``box`` scenes are closed metal shells holding the transmitter). raytrack decides by
size. Every solid of a building — a wall, a slab, a pillar, a cabinet, a kiosk — is thin
in some direction: somewhere a ray cast from one of its faces straight into it leaves it
again within a metre or so. A room is not: from every face the opposite side is at least
the height a person stands in. So, in ``wall_model = "auto"``, a closed body is a
**room shell** (thin, two-sided sheets of its material) when its **depth** — the
shortest distance, over its faces, from the face's centroid along the inward normal to
the body's next face — is at least :data:`ROOM_DEPTH_M`; otherwise it is a solid.

The rule needs no transmitter: it is decided when the map is loaded, the same for every
trace. A closed body that is a room by this rule but was meant as a solid block (a 3 m
cube of concrete) takes ``wall_model = "solid"`` for its part; a closet smaller than
:data:`ROOM_DEPTH_M` meant as a room takes ``"thin"``. Thin is what Sionna RT does with
every surface, so a room shell traces as it does there.
"""

from __future__ import annotations

import numpy as np
import trimesh

ROOM_DEPTH_M = 2.0
"""Least depth of a closed body that is a room: about a person's height, more than any solid wall's thickness."""


def body_depths_m(vertices: np.ndarray, faces: np.ndarray, body: np.ndarray, closed: np.ndarray,
                  volume_m3: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
    """Depth of each closed body: the shortest inward distance across it from one of its faces.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    body : (F,) int64 — body of each face (:func:`~raytrack.geometry.surfaces.face_bodies`)
    closed : (B,) bool
    volume_m3 : (B,) float64 — signed volume; its sign says which way is inward
    which : (B,) bool, optional
        Bodies to measure (default: every closed body with a non-zero volume).

    Returns
    -------
    (B,) float64, m
        ``inf`` for bodies not measured, and for a body none of whose inward rays meets
        the body again (numerically grazing: no solid is that).
    """
    from raytrack.geometry.surfaces import face_geometry, volume_tolerance_m3

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n_body = len(closed)
    depth = np.full(n_body, np.inf)
    measure = closed & (np.abs(volume_m3) > volume_tolerance_m3(vertices))
    if which is not None:
        measure &= which
    rays = np.flatnonzero(measure[body])
    if len(rays) == 0:
        return depth
    cross, area = face_geometry(vertices, faces[rays])
    inward = -cross / (2.0 * area[:, None]) * np.sign(volume_m3[body[rays]])[:, None]
    scale = max(float(np.ptp(vertices, axis=0).max()), 1.0)
    eps = max(1e-5, 1e-7 * scale)  # step into the body so the own face is not hit
    origin = vertices[faces[rays]].mean(axis=1) + eps * inward
    mesh = trimesh.Trimesh(vertices, faces, process=False, validate=False)
    loc, ray, tri = mesh.ray.intersects_location(origin, inward, multiple_hits=True)
    if len(ray) == 0:
        return depth
    dist = np.einsum("ij,ij->i", loc - origin[ray], inward[ray]) + eps
    own = (body[tri] == body[rays[ray]]) & (tri != rays[ray]) & (dist > eps)
    np.minimum.at(depth, body[rays[ray[own]]], dist[own])
    return depth


def room_shell_bodies(vertices: np.ndarray, faces: np.ndarray, body: np.ndarray, closed: np.ndarray,
                      volume_m3: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
    """``(B,) bool``: closed bodies at least :data:`ROOM_DEPTH_M` deep (see the module docstring).

    Parameters are those of :func:`body_depths_m`; bodies not in ``which``, and bodies
    without a measured depth, are never rooms.
    """
    depth = body_depths_m(vertices, faces, body, closed, volume_m3, which)
    return np.isfinite(depth) & (depth >= ROOM_DEPTH_M)
