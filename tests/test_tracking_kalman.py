"""KF/EKF/UKF step functions (seed eqs. 29–36) and the streaming Kalman trackers."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.tracking.kalman import (
    ExtendedKalmanFilter,
    KalmanConfig,
    KalmanFilter,
    UnscentedKalmanFilter,
    UnscentedParams,
    ekf_update,
    kf_predict,
    kf_update,
    ukf_predict,
    ukf_update,
)
from raytrack.tracking.measurement import MeasurementModel, ToaModel
from raytrack.tracking.motion import cv_process_noise, cv_transition
from raytrack.tracking.runner import run_filter

ANCHORS = np.array([[0.0, 0.0, 2.5], [12.0, 0.0, 2.5], [12.0, 9.0, 2.5], [0.0, 9.0, 2.5], [6.0, -1.0, 2.0]])


def test_kf_equals_closed_form_scalar_case():
    # x ~ N(m, p), z = x + v, v ~ N(0, r): posterior mean m + p/(p+r)(z−m), variance p r/(p+r)
    m, p, r, z = 1.5, 4.0, 1.0, 3.0
    upd = kf_update(np.array([m]), np.array([[p]]), np.array([z]), R=np.array([[r]]), H=np.eye(1))
    np.testing.assert_allclose(upd.x, [m + p / (p + r) * (z - m)], rtol=1e-14)
    np.testing.assert_allclose(upd.P, [[p * r / (p + r)]], rtol=1e-14)
    np.testing.assert_allclose(upd.S, [[p + r]])
    np.testing.assert_allclose(upd.nis, (z - m) ** 2 / (p + r))
    # scalar random walk prediction: p' = a² p + q
    x, P = kf_predict(np.array([2.0]), np.array([[p]]), np.array([[0.5]]), np.array([[0.3]]))
    np.testing.assert_allclose([x[0], P[0, 0]], [1.0, 0.25 * p + 0.3])


def test_kf_update_matches_information_form(rng):
    A = rng.normal(size=(4, 4))
    P = A @ A.T + np.eye(4)
    H = rng.normal(size=(3, 4))
    R = np.diag([0.5, 1.0, 2.0])
    x, z = rng.normal(size=4), rng.normal(size=3)
    upd = kf_update(x, P, z, R=R, H=H)
    info = np.linalg.inv(P) + H.T @ np.linalg.inv(R) @ H
    np.testing.assert_allclose(upd.P, np.linalg.inv(info), rtol=1e-10)
    np.testing.assert_allclose(upd.x, x + upd.P @ H.T @ np.linalg.inv(R) @ (z - H @ x), rtol=1e-10)
    np.testing.assert_allclose(upd.P, upd.P.T, atol=0)


def test_ekf_jacobian_vs_finite_differences():
    model = MeasurementModel(ANCHORS, 1.1, ToaModel())
    ekf = ExtendedKalmanFilter(model, initial_state=np.array([4.0, 3.0, 0.2, -0.1]))
    use = np.ones(len(ANCHORS), dtype=bool)
    H = ekf._jacobian(use, np.zeros_like(use))
    h = 1e-5
    x = ekf.x.copy()
    fd = np.stack(
        [(ekf._h((x + h * e)[None], use, ~use)[0] - ekf._h((x - h * e)[None], use, ~use)[0]) / (2 * h) for e in np.eye(4)],
        axis=1,
    )
    np.testing.assert_allclose(H, fd, atol=1e-8)
    assert np.all(H[:, 2:] == 0), "ranges do not depend on velocity"


def test_ukf_on_linear_model_equals_kf(rng):
    F, Q = cv_transition(0.2), cv_process_noise(0.2, 0.7)
    H = np.hstack([np.eye(2), np.zeros((2, 2))])
    R = np.diag([0.3, 0.5])
    x, P = rng.normal(size=4), np.diag([2.0, 1.0, 0.5, 0.4])
    for params in (UnscentedParams(), UnscentedParams(alpha=0.5, kappa=1.0)):
        xk, Pk = kf_predict(x, P, F, Q)
        xu, Pu = ukf_predict(x, P, lambda X: X @ F.T, Q, params)
        np.testing.assert_allclose(xu, xk, atol=1e-12)
        np.testing.assert_allclose(Pu, Pk, atol=1e-12)
        z = rng.normal(size=2)
        a, b = kf_update(xk, Pk, z, R=R, H=H), ukf_update(xk, Pk, z, lambda X: X @ H.T, R, params)
        np.testing.assert_allclose(b.x, a.x, atol=1e-10)
        np.testing.assert_allclose(b.P, a.P, atol=1e-10)
    e = ekf_update(xk, Pk, z, H @ xk, H, R)
    np.testing.assert_allclose(e.x, a.x, atol=1e-12)


def _simulate(rng, T=120, dt=0.1, sigma_s=1e-9):
    t = np.arange(T) * dt
    xy = np.column_stack([2.0 + 0.8 * t, 4.0 + 2.0 * np.sin(0.4 * t)])
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=sigma_s, p_los=1.0))
    toa = model.toa_s(xy) + sigma_s * rng.standard_normal((T, len(ANCHORS)))
    return t, xy, model, toa


@pytest.mark.parametrize("cls", [KalmanFilter, ExtendedKalmanFilter, UnscentedKalmanFilter])
def test_trackers_follow_a_walk(cls, rng):
    t, xy, model, toa = _simulate(rng)
    toa[rng.random(toa.shape) < 0.1] = np.nan
    toa[30] = np.nan  # a whole missing epoch: predict only
    res = run_filter(cls(model, KalmanConfig(accel_psd_m2_s3=0.5)), t, toa)
    err = np.linalg.norm(res.positions_m - xy, axis=1)
    rmse = float(np.sqrt(np.mean(err[10:] ** 2)))
    assert rmse < 0.25, f"{cls.__name__}: RMSE {rmse:.3f} m (range sigma 0.30 m, 5 anchors)"
    assert res.num_used[30] == 0 and np.all(np.isfinite(res.states))
    assert np.all(np.isnan(res.ess))
    assert np.all(np.linalg.eigvalsh(res.covariances) > 0), "covariances must stay positive definite"


def test_ekf_gate_drops_a_gross_outlier(rng):
    t, xy, model, toa = _simulate(rng)
    toa[60, 2] += 20.0 / C  # 20 m of excess delay
    res = run_filter(ExtendedKalmanFilter(model), t, toa)
    assert res.num_used[60] == len(ANCHORS) - 1 and (res.flags[60] & 16)
    assert np.linalg.norm(res.positions_m[60] - xy[60]) < 0.5


def test_step_rejects_time_going_back(rng):
    _, _, model, toa = _simulate(rng, T=3)
    ekf = ExtendedKalmanFilter(model)
    ekf.step(1.0, toa[0])
    with pytest.raises(InputError, match="time must increase"):
        ekf.step(1.0, toa[1])
    with pytest.raises(InputError):
        ekf.step(2.0, toa[1][:3])


def test_kalman_steps_report_nis_and_log_likelihood(rng):
    """On a consistent linear-Gaussian problem the NIS of the KF's position fixes averages its 2 dof."""
    from raytrack.tracking import KalmanConfig, KalmanFilter
    from raytrack.tracking.measurement import MeasurementModel
    from raytrack.tracking.noise import ToaModel

    anchors = np.array([[0.0, 0.0, 1.0], [20.0, 0.0, 1.0], [20.0, 20.0, 1.0], [0.0, 20.0, 1.0]])
    model = MeasurementModel(anchors, 1.0, ToaModel(sigma_s=1e-9, p_los=1.0))
    kf = KalmanFilter(model, KalmanConfig(accel_psd_m2_s3=0.05, limits=None, gate_sigma=np.inf))
    xy = np.array([8.0, 9.0])
    nis, ll = [], []
    for k in range(400):
        xy = xy + 0.05
        toa = model.toa_s(xy[None])[0] + 1e-9 * rng.standard_normal(4)
        r = kf.step(0.1 * (k + 1), toa)
        if k >= 20:
            nis.append(r.nis)
            ll.append(r.log_likelihood)
    assert np.all(np.isfinite(nis)) and np.all(np.isfinite(ll))
    assert 1.5 < np.mean(nis) < 2.8, f"mean NIS {np.mean(nis):.2f} for 2 degrees of freedom"


def _ranges_toa(xy: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.r_[xy, 1.0] - ANCHORS, axis=1) / C


@pytest.mark.parametrize("kind", [ExtendedKalmanFilter, UnscentedKalmanFilter])
def test_a_locked_wrong_track_restarts_from_the_fix(kind):
    """A track settled 6 m off with a tiny covariance gates every correct range; it restarts from the fix."""
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=0.5e-9))
    truth = np.array([4.0, 4.0])
    wrong = np.diag([1e-4, 1e-4, 1e-4, 1e-4])

    def run(reinitialise_after: int) -> float:
        f = kind(model, KalmanConfig(reinitialise_after=reinitialise_after), initial_state=np.r_[truth + 6.0, 0, 0],
                 initial_covariance=wrong)
        for k in range(20):
            res = f.step(0.1 * k, _ranges_toa(truth))
        return float(np.hypot(*(res.state[:2] - truth)))

    assert run(0) > 1.0  # the gate drops the ranges that would correct it: still metres off after 2 s
    assert run(10) < 0.05


def test_reinitialise_after_is_checked():
    with pytest.raises(InputError, match="reinitialise_after"):
        KalmanConfig(reinitialise_after=-1)
