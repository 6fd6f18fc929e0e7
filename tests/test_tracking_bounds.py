"""Static CRLB and the posterior CRLB (Tichavský et al. 1998)."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.errors import InputError
from raytrack.tracking.bounds import (
    crlb_rmse_m,
    measurement_fim,
    posterior_crlb,
    rss_fim,
    tichavsky_step,
    toa_fim,
)
from raytrack.tracking.kalman import ExtendedKalmanFilter, KalmanConfig, kf_predict, kf_update
from raytrack.tracking.measurement import MeasurementModel, RssModel, ToaModel
from raytrack.tracking.motion import cv_process_noise, cv_transition
from raytrack.tracking.runner import run_filter

SQUARE = np.array([[5.0, 0.0, 1.0], [0.0, 5.0, 1.0], [-5.0, 0.0, 1.0], [0.0, -5.0, 1.0]])


def test_toa_crlb_closed_form_square():
    # four anchors at the target height on the axes: Σ u uᵀ = 2 I, so CRLB = σ²/2 I, RMSE bound = σ
    fim = toa_fim(np.zeros(2), SQUARE, 1.0, 0.3)
    np.testing.assert_allclose(fim, 2.0 / 0.09 * np.eye(2), rtol=1e-12)
    assert crlb_rmse_m(fim) == pytest.approx(0.3)
    # raised anchors: the horizontal part of the unit vector shrinks by cos(elevation)
    raised = SQUARE.copy()
    raised[:, 2] = 1.0 + 5.0  # 45° elevation
    np.testing.assert_allclose(toa_fim(np.zeros(2), raised, 1.0, 0.3), 1.0 / 0.09 * np.eye(2), rtol=1e-12)


def test_rss_crlb_closed_form_square():
    n, sigma = 2.5, 4.0
    fim = rss_fim(np.zeros(2), SQUARE, 1.0, sigma, n)
    k = (10 * n / np.log(10)) ** 2 / (sigma**2 * 25.0)
    np.testing.assert_allclose(fim, 2.0 * k * np.eye(2), rtol=1e-12)
    model = MeasurementModel(SQUARE, 1.0, ToaModel(sigma_s=1e-9), RssModel(sigma_db=sigma, exponent=n))
    np.testing.assert_allclose(measurement_fim(np.zeros(2), model),
                               fim + toa_fim(np.zeros(2), SQUARE, 1.0, model.toa.sigma_m), rtol=1e-12)


def test_collinear_anchors_are_singular():
    line = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    assert np.isinf(crlb_rmse_m(toa_fim(np.array([5.0, 0.0]), line, 1.0, 0.3)))


def test_tichavsky_recursion_equals_kf_information_for_linear_model(rng):
    F, Q = cv_transition(0.1), cv_process_noise(0.1, 0.5)
    H, R = np.hstack([np.eye(2), np.zeros((2, 2))]), 0.2 * np.eye(2)
    Jz = H.T @ np.linalg.inv(R) @ H
    P = np.diag([2.0, 2.0, 1.0, 1.0])
    J = np.linalg.inv(P)
    x = np.zeros(4)
    for _ in range(20):
        x, P = kf_predict(x, P, F, Q)
        P = kf_update(x, P, np.zeros(2), R=R, H=H).P
        J = tichavsky_step(J, F, Q, Jz)
        np.testing.assert_allclose(np.linalg.inv(J), P, rtol=1e-9)


def test_posterior_crlb_bounds_ekf_mse(rng):
    model = MeasurementModel(SQUARE * [2, 2, 1], 1.0, ToaModel(sigma_s=1e-9, p_los=1.0))
    T, dt, q = 40, 0.1, 0.5
    t = np.arange(T) * dt
    xy = np.column_stack([0.5 * t - 1.0, 0.3 * t])
    P0 = np.diag([0.25, 0.25, 1.0, 1.0])
    bound = posterior_crlb(xy, t, model, q, P0)
    assert bound.covariance_bound.shape == (T, 4, 4)
    assert bound.position_rmse_m[1] < bound.position_rmse_m[0], "a second epoch of information must tighten the bound"
    # Monte Carlo EKF MSE (truth drawn from the CV prior each run) must not beat the bound
    errs = []
    F, Q = cv_transition(dt), cv_process_noise(dt, q)
    for _ in range(40):
        x = np.r_[xy[0], 0.5, 0.3] + rng.multivariate_normal(np.zeros(4), P0)
        states = [x]
        for _ in range(T - 1):
            states.append(F @ states[-1] + rng.multivariate_normal(np.zeros(4), Q))
        states = np.array(states)
        toa = model.toa_s(states[:, :2]) + 1e-9 * rng.standard_normal((T, 4))
        ekf = ExtendedKalmanFilter(model, KalmanConfig(accel_psd_m2_s3=q, gate_sigma=np.inf),
                                   initial_state=np.r_[xy[0], 0.5, 0.3], initial_covariance=P0)
        res = run_filter(ekf, t, toa)
        errs.append(np.sum((res.positions_m - states[:, :2]) ** 2, axis=1))
        pb = posterior_crlb(states[:, :2], t, model, q, P0)
        errs[-1] = errs[-1] / pb.position_rmse_m**2  # normalise by this run's bound
    # averaged over 40 runs × the last 20 epochs the MC noise of the ratio is ≈ 0.05
    ratio = float(np.mean(np.asarray(errs)[:, -20:]))
    assert ratio > 0.85, f"EKF MSE / PCRLB = {ratio:.3f}: below the bound beyond Monte Carlo noise"
    assert ratio < 1.3, f"EKF MSE / PCRLB = {ratio:.3f}: the EKF should be near-efficient on LOS TOA"


def test_posterior_crlb_validates_inputs():
    model = MeasurementModel(SQUARE, 1.0)
    with pytest.raises(InputError):
        posterior_crlb(np.zeros((3, 2)), np.array([0.0, 0.0, 1.0]), model, 0.5, np.eye(4))
