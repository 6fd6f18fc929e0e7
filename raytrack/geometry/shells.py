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

The same rule says which closed bodies wound inward are solids to turn outward on load
(:func:`inward_faces`): a room shell's winding is no defect.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from raytrack.errors import MapError
from raytrack.geometry.surfaces import face_bodies, face_geometry, signed_volume, volume_tolerance_m3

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


def inward_faces(vertices: np.ndarray, faces: np.ndarray, face_part: np.ndarray,
                 part_wall_models: Sequence[str] | None = None) -> np.ndarray:
    """``(F,)`` bool: the faces of solid bodies wound inward (closed, negative signed volume).

    Such a body is a solid with every face reversed: flipping these faces makes it one.
    A room shell (see the module docstring) of an ``"auto"`` part is no solid and is left out, as is every body of a ``"thin"`` part; a ``"solid"`` part's are all in.

    Parameters
    ----------
    part_wall_models : sequence of {"auto", "thin", "solid"}, optional
        Per part (default: all ``"auto"``).
    """
    body, closed, _ = face_bodies(faces, face_part)
    volume = signed_volume(vertices, faces, body, len(closed))
    inward = closed & (volume < -volume_tolerance_m3(vertices))
    mode = body_wall_models(face_part, body, len(closed), part_wall_models)
    inward &= mode != "thin"
    auto = inward & (mode == "auto")
    if auto.any():
        inward &= ~room_shell_bodies(vertices, faces, body, closed, volume, auto)
    return inward[body]


def body_wall_models(face_part: np.ndarray, body: np.ndarray, n_body: int,
                 part_wall_models: Sequence[str] | None) -> np.ndarray:
    """``(B,)`` object array: the wall model of each body, its part's (a body lies in one part).

    Parameters
    ----------
    face_part : (F,) int64
    body : (F,) int64
    n_body : int
    part_wall_models : sequence of {"auto", "thin", "solid"} per part, or None (all ``"auto"``)
    """
    if part_wall_models is None:
        return np.full(n_body, "auto", dtype=object)
    models = np.asarray(list(part_wall_models), dtype=object)
    bad = [m for m in models if m not in ("auto", "thin", "solid")]
    if bad:
        raise MapError(f"wall_model must be 'auto', 'thin' or 'solid', got {bad[0]!r}")
    first = np.full(n_body, len(face_part), dtype=np.int64)
    np.minimum.at(first, body, np.arange(len(face_part)))
    return models[np.asarray(face_part, dtype=np.int64)[first]]
