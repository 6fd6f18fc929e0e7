"""Scalar compiled forms of raytrack.em's formulas, for kernels that loop over paths.

One interaction or one direction at a time, in numba: the slab / half-space coefficients
of :mod:`raytrack.em.fresnel`, the element patterns of :mod:`raytrack.em.antenna`, the
angles of :func:`~raytrack.em.antenna.direction_to_angles` and the implicit basis of
:mod:`raytrack.em.jones`. The vectorised numpy functions there are the reference
(equations cited there); these follow them operation by operation — the square root and
the complex quotient use numpy's algorithms, so the coefficients agree bit for bit with
numpy's where its complex products round as these do.

The constants are read from the reference modules at compile time; numba's cache is
keyed on this file, so clear ``__pycache__`` after changing them.
"""

from __future__ import annotations

import math

import numba

from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.em.antenna import _HALF_WAVE_DIPOLE_GAIN, _POLE_ATOL, _SHORT_DIPOLE_GAIN
from raytrack.em.fresnel import _MIN_COS

jit = numba.njit(cache=True, nogil=True, error_model="numpy")  # x/0 → inf/nan, as numpy

_SQRT_SHORT = math.sqrt(_SHORT_DIPOLE_GAIN)
_SQRT_HALF_WAVE = math.sqrt(_HALF_WAVE_DIPOLE_GAIN)


@jit
def clip_cos(c):
    """|cos θ| clipped to [_MIN_COS, 1], as fresnel._as_cos."""
    c = abs(c)
    return min(max(c, _MIN_COS), 1.0)


@jit
def csqrt(z):
    """Principal square root, as C99 ``csqrt`` (glibc's algorithm, bit for bit numpy's; no rescaling
    near the overflow limits) — several times faster than numba's ``cmath.sqrt``."""
    x, y = z.real, z.imag
    if y == 0.0:
        if x < 0.0:
            return complex(0.0, math.copysign(math.sqrt(-x), y))
        return complex(abs(math.sqrt(x)), y)
    if x == 0.0:
        r = math.sqrt(0.5 * abs(y))
        return complex(r, math.copysign(r, y))
    d = math.hypot(x, y)
    if x > 0.0:
        r = math.sqrt(0.5 * (d + x))
        s = 0.5 * (y / r)
    else:
        s = math.sqrt(0.5 * (d - x))
        r = abs(0.5 * (y / s))
    return complex(r, math.copysign(s, y))


@jit
def cdiv(a, b):
    """a / b by numpy's algorithm (Smith's, with a reciprocal), so quotients match it bit for bit."""
    br, bi = b.real, b.imag
    if abs(br) >= abs(bi):
        rat = bi / br
        scl = 1.0 / (br + bi * rat)
        return complex((a.real + a.imag * rat) * scl, (a.imag - a.real * rat) * scl)
    rat = br / bi
    scl = 1.0 / (bi + br * rat)
    return complex((a.real * rat + a.imag) * scl, (a.imag * rat - a.real) * scl)


@jit
def interaction_coefficients(eta, cos_t, d, f, slab, reflect):
    """(c_TE, c_TM) of one interaction (ITU-R P.2040-3 eqs. 37a–b, 43–44; see raytrack.em.fresnel).

    ``eta`` complex relative permittivity, ``cos_t`` the clipped |cos θ_i| (:func:`clip_cos`),
    ``d`` thickness (m), ``f`` carrier (Hz). Returns the slab's (R, R) or (T, T) when ``slab``,
    else the half-space r or the single-pass (1 − r'²)e^{−jq}, by ``reflect``.
    """
    root = csqrt((eta - 1.0) + cos_t * cos_t)  # √(η − sin²θ)
    r_te = cdiv(cos_t - root, cos_t + root)  # eq. 37a
    r_tm = cdiv(eta * cos_t - root, eta * cos_t + root)  # eq. 37b
    if reflect and not slab:
        return r_te, r_tm
    q = 2.0 * math.pi * d * f / C * root  # eq. 44
    decay = math.exp(q.imag)
    e1 = complex(decay * math.cos(q.real), -decay * math.sin(q.real))  # e^{−jq}
    if slab:
        e2 = e1 * e1
        den_te = 1.0 - r_te * r_te * e2
        den_tm = 1.0 - r_tm * r_tm * e2
        if reflect:
            return cdiv(r_te * (1.0 - e2), den_te), cdiv(r_tm * (1.0 - e2), den_tm)  # eq. 43a
        return cdiv((1.0 - r_te * r_te) * e1, den_te), cdiv((1.0 - r_tm * r_tm) * e1, den_tm)  # eq. 43b
    return (1.0 - r_te * r_te) * e1, (1.0 - r_tm * r_tm) * e1  # single pass


@jit
def element_pattern(code, theta):
    """Vertical element pattern C̃_θ(θ) of raytrack.em.antenna: code 0 iso, 1 short, 2 half-wave dipole."""
    if code == 0:
        return 1.0
    st = math.sin(theta)
    if code == 1:
        return _SQRT_SHORT * abs(st)
    safe = 1.0 if abs(st) < _POLE_ATOL else st
    return _SQRT_HALF_WAVE * abs(math.cos(0.5 * math.pi * math.cos(theta)) / safe)


@jit
def direction_angles(x, y, z):
    """(θ, φ) of a direction (any length), as direction_to_angles."""
    nrm = math.sqrt((x * x + y * y) + z * z)
    return math.acos(min(max(z / nrm, -1.0), 1.0)), math.atan2(y / nrm, x / nrm)


@jit
def implicit_basis(x, y, z):
    """Implicit basis of a unit k̂ (as jones._implicit_basis): θ̂x, θ̂y, θ̂z, φ̂x, φ̂y (φ̂z = 0)."""
    rho = math.hypot(x, y)
    if rho == 0.0:
        return z, 0.0, -rho, -0.0, 1.0
    inv = 1.0 / rho
    cp, sp = x * inv, y * inv
    return z * cp, z * sp, -rho, -sp, cp
