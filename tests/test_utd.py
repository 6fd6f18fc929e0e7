"""The UTD diffraction coefficient (raytrack.em.utd) against oracles it does not share code with.

* The transition function against the Faddeeva function (scipy's complex erfcx) and its
  small- and large-argument limits.
* A perfectly conducting half-plane lit by a plane wave: Sommerfeld's exact solution in
  Fresnel integrals. UTD (geometric optics + KP's D_s,h) is its asymptotic expansion, so
  the total field must agree to O((kρ)^-3/2) everywhere, across the incident and
  reflection shadow boundaries too, where the geometric-optics field alone jumps by 1.
* Reciprocity of the wedge operator for perfectly conducting faces: M(B→A) = M(A→B)ᵀ.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import erfcx, fresnel

from raytrack.em.utd import diffraction_operator, kp_coefficients, transition_function, wedge_angles
from raytrack.errors import InputError


def test_transition_function_matches_faddeeva_and_limits():
    x = np.geomspace(1e-10, 1e9, 400)
    # F(x) = √(πx) e^{jπ/4} erfcx(e^{jπ/4} √x), as
    # ∫_{√x}^∞ e^{-jτ²}dτ = (√π/2) e^{-jπ/4} erfc(e^{jπ/4}√x)
    z = np.exp(0.25j * np.pi) * np.sqrt(x)
    ref = np.sqrt(np.pi * x) * np.exp(0.25j * np.pi) * erfcx(z)
    got = transition_function(x)
    err = np.abs(got - ref) / np.abs(ref)
    assert err.max() < 1e-12, f"F(x) off the Faddeeva form by {err.max():.2e} at x = {x[np.argmax(err)]:.3g}"
    assert transition_function(0.0) == 0
    small = np.array([1e-8, 1e-6])  # F ≈ [√(πx) − 2x e^{jπ/4}] e^{jπ/4} for small x
    np.testing.assert_allclose(transition_function(small),
                               (np.sqrt(np.pi * small) - 2 * small * np.exp(0.25j * np.pi)) * np.exp(0.25j * np.pi),
                               rtol=1e-5)
    np.testing.assert_allclose(transition_function(1e6), 1 + 0.5j / 1e6, rtol=1e-12)
    with pytest.raises(InputError, match="x must be finite and >= 0"):
        transition_function(-1.0)


def _sommerfeld(k_rho: np.ndarray, phi: np.ndarray, phi_p: float, sign: float) -> np.ndarray:
    """Exact total field of a PEC half-plane (face at φ = 0) for a unit plane wave from φ'.

    u = G(φ − φ') + sign · G(φ + φ'),
    G(β) = (e^{jπ/4}/√π) e^{jkρ cos β} ∫_{−∞}^{√(2kρ) cos(β/2)} e^{−jτ²} dτ,
    sign = −1 soft (u = 0 on the screen), +1 hard, and
    ∫_{−∞}^{a} e^{−jτ²}dτ = √(π/2) [(½ + C(b)) − j(½ + S(b))], b = a √(2/π).
    """
    def g(beta):
        a = np.sqrt(2.0 * k_rho) * np.cos(beta / 2.0)
        s, c = fresnel(a * np.sqrt(2.0 / np.pi))
        integral = np.sqrt(np.pi / 2.0) * ((0.5 + c) - 1j * (0.5 + s))
        return np.exp(0.25j * np.pi) / np.sqrt(np.pi) * np.exp(1j * k_rho * np.cos(beta)) * integral

    return g(phi - phi_p) + sign * g(phi + phi_p)


@pytest.mark.parametrize("sign", [-1.0, 1.0], ids=["soft", "hard"])
def test_pec_half_plane_matches_sommerfeld(sign):
    k = 2.0 * np.pi / 0.046  # 6.5 GHz
    rho = 2.0  # kρ ≈ 273
    phi_p = np.deg2rad(50.0)
    isb, rsb = np.pi + phi_p, np.pi - phi_p
    phi = np.concatenate([np.linspace(0.05, 2 * np.pi - 0.05, 181),
                          isb + np.array([-1e-7, 1e-7, -1e-3, 1e-3]), rsb + np.array([-1e-7, 1e-7, -1e-3, 1e-3])])
    n = np.full_like(phi, 2.0)
    d = kp_coefficients(phi, np.full_like(phi, phi_p), n, np.ones_like(phi), np.full_like(phi, rho), k)
    r = sign  # PEC: R⊥ = −1 (soft), R∥ = +1 (hard)
    diffracted = (d[:, 0] + d[:, 1] + r * (d[:, 2] + d[:, 3])) * np.exp(-1j * k * rho) / np.sqrt(rho)
    lit = phi - phi_p < np.pi  # incident field present
    reflected = phi + phi_p < np.pi  # image of the 0-face visible
    go = (lit * np.exp(1j * k * rho * np.cos(phi - phi_p))
          + sign * reflected * np.exp(1j * k * rho * np.cos(phi + phi_p)))
    exact = _sommerfeld(k * rho, phi, phi_p, sign)
    err = np.abs(go + diffracted - exact)
    worst = np.argmax(err)
    assert err.max() < 2e-3, f"UTD vs Sommerfeld: worst |Δu| {err.max():.2e} at φ = {np.rad2deg(phi[worst]):.4f}°"
    # The geometric-optics field alone jumps by 1 at both boundaries; UTD's total must not.
    for b in (isb, rsb):
        i, j = np.argmin(np.abs(phi - (b - 1e-7))), np.argmin(np.abs(phi - (b + 1e-7)))
        assert abs(go[i] - go[j]) > 0.99
        assert abs((go + diffracted)[i] - (go + diffracted)[j]) < 1e-3


def test_without_transition_function_the_field_jumps(monkeypatch):
    """The check above has teeth: GTD (F ≡ 1) is singular at the shadow boundaries."""
    import raytrack.em.utd as utd

    k, rho, phi_p = 2.0 * np.pi / 0.046, 2.0, np.deg2rad(50.0)
    phi = np.pi + phi_p + np.array([-1e-3, 1e-3])
    monkeypatch.setattr(utd, "transition_function", lambda x: np.ones(np.shape(x), dtype=np.complex128))
    d = utd.kp_coefficients(phi, np.full(2, phi_p), np.full(2, 2.0), np.ones(2), np.full(2, rho), k)
    diffracted = (d[:, 0] + d[:, 1] - (d[:, 2] + d[:, 3])) * np.exp(-1j * k * rho) / np.sqrt(rho)
    assert np.abs(diffracted).min() > 10.0  # ~ 1/ε: the GTD field blows up


def _random_wedge_geometry(rng, m):
    """Random exterior points of a right-angled wedge with edge ẑ, 0-face along x̂, n0 = ŷ."""
    e = np.tile([0.0, 0.0, 1.0], (m, 1))
    t0 = np.tile([1.0, 0.0, 0.0], (m, 1))
    n0 = np.tile([0.0, 1.0, 0.0], (m, 1))
    nn = np.tile([1.0, 0.0, 0.0], (m, 1))  # n-face along −ŷ (φ = 3π/2), its exterior normal +x̂
    def point():
        phi = rng.uniform(0.1, 1.5 * np.pi - 0.1, m)
        rho = rng.uniform(0.5, 5.0, m)
        return np.column_stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(-3, 3, m)])
    a, b = point(), point()
    # Keller's point on the z axis (unfolded straight line).
    ra, rb = np.hypot(a[:, 0], a[:, 1]), np.hypot(b[:, 0], b[:, 1])
    q = np.zeros((m, 3))
    q[:, 2] = (a[:, 2] * rb + b[:, 2] * ra) / (ra + rb)
    return a, b, q, e, t0, n0, nn


def _operator(a, b, q, e, t0, n0, nn, r0, rn, k=2 * np.pi / 0.046):
    s_in, s_out = q - a, b - q
    sp, s = np.linalg.norm(s_in, axis=1), np.linalg.norm(s_out, axis=1)
    s_in, s_out = s_in / sp[:, None], s_out / s[:, None]
    phi_p, phi, sb = wedge_angles(s_in, s_out, e, t0, n0)
    d = kp_coefficients(phi, phi_p, np.full(len(a), 1.5), sb, s * sp / (s + sp) * sb**2, k)
    return diffraction_operator(s_in, s_out, e, n0, nn, d, r0, rn)


def test_pec_wedge_operator_is_reciprocal(rng):
    m = 200
    a, b, q, e, t0, n0, nn = _random_wedge_geometry(rng, m)
    pec = (np.full(m, -1.0 + 0j), np.full(m, 1.0 + 0j))
    forward = _operator(a, b, q, e, t0, n0, nn, pec, pec)
    backward = _operator(b, a, q, e, t0, n0, nn, pec, pec)
    err = np.abs(backward - np.swapaxes(forward, 1, 2)).max() / np.abs(forward).max()
    assert err < 1e-12, f"M(B→A) − M(A→B)ᵀ: {err:.2e}"
    # The operator maps fields transverse to ŝ' onto fields transverse to ŝ.
    s_in = (q - a) / np.linalg.norm(q - a, axis=1)[:, None]
    s_out = (b - q) / np.linalg.norm(b - q, axis=1)[:, None]
    assert np.abs(np.einsum("ni,nij->nj", s_out, forward)).max() < 1e-12 * np.abs(forward).max()
    assert np.abs(np.einsum("nij,nj->ni", forward, s_in)).max() < 1e-12 * np.abs(forward).max()
    # Swapping the soft and hard coefficients breaks it: the check can fail.
    wrong = (np.full(m, 1.0 + 0j), np.full(m, -1.0 + 0j))
    back_wrong = _operator(b, a, q, e, t0, n0, nn, pec, wrong)
    assert np.abs(back_wrong - np.swapaxes(forward, 1, 2)).max() / np.abs(forward).max() > 1e-3


def test_rejects_rays_along_the_edge():
    with pytest.raises(InputError, match="sin_beta0 must be > 0"):
        kp_coefficients(np.array([1.0]), np.array([0.5]), np.array([1.5]), np.array([0.0]), np.array([1.0]), 100.0)
