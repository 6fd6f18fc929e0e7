"""Polarimetric (Jones) transfer of a polyline path and its complex gain.

The field is carried along the path as a 3-vector transverse to the direction of
propagation. At each interaction it is split on the local TE/TM basis

    ŝ = k̂_in × n̂ / |k̂_in × n̂|,   p̂_in = k̂_in × ŝ,   p̂_out = k̂_out × ŝ,

and mapped by the interaction's Jones operator (NVIDIA Sionna RT's convention)

    J = c_TE ŝ ŝᵀ + c_TM p̂_out p̂_inᵀ,

with (c_TE, c_TM) = (r_TE, r_TM) for a specular reflection (k̂_out the mirror of k̂_in)
and (t_TE, t_TM) for a transmission (k̂_out = k̂_in: the ray goes straight through the
wall). At normal incidence ŝ is any unit vector in the surface — J does not depend on
the choice since r_TM = −r_TE there; the one of Mitsuba's ``coordinate_system(n̂)`` is
used, as in Sionna RT. The normal's orientation is irrelevant (it is turned towards the
incident wave, and J is invariant under ŝ → −ŝ).

The 2×2 transfer matrix expresses the product of the operators, times the spreading
λ/(4π L) over the total unfolded length L, from Sionna's *implicit* basis of the departing
wave (θ̂(k̂₀), φ̂(k̂₀)), k̂₀ the propagation direction of the first leg, to the implicit basis
(θ̂(k̂ₑ), φ̂(k̂ₑ)) of the arriving wave, k̂ₑ the propagation direction of the last leg
(pointing *into* the receiver). A line-of-sight path therefore has transfer
λ/(4π d)·I. The path coefficient is (Sionna RT's ``a``, without e^{−j2πfτ})

    a = f_rxᴴ · T · f_tx,

f_tx = (C_θ, C_φ) of the transmit pattern towards k̂₀, and f_rx the receive pattern
evaluated towards −k̂ₑ (the angle of arrival) and expressed in the basis of k̂ₑ.

These vectorised functions are the reference implementation; the tracer evaluates the same
per path in compiled form (:mod:`raytrack.tracing.fieldkernel`, :mod:`raytrack.em.scalar`),
cross-checked against them in ``tests/test_field_kernel.py``.
"""

from __future__ import annotations

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.em.antenna import AntennaPattern
from raytrack.em.fresnel import half_space_coefficients, single_pass_transmission, slab_coefficients
from raytrack.em.interactions import NONE, REFLECTION, TRACED, TRANSMISSION, bad_code_message
from raytrack.errors import InputError

__all__ = ["NONE", "REFLECTION", "TRANSMISSION", "path_directions", "path_gain", "path_transfer", "reflection_dyad"]

_PARALLEL_TOL = 1e-9  # |k̂ × n̂| below this is normal incidence


def _num_interactions(interaction: np.ndarray) -> np.ndarray:
    """(N,) number of real interactions; checks codes and that padding is trailing."""
    codes = np.asarray(interaction)
    if codes.ndim != 2:
        raise InputError(f"interaction must have shape (N, W), got {codes.shape}")
    bad = ~np.isin(codes, (NONE, *TRACED))  # Sionna RT's codes 0, 1, 4
    if np.any(bad):
        i, j = np.argwhere(bad)[0]
        raise InputError(bad_code_message(i, j, codes[i, j]))
    real = codes != NONE
    gap = real[:, 1:] & ~real[:, :-1]
    if np.any(gap):
        i = int(np.argwhere(gap)[0, 0])
        raise InputError(f"path {i}: padding (0) must come after all real interactions, got {codes[i].tolist()}")
    return real.sum(axis=1)


def _legs(points_m: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions (N, W+1, 3) and lengths (N, W+1) of the legs; legs after the RX have length 0."""
    n, w2, _ = points_m.shape
    idx = np.minimum(np.arange(w2)[None, :], (k + 1)[:, None])  # RX repeated after the real vertices
    verts = np.take_along_axis(points_m, idx[:, :, None], axis=1)
    if not np.all(np.isfinite(verts)):
        i = int(np.argwhere(~np.isfinite(verts).all(axis=(1, 2)))[0, 0])
        raise InputError(f"path {i}: TX, interaction points and RX (index k+1) must be finite")
    legs = np.diff(verts, axis=1)
    length = np.sqrt(np.einsum("...j,...j->...", legs, legs))
    active = np.arange(w2 - 1)[None, :] <= k[:, None]
    short = active & ~(length > 0.0)
    if np.any(short):
        i, j = np.argwhere(short)[0]
        raise InputError(f"path {i}: leg {j} has zero length (coincident points)")
    safe = np.where(active, length, 1.0)
    return legs / safe[..., None], np.where(active, length, 0.0)


def path_directions(points_m: np.ndarray, interaction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Propagation directions of the first and last legs of each path.

    Parameters
    ----------
    points_m, interaction
        As for :func:`path_transfer`.

    Returns
    -------
    departure_dir : (N, 3) float64
        Unit vector from the TX along the first leg.
    arrival_dir : (N, 3) float64
        Unit propagation direction of the last leg, pointing into the RX (the angle of
        arrival is ``-arrival_dir``).
    """
    points_m = _as_points(points_m, np.shape(interaction))
    k = _num_interactions(interaction)
    k_dir, _ = _legs(points_m, k)
    return k_dir[:, 0], k_dir[np.arange(len(k)), k]


def _as_points(points_m: np.ndarray, interaction_shape: tuple[int, ...]) -> np.ndarray:
    pts = np.asarray(points_m, dtype=np.float64)
    if len(interaction_shape) != 2:
        raise InputError(f"interaction must have shape (N, W), got {interaction_shape}")
    n, w = interaction_shape
    if pts.shape != (n, w + 2, 3):
        raise InputError(f"points_m must have shape (N, W+2, 3) = ({n}, {w + 2}, 3), got {pts.shape}")
    return pts


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross is several times slower on small rows)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def _surface_tangent(n: np.ndarray) -> np.ndarray:
    """First tangent of Mitsuba's ``coordinate_system(n)`` (Duff et al. 2017), (..., 3)."""
    sign = np.where(n[..., 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[..., 2])
    b = n[..., 0] * n[..., 1] * a
    return np.stack([sign * n[..., 0] ** 2 * a + 1.0, sign * b, -sign * n[..., 0]], axis=-1)


def _interaction_frames(
    k_in: np.ndarray, normal: np.ndarray, reflect: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """TE direction ŝ and TM directions p̂_in, p̂_out (..., 3) of each interaction.

    The interaction's Jones operator is J = c_TE ŝŝᵀ + c_TM p̂_out p̂_inᵀ.
    """
    dot = np.einsum("...j,...j->...", k_in, normal)
    n_face = np.where((dot > 0.0)[..., None], -normal, normal)  # facing the incident wave
    s = _cross(k_in, n_face)
    s_norm = np.sqrt(np.einsum("...j,...j->...", s, s))
    at_normal = s_norm < _PARALLEL_TOL
    if at_normal.any():
        s = np.where(at_normal[..., None], _surface_tangent(n_face), s / np.where(at_normal, 1.0, s_norm)[..., None])
    else:
        s = s / s_norm[..., None]
    k_dot_n = np.einsum("...j,...j->...", k_in, n_face)
    k_out = np.where(reflect[..., None], k_in - 2.0 * k_dot_n[..., None] * n_face, k_in)  # law of reflection / straight
    return s, _cross(k_in, s), _cross(k_out, s)


def reflection_dyad(k_in: np.ndarray, normal: np.ndarray, eta: np.ndarray, thickness_m: np.ndarray,
                    frequency_hz: float, *, slab: bool = True) -> np.ndarray:
    """World-frame operators J = r_TE ŝŝᵀ + r_TM p̂_out p̂_inᵀ (N, 3, 3) of specular reflections.

    The operator :func:`path_transfer` applies at a reflection, for composing with other
    interactions (an edge diffraction before or after it). ``k_in`` (N, 3) unit incident
    directions, ``normal`` (N, 3) unit normals (either side), ``eta`` (N,) complex,
    ``thickness_m`` (N,).
    """
    k = np.asarray(k_in, dtype=np.float64)
    nrm = np.asarray(normal, dtype=np.float64)
    cos_i = np.abs(np.einsum("ij,ij->i", k, nrm))
    if slab:
        r_te, r_tm, _, _ = slab_coefficients(eta, cos_i, thickness_m, float(frequency_hz))
    else:
        r_te, r_tm, _, _ = half_space_coefficients(eta, cos_i)
    s, p_in, p_out = _interaction_frames(k, nrm, np.ones(len(k), dtype=bool))
    return (r_te[:, None, None] * s[:, :, None] * s[:, None, :]
            + r_tm[:, None, None] * p_out[:, :, None] * p_in[:, None, :])


def _implicit_basis(direction: np.ndarray) -> np.ndarray:
    """(N, 2, 3) rows θ̂(k̂), φ̂(k̂) of the implicit Jones basis of a wave travelling along k̂.

    Written without trigonometry: cos θ = k_z, sin θ = ρ = |k_xy|, (cos φ, sin φ) = k_xy/ρ
    (φ = 0 on the poles, as ``atan2(0, 0)``).
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.sqrt(np.einsum("...j,...j->...", d, d))[..., None]
    rho = np.hypot(d[..., 0], d[..., 1])
    pole = rho == 0.0
    safe = np.where(pole, 1.0, rho)
    cp = np.where(pole, 1.0, d[..., 0] / safe)
    sp = np.where(pole, 0.0, d[..., 1] / safe)
    ct = d[..., 2]
    out = np.empty(d.shape[:-1] + (2, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = ct * cp, ct * sp, -rho  # θ̂
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = -sp, cp, 0.0  # φ̂
    return out


def path_transfer(
    points_m: np.ndarray,
    interaction: np.ndarray,
    normal: np.ndarray,
    eta: np.ndarray,
    thickness_m: np.ndarray,
    frequency_hz: float,
    *,
    slab: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Polarimetric transfer matrices and unfolded lengths of padded polyline paths.

    Parameters
    ----------
    points_m : (N, W+2, 3) float64
        Per path: TX at index 0, its k real interaction points at 1..k, the RX at k+1.
        Slots after k+1 are ignored (they may hold copies of the RX or NaN).
    interaction : (N, W) int
        1 = specular reflection, 2 = transmission (straight through), 0 = padding,
        which must follow all real interactions.
    normal : (N, W, 3) float64
        Surface normal at each interaction (any length > 0, either orientation).
    eta : (N, W) complex128
        Complex relative permittivity ε_r' − jσ/(ε0 ω) of each interaction's material.
    thickness_m : (N, W) float64
        Slab thickness of each interaction's wall.
    frequency_hz : float
        Carrier frequency.
    slab : bool
        True: ITU-R P.2040 single-layer slab coefficients (as Sionna RT). False:
        half-space reflection, and single-pass transmission (1 − r'²)e^{−jq}.

    Returns
    -------
    transfer : (N, 2, 2) complex128
        Maps the departing field in (θ̂(k̂₀), φ̂(k̂₀)) to the arriving field in
        (θ̂(k̂ₑ), φ̂(k̂ₑ)) (see the module docstring), including λ/(4π L).
    length_m : (N,) float64
        Total unfolded length L of each path.

    Padding entries of ``normal``, ``eta`` and ``thickness_m`` are ignored.
    """
    f = float(frequency_hz)
    if not (np.isfinite(f) and f > 0.0):
        raise InputError(f"frequency_hz must be a positive finite number, got {frequency_hz!r}")
    codes = np.asarray(interaction)
    points_m = _as_points(points_m, codes.shape)
    n_paths, width = codes.shape
    k = _num_interactions(codes)
    k_dir, leg_len = _legs(points_m, k)
    length_m = leg_len.sum(axis=1)
    real = codes != NONE

    nrm = np.asarray(normal, dtype=np.float64)
    eta_a = np.asarray(eta, dtype=np.complex128)
    thk = np.asarray(thickness_m, dtype=np.float64)
    for name, arr, shape in (("normal", nrm, (n_paths, width, 3)), ("eta", eta_a, (n_paths, width)),
                             ("thickness_m", thk, (n_paths, width))):
        if arr.shape != shape:
            raise InputError(f"{name} must have shape {shape}, got {arr.shape}")
    nrm = np.where(real[..., None], nrm, np.array([0.0, 0.0, 1.0]))
    n_len = np.sqrt(np.einsum("...j,...j->...", nrm, nrm))
    if not np.all(np.isfinite(n_len)) or np.any(n_len == 0.0):
        i, j = np.argwhere(~(np.isfinite(n_len) & (n_len > 0.0)))[0]
        raise InputError(f"path {i}, interaction {j}: surface normal must be finite and non-zero")
    nrm = nrm / n_len[..., None]
    eta_a = np.where(real, eta_a, 1.0 + 0.0j)  # padding: vacuum, never used
    thk = np.where(real, thk, 0.0)

    k_in = k_dir[:, :width]  # leg i arrives at interaction i
    cos_i = np.where(real, np.abs(np.sum(k_in * nrm, axis=-1)), 1.0)  # padding: any finite value
    # Coefficients only where there is an interaction (padding stays 1: the identity).
    reflect = codes == REFLECTION
    c_te = np.ones((n_paths, width), dtype=np.complex128)
    c_tm = np.ones((n_paths, width), dtype=np.complex128)
    if real.any():
        e_r, c_r, d_r, refl_r = eta_a[real], cos_i[real], thk[real], reflect[real]
        if slab:
            r_te, r_tm, t_te, t_tm = slab_coefficients(e_r, c_r, d_r, f)
        else:
            r_te, r_tm, _, _ = half_space_coefficients(e_r, c_r)
            t_te, t_tm = single_pass_transmission(e_r, c_r, d_r, f)
        c_te[real] = np.where(refl_r, r_te, t_te)
        c_tm[real] = np.where(refl_r, r_tm, t_tm)
    s_hat, p_in, p_out = _interaction_frames(k_in, nrm, reflect)

    # Carry the two departing basis fields (θ̂, φ̂ of k̂₀) through the interactions:
    # E' = c_TE (ŝ·E) ŝ + c_TM (p̂_in·E) p̂_out — the operator J applied without forming it.
    b_dep = _implicit_basis(k_dir[:, 0])
    field = b_dep.astype(np.complex128)  # (N, 2, 3): row i is the field launched as basis vector i
    # Deepest paths first, so the paths still interacting at depth j are a prefix (views, no copies).
    by_depth = np.argsort(-k, kind="stable")
    live_count = np.searchsorted(-k[by_depth], -np.arange(1, width + 1), side="right")
    field = field[by_depth]
    s_d, pi_d, po_d = s_hat[by_depth], p_in[by_depth], p_out[by_depth]
    cte_d, ctm_d = c_te[by_depth], c_tm[by_depth]
    for j in range(width):  # W is the path depth (a few); paths are vectorised
        m = int(live_count[j])
        if m == 0:
            break
        e = field[:m]
        a_s = np.einsum("nij,nj->ni", e, s_d[:m, j]) * cte_d[:m, j, None]
        a_p = np.einsum("nij,nj->ni", e, pi_d[:m, j]) * ctm_d[:m, j, None]
        field[:m] = a_s[..., None] * s_d[:m, j, None, :] + a_p[..., None] * po_d[:m, j, None, :]
    field[by_depth] = field.copy()

    b_arr = _implicit_basis(k_dir[np.arange(n_paths), k])
    wavelength_m = SPEED_OF_LIGHT_M_S / f
    spreading = wavelength_m / (4.0 * np.pi * length_m)  # free-space spreading over unfolded length
    # T[a, b] = arriving basis vector a · (field launched as departing basis vector b)
    transfer = np.einsum("naj,nbj->nab", b_arr, field) * spreading[:, None, None]
    return transfer, length_m


def path_gain(
    transfer: np.ndarray,
    departure_dir: np.ndarray,
    arrival_dir: np.ndarray,
    tx_pattern: AntennaPattern,
    rx_pattern: AntennaPattern,
    *,
    tx_rotation: np.ndarray | None = None,
    rx_rotation: np.ndarray | None = None,
) -> np.ndarray:
    """Complex path coefficient a = f_rxᴴ T f_tx (Sionna RT's ``a``, no e^{−j2πfτ}).

    Parameters
    ----------
    transfer : (N, 2, 2) complex128
        From :func:`path_transfer`.
    departure_dir : (N, 3) float64
        Propagation direction of the first leg (from the TX).
    arrival_dir : (N, 3) float64
        Propagation direction of the last leg (into the RX) — *not* the angle of arrival,
        which is its opposite. :func:`path_directions` gives both.
    tx_pattern, rx_pattern : AntennaPattern
        Antenna patterns; the receive pattern is conjugated (a Hermitian product).
    tx_rotation, rx_rotation : (3, 3) float64, optional
        ``world_from_antenna`` rotations; identity (antenna frame = world) by default.

    Returns
    -------
    (N,) complex128
    """
    t = np.asarray(transfer, dtype=np.complex128)
    if t.ndim != 3 or t.shape[1:] != (2, 2):
        raise InputError(f"transfer must have shape (N, 2, 2), got {t.shape}")
    dep = np.asarray(departure_dir, dtype=np.float64)
    arr = np.asarray(arrival_dir, dtype=np.float64)
    if dep.shape != (len(t), 3) or arr.shape != (len(t), 3):
        raise InputError(f"departure_dir and arrival_dir must have shape ({len(t)}, 3), got {dep.shape}, {arr.shape}")
    b_dep = _implicit_basis(dep)
    b_arr = _implicit_basis(arr)
    f_tx = np.einsum("nij,nj->ni", b_dep, tx_pattern.field_vector(dep, tx_rotation))
    f_rx = np.einsum("nij,nj->ni", b_arr, rx_pattern.field_vector(-arr, rx_rotation))  # AoA, in k̂ₑ's basis
    return np.einsum("ni,nij,nj->n", np.conj(f_rx), t, f_tx)
