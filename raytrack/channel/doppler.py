"""Doppler shift of each path from the transmitter's and receivers' velocities, and the channel over time.

Sign and geometry are NVIDIA Sionna RT 2.x's: with k̂_tx the unit direction in which
the path leaves the transmitter and k̂_rx the unit direction *from which* it arrives at
the receiver (from the receiver back along the last leg, as ``aoa_*``),

    f_D = (v_tx · k̂_tx + v_rx · k̂_rx) / λ,   λ = c / f                            (1)

positive when the ends approach each other along the path (Sionna's ``Paths.doppler``,
f_Δ = (v_0ᵀk̂_0 − v_(n+1)ᵀk̂_n)/λ with k̂_0 = r̂(θ_T, φ_T) and k̂_n = −r̂(θ_R, φ_R), for
static scene objects). The directions are taken from the interaction points, which
the angles were computed from. Eq. (1) is −f dτ/dt of the geometric delay L/c of a path
whose interaction points stay on fixed surfaces: by Fermat's principle the length is
stationary in the reflection and diffraction points, so only the end legs count
(dL/dt = v_rx·(−k̂_rx) − v_tx·k̂_tx).

A path through a slab is also delayed by ``excess_delay_s``, Δτ = (d/c)(√(ε' − sin²θ) −
cos θ) per wall (:func:`raytrack.em.fresnel.slab_excess_delay_s`), which changes with the
angle θ at which the leg meets the wall. Given the walls (:class:`Slabs`),
:func:`doppler_hz` adds that rate,

    f_D = (v_tx · k̂_tx + v_rx · k̂_rx) / λ − f Σ_walls dΔτ/dt,                       (2)
    dΔτ/dt = (d/c) (cos θ / √(ε' − sin²θ) − 1) · d cos θ / dt,

so that f_D = −f d(delay_s)/dt exactly for every path the tracer returns (Sionna's thin
walls add no delay and its shift is eq. 1). The slab delay is the first-order (in d/L)
delay of the refracted ray, so eq. (2) is that ray's shift to O((d/L)²) and eq. (1) only
to O(d/L): behind 0.3 m of concrete 10 m away, 1e-4 against 1e-2 of |v|/λ
(``tests/test_channel_doppler.py``). The leg's turning rate d k̂/dt = (I − k̂k̂ᵀ)
(v_b − v_a) / |b − a| needs the velocities of the leg's ends; a reflection point's is
carried through the chain of images (:func:`_reflection_point_velocities`).

The gains' own phase (Fresnel and slab coefficients change with the angles too) is not
part of the shift, as in Sionna. :func:`time_varying_cir` applies eq. (2) to the
baseband CIR of :mod:`raytrack.channel.baseband`: ``a_i(t) = a^b_i · exp(j 2π f_D,i t)``
with the delays held, Sionna's ``Paths.cir(sampling_frequency, num_time_steps)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from raytrack.channel.baseband import baseband_cir
from raytrack.channel.cir import checked_count, checked_positive
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.geometry.building import Building
from raytrack.materials import material_table
from raytrack.tracing.paths import NONE, REFLECTION, TRANSMISSION, Paths

_MIN_COS = 1e-12
"""Smallest |cos θ| the tracer's slab delay uses (``raytrack.em.fresnel``): below it Δτ is constant."""

_EXCESS_RTOL = 1e-9
"""Relative agreement of the slab delays recomputed from :class:`Slabs` with ``excess_delay_s``."""


@dataclass(frozen=True, slots=True)
class Slabs:
    """The walls' slab parameters, per surface, that the tracer's excess delays were computed from.

    Attributes
    ----------
    normal : (S, 3) float64
        Surface normals (any non-zero length).
    thickness_m : (S,) float64
        Slab thickness d ≥ 0.
    permittivity : (S,) float64
        Real relative permittivity ε' ≥ 1 of each surface's material at the trace's carrier.
    """

    normal: np.ndarray
    thickness_m: np.ndarray
    permittivity: np.ndarray

    def __post_init__(self) -> None:
        s = np.shape(self.thickness_m)
        if len(s) != 1 or np.shape(self.normal) != (s[0], 3) or np.shape(self.permittivity) != s:
            raise InputError(f"Slabs: normal must be (S, 3), thickness_m and permittivity (S,); got "
                             f"{np.shape(self.normal)}, {s}, {np.shape(self.permittivity)}")

    @staticmethod
    def of_building(building: Building, frequency_hz: float | None = None) -> "Slabs":
        """The slabs of ``building``'s surfaces at ``frequency_hz`` (default: the building's carrier)."""
        surf = building.surfaces
        table = material_table(building.materials, float(frequency_hz or building.frequency_hz))
        return Slabs(normal=np.asarray(surf.normal, dtype=np.float64),
                     thickness_m=np.asarray(surf.thickness_m, dtype=np.float64),
                     permittivity=table["eta"].real[np.asarray(surf.material_index, dtype=np.int64)])


def doppler_hz(paths: Paths, tx_velocity_m_s: np.ndarray, rx_velocity_m_s: np.ndarray,
               frequency_hz: float | None = None, *, slabs: Slabs | None = None) -> np.ndarray:
    """Doppler shift of every path, eq. (1), or eq. (2) with ``slabs``.

    Parameters
    ----------
    paths : Paths
    tx_velocity_m_s : (3,) float64
        Transmitter velocity.
    rx_velocity_m_s : (3,) or (R, 3) float64
        One velocity for all receivers, or one per receiver (``paths.rx_m``'s rows).
    frequency_hz : float, optional
        Carrier of the shift; default ``paths.frequency_hz``.
    slabs : Slabs, optional
        The walls the paths were traced through (``Slabs.of_building(building, f)``): adds
        the rate of change of the slab excess delay, so the shift is −f d(delay_s)/dt for
        every path. Without it, a path with ``excess_delay_s > 0`` gets Sionna RT's eq. (1)
        (off by O(thickness / length) of the shift).

    Returns
    -------
    (N,) float64
        Hz, positive when the path shortens.

    Raises
    ------
    InputError
        Velocities of the wrong shape or not finite, a bad frequency, ``slabs`` that do not
        reproduce the paths' excess delays, or a transmission on a diffracted path.
    """
    f = paths.frequency_hz if frequency_hz is None else frequency_hz
    if not (isinstance(f, (int, float, np.floating, np.integer)) and math.isfinite(f) and f > 0):
        raise InputError(f"frequency_hz must be a positive finite number, got {frequency_hz!r}")
    v_tx, v_rx = _velocities(paths, tx_velocity_m_s, rx_velocity_m_s)
    n = len(paths)
    if n == 0:
        return np.zeros(0)
    pts = _polyline(paths)
    k = (paths.interaction != NONE).sum(axis=1)
    rows = np.arange(n)
    first = _unit(pts[rows, 1] - pts[rows, 0])
    last = _unit(pts[rows, k + 1] - pts[rows, k])
    vr = v_rx[paths.rx_index]
    # eq. (1): k̂_tx = first leg's direction, k̂_rx = −(last leg's direction)
    shift = (np.einsum("j,nj->n", v_tx, first) - np.einsum("nj,nj->n", vr, last)) * (f / SPEED_OF_LIGHT_M_S)
    if slabs is not None:
        shift -= f * _excess_delay_rate(paths, pts, k, v_tx, vr, slabs)  # eq. (2)
    return shift


def _velocities(paths: Paths, tx_velocity_m_s, rx_velocity_m_s) -> tuple[np.ndarray, np.ndarray]:
    v_tx = np.asarray(tx_velocity_m_s, dtype=np.float64)
    if v_tx.shape != (3,) or not np.all(np.isfinite(v_tx)):
        raise InputError(f"tx_velocity_m_s must be 3 finite numbers (m/s), got shape {v_tx.shape}")
    v_rx = np.asarray(rx_velocity_m_s, dtype=np.float64)
    r = paths.num_rx
    if v_rx.shape == (3,):
        v_rx = np.broadcast_to(v_rx, (r, 3))
    elif v_rx.shape != (r, 3):
        raise InputError(f"rx_velocity_m_s must be (3,) or ({r}, 3) (one per receiver), got shape {v_rx.shape}")
    if not np.all(np.isfinite(v_rx)):
        raise InputError(f"rx_velocity_m_s: receiver {int(np.flatnonzero(~np.isfinite(v_rx).all(1))[0])} "
                         "is not finite")
    return v_tx, v_rx


def _polyline(paths: Paths) -> np.ndarray:
    """``(N, W + 2, 3)``: TX, the interaction points, RX, then RX repeated over the padding."""
    n, w = paths.interaction.shape
    pts = np.empty((n, w + 2, 3))
    pts[:, 0] = paths.tx_m
    valid = paths.interaction != NONE
    pts[:, 1:-1] = np.where(valid[..., None], paths.vertices_m, paths.rx_m[paths.rx_index][:, None, :])
    pts[:, -1] = paths.rx_m[paths.rx_index]
    return pts


def _unit(d: np.ndarray) -> np.ndarray:
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _excess_delay_rate(paths: Paths, pts: np.ndarray, k: np.ndarray, v_tx: np.ndarray, v_rx: np.ndarray,
                       slabs: Slabs) -> np.ndarray:
    """``(N,)`` d(excess_delay_s)/dt in s/s: eq. (2)'s sum over each path's penetrated walls."""
    out = np.zeros(len(paths))
    rows = np.flatnonzero((paths.interaction == TRANSMISSION).any(axis=1))
    if len(rows) == 0:
        return out
    sub = paths.select(rows)  # only paths through walls: the rest have no slab delay
    out[rows] = _slab_rate(sub, rows, pts[rows], k[rows], v_tx, v_rx[rows], slabs)
    return out


def _slab_rate(paths: Paths, index: np.ndarray, pts: np.ndarray, k: np.ndarray, v_tx: np.ndarray,
               v_rx: np.ndarray, slabs: Slabs) -> np.ndarray:
    """:func:`_excess_delay_rate` of paths that all cross a wall (``v_rx`` per path; ``index``: their
    numbers in the caller's paths, for messages)."""
    kind, surf = paths.interaction, paths.surface
    trans = kind == TRANSMISSION
    bad = np.flatnonzero(((kind != NONE) & ~trans & (kind != REFLECTION)).any(axis=1))
    if len(bad):
        raise InputError(f"path {int(index[bad[0]])} crosses a wall and has a non-specular interaction: its slab delay "
                         "rate needs the velocity of that interaction point, which is not modelled")
    if int(surf.max()) >= len(slabs.thickness_m):
        raise InputError(f"slabs describe {len(slabs.thickness_m)} surfaces, the paths meet surface {int(surf.max())}")
    # The ends of every leg: TX, the reflection points, RX (a transmission point lies on a straight leg).
    anchors, velocity = _leg_ends(paths, pts, k, v_tx, v_rx, slabs)
    leg = np.cumsum(kind == REFLECTION, axis=1) - (kind == REFLECTION)  # the leg each slot lies on
    i, j = np.nonzero(trans)
    m = leg[i, j]
    a, b = anchors[i, m], anchors[i, m + 1]
    span = np.linalg.norm(b - a, axis=1)
    u = (b - a) / span[:, None]
    w = (velocity[i, m + 1] - velocity[i, m]) / span[:, None]
    du = w - u * np.einsum("nj,nj->n", u, w)[:, None]  # dk̂/dt = (I − k̂k̂ᵀ)(v_b − v_a)/|b − a|
    s = surf[i, j]
    nrm = _unit(slabs.normal[s])
    un = np.einsum("nj,nj->n", u, nrm)
    cos = np.clip(np.abs(un), _MIN_COS, 1.0)
    d, eps = slabs.thickness_m[s], slabs.permittivity[s]
    root = np.sqrt(eps - (1.0 - cos * cos))
    excess = d / SPEED_OF_LIGHT_M_S * (root - cos)  # Δτ = (d/c)(√(ε' − sin²θ) − cos θ)
    total = np.bincount(i, weights=excess, minlength=len(paths))
    scale = np.maximum(np.abs(paths.excess_delay_s), 1e-300)
    off = np.flatnonzero(np.abs(total - paths.excess_delay_s) > _EXCESS_RTOL * scale + 1e-21)
    if len(off):
        p = int(off[0])
        raise InputError(f"slabs do not describe the walls of path {int(index[p])}: its slab delay is {total[p]:.6g} s from "
                         f"them, {paths.excess_delay_s[p]:.6g} s in the paths (another building or carrier?)")
    dcos = np.where(np.abs(un) > _MIN_COS, np.sign(un) * np.einsum("nj,nj->n", nrm, du), 0.0)
    rate = d / SPEED_OF_LIGHT_M_S * (cos / root - 1.0) * dcos  # dΔτ/dt
    return np.bincount(i, weights=rate, minlength=len(paths))


def _leg_ends(paths: Paths, pts: np.ndarray, k: np.ndarray, v_tx: np.ndarray, v_rx: np.ndarray,
              slabs: Slabs) -> tuple[np.ndarray, np.ndarray]:
    """``(N, K + 2, 3)`` positions and velocities of TX, the reflection points in order, RX.

    Slots past a path's last reflection repeat its RX.
    """
    kind = paths.interaction
    refl = kind == REFLECTION
    order = np.argsort(~refl, axis=1, kind="stable")  # reflection slots first, in path order
    num = refl.sum(axis=1)
    kmax = int(num.max())
    n = len(paths)
    rows = np.arange(n)
    rx = pts[rows, k + 1]
    p = np.take_along_axis(paths.vertices_m, order[:, :kmax, None], axis=1)
    nrm = _unit(slabs.normal[np.maximum(np.take_along_axis(paths.surface, order[:, :kmax], axis=1), 0)])
    active = np.arange(kmax)[None, :] < num[:, None]
    p = np.where(active[..., None], p, rx[:, None, :])
    velocity = _reflection_point_velocities(paths.tx_m, v_tx, rx, v_rx, p, nrm, active)
    ends = np.concatenate([np.broadcast_to(paths.tx_m, (n, 1, 3)), p, rx[:, None, :]], axis=1)
    vel = np.concatenate([np.broadcast_to(v_tx, (n, 1, 3)), velocity, v_rx[:, None, :]], axis=1)
    return ends, vel


def _reflection_point_velocities(tx: np.ndarray, v_tx: np.ndarray, rx: np.ndarray, v_rx: np.ndarray,
                                 p: np.ndarray, nrm: np.ndarray, active: np.ndarray) -> np.ndarray:
    """``(N, K, 3)`` velocities of the reflection points ``p`` on their fixed planes.

    The image method backwards: T_0 = TX, T_r = mirror of T_(r−1) in plane r
    (dT_r = (I − 2n̂n̂ᵀ) dT_(r−1)); the last point is where T_K → RX meets plane K, point r
    where T_r → p_(r+1) meets plane r. For p = A + s(B − A), s = (c − n̂·A) / n̂·(B − A):
    dp = dA + s (dB − dA) + ds (B − A), ds = −(n̂·dA + s n̂·(dB − dA)) / n̂·(B − A).
    Inactive slots (past a path's reflections) get the RX's velocity.
    """
    n, kmax = active.shape
    images, d_images = [], []
    t = np.broadcast_to(tx, (n, 3)).astype(np.float64)
    dt = np.broadcast_to(v_tx, (n, 3)).astype(np.float64)
    for r in range(kmax):
        c = np.einsum("nj,nj->n", nrm[:, r], p[:, r])  # the plane through its reflection point
        h = np.einsum("nj,nj->n", nrm[:, r], t) - c
        on = active[:, r, None]
        t = np.where(on, t - 2.0 * h[:, None] * nrm[:, r], t)
        dt = np.where(on, dt - 2.0 * np.einsum("nj,nj->n", nrm[:, r], dt)[:, None] * nrm[:, r], dt)
        images.append(t)
        d_images.append(dt)
    out = np.empty((n, kmax, 3))
    b, db = rx, np.asarray(v_rx, dtype=np.float64)
    for r in range(kmax - 1, -1, -1):
        a, da, nr = images[r], d_images[r], nrm[:, r]
        ab = b - a
        den = np.einsum("nj,nj->n", nr, ab)
        den = np.where(active[:, r], den, 1.0)
        s = np.einsum("nj,nj->n", nr, p[:, r] - a) / den
        ds = -(np.einsum("nj,nj->n", nr, da) + s * np.einsum("nj,nj->n", nr, db - da)) / den
        dp = da + s[:, None] * (db - da) + ds[:, None] * ab
        on = active[:, r, None]
        out[:, r] = np.where(on, dp, db)
        b, db = np.where(on, p[:, r], b), np.where(on, dp, db)
    return out


def sampling_times_s(num_time_steps: int, sampling_frequency_hz: float) -> np.ndarray:
    """``(T,)`` times ``k / sampling_frequency_hz``, k = 0..T−1 (Sionna's ``cir`` time steps)."""
    t = checked_count(num_time_steps, "num_time_steps")
    return np.arange(t) / checked_positive(sampling_frequency_hz, "sampling_frequency_hz")


def time_varying_cir(paths: Paths, doppler: np.ndarray, times_s: np.ndarray, rx: int | None = None, *,
                     normalize_delays: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Baseband CIR at times ``times_s``: ``a_i(t) = a^b_i · exp(j 2π f_D,i t)``, delays held.

    The conventions of :func:`~raytrack.channel.baseband.baseband_cir` (``(a, tau)`` in the
    order of ``paths``, optionally normalised delays); at ``t = 0`` it is that CIR.

    Parameters
    ----------
    paths : Paths
    doppler : (N,) float64
        Hz, per path (:func:`doppler_hz`).
    times_s : (T,) float64
        Sampling times, e.g. :func:`sampling_times_s`.
    rx : int, optional
        Only this receiver's paths.
    normalize_delays : bool

    Returns
    -------
    a : (N, T) complex128
    tau : (N,) float64
    """
    f_d = np.asarray(doppler, dtype=np.float64)
    if f_d.shape != (len(paths),) or not np.all(np.isfinite(f_d)):
        raise InputError(f"doppler must be ({len(paths)},) finite Hz, one per path, got shape {f_d.shape}")
    t = np.asarray(times_s, dtype=np.float64)
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise InputError(f"times_s must be (T,) finite seconds, got shape {t.shape}")
    a, tau = baseband_cir(paths, rx, normalize_delays=normalize_delays)
    if rx is not None:
        f_d = f_d[paths.rx_index == int(rx)]
    return a[:, None] * np.exp(2j * np.pi * f_d[:, None] * t[None, :]), tau
