"""TOA and RSS noise models (seed eqs. 9, 16) and their densities, in vectorised log form.

* TOA (eq. 16): ``τ_m = ||p − a_m||/c + b_m + n``, ``n ~ N(0, σ²)``, with a bias ``b_m = 0``
  on a line-of-sight (LOS) link and ``b_m ≥ 0`` otherwise. The NLOS bias is exponential
  (giving an exponentially-modified Gaussian residual) or a shifted Gaussian.
* RSS (eq. 9): ``P_m = P_0 − 10 n log10(d_m/d_0) − L_m + n``, extra loss ``L_m ≥ 0`` in NLOS.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError

NlosShape = Literal["exponential", "gaussian"]
_LOG_2PI = float(np.log(2.0 * np.pi))
_LN2 = float(np.log(2.0))
_SQRT_HALF = float(np.sqrt(0.5))


def gaussian_logpdf(residual: np.ndarray, sigma: float | np.ndarray) -> np.ndarray:
    """``log N(residual; 0, σ²)``, elementwise."""
    z = np.square(residual / sigma)
    z += _LOG_2PI
    z *= -0.5
    z -= np.log(sigma)
    return z


# Chebyshev fit of erfc (Press et al., Numerical Recipes 3rd ed. 2007, §6.2.2, "erfcc"):
# erfc(z) = t exp(−z² + P(t)), t = 1/(1 + z/2), z ≥ 0, fractional error < 1.2e-7 everywhere.
_ERFCC = (-1.26551223, 1.00002368, 0.37409196, 0.09678418, -0.18628806,
          0.27886807, -1.13520398, 1.48851587, -0.82215223, 0.17087277)


def log_ndtr_fast(x: np.ndarray) -> np.ndarray:
    """``log Φ(x)`` of the standard normal CDF, vectorised and finite in both tails.

    The erfc Chebyshev fit above in log form (absolute error < 2e-7 in the result),
    evaluated in place: it runs once per particle and anchor every epoch.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 0:  # the in-place arithmetic below needs an array
        return log_ndtr_fast(x.reshape(1))[0]
    z = np.abs(x)
    z *= _SQRT_HALF  # Φ(x) = erfc(−x/√2)/2
    t = 0.5 * z
    t += 1.0
    np.reciprocal(t, out=t)
    log_erfc = np.full_like(t, _ERFCC[-1])
    for c in _ERFCC[-2::-1]:  # Horner
        log_erfc *= t
        log_erfc += c
    log_erfc -= np.square(z, out=z)
    log_erfc += np.log(t, out=t)  # log erfc(|x|/√2) = log t − z² + P(t)
    upper = np.exp(log_erfc)
    upper *= -0.5
    upper += 1.0
    np.log(upper, out=upper)  # x ≥ 0: log Φ = log(1 − erfc(x/√2)/2), argument in [1/2, 1]
    log_erfc -= _LN2  # x < 0: log Φ = log(erfc(|x|/√2)/2)
    # select by the sign of x with arithmetic (both branches are finite): faster than np.where
    log_erfc -= upper
    log_erfc *= x < 0
    log_erfc += upper
    return log_erfc


def exp_gaussian_logpdf(residual: np.ndarray, sigma: float, mean_bias: np.ndarray | float) -> np.ndarray:
    """Log-density of ``Gaussian(0, σ²) + Exponential(mean)``: the exponentially-modified Gaussian.

    ``f(r) = λ Φ((r − λσ²)/σ) exp(λ²σ²/2 − λ r)`` with ``λ = 1/mean``; evaluated in log
    form (:func:`log_ndtr_fast`) so both tails stay finite.
    """
    lam = 1.0 / np.maximum(mean_bias, 1e-3 * sigma)  # a vanishing bias tends to the Gaussian
    out = log_ndtr_fast((residual - lam * sigma**2) / sigma)
    out += np.log(lam) + 0.5 * (lam * sigma) ** 2
    out -= lam * residual
    return out


def mixture_logpdf(
    residual: np.ndarray, sigma: float, p_los: np.ndarray | float, mean_bias: np.ndarray | float, shape: NlosShape
) -> np.ndarray:
    """``log[p_los N(r; 0, σ²) + (1 − p_los) f_NLOS(r)]`` with a positive-bias NLOS part.

    ``shape="exponential"``: ``f_NLOS`` is :func:`exp_gaussian_logpdf`; ``"gaussian"``:
    ``N(r; μ_b, σ² + μ_b²)``, a shifted Gaussian whose spread equals its mean.
    """
    if np.ndim(residual) == 0:  # the in-place arithmetic below needs arrays
        return mixture_logpdf(np.reshape(residual, 1), sigma, p_los, mean_bias, shape)[0]
    p = np.minimum(np.maximum(p_los, 0.0), 1.0)  # faster than np.clip on big arrays
    log_los = gaussian_logpdf(residual, sigma)
    if np.ndim(p) == 0 and p >= 1.0:
        return log_los
    if np.ndim(mean_bias) and np.min(mean_bias) == np.max(mean_bias):
        mean_bias = float(np.min(mean_bias))  # a constant bias: scalar arithmetic below
    if shape == "exponential":
        log_nlos = exp_gaussian_logpdf(residual, sigma, mean_bias)
    else:
        spread = np.sqrt(sigma**2 + np.square(mean_bias))
        log_nlos = gaussian_logpdf(residual - mean_bias, spread)
    # log(p e^a + (1−p) e^b) = m + log(p e^(a−m) + (1−p) e^(b−m)), m = max(a, b): SIMD exps,
    # no log of p, and finite whenever either component is
    m = np.maximum(log_los, log_nlos)
    np.maximum(m, -1e300, out=m)  # both −inf: the result stays −inf instead of NaN
    log_los -= m
    log_nlos -= m
    np.exp(log_los, out=log_los)
    np.exp(log_nlos, out=log_nlos)
    log_los *= p
    log_nlos *= 1.0 - p
    log_los += log_nlos
    with np.errstate(divide="ignore"):
        np.log(log_los, out=log_los)
    log_los += m
    return log_los


@dataclass(frozen=True, slots=True)
class ToaModel:
    """One-way time-of-arrival noise model (seed eq. 16).

    Parameters
    ----------
    sigma_s : float
        Standard deviation of the LOS timing noise (1 ns ≈ 0.3 m, UWB-like).
    p_los : float
        Prior probability a link is LOS when no LOS hook says otherwise; 1 gives the
        plain Gaussian model.
    nlos_bias_mean_s : float
        Mean positive NLOS excess delay (3 ns ≈ 0.9 m).
    nlos_shape : {"exponential", "gaussian"}
    """

    sigma_s: float = 1e-9
    p_los: float = 0.9
    nlos_bias_mean_s: float = 3e-9
    nlos_shape: NlosShape = "exponential"

    def __post_init__(self) -> None:
        if not (self.sigma_s > 0 and np.isfinite(self.sigma_s)):
            raise InputError(f"TOA sigma_s must be a finite number > 0, got {self.sigma_s}")
        if not (0.0 <= self.p_los <= 1.0):
            raise InputError(f"TOA p_los must be in [0, 1], got {self.p_los}")
        if not (self.nlos_bias_mean_s > 0 and np.isfinite(self.nlos_bias_mean_s)):
            raise InputError(f"nlos_bias_mean_s must be finite and > 0, got {self.nlos_bias_mean_s}")
        if self.nlos_shape not in ("exponential", "gaussian"):
            raise InputError(f"nlos_shape must be 'exponential' or 'gaussian', got {self.nlos_shape!r}")

    @property
    def sigma_m(self) -> float:
        """Range standard deviation ``c σ``."""
        return SPEED_OF_LIGHT_M_S * self.sigma_s


@dataclass(frozen=True, slots=True)
class RssModel:
    """Log-distance received-power model (seed eq. 9).

    Parameters
    ----------
    ref_dbm : float
        Received power ``P_0`` at the reference distance ``d_0`` in free space.
    ref_distance_m : float
    exponent : float
        Path-loss exponent ``n`` (2 in free space).
    sigma_db : float
        Shadowing standard deviation.
    p_los : float
        Prior LOS probability when no LOS hook is given.
    nlos_loss_mean_db : float
        Mean extra loss of an NLOS link (exponential).
    """

    ref_dbm: float = -40.0
    ref_distance_m: float = 1.0
    exponent: float = 2.0
    sigma_db: float = 4.0
    p_los: float = 0.9
    nlos_loss_mean_db: float = 8.0

    def __post_init__(self) -> None:
        for name in ("ref_distance_m", "exponent", "sigma_db", "nlos_loss_mean_db"):
            value = getattr(self, name)
            if not (value > 0 and np.isfinite(value)):
                raise InputError(f"RSS {name} must be a finite number > 0, got {value}")
        if not np.isfinite(self.ref_dbm):
            raise InputError(f"RSS ref_dbm must be finite, got {self.ref_dbm}")
        if not (0.0 <= self.p_los <= 1.0):
            raise InputError(f"RSS p_los must be in [0, 1], got {self.p_los}")

    def mean_dbm(self, ranges_m: np.ndarray) -> np.ndarray:
        """LOS received power at the given ranges (eq. 9)."""
        d = np.maximum(ranges_m, 1e-3)  # the model is not meant for the near field
        return self.ref_dbm - self.exponent * 10.0 * np.log10(d / self.ref_distance_m)
