"""Edge diffraction by the uniform theory of diffraction (UTD), polarimetric.

Kouyoumjian & Pathak (Proc. IEEE 62(11), 1974) for a wedge of exterior angle nπ, with
Luebbers' heuristic for lossy faces (IEEE Trans. AP 32(1), 1984; the finitely conducting
wedge of ITU-R P.526), in KP's edge-fixed frame. Time dependence e^{+jωt}, as
:mod:`raytrack.em.fresnel`.

Geometry (edge-fixed frame, :mod:`raytrack.tracing.wedges`): unit edge ê = t̂₀ × n̂₀, with
t̂₀ the 0-face's direction away from the edge and n̂₀ its exterior normal; the angle φ
about the edge grows from the 0-face (φ = 0) through the air to the n-face (φ = nπ).
ŝ' is the incident propagation direction (source → diffraction point Q), ŝ the
diffracted one (Q → observer); φ' is the source's angle, φ the observer's, and β₀ the
angle between ŝ' and ê (Keller's cone: the same for ŝ). With the KP unit vectors

    φ̂' = ŝ' × ê / |ŝ' × ê|,  β̂₀' = φ̂' × ŝ',   φ̂ = −ŝ × ê / |ŝ × ê|,  β̂₀ = φ̂ × ŝ,

the diffracted field at distance s from Q, for a point source at distance s' from Q, is

    E_d = M E_i(Q) √(s' / (s (s + s'))) e^{−jks},   M = −D_s β̂₀β̂₀'ᵀ − D_h φ̂φ̂'ᵀ,

(KP's dyadic −β̂₀'β̂₀ D_s − φ̂'φ̂ D_h acting on column vectors), with Luebbers' coefficients

    D_s,h = D₁ + D₂ + R₀^{⊥,∥} D₄ + R_n^{⊥,∥} D₃,
    D₁,₂ = C cot((π ± (φ − φ'))/(2n)) F(kL a^±(φ − φ')),
    D₃,₄ = C cot((π ± (φ + φ'))/(2n)) F(kL a^±(φ + φ')),
    C = −e^{−jπ/4} / (2n √(2πk) sin β₀),   L = s s' sin²β₀ / (s + s'),
    a^±(β) = 2 cos²((2nπN^± − β)/2),  N^± the integer nearest (β ± π)/(2nπ),

R^⊥ = r_TE and R^∥ = r_TM of :mod:`raytrack.em.fresnel` for the face's material (soft:
E along β̂₀, tangential to the faces in the plane normal to the edge). A perfect conductor
(r_TE = −1, r_TM = +1) gives KP's D_s,h = D₁ + D₂ ∓ (D₃ + D₄), and the result is then
reciprocal. The reflection coefficients are evaluated at the angles of the rays on the
faces, cos θ₀ = |ŝ'·n̂₀| and cos θ_n = |ŝ·n̂_n|: in the plane normal to the edge these are
Luebbers' |sin φ'| and |sin(nπ − φ)|; off it they are the incidence angles of the
geometric-optics reflections at the reflection shadow boundaries (where the D₄, D₃ terms
must cancel those reflections' jumps). For lossy faces swapping source and observer changes
which ray's angle sets R₀ and R_n, so Luebbers' heuristic is reciprocal only approximately.

Differences from NVIDIA Sionna RT 2.2. Its primer documents D₁ … D₄ as above but replaces
R₀ D₄ + R_n D₃ by D₄ J₀ + D₃ J_n, J_ν a reflection Jones operator with TE direction ŝ' × n̂_ν
(KP–Luebbers in the plane normal to the edge; off it not reciprocal even for a perfect
conductor, and ill-defined for a screen lit head-on, where that TE direction is set by the
ray's small component along the edge). The 2.2.0 code computes yet another form,
R̃₀ (D₁ − D₄) + R̃_n (D₂ − D₃), R̃_ν the face's reflection matrix taken to the basis of the
specular direction off face ν (R̃_n = −I when nπ > π + φ'), with both coefficients at the
incident ray's angles |ŝ'·n̂_ν|. Its gains agree with these next to the incident shadow
boundary and differ elsewhere, and its total field jumps at reflection shadow boundaries
(``tests/test_tracing_diffraction_sionna.py``).
"""

from __future__ import annotations

import numpy as np
from scipy.special import fresnel

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.em.fresnel import half_space_coefficients, slab_coefficients
from raytrack.em.jones import _implicit_basis
from raytrack.errors import InputError

__all__ = ["diffraction_operator", "diffraction_transfer", "kp_coefficients", "transition_function", "wedge_angles"]

_ASYMPTOTIC_X = 1e3  # F(x) from its asymptotic series beyond this
_TINY_EPS = 1e-9  # |ε| below which cot·F takes its shadow-boundary limit (exact to O(ε))


def transition_function(x: np.ndarray) -> np.ndarray:
    """KP's transition function F(x) = 2j√x e^{jx} ∫_{√x}^∞ e^{−jτ²} dτ, for x ≥ 0.

    Written with the Fresnel integrals S, C of ``scipy.special.fresnel`` (argument
    u = √(2x/π)): F(x) = √(2πx) e^{jx} [(½ − S(u)) + j(½ − C(u))]. F(0) = 0 and F → 1
    (as 1 + j/(2x)) for large x.

    Parameters
    ----------
    x : (...) float64, ≥ 0

    Returns
    -------
    (...) complex128
    """
    x = np.asarray(x, dtype=np.float64)
    if np.any(x < 0.0) or not np.all(np.isfinite(x)):
        raise InputError("transition_function: x must be finite and >= 0")
    s, c = fresnel(np.sqrt(2.0 * x / np.pi))
    near = np.sqrt(2.0 * np.pi * x) * np.exp(1j * x) * ((0.5 - s) + 1j * (0.5 - c))
    # Past x = 1e3 the phase of e^{jx} against the integrals' loses ~x·1e-16: the asymptotic
    # series 1 + j/(2x) − 3/(4x²) − 15j/(8x³) + 105/(16x⁴) + 945j/(32x⁵) is exact to 1e-16 there.
    y = 1.0 / np.maximum(x, 1.0)
    far = 1.0 + y * (0.5j + y * (-0.75 + y * (-15j / 8 + y * (105 / 16 + y * 945j / 32))))
    return np.where(x > _ASYMPTOTIC_X, far, near)


def _cot_f(eps: np.ndarray, n: np.ndarray, kl: np.ndarray) -> np.ndarray:
    """cot(ε/(2n)) · F(2kL sin²(ε/2)): one KP term written about its shadow boundary ε = 0.

    With ε = π ± β − 2πnN (so a = 2 sin²(ε/2) without cancellation). Close to ε = 0 the
    product tends to n [√(2πkL) sgn ε − 2kLε e^{jπ/4}] e^{jπ/4}: the jump that cancels the
    geometric-optics field's (zero on the boundary itself, the mean of both sides).
    """
    small = np.abs(eps) < _TINY_EPS
    e = np.where(small, 1.0, eps)
    exact = transition_function(2.0 * kl * np.sin(e / 2.0) ** 2) / np.tan(e / (2.0 * n))
    limit = n * (np.sqrt(2.0 * np.pi * kl) * np.sign(eps) - 2.0 * kl * eps * np.exp(0.25j * np.pi)) \
        * np.exp(0.25j * np.pi)
    return np.where(small, limit, exact)


def kp_coefficients(phi_rad: np.ndarray, phi_prime_rad: np.ndarray, n: np.ndarray, sin_beta0: np.ndarray,
                    distance_m: np.ndarray, wavenumber: float) -> np.ndarray:
    """The four Kouyoumjian–Pathak terms D₁ … D₄ (module docstring), each with its factor C.

    Parameters
    ----------
    phi_rad, phi_prime_rad : (N,) float64
        Observer and source angles about the edge, in [0, nπ].
    n : (N,) float64
        Exterior angle over π.
    sin_beta0 : (N,) float64
        sin β₀ > 0.
    distance_m : (N,) float64
        L = s s' sin²β₀ / (s + s') (spherical incidence).
    wavenumber : float
        k = 2π/λ in rad/m.

    Returns
    -------
    (N, 4) complex128 — D₁, D₂, D₃, D₄ in √m.
    """
    phi = np.asarray(phi_rad, dtype=np.float64)
    phi_p = np.asarray(phi_prime_rad, dtype=np.float64)
    n = np.broadcast_to(np.asarray(n, dtype=np.float64), phi.shape)
    sb = np.asarray(sin_beta0, dtype=np.float64)
    if np.any(~(sb > 0.0)):
        raise InputError("kp_coefficients: sin_beta0 must be > 0 (a ray along the edge does not diffract)")
    kl = wavenumber * np.asarray(distance_m, dtype=np.float64)
    c = -np.exp(-0.25j * np.pi) / (2.0 * n * np.sqrt(2.0 * np.pi * wavenumber) * sb)
    out = np.empty(phi.shape + (4,), dtype=np.complex128)
    for j, beta in ((0, phi - phi_p), (2, phi + phi_p)):
        n_plus = np.round((beta + np.pi) / (2.0 * np.pi * n))  # N⁺
        n_minus = np.round((beta - np.pi) / (2.0 * np.pi * n))  # N⁻
        eps_plus = np.pi + beta - 2.0 * np.pi * n * n_plus  # (π + β)/(2n) = ε⁺/(2n) + πN⁺
        eps_minus = np.pi - beta + 2.0 * np.pi * n * n_minus  # (π − β)/(2n) = ε⁻/(2n) − πN⁻
        out[..., j] = c * _cot_f(eps_plus, n, kl)
        out[..., j + 1] = c * _cot_f(eps_minus, n, kl)
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def wedge_angles(s_in: np.ndarray, s_out: np.ndarray, edge: np.ndarray, tangent0: np.ndarray,
                 normal0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source and observer angles about the edge and sin β₀.

    Parameters
    ----------
    s_in, s_out : (N, 3) float64
        Unit incident (source → Q) and diffracted (Q → observer) directions.
    edge, tangent0, normal0 : (N, 3) float64
        The wedge's ê, t̂₀, n̂₀ (:class:`~raytrack.tracing.wedges.Wedges`).

    Returns
    -------
    phi_prime_rad, phi_rad : (N,) float64 in [0, 2π)
        φ' of the source (seen from Q along −ŝ') and φ of the observer.
    sin_beta0 : (N,) float64
        |ŝ' × ê|.
    """
    def angle(d: np.ndarray) -> np.ndarray:
        a = np.arctan2(np.einsum("ij,ij->i", d, normal0), np.einsum("ij,ij->i", d, tangent0))
        return np.where(a < 0.0, a + 2.0 * np.pi, a)

    sin_beta0 = np.linalg.norm(np.cross(s_in, edge), axis=1)
    return angle(-s_in), angle(s_out), sin_beta0


def diffraction_operator(s_in: np.ndarray, s_out: np.ndarray, edge: np.ndarray, normal0: np.ndarray,
                         normaln: np.ndarray, d: np.ndarray, r0: tuple[np.ndarray, np.ndarray],
                         rn: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The operator M of the module docstring, acting on world-frame field vectors.

    Parameters
    ----------
    s_in, s_out, edge, normal0, normaln : (N, 3) float64
    d : (N, 4) complex128
        :func:`kp_coefficients`.
    r0, rn : pairs of (N,) complex128
        (r_TE, r_TM) of the 0-face and the n-face.

    Returns
    -------
    (N, 3, 3) complex128, in √m.
    """
    phi_in = _unit(np.cross(s_in, edge))  # φ̂'
    beta_in = np.cross(phi_in, s_in)  # β̂₀'
    phi_out = -_unit(np.cross(s_out, edge))  # φ̂
    beta_out = np.cross(phi_out, s_out)  # β̂₀
    d12 = d[:, 0] + d[:, 1]
    soft = d12 + r0[0] * d[:, 3] + rn[0] * d[:, 2]  # D_s = D₁ + D₂ + R₀⊥ D₄ + R_n⊥ D₃ (Luebbers)
    hard = d12 + r0[1] * d[:, 3] + rn[1] * d[:, 2]  # D_h with R∥
    return -(soft[:, None, None] * beta_out[:, :, None] * beta_in[:, None, :]
             + hard[:, None, None] * phi_out[:, :, None] * phi_in[:, None, :])


def diffraction_dyad(
    s_in: np.ndarray,
    s_out: np.ndarray,
    s_prime_m: np.ndarray,
    s_m: np.ndarray,
    edge: np.ndarray,
    tangent0: np.ndarray,
    normal0: np.ndarray,
    normaln: np.ndarray,
    n: np.ndarray,
    eta: tuple[np.ndarray, np.ndarray],
    thickness_m: tuple[np.ndarray, np.ndarray],
    frequency_hz: float,
    *,
    slab: bool = True,
) -> np.ndarray:
    """World-frame operators λ/(4π) · M / √(s s' (s + s')) of diffractions at Q (M: the module doc).

    The point source's spherical spreading to Q times the UTD spreading √(s'/(s(s + s')))
    beyond it (λ/(4π d) for a straight path of length d). With a plane reflection before or
    after the edge, s' and s are the unfolded lengths (from the source's image, to the
    observer's image), and the operator composes with the reflection's
    (:func:`raytrack.em.jones.reflection_dyad`).

    Parameters
    ----------
    s_in, s_out : (N, 3) float64
        Unit directions TX → Q and Q → RX.
    s_prime_m, s_m : (N,) float64
        |Q − TX| and |RX − Q|.
    edge, tangent0, normal0, normaln, n : wedge geometry per path (see
        :class:`~raytrack.tracing.wedges.Wedges`).
    eta : pair of (N,) complex128
        Complex relative permittivity of the 0-face's and the n-face's materials.
    thickness_m : pair of (N,) float64
        Their wall thicknesses (used by the slab model).
    frequency_hz : float
    slab : bool
        Single-layer slab reflection coefficients (True, as the specular tracer's default
        and Sionna RT) or half-space Fresnel coefficients (False).

    Returns
    -------
    (N, 3, 3) complex128, acting on field vectors (E_out = T E_in).
    """
    f = float(frequency_hz)
    if not (np.isfinite(f) and f > 0.0):
        raise InputError(f"frequency_hz must be a positive finite number, got {frequency_hz!r}")
    wavelength = SPEED_OF_LIGHT_M_S / f
    k = 2.0 * np.pi / wavelength
    phi_p, phi, sin_b = wedge_angles(s_in, s_out, edge, tangent0, normal0)
    dist = s_m * s_prime_m / (s_m + s_prime_m) * sin_b**2  # L
    d = kp_coefficients(phi, phi_p, n, sin_b, dist, k)
    cos0 = np.abs(np.einsum("ij,ij->i", s_in, normal0))  # incidence on the 0-face
    cosn = np.abs(np.einsum("ij,ij->i", s_out, normaln))  # reflection off the n-face
    coeffs = []
    for e, c, t in ((eta[0], cos0, thickness_m[0]), (eta[1], cosn, thickness_m[1])):
        if slab:
            r_te, r_tm, _, _ = slab_coefficients(e, c, t, f)
        else:
            r_te, r_tm, _, _ = half_space_coefficients(e, c)
        coeffs.append((r_te, r_tm))
    m = diffraction_operator(s_in, s_out, edge, normal0, normaln, d, coeffs[0], coeffs[1])
    spread = wavelength / (4.0 * np.pi) / np.sqrt(s_m * s_prime_m * (s_m + s_prime_m))
    return m * spread[:, None, None]


def diffraction_transfer(s_in: np.ndarray, s_out: np.ndarray, s_prime_m: np.ndarray, s_m: np.ndarray,
                         edge: np.ndarray, tangent0: np.ndarray, normal0: np.ndarray, normaln: np.ndarray,
                         n: np.ndarray, eta: tuple[np.ndarray, np.ndarray],
                         thickness_m: tuple[np.ndarray, np.ndarray], frequency_hz: float, *,
                         slab: bool = True) -> np.ndarray:
    """Polarimetric transfer matrices (N, 2, 2) of first-order diffracted paths TX → Q → RX.

    In the convention of :func:`raytrack.em.jones.path_transfer`: from the departing wave's
    implicit basis (θ̂(ŝ'), φ̂(ŝ')) to the arriving wave's (θ̂(ŝ), φ̂(ŝ)); the parameters
    and the spreading are :func:`diffraction_dyad`'s.
    """
    dyad = diffraction_dyad(s_in, s_out, s_prime_m, s_m, edge, tangent0, normal0, normaln, n, eta, thickness_m,
                            frequency_hz, slab=slab)
    return to_path_basis(dyad, s_in, s_out)


def to_path_basis(operator: np.ndarray, departure: np.ndarray, arrival: np.ndarray) -> np.ndarray:
    """(N, 2, 2) ``operator`` (N, 3, 3) from the departing wave's implicit basis to the arriving one's."""
    b_dep, b_arr = _implicit_basis(departure), _implicit_basis(arrival)
    return np.einsum("naj,njk,nbk->nab", b_arr, operator, b_dep)
