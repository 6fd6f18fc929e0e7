"""Which faces a straight segment meets: occlusion and wall penetration.

Embree (through embreex) answers first-hit queries in float32; the segment is walked
hit by hit in float64. Hits on the plane of a segment's own end points are round-off (a
straight line meets a plane once) and are skipped, so a ray leaving a wall at a grazing
angle does not occlude itself.

At an end lying on a surface (an interaction point) the walk starts where the segment has
left that plane's round-off band: after ``noise_m / sin θ`` of arc (θ the angle to the
plane, ``noise_m`` = ``FreeCells.noise_m``, 4e-6 of the building's size, some thirty
times float32's resolution there), but never later than ``eps_m``. So a blocker tens of
micrometres from an interaction point is seen, while a leg leaving its own plane at a
grazing angle still starts ``eps_m`` out and skips its own plane's hits. At a free end
(TX, RX: the tracer keeps them ``min_segment_m`` off every surface) it starts ``eps_m``
out. It stops as far short of the other end. After a hit it steps ``eps_m`` on.

Where only a yes/no is asked (``max_hits=0``) the first query returns the face alone and
only the few segments whose first hit lies on their own planes walk on: the answer is
the walk's. (Most segments of a trace never get here: ``legs`` decides them first.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raytrack.tracing.scene import TraceScene


def segment_hits(
    scene: TraceScene,
    a_m: np.ndarray,
    b_m: np.ndarray,
    start_surface: np.ndarray,
    end_surface: np.ndarray,
    max_hits: int,
    eps_m: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces met by each segment a → b, in order, up to ``max_hits``.

    Parameters
    ----------
    scene : TraceScene
    a_m, b_m : (n, 3) float64
        Segment end points.
    start_surface, end_surface : (n,) int64
        Surface each end point lies on (−1 for a free point such as TX or RX); hits on
        these surfaces' planes are ignored.
    max_hits : int
        Record at most this many hits; ``more`` flags segments with further hits.
    eps_m : float
        Distance stepped past each hit, and the most skipped at an end point lying on a
        surface (see the module docstring).

    Returns
    -------
    faces : (n, max_hits) int64, −1 padded
    t_m : (n, max_hits) float64 distance of each hit from ``a_m``, NaN padded
    more : (n,) bool — the segment meets more than ``max_hits`` faces
    """
    if max_hits > 0:
        return _walk(scene, a_m, b_m, start_surface, end_surface, max_hits, eps_m)
    n = len(a_m)
    faces = np.full((n, 0), -1, dtype=np.int64)
    t_out = np.full((n, 0), np.nan)
    more = np.zeros(n, dtype=bool)
    if n == 0:
        return faces, t_out, more
    seg = b_m - a_m
    length = np.linalg.norm(seg, axis=1)
    start, stop = _span(scene, a_m, b_m, length, start_surface, end_surface, eps_m)
    live = np.flatnonzero(stop > start)
    if len(live):
        # Yes/no: one face-only query; only segments whose first hit is on an own plane walk on.
        d = seg[live] / length[live, None]
        face = scene.first_faces(a_m[live] + start[live, None] * d, d, stop[live] - start[live])  # the walk's first ray
        hit = face >= 0
        plane = scene.plane_id
        p = plane[scene.face_surface[np.maximum(face, 0)]]
        sa, sb = start_surface[live], end_surface[live]
        own = hit & (((sa >= 0) & (p == plane[np.maximum(sa, 0)])) | ((sb >= 0) & (p == plane[np.maximum(sb, 0)])))
        more[live[hit & ~own]] = True
        rest = live[own]
        if len(rest):
            more[rest] = _walk(scene, a_m[rest], b_m[rest], start_surface[rest], end_surface[rest], 0, eps_m)[2]
    return faces, t_out, more


def _walk(scene: TraceScene, a_m: np.ndarray, b_m: np.ndarray, start_surface: np.ndarray, end_surface: np.ndarray,
          max_hits: int, eps_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hit-by-hit walk of :func:`segment_hits`."""
    n = len(a_m)
    faces = np.full((n, max_hits), -1, dtype=np.int64)
    t_out = np.full((n, max_hits), np.nan)
    more = np.zeros(n, dtype=bool)
    if n == 0:
        return faces, t_out, more
    seg = b_m - a_m
    length = np.linalg.norm(seg, axis=1)
    d = seg / np.where(length > 0, length, 1.0)[:, None]
    plane = scene.plane_id
    ignore_a = np.where(start_surface >= 0, plane[np.maximum(start_surface, 0)], -1)
    ignore_b = np.where(end_surface >= 0, plane[np.maximum(end_surface, 0)], -1)
    pos, stop = _span(scene, a_m, b_m, length, start_surface, end_surface, eps_m)  # pos: distance walked from a
    count = np.zeros(n, dtype=np.int64)
    live = np.flatnonzero(stop > pos)
    # Each pass consumes one hit per live segment; self-hits cost a pass but are rare.
    for _ in range(4 * max_hits + 8):
        if len(live) == 0:
            break
        origin = a_m[live] + pos[live, None] * d[live]
        remaining = stop[live] - pos[live]
        face, t = scene.first_hits(origin, d[live], remaining)
        hit = face >= 0
        live, face, t = live[hit], face[hit], t[hit]
        if len(live) == 0:
            break
        p = plane[scene.face_surface[face]]
        real = (p != ignore_a[live]) & (p != ignore_b[live])
        at = pos[live] + t
        rec = live[real]
        full = count[rec] >= max_hits
        more[rec[full]] = True
        ok = rec[~full]
        slot = count[ok]
        faces[ok, slot] = face[real][~full]
        t_out[ok, slot] = at[real][~full]
        count[ok] += 1
        pos[live] = at + eps_m
        live = live[~np.isin(live, rec[full])]
    return faces, t_out, more


def _span(scene: TraceScene, a_m: np.ndarray, b_m: np.ndarray, length: np.ndarray, start_surface: np.ndarray,
          end_surface: np.ndarray, eps_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``(start, stop)``, each ``(n,)`` m from ``a_m``: the stretch of each segment the walk queries.

    At an end on surface s the segment is within round-off of s's plane for
    ``noise · L / rise`` of arc (``rise`` the other end's distance from the plane: the
    distance grows linearly along the segment); the walk starts past that, or at
    ``eps_m`` if that is nearer. At a free end it starts ``eps_m`` out.
    """
    noise = scene.cells.noise_m

    def band(surface: np.ndarray, other: np.ndarray) -> np.ndarray:
        on = surface >= 0
        s = np.maximum(surface, 0)
        rise = np.abs(np.einsum("ij,ij->i", other, scene.normal[s]) - scene.offset_m[s])
        with np.errstate(divide="ignore", invalid="ignore"):
            zone = np.where(rise > 0, noise * length / np.where(rise > 0, rise, 1.0), np.inf)
        return np.where(on, np.minimum(zone, eps_m), eps_m)

    return band(start_surface, b_m), length - band(end_surface, a_m)


def segments_clear(
    scene: TraceScene, a_m: np.ndarray, b_m: np.ndarray, start_surface: np.ndarray, end_surface: np.ndarray,
    eps_m: float = 1e-4,
) -> np.ndarray:
    """``(n,) bool``: the segment a → b meets no face besides its own end surfaces."""
    _, _, more = segment_hits(scene, a_m, b_m, start_surface, end_surface, 0, eps_m)
    return ~more


@dataclass(frozen=True, slots=True)
class Penetration:
    """The walls each of n segments passes through (the tracer's transmissions)."""

    valid: np.ndarray  # (n,) bool: at most t_max walls and nothing else in the way
    count: np.ndarray  # (n,) walls penetrated
    surface: np.ndarray  # (n, t) surfaces penetrated, in order, -1 padded
    points_m: np.ndarray  # (n, t, 3)


def penetrations(scene: TraceScene, a: np.ndarray, b: np.ndarray, sa: np.ndarray, sb: np.ndarray, t_max: int,
                 clear: np.ndarray) -> Penetration:
    """Walls a segment passes through: thin surfaces once, solid bodies at their entry face.

    ``a``, ``b`` (n, 3) float64 segment ends on surfaces ``sa``, ``sb`` (n,) (−1: a free end);
    at most ``t_max`` walls may be penetrated.

    ``clear`` marks segments known to meet nothing (they are not queried).
    """
    n = len(a)
    raw = 2 * t_max + 1  # a solid wall is met twice (entry and exit face)
    faces = np.full((n, raw), -1, dtype=np.int64)
    t = np.full((n, raw), np.nan)
    more = np.zeros(n, dtype=bool)
    ask = np.flatnonzero(~clear)
    if len(ask):
        faces[ask], t[ask], more[ask] = segment_hits(scene, a[ask], b[ask], sa[ask], sb[ask], raw)
    w = max(t_max, 1)
    surface = np.full((n, w), -1, dtype=np.int64)
    points = np.full((n, w, 3), np.nan)
    hit = faces >= 0
    s = np.where(hit, scene.face_surface[np.maximum(faces, 0)], -1)
    d = b - a
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    dn = np.einsum("nj,nhj->nh", d, scene.normal[np.maximum(s, 0)])
    # Exit faces of solids do not count: the wall was counted where the ray entered it.
    counted = hit & (~scene.solid_surface[np.maximum(s, 0)] | (dn < 0))
    count = counted.sum(axis=1)
    valid = ~more & (count <= t_max)
    if t_max > 0 and counted.any():
        order = np.argsort(~counted, axis=1, kind="stable")[:, :w]
        take = np.take_along_axis(counted, order, axis=1)
        surface = np.where(take, np.take_along_axis(s, order, axis=1), -1)
        tt = np.take_along_axis(t, order, axis=1)
        points = np.where(take[..., None], a[:, None, :] + tt[..., None] * d[:, None, :], np.nan)
    return Penetration(valid=valid, count=count, surface=surface, points_m=points)
