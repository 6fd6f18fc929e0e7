"""Kalman filters: KF, EKF and UKF as pure step functions, and thin streaming trackers.

Equations follow the seed paper (eqs. 29–33: predict, innovation covariance, gain,
Joseph-form update; eq. 36: the TOA Jacobian) and Wan & van der Merwe (2000) for the
unscented transform. No explicit inverses: gains come from Cholesky solves.

What each tracker measures:

* :class:`KalmanFilter` ("kf"): a linear KF whose measurement is the epoch's
  least-squares multilateration fix ``z = [x, y]`` with covariance ``σ_r² (JᵀJ)⁻¹``
  (:func:`~raytrack.tracking.measurement.position_fix`), ``H = [I 0]``.
* :class:`ExtendedKalmanFilter` ("ekf") and :class:`UnscentedKalmanFilter` ("ukf"):
  ranges ``c·τ`` (m) and, with an RSS model, RSS (dB) directly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.special import ndtr

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.tracking.measurement import MeasurementModel, PositionFix, position_fix
from raytrack.tracking.motion import PEDESTRIAN, STATE_DIM, MotionLimits, cv_process_noise, cv_transition
from raytrack.tracking.results import StepResult


@dataclass(frozen=True, slots=True)
class GaussianUpdate:
    """Result of a measurement update.

    Attributes
    ----------
    x : (n,) float64
    P : (n, n) float64
    innovation : (m,) float64
    S : (m, m) float64
        Innovation covariance.
    nis : float
        Normalised innovation squared ``yᵀ S⁻¹ y``.
    """

    x: np.ndarray
    P: np.ndarray
    innovation: np.ndarray
    S: np.ndarray
    nis: float


def _sym(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + P.T)


def kf_predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kalman prediction: ``x⁻ = F x`` (eq. 29), ``P⁻ = F P Fᵀ + Q`` (eq. 30)."""
    return F @ x, _sym(F @ P @ F.T + Q)


def _gain_update(x: np.ndarray, P: np.ndarray, y: np.ndarray, H: np.ndarray, R: np.ndarray) -> GaussianUpdate:
    S = _sym(H @ P @ H.T + R)  # S = H P Hᵀ + R (eq. 31)
    c = cho_factor(S)
    K = cho_solve(c, H @ P).T  # K = P Hᵀ S⁻¹ (eq. 32), S symmetric so K = (S⁻¹ H P)ᵀ
    x_new = x + K @ y
    A = np.eye(len(x)) - K @ H
    P_new = _sym(A @ P @ A.T + K @ R @ K.T)  # Joseph form (eq. 33): PSD under round-off
    return GaussianUpdate(x_new, P_new, y, S, float(y @ cho_solve(c, y)))


def kf_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, H: np.ndarray) -> GaussianUpdate:
    """Linear Kalman update with innovation ``y = z − H x`` (eqs. 31–33, Joseph form).

    Arguments in FilterPy's order, ``filterpy.kalman.update(x, P, z, R, H)``: the
    measurement covariance before the measurement matrix (keywords read best:
    ``kf_update(x, P, z, R=R, H=H)``).

    Parameters
    ----------
    x : (n,) float64
    P : (n, n) float64
    z : (m,) float64
    R : (m, m) float64
        Measurement noise covariance.
    H : (m, n) float64
        Measurement matrix.
    """
    n, m = np.shape(x)[0], np.shape(z)[0]
    if np.shape(R) != (m, m) or np.shape(H) != (m, n):
        raise InputError(f"kf_update(x, P, z, R, H) wants R {(m, m)} and H {(m, n)}, got R {np.shape(R)} and "
                         f"H {np.shape(H)} (the order is FilterPy's: R before H)")
    return _gain_update(x, P, z - H @ x, H, R)


def ekf_update(
    x: np.ndarray, P: np.ndarray, z: np.ndarray, h: np.ndarray, H: np.ndarray, R: np.ndarray
) -> GaussianUpdate:
    """Extended Kalman update: ``y = z − h(x)`` with the Jacobian ``H = ∂h/∂x`` at ``x`` (eq. 36)."""
    return _gain_update(x, P, z - h, H, R)


@dataclass(frozen=True, slots=True)
class UnscentedParams:
    """Scaled unscented transform parameters (van der Merwe): spread α, prior β, κ."""

    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0

    def weights(self, n: int) -> tuple[np.ndarray, np.ndarray, float]:
        """Mean weights ``(2n+1,)``, covariance weights ``(2n+1,)`` and ``λ``."""
        lam = self.alpha**2 * (n + self.kappa) - n
        wm = np.full(2 * n + 1, 0.5 / (n + lam))
        wc = wm.copy()
        wm[0] = lam / (n + lam)
        wc[0] = wm[0] + 1.0 - self.alpha**2 + self.beta
        return wm, wc, lam


def sigma_points(x: np.ndarray, P: np.ndarray, lam: float) -> np.ndarray:
    """``(2n+1, n)`` sigma points ``x, x ± columns of chol((n+λ) P)``."""
    n = len(x)
    L = np.linalg.cholesky((n + lam) * P)
    return np.vstack([x, x + L.T, x - L.T])


def ukf_predict(
    x: np.ndarray, P: np.ndarray, f: Callable[[np.ndarray], np.ndarray], Q: np.ndarray, params: UnscentedParams
) -> tuple[np.ndarray, np.ndarray]:
    """Unscented prediction through ``f`` (rows of sigma points → rows)."""
    wm, wc, lam = params.weights(len(x))
    Y = f(sigma_points(x, P, lam))
    m = wm @ Y
    D = Y - m
    return m, _sym((wc[:, None] * D).T @ D + Q)


def ukf_update(
    x: np.ndarray,
    P: np.ndarray,
    z: np.ndarray,
    h: Callable[[np.ndarray], np.ndarray],
    R: np.ndarray,
    params: UnscentedParams,
) -> GaussianUpdate:
    """Unscented update: ``S = Σ w (Z − ẑ)(Z − ẑ)ᵀ + R``, ``K = P_xz S⁻¹``, ``P⁺ = P − K S Kᵀ``."""
    wm, wc, lam = params.weights(len(x))
    X = sigma_points(x, P, lam)
    Z = h(X)
    z_hat = wm @ Z
    dz = Z - z_hat
    dx = X - x
    S = _sym((wc[:, None] * dz).T @ dz + R)
    Pxz = (wc[:, None] * dx).T @ dz
    c = cho_factor(S)
    K = cho_solve(c, Pxz.T).T  # K = P_xz S⁻¹
    y = z - z_hat
    return GaussianUpdate(x + K @ y, _sym(P - K @ S @ K.T), y, S, float(y @ cho_solve(c, y)))


@dataclass(frozen=True, slots=True)
class KalmanConfig:
    """Settings shared by the Kalman trackers.

    Parameters
    ----------
    accel_psd_m2_s3 : float
        CV process noise (eq. 13).
    limits : MotionLimits or None
        Sets the initial velocity spread (``v_max/2``); None: 1 m/s. The velocity estimate
        is not projected onto ``|v| <= v_max`` (estimate projection, Simon 2010): with the
        covariance kept, that cost the office tour's EKF 0.295 → 1.12 m.
    gate_sigma : float
        A scalar measurement whose innovation exceeds this many of its standard
        deviations is dropped as an outlier (``inf`` disables gating). For "kf" the
        fix is gated on its 2-D NIS at the same tail probability.
    initial_position_sigma_m : float
        Prior spread when the first epoch allows no position fix.
    reinitialise_after : int
        Epochs in a row in which the gate drops at least as many measurements as it keeps
        (and at least one) before the track restarts from the epoch's position fix, as a
        lost track is dropped and re-initiated, if that fix lies outside the track's gate
        (a fix the track agrees with says the dropped ranges were outliers); 0: never. A
        filter that has settled on a wrong position with a small covariance gates the
        measurements that would correct it: on the L corridor with a 250 MHz receiver the
        EKF sat 15–24 m off for 10 s. With the restart the mismatch benchmark's L corridor,
        seed 0, went from 38.8 to 1.33 m (map exact) and from 10.7 to 2.11 m (250 MHz). 10
        epochs (1 s at 10 Hz): long enough that one NLOS-biased burst does not restart it.
    unscented : UnscentedParams
    """

    accel_psd_m2_s3: float = 0.5
    limits: MotionLimits | None = PEDESTRIAN
    gate_sigma: float = 5.0
    initial_position_sigma_m: float = 10.0
    reinitialise_after: int = 10
    unscented: UnscentedParams = UnscentedParams()

    def __post_init__(self) -> None:
        if not self.gate_sigma > 0:
            raise InputError(f"gate_sigma must be > 0, got {self.gate_sigma}")
        if int(self.reinitialise_after) < 0:
            raise InputError(f"reinitialise_after must be >= 0, got {self.reinitialise_after}")


def fix_gate_threshold(gate_sigma: float) -> float:
    """The 2-D NIS gate of a position fix at ``gate_sigma``'s two-sided tail probability: χ²₂'s
    quantile −2 ln(2 Φ(−g)), closed form for 2 dof (``inf`` for an infinite gate)."""
    g = float(gate_sigma)
    return -2.0 * np.log(2.0 * ndtr(-g)) if np.isfinite(g) else np.inf


class _GaussianTracker:
    """Shared streaming logic: initialise, predict with the CV model, update, report."""

    def __init__(
        self,
        model: MeasurementModel,
        config: KalmanConfig | None = None,
        initial_state: np.ndarray | None = None,
        initial_covariance: np.ndarray | None = None,
    ) -> None:
        self.model = model
        self.config = config or KalmanConfig()
        self.x: np.ndarray | None = None if initial_state is None else np.asarray(initial_state, float).reshape(4)
        if self.x is not None:
            P0 = self._default_covariance(self.config.initial_position_sigma_m)
            self.P = P0 if initial_covariance is None else np.asarray(initial_covariance, float).reshape(4, 4)
        self.time_s: float | None = None
        self._gated_run = 0  # epochs in a row the gate dropped at least as much as it kept

    def _default_covariance(self, pos_sigma_m: float) -> np.ndarray:
        v_sigma = 1.0 if self.config.limits is None else 0.5 * self.config.limits.v_max_m_s
        return np.diag([pos_sigma_m**2, pos_sigma_m**2, v_sigma**2, v_sigma**2])

    def _initialise(self, toa: np.ndarray) -> bool:
        """Start at the epoch's LS fix (then this epoch is used up) or at the anchors' centroid."""
        return self._start(position_fix(toa, self.model))

    def _start(self, fix: PositionFix | None) -> bool:
        """Start at ``fix`` (True) or, without one, at the anchors' centroid (False)."""
        P = self._default_covariance(self.config.initial_position_sigma_m)
        if fix is None:
            self.x = np.r_[self.model.anchors_m[:, :2].mean(axis=0), 0.0, 0.0]
            self.P = P
            return False
        self.x = np.r_[fix.xy_m, 0.0, 0.0]
        P[:2, :2] = fix.covariance_m2
        self.P = P
        return True

    def _predict(self, dt: float) -> None:
        F = cv_transition(dt)
        Q = cv_process_noise(dt, self.config.accel_psd_m2_s3)
        assert self.x is not None
        self.x, self.P = kf_predict(self.x, self.P, F, Q)

    def _update(self, toa: np.ndarray, rss: np.ndarray | None) -> tuple[int, int, GaussianUpdate | None]:
        """``(measurements used, measurements gated, the update or None)``."""
        raise NotImplementedError

    def step(self, time_s: float, toa_s: np.ndarray, rss_dbm: np.ndarray | None = None) -> StepResult:
        """Advance to ``time_s`` and use one epoch of measurements ``(M,)`` (NaN = missing)."""
        toa = np.asarray(toa_s, dtype=np.float64).reshape(-1)
        rss = None if rss_dbm is None else np.asarray(rss_dbm, dtype=np.float64).reshape(-1)
        if len(toa) != self.model.num_anchors:
            raise InputError(f"toa_s has {len(toa)} entries for {self.model.num_anchors} anchors")
        if self.time_s is not None and not time_s > self.time_s:
            raise InputError(f"time must increase: got {time_s} s after {self.time_s} s")
        initialised = False
        if self.x is None:
            initialised = True
            used, gated, upd = (int(np.isfinite(toa).sum()), 0, None) if self._initialise(toa) else self._update(toa, rss)
        else:
            if self.time_s is not None:
                self._predict(time_s - self.time_s)
            used, gated, upd = self._update(toa, rss)
            self._gated_run = self._gated_run + 1 if gated and gated >= used else 0
            n = int(self.config.reinitialise_after)
            lost = self._disagreeing_fix(toa) if n and self._gated_run >= n else None
            if lost is not None:
                self._start(lost)  # the track is lost: restart from this epoch's fix
                used, gated, upd, initialised, self._gated_run = int(np.isfinite(toa).sum()), 0, None, True, 0
        self.time_s = float(time_s)
        assert self.x is not None
        nis = log_lik = float("nan")
        if upd is not None:  # log N(y; 0, S) of the innovation, in the filter's units (m, dB)
            nis = upd.nis
            _, logdet = np.linalg.slogdet(2.0 * np.pi * upd.S)
            log_lik = -0.5 * (nis + float(logdet))
        return StepResult(
            self.time_s, self.x.copy(), self.P.copy(), num_used=used, initialised=initialised, num_gated=gated,
            log_likelihood=log_lik, nis=nis,
        )

    def _disagreeing_fix(self, toa: np.ndarray) -> PositionFix | None:
        """This epoch's position fix if it lies outside the track's gate (its 2-D NIS against the
        estimate above :func:`fix_gate_threshold`, as the "kf" gate), else None."""
        fix = position_fix(toa, self.model)
        if fix is None:
            return None
        assert self.x is not None
        y = fix.xy_m - self.x[:2]
        S = self.P[:2, :2] + fix.covariance_m2
        return fix if float(y @ np.linalg.solve(S, y)) > fix_gate_threshold(self.config.gate_sigma) else None

    # -- the stacked measurement of the EKF/UKF: ranges (m) then RSS (dB) ---------------------

    def _stack(self, toa: np.ndarray, rss: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        use_t = np.isfinite(toa)
        use_r = np.zeros_like(use_t) if (rss is None or self.model.rss is None) else np.isfinite(rss)
        z = np.r_[SPEED_OF_LIGHT_M_S * toa[use_t], rss[use_r] if rss is not None else []]
        var = np.r_[np.full(use_t.sum(), self.model.toa.sigma_m**2)]
        if use_r.any():
            assert self.model.rss is not None
            var = np.r_[var, np.full(use_r.sum(), self.model.rss.sigma_db**2)]
        return z, var, use_t, use_r

    def _h(self, X: np.ndarray, use_t: np.ndarray, use_r: np.ndarray) -> np.ndarray:
        d = self.model.ranges_m(X[:, :2])
        parts = [d[:, use_t]]
        if use_r.any():
            assert self.model.rss is not None
            parts.append(self.model.rss.mean_dbm(d[:, use_r]))
        return np.hstack(parts)

    def _gate(self, y: np.ndarray, S: np.ndarray) -> np.ndarray:
        return np.abs(y) <= self.config.gate_sigma * np.sqrt(np.diag(S))


class KalmanFilter(_GaussianTracker):
    """Linear KF on per-epoch least-squares position fixes (``kind="kf"``)."""

    H = np.hstack([np.eye(2), np.zeros((2, 2))])

    def _update(self, toa: np.ndarray, rss: np.ndarray | None) -> tuple[int, int, GaussianUpdate | None]:
        assert self.x is not None
        fix = position_fix(toa, self.model, initial_xy=self.x[:2])
        if fix is None:
            return 0, 0, None
        y = fix.xy_m - self.H @ self.x
        S = self.H @ self.P @ self.H.T + fix.covariance_m2
        if float(y @ np.linalg.solve(S, y)) > fix_gate_threshold(self.config.gate_sigma):
            return 0, fix.num_anchors, None
        upd = kf_update(self.x, self.P, fix.xy_m, R=fix.covariance_m2, H=self.H)
        self.x, self.P = upd.x, upd.P
        return fix.num_anchors, 0, upd


class ExtendedKalmanFilter(_GaussianTracker):
    """EKF on ranges (and RSS), linearised with the Jacobian of eq. 36 (``kind="ekf"``)."""

    def _jacobian(self, use_t: np.ndarray, use_r: np.ndarray) -> np.ndarray:
        assert self.x is not None
        rows = [SPEED_OF_LIGHT_M_S * self.model.toa_jacobian(self.x[:2])[use_t]]  # ∂(cτ)/∂p
        if use_r.any():
            rows.append(self.model.rss_jacobian(self.x[:2])[use_r])
        J = np.vstack(rows)
        return np.hstack([J, np.zeros((len(J), 2))])

    def _update(self, toa: np.ndarray, rss: np.ndarray | None) -> tuple[int, int, GaussianUpdate | None]:
        assert self.x is not None
        z, var, use_t, use_r = self._stack(toa, rss)
        if len(z) == 0:
            return 0, 0, None
        h = self._h(self.x[None], use_t, use_r)[0]
        H = self._jacobian(use_t, use_r)
        R = np.diag(var)
        S = H @ self.P @ H.T + R
        keep = self._gate(z - h, S)
        if not keep.any():
            return 0, len(z), None
        upd = ekf_update(self.x, self.P, z[keep], h[keep], H[keep], R[np.ix_(keep, keep)])
        self.x, self.P = upd.x, upd.P
        return int(keep.sum()), int((~keep).sum()), upd


class UnscentedKalmanFilter(_GaussianTracker):
    """UKF on ranges (and RSS) (``kind="ukf"``); the CV prediction is linear, so it is exact."""

    def _predict(self, dt: float) -> None:
        F = cv_transition(dt)
        Q = cv_process_noise(dt, self.config.accel_psd_m2_s3)
        assert self.x is not None
        self.x, self.P = ukf_predict(self.x, self.P, lambda X: X @ F.T, Q, self.config.unscented)

    def _update(self, toa: np.ndarray, rss: np.ndarray | None) -> tuple[int, int, GaussianUpdate | None]:
        assert self.x is not None
        z, var, use_t, use_r = self._stack(toa, rss)
        if len(z) == 0:
            return 0, 0, None
        params = self.config.unscented
        wm, wc, lam = params.weights(STATE_DIM)
        Z = self._h(sigma_points(self.x, self.P, lam), use_t, use_r)
        z_hat = wm @ Z
        S = (wc[:, None] * (Z - z_hat)).T @ (Z - z_hat) + np.diag(var)
        keep = self._gate(z - z_hat, S)
        if not keep.any():
            return 0, len(z), None
        sel = np.flatnonzero(keep)
        R = np.diag(var[sel])
        upd = ukf_update(self.x, self.P, z[sel], lambda X: self._h(X, use_t, use_r)[:, sel], R, params)
        self.x, self.P = upd.x, upd.P
        return int(keep.sum()), int((~keep).sum()), upd
