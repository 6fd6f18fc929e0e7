"""Cramér–Rao lower bounds for TOA/RSS positioning: static (per position) and posterior (per track).

* Static TOA: ``FIM = Σ_m u_m u_mᵀ / σ_r²`` with ``u_m = (p − a_m)_xy / d_m`` the horizontal
  part of the unit line-of-sight vector (3D ranges, target height fixed).
* Static RSS (log-distance, eq. 9): ``FIM = Σ_m (10 n/ln 10)² / (σ² d_m²) u_m u_mᵀ``.
* Posterior CRLB along a trajectory for the CV model: Tichavský, Muravchik & Nehorai,
  "Posterior Cramér–Rao bounds for discrete-time nonlinear filtering", IEEE TSP 46(5),
  1998, with additive Gaussian process noise:
  ``J_{k+1} = D22 − D21 (J_k + D11)⁻¹ D12``, ``D11 = Fᵀ Q⁻¹ F``, ``D12 = D21ᵀ = −Fᵀ Q⁻¹``,
  ``D22 = Q⁻¹ + E[Hᵀ R⁻¹ H]`` — the measurement term evaluated on the true trajectory.

All bounds assume LOS (unbiased Gaussian) measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from raytrack.errors import InputError
from raytrack.tracking.measurement import MeasurementModel, ranges_m
from raytrack.tracking.motion import STATE_DIM, cv_process_noise, cv_transition

_TEN_OVER_LN10 = 10.0 / np.log(10.0)


def _directions(xy: np.ndarray, anchors_m: np.ndarray, height_m: float) -> tuple[np.ndarray, np.ndarray]:
    xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
    a = np.asarray(anchors_m, dtype=np.float64).reshape(-1, 3)
    d = ranges_m(xy, a, height_m)  # (n, M)
    u = (xy[:, None, :] - a[None, :, :2]) / d[..., None]  # (n, M, 2)
    return u, d


def toa_fim(xy: np.ndarray, anchors_m: np.ndarray, height_m: float, sigma_range_m: float) -> np.ndarray:
    """TOA Fisher information about the horizontal position.

    Parameters
    ----------
    xy : (2,) or (n, 2) float64
    anchors_m : (M, 3) float64
    height_m : float
    sigma_range_m : float
        Range noise ``c σ_τ``.

    Returns
    -------
    (n, 2, 2) float64 (``(2, 2)`` for a single position), in 1/m².
    """
    u, _ = _directions(xy, anchors_m, height_m)
    fim = np.einsum("nmi,nmj->nij", u, u) / sigma_range_m**2  # Σ u uᵀ / σ_r²
    return fim[0] if np.ndim(xy) == 1 else fim


def rss_fim(
    xy: np.ndarray, anchors_m: np.ndarray, height_m: float, sigma_db: float, exponent: float
) -> np.ndarray:
    """RSS (log-distance) Fisher information about the horizontal position, ``(n, 2, 2)`` or ``(2, 2)``."""
    u, d = _directions(xy, anchors_m, height_m)
    scale = (exponent * _TEN_OVER_LN10) ** 2 / (sigma_db**2 * d**2)  # (10n/ln10)² / (σ² d²)
    fim = np.einsum("nm,nmi,nmj->nij", scale, u, u)
    return fim[0] if np.ndim(xy) == 1 else fim


def measurement_fim(xy: np.ndarray, model: MeasurementModel) -> np.ndarray:
    """Position information of one epoch of ``model`` (TOA, plus RSS when it has an RSS model)."""
    fim = toa_fim(xy, model.anchors_m, model.height_m, model.toa.sigma_m)
    if model.rss is not None:
        fim = fim + rss_fim(xy, model.anchors_m, model.height_m, model.rss.sigma_db, model.rss.exponent)
    return fim


def crlb_rmse_m(fim: np.ndarray) -> np.ndarray:
    """Position RMSE bound ``sqrt(trace(FIM⁻¹))`` of ``(..., d, d)`` information; inf where singular."""
    fim = np.asarray(fim, dtype=np.float64)
    flat = fim.reshape(-1, *fim.shape[-2:])
    out = np.full(len(flat), np.inf)
    for k, F in enumerate(flat):  # loop over a handful of positions, not particles
        try:
            out[k] = np.sqrt(np.trace(cho_solve(cho_factor(F), np.eye(len(F)))))
        except np.linalg.LinAlgError:
            pass
    return out.reshape(fim.shape[:-2])


def tichavsky_step(J: np.ndarray, F: np.ndarray, Q: np.ndarray, Jz: np.ndarray) -> np.ndarray:
    """One step of the posterior information recursion (Tichavský et al. 1998).

    Parameters
    ----------
    J : (d, d) float64
        Information at step k.
    F, Q : (d, d) float64
        Linear transition and (positive-definite) process noise.
    Jz : (d, d) float64
        Measurement information ``E[Hᵀ R⁻¹ H]`` at step k+1.
    """
    cq = cho_factor(Q)
    Qi_F = cho_solve(cq, F)  # Q⁻¹ F
    D11 = F.T @ Qi_F  # Fᵀ Q⁻¹ F
    D12 = -Qi_F.T  # −Fᵀ Q⁻¹
    D22 = cho_solve(cq, np.eye(len(Q))) + Jz  # Q⁻¹ + Jz
    J_next = D22 - D12.T @ cho_solve(cho_factor(J + D11), D12)  # D22 − D21 (J + D11)⁻¹ D12
    return 0.5 * (J_next + J_next.T)


@dataclass(frozen=True, slots=True)
class PosteriorBound:
    """The posterior CRLB along a trajectory.

    Attributes
    ----------
    information : (T, 4, 4) float64
    covariance_bound : (T, 4, 4) float64
        ``J_k⁻¹``: no unbiased estimator's error covariance is smaller.
    position_rmse_m : (T,) float64
        ``sqrt(trace of the position block)``.
    """

    information: np.ndarray
    covariance_bound: np.ndarray
    position_rmse_m: np.ndarray


def posterior_crlb(
    true_xy: np.ndarray,
    times_s: np.ndarray,
    model: MeasurementModel,
    accel_psd_m2_s3: float,
    prior_covariance: np.ndarray,
    measured: np.ndarray | None = None,
) -> PosteriorBound:
    """Posterior CRLB of the CV model with TOA (and RSS) measurements along a true trajectory.

    Parameters
    ----------
    true_xy : (T, 2) float64
    times_s : (T,) float64
        Strictly increasing.
    model : MeasurementModel
    accel_psd_m2_s3 : float
    prior_covariance : (4, 4) float64
        Covariance of the prior at the first epoch (``J_0 = P_0⁻¹ + Jz_0``).
    measured : (T, M) bool, optional
        Which anchors measured at each epoch (default all).

    Returns
    -------
    PosteriorBound
    """
    xy = np.asarray(true_xy, dtype=np.float64).reshape(-1, 2)
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    if len(t) != len(xy) or len(t) == 0:
        raise InputError(f"true_xy {xy.shape} and times_s {t.shape} must have the same T >= 1")
    if np.any(np.diff(t) <= 0):
        raise InputError("times_s must increase strictly")
    mask = np.ones((len(t), model.num_anchors), dtype=bool) if measured is None else np.asarray(measured, bool)
    jz = np.zeros((len(t), 2, 2))
    for k in range(len(t)):  # T small matrices
        if mask[k].any():
            jz[k] = measurement_fim(xy[k], MeasurementModel(model.anchors_m[mask[k]], model.height_m, model.toa,
                                                            model.rss))
    return posterior_bound(jz, t, accel_psd_m2_s3, prior_covariance)


def posterior_bound(position_information: np.ndarray, times_s: np.ndarray, accel_psd_m2_s3: float,
                    prior_covariance: np.ndarray) -> PosteriorBound:
    """Posterior CRLB of the CV model given each epoch's information about the position.

    Parameters
    ----------
    position_information : (T, 2, 2) float64
        Measurement information at each epoch, evaluated on the true trajectory (e.g.
        :func:`measurement_fim`, or a CIR's: :mod:`raytrack.channel.position_information`).
    times_s : (T,) float64
        Strictly increasing.
    accel_psd_m2_s3 : float
    prior_covariance : (4, 4) float64
        Of the state at the first epoch (``J_0 = P_0⁻¹ + Jz_0``).
    """
    info = np.asarray(position_information, dtype=np.float64)
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    if info.shape != (len(t), 2, 2) or len(t) == 0:
        raise InputError(f"position_information must be (T, 2, 2) for T = {len(t)} >= 1 epochs, got {info.shape}")
    if np.any(np.diff(t) <= 0):
        raise InputError("times_s must increase strictly")
    d = STATE_DIM
    jz = np.zeros((len(t), d, d))
    jz[:, :2, :2] = info
    J = np.empty((len(t), d, d))
    J[0] = cho_solve(cho_factor(np.asarray(prior_covariance, float)), np.eye(d)) + jz[0]
    for k in range(1, len(t)):  # sequential
        dt = t[k] - t[k - 1]
        J[k] = tichavsky_step(J[k - 1], cv_transition(dt), cv_process_noise(dt, accel_psd_m2_s3), jz[k])
    cov = np.stack([cho_solve(cho_factor(Jk), np.eye(d)) for Jk in J])
    return PosteriorBound(J, cov, np.sqrt(cov[:, 0, 0] + cov[:, 1, 1]))
