"""The beam test of the image tree: which next surfaces an image's reflected beam can reach.

The beam of an image through its last surface is bounded by the four planes through the
image and the edges of that surface's bounding rectangle; a next surface whose rectangle's
corners all lie beyond one of them cannot be met by any ray of the beam (a separating
plane: conservative, never excludes a reachable surface). :func:`_beam_excludes` states
the test in numpy; the image tree uses the compiled :func:`_reachable_pairs`, which also
applies the cheaper reach tests first, and must agree with it pair for pair.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def _beam_excludes(image: np.ndarray, aperture: np.ndarray, candidates: np.ndarray, tol: float) -> np.ndarray:
    """Whether a candidate's corners all lie outside one side plane of the beam.

    The numpy statement of the test; the tree uses the compiled
    :func:`_beam_excludes_rows`, which must agree with it pair for pair.

    Parameters
    ----------
    image : (n, 3) apex of each beam
    aperture : (n, 4, 3) corners of the surface the beam passes through
    candidates : (n, 4, 3) corners of the next surface to test
    """
    a = aperture - image[:, None, :]
    b = np.roll(aperture, -1, axis=1) - image[:, None, :]
    side_normal = np.cross(a, b)  # (n, 4, 3) plane through apex and one aperture edge
    inner = aperture.mean(axis=1) - image  # a point inside the beam
    sign = np.sign(np.einsum("nej,nj->ne", side_normal, inner))
    sign[sign == 0] = 1.0
    rel = candidates - image[:, None, :]  # (n, 4, 3)
    proj = np.einsum("nej,ncj->nec", side_normal, rel) * sign[:, :, None]  # (n, edge, corner)
    scale = np.linalg.norm(side_normal, axis=2, keepdims=True) * np.linalg.norm(rel, axis=2)[:, None, :] + 1e-300
    return np.any(np.all(proj / scale < -tol, axis=2), axis=1)


@njit(inline="always")
def _side_planes(image, aperture, i, side, sgn, side_norm):  # pragma: no cover - compiled
    """The four planes through the apex ``image[i]`` and the edges of ``aperture[i]``, each
    signed so that the aperture's centre is on its positive side; returns the apex."""
    ix, iy, iz = image[i, 0], image[i, 1], image[i, 2]
    cx = (((aperture[i, 0, 0] + aperture[i, 1, 0]) + aperture[i, 2, 0]) + aperture[i, 3, 0]) / 4.0 - ix
    cy = (((aperture[i, 0, 1] + aperture[i, 1, 1]) + aperture[i, 2, 1]) + aperture[i, 3, 1]) / 4.0 - iy
    cz = (((aperture[i, 0, 2] + aperture[i, 1, 2]) + aperture[i, 2, 2]) + aperture[i, 3, 2]) / 4.0 - iz
    for e in range(4):
        f = (e + 1) % 4
        ax, ay, az = aperture[i, e, 0] - ix, aperture[i, e, 1] - iy, aperture[i, e, 2] - iz
        bx, by, bz = aperture[i, f, 0] - ix, aperture[i, f, 1] - iy, aperture[i, f, 2] - iz
        side[e, 0] = ay * bz - az * by  # plane through the apex and one aperture edge
        side[e, 1] = az * bx - ax * bz
        side[e, 2] = ax * by - ay * bx
        d = (side[e, 0] * cx + side[e, 1] * cy) + side[e, 2] * cz
        sgn[e] = -1.0 if d < 0 else 1.0
        side_norm[e] = np.sqrt((side[e, 0] * side[e, 0] + side[e, 1] * side[e, 1]) + side[e, 2] * side[e, 2])
    return ix, iy, iz


@njit(inline="always")
def _outside_beam(side, sgn, side_norm, corners, c, ix, iy, iz, tol, rel, rel_norm):  # pragma: no cover
    """Whether all four corners of ``corners[c]`` lie beyond one side plane (by ``tol``)."""
    for q in range(4):
        rel[q, 0] = corners[c, q, 0] - ix
        rel[q, 1] = corners[c, q, 1] - iy
        rel[q, 2] = corners[c, q, 2] - iz
        rel_norm[q] = np.sqrt((rel[q, 0] * rel[q, 0] + rel[q, 1] * rel[q, 1]) + rel[q, 2] * rel[q, 2])
    for e in range(4):
        outside = True
        for q in range(4):
            proj = ((side[e, 0] * rel[q, 0] + side[e, 1] * rel[q, 1]) + side[e, 2] * rel[q, 2]) * sgn[e]
            if not proj / (side_norm[e] * rel_norm[q] + 1e-300) < -tol:
                outside = False
                break
        if outside:
            return True
    return False


@njit(cache=True, nogil=True)
def _beam_excludes_rows(image, aperture, row, col, corners, tol, out):  # pragma: no cover - compiled
    """:func:`_beam_excludes` for pairs grouped by parent, the same arithmetic: pair p tests
    ``corners[col[p]]`` against the beam of ``image[row[p]]`` through ``aperture[row[p]]``
    (``row`` sorted), so the beam's four side planes are computed once per parent."""
    side = np.empty((4, 3))
    sgn = np.empty(4)
    side_norm = np.empty(4)
    rel = np.empty((4, 3))
    rel_norm = np.empty(4)
    prev = -1
    ix = iy = iz = 0.0
    for p in range(row.shape[0]):
        if row[p] != prev:
            prev = row[p]
            ix, iy, iz = _side_planes(image, aperture, prev, side, sgn, side_norm)
        out[p] = _outside_beam(side, sgn, side_norm, corners, col[p], ix, iy, iz, tol, rel, rel_norm)


@njit(cache=True, nogil=True)
def _reachable_pairs(image, last, travel_front, front_has, back_has, prod, offset, two_sided, tol, aperture, corners,
                     beam_tol):  # pragma: no cover - compiled
    """``(row, surface)`` pairs, row-major, of next surfaces each image can reflect on:
    not its own, with a corner on the side of its last surface it travels into
    (``front_has``/``back_has``), the image strictly off the plane (on its front for a
    one-sided surface; ``prod`` is ``image @ normal.T``) and the surface not outside the
    beam (:func:`_beam_excludes_rows`)."""
    m, S = prod.shape
    cap = max(16, 4 * m)
    out_r = np.empty(cap, dtype=np.int64)
    out_s = np.empty(cap, dtype=np.int64)
    side = np.empty((4, 3))
    sgn = np.empty(4)
    side_norm = np.empty(4)
    rel = np.empty((4, 3))
    rel_norm = np.empty(4)
    n = 0
    for i in range(m):
        lst = last[i]
        table = front_has if travel_front[i] else back_has
        ix, iy, iz = _side_planes(image, aperture, i, side, sgn, side_norm)
        for s in range(S):
            if s == lst or not table[lst, s]:
                continue
            d = prod[i, s] - offset[s]
            if not (abs(d) > tol if two_sided[s] else d > tol):
                continue
            if _outside_beam(side, sgn, side_norm, corners, s, ix, iy, iz, beam_tol, rel, rel_norm):
                continue
            if n == cap:
                cap *= 2
                out_r = _grow_rows(out_r, n, cap)
                out_s = _grow_rows(out_s, n, cap)
            out_r[n] = i
            out_s[n] = s
            n += 1
    return out_r[:n], out_s[:n]


@njit(cache=True, nogil=True)
def _grow_rows(a, n, cap):  # pragma: no cover - compiled
    b = np.empty(cap, dtype=np.int64)
    b[:n] = a[:n]
    return b
