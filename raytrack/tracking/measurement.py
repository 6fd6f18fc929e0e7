"""TOA and RSS measurement models (seed eqs. 9, 16, 36), robust LOS/NLOS mixtures and the map hook.

* TOA (eq. 16): ``τ_m = ||p − a_m||/c + b_m + n``, ``n ~ N(0, σ²)``, with a bias ``b_m = 0``
  on a line-of-sight (LOS) link and ``b_m ≥ 0`` otherwise. The NLOS bias is exponential
  (giving an exponentially-modified Gaussian residual) or a shifted Gaussian.
* RSS (eq. 9): ``P_m = P_0 − 10 n log10(d_m/d_0) − L_m + n``, extra loss ``L_m ≥ 0`` in NLOS.

Ranges are 3D: the target moves in the plane ``z = height_m``, anchors are 3D points.
Which links are LOS can depend on the hypothesis: a *LOS hook*
``expected_bias(particles_xy (n, 2), anchor_index) -> (mean_bias_s (n,), p_los (n,))``
supplied by the map gives, per hypothesis, the probability that the link is LOS and the
mean of its NLOS bias (:class:`~raytrack.tracking.los.FloorPlanLos` is the floor-plan one).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError

LosHook = Callable[[np.ndarray, int], tuple[np.ndarray, np.ndarray]]
"""``expected_bias(particles_xy (n, 2), anchor_index) -> (mean_bias_s (n,), p_los (n,))``."""

NlosShape = Literal["exponential", "gaussian"]
_LOG_2PI = float(np.log(2.0 * np.pi))
_LN2 = float(np.log(2.0))
_SQRT_HALF = float(np.sqrt(0.5))
_TEN_OVER_LN10 = 10.0 / np.log(10.0)


def ranges_m(xy: np.ndarray, anchors_m: np.ndarray, height_m: float) -> np.ndarray:
    """3D ranges ``(n, M)`` from targets at ``(x, y, height_m)`` (``xy`` is ``(n, 2)``) to anchors ``(M, 3)``."""
    xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
    a = np.asarray(anchors_m, dtype=np.float64)
    dx = xy[:, None, 0] - a[None, :, 0]
    dy = xy[:, None, 1] - a[None, :, 1]
    dz = height_m - a[:, 2]
    return np.sqrt(dx * dx + dy * dy + dz * dz)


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


@dataclass(frozen=True, slots=True)
class MeasurementModel:
    """Anchors plus TOA (and optionally RSS) noise models: everything a tracker needs to weigh a hypothesis.

    Parameters
    ----------
    anchors_m : (M, 3) float64
    height_m : float
        Height of the target's antenna.
    toa : ToaModel
    rss : RssModel or None
        None: RSS columns are ignored.
    los_hook : LosHook or None
        Map-aware per-hypothesis LOS probabilities and NLOS bias means. A hook may also
        offer ``expected_bias_all(xy) -> (mean_bias_s (n, M) or float, p_los (n, M))``,
        used instead of one call per anchor, and ``expected_offset_all(xy) -> (n, M)``:
        a first-arrival excess delay the map *predicts* for each hypothesis (a traced
        NLOS bias), subtracted from the TOA residual before the LOS/NLOS mixture — so
        a blocked link becomes a measurement of the map's delay instead of an outlier.
        A hook with ``toa_logpdf(xy (n, 2), residual_s (n, K), anchors (K,)) -> (n, K)``
        supplies the density of the TOA residual itself (the traced bias map does),
        replacing the mixture for TOA.
    """

    anchors_m: np.ndarray
    height_m: float = 1.0
    toa: ToaModel = ToaModel()
    rss: RssModel | None = None
    los_hook: LosHook | None = None

    def __post_init__(self) -> None:
        a = np.asarray(self.anchors_m, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0 or not np.all(np.isfinite(a)):
            raise InputError(f"anchors_m must be (M >= 1, 3) finite, got shape {a.shape}")
        if not np.isfinite(self.height_m):
            raise InputError(f"height_m must be finite, got {self.height_m}")
        object.__setattr__(self, "anchors_m", a)

    @property
    def num_anchors(self) -> int:
        return len(self.anchors_m)

    def ranges_m(self, xy: np.ndarray) -> np.ndarray:
        """``(n, M)`` 3D ranges from ``(n, 2)`` positions."""
        return ranges_m(xy, self.anchors_m, self.height_m)

    def toa_s(self, xy: np.ndarray) -> np.ndarray:
        """``(n, M)`` noise-free LOS flight times (eq. 16)."""
        return self.ranges_m(xy) / SPEED_OF_LIGHT_M_S

    def rss_dbm(self, xy: np.ndarray) -> np.ndarray:
        """``(n, M)`` noise-free LOS received power (eq. 9); requires ``rss``."""
        if self.rss is None:
            raise InputError("this measurement model has no RSS model")
        return self.rss.mean_dbm(self.ranges_m(xy))

    def toa_jacobian(self, xy: np.ndarray) -> np.ndarray:
        """``(M, 2)`` Jacobian ``∂τ_m/∂(x, y) = (p − a_m)_xy / (c d_m)`` (seed eq. 36) at one position."""
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        d = self.ranges_m(xy[None])[0]
        return (xy[None, :] - self.anchors_m[:, :2]) / (SPEED_OF_LIGHT_M_S * d[:, None])

    def rss_jacobian(self, xy: np.ndarray) -> np.ndarray:
        """``(M, 2)`` Jacobian ``∂P_m/∂(x, y) = −(10 n/ln 10)(p − a_m)_xy / d_m²`` of eq. 9."""
        if self.rss is None:
            raise InputError("this measurement model has no RSS model")
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        d = self.ranges_m(xy[None])[0]
        return -self.rss.exponent * _TEN_OVER_LN10 * (xy[None, :] - self.anchors_m[:, :2]) / (d * d)[:, None]

    def log_likelihood(
        self, xy: np.ndarray, toa_s: np.ndarray, rss_dbm: np.ndarray | None = None, ranges: np.ndarray | None = None
    ) -> np.ndarray:
        """``log p(z | x)`` per hypothesis, summed over the anchors measured (NaN = missing).

        Parameters
        ----------
        xy : (n, 2) float64
        toa_s : (M,) float64
        rss_dbm : (M,) float64 or None
        ranges : (n, M) float64, optional
            Precomputed :meth:`ranges_m` of ``xy``.

        Returns
        -------
        (n,) float64
        """
        xy = np.atleast_2d(xy)
        d = self.ranges_m(xy) if ranges is None else ranges
        toa = np.asarray(toa_s, dtype=np.float64).reshape(-1)
        use_t = np.isfinite(toa)
        use_r = np.zeros_like(use_t)
        if self.rss is not None and rss_dbm is not None:
            rss = np.asarray(rss_dbm, dtype=np.float64).reshape(-1)
            use_r = np.isfinite(rss)
        used = np.flatnonzero(use_t | use_r)
        out = np.zeros(len(xy))
        if len(used) == 0:
            return out
        density = getattr(self.los_hook, "toa_logpdf", None)
        kt = use_t[used]
        kr = use_r[used]
        need_hook = self.los_hook is not None and (kr.any() or (kt.any() and density is None))
        if need_hook:  # per-hypothesis LOS probability and NLOS bias of each used anchor, (n, K)
            batch = getattr(self.los_hook, "expected_bias_all", None)
            if batch is not None:  # optional batch form: all anchors in one call
                b_all, p_all = batch(xy)
                bias = b_all if np.ndim(b_all) == 0 else np.asarray(b_all, dtype=np.float64)[:, used]
                p_los = np.asarray(p_all, dtype=np.float64)[:, used]
            else:
                hooked = [self.los_hook(xy, int(m)) for m in used]
                bias = np.stack([np.asarray(b, dtype=np.float64) for b, _ in hooked], axis=1)
                p_los = np.stack([np.asarray(p, dtype=np.float64) for _, p in hooked], axis=1)
        if kt.any():
            r = toa[used[kt]] - d[:, used[kt]] / SPEED_OF_LIGHT_M_S  # residual of eq. 16, seconds
            if density is not None:  # the map's own density of the residual
                out += np.asarray(density(xy, r, used[kt]), dtype=np.float64).sum(axis=1)
            else:
                offset = getattr(self.los_hook, "expected_offset_all", None)
                if offset is not None:
                    r = r - np.asarray(offset(xy), dtype=np.float64)[:, used[kt]]  # map-predicted excess delay
                if self.los_hook is None:
                    p, b = self.toa.p_los, self.toa.nlos_bias_mean_s
                else:
                    p, b = p_los[:, kt], (bias if np.ndim(bias) == 0 else bias[:, kt])
                out += mixture_logpdf(r, self.toa.sigma_s, p, b, self.toa.nlos_shape).sum(axis=1)
        if kr.any():
            assert self.rss is not None
            loss = self.rss.mean_dbm(d[:, used[kr]]) - rss[used[kr]]  # extra loss: a positive residual
            p = self.rss.p_los if self.los_hook is None else p_los[:, kr]
            out += mixture_logpdf(loss, self.rss.sigma_db, p, self.rss.nlos_loss_mean_db, "exponential").sum(axis=1)
        return out


@dataclass(frozen=True, slots=True)
class PositionFix:
    """A least-squares multilateration fix from one epoch of TOA.

    Attributes
    ----------
    xy_m : (2,) float64
    covariance_m2 : (2, 2) float64
        ``σ_r² (JᵀJ)⁻¹`` at the solution.
    num_anchors : int
    rms_residual_m : float
    """

    xy_m: np.ndarray
    covariance_m2: np.ndarray
    num_anchors: int
    rms_residual_m: float


def position_fix(
    toa_s: np.ndarray, model: MeasurementModel, initial_xy: np.ndarray | None = None, iterations: int = 10
) -> PositionFix | None:
    """Gauss–Newton least-squares position from one epoch of TOA (the KF's pseudo-measurement).

    Starts from the linearised (differenced-squares) solution unless ``initial_xy`` is
    given. Returns None with fewer than 3 anchors or a degenerate geometry.
    """
    toa = np.asarray(toa_s, dtype=np.float64).reshape(-1)
    ok = np.isfinite(toa)
    if ok.sum() < 3:
        return None
    a = model.anchors_m[ok]
    r = SPEED_OF_LIGHT_M_S * toa[ok]
    if initial_xy is None:
        # ||p − a_i||² = r_i², differenced against anchor 0, is linear in p (the height is known)
        rho2 = r**2 - (model.height_m - a[:, 2]) ** 2
        A = 2.0 * (a[1:, :2] - a[0, :2])
        b = rho2[0] - rho2[1:] + np.sum(a[1:, :2] ** 2, axis=1) - np.sum(a[0, :2] ** 2)
        xy, *_ = np.linalg.lstsq(A, b, rcond=None)
    else:
        xy = np.asarray(initial_xy, dtype=np.float64).reshape(2).copy()
    sub = MeasurementModel(a, model.height_m, model.toa)
    for _ in range(iterations):
        d = sub.ranges_m(xy[None])[0]
        J = (xy[None, :] - a[:, :2]) / d[:, None]
        JtJ = J.T @ J
        if not np.linalg.cond(JtJ) < 1e10:
            return None
        step = np.linalg.solve(JtJ, J.T @ (r - d))
        xy = xy + step
        if np.linalg.norm(step) < 1e-6:
            break
    d = sub.ranges_m(xy[None])[0]
    J = (xy[None, :] - a[:, :2]) / d[:, None]
    JtJ = J.T @ J
    if not (np.all(np.isfinite(xy)) and np.linalg.cond(JtJ) < 1e10):
        return None
    cov = model.toa.sigma_m**2 * np.linalg.solve(JtJ, np.eye(2))  # σ_r² (JᵀJ)⁻¹
    return PositionFix(xy, 0.5 * (cov + cov.T), int(ok.sum()), float(np.sqrt(np.mean((r - d) ** 2))))
