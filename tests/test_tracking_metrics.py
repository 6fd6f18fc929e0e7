"""Track metrics and NEES consistency (Bar-Shalom, Li & Kirubarajan 2001, §5.4)."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.tracking.kalman import kf_predict, kf_update
from raytrack.tracking.metrics import ellipse_coverage, nees, nees_bounds, track_metrics
from raytrack.tracking.motion import cv_process_noise, cv_transition
from tests.tracking_walls import one_wall


def test_simple_metrics_exact():
    t = np.arange(5) * 1.0
    true = np.column_stack([t, np.zeros(5)])
    est = true + np.array([[0, 0], [0, 1.0], [0, 0], [0, -2.0], [0, 0]])
    m = track_metrics(est, true, t, v_max_m_s=2.5)
    assert m.rmse_m == pytest.approx(np.sqrt(5.0 / 5))
    assert m.median_m == 0.0 and m.max_m == 2.0
    # steps: √2, √2, √5, √5 (1 s apart): none above 2.5 m/s, two of four above 2 m/s
    assert m.max_jump_m == pytest.approx(np.sqrt(5.0))
    assert m.frac_over_speed == 0.0
    m2 = track_metrics(est, true, t, v_max_m_s=2.0)
    assert m2.frac_over_speed == pytest.approx(0.5)
    assert m.wall_crossings == -1 and np.isnan(m.nees_mean)


def test_wall_crossings_of_estimated_path():
    walls = one_wall(x_m=0.0, half_length_m=5.0)
    est = np.array([[-1.0, 0.0], [1.0, 0.0], [1.0, 6.0], [-1.0, 6.0], [-1.0, 0.0]])
    m = track_metrics(est, est, np.arange(5.0), wall_map=walls)
    assert m.wall_crossings == 1, "only the first move passes through the wall (the third goes around it)"


def test_nees_of_consistent_linear_filter_within_chi2_bounds(rng):
    # N Monte Carlo runs of a KF on its own model: the run-averaged NEES at each step lies in
    # [χ²(0.025, N d)/N, χ²(0.975, N d)/N] for about 95 % of the steps
    F, Q = cv_transition(0.1), cv_process_noise(0.1, 1.0)
    H, R = np.hstack([np.eye(2), np.zeros((2, 2))]), 0.25 * np.eye(2)
    runs, steps = 50, 60
    values = np.empty((runs, steps))
    pos_cov = np.empty((runs, steps, 2, 2))
    pos_err = np.empty((runs, steps, 2))
    for r in range(runs):
        x_true = rng.multivariate_normal(np.zeros(4), np.eye(4))
        x, P = np.zeros(4), np.eye(4)
        for k in range(steps):
            x_true = F @ x_true + rng.multivariate_normal(np.zeros(4), Q)
            z = H @ x_true + rng.multivariate_normal(np.zeros(2), R)
            x, P = kf_predict(x, P, F, Q)
            upd = kf_update(x, P, z, R=R, H=H)
            x, P = upd.x, upd.P
            values[r, k] = nees((x - x_true)[None], P[None])[0]
            pos_err[r, k], pos_cov[r, k] = (x - x_true)[:2], P[:2, :2]
    lo, hi = nees_bounds(4, runs)
    avg = values.mean(axis=0)
    inside = np.mean((avg >= lo) & (avg <= hi))
    assert inside >= 0.85, f"{inside:.0%} of steps inside [{lo:.2f}, {hi:.2f}]; averaged NEES {avg.mean():.2f}"
    assert lo <= float(values.mean()) * 1.0 <= hi, f"overall mean NEES {values.mean():.3f} vs d = 4"
    cov = ellipse_coverage(pos_err.reshape(-1, 2), pos_cov.reshape(-1, 2, 2))
    assert 0.93 <= cov <= 0.97, f"95 % ellipse coverage {cov:.3f}"
    # an overconfident filter (covariance / 4) must fail the same test
    over = np.mean(nees(pos_err.reshape(-1, 2), pos_cov.reshape(-1, 2, 2) / 4.0))
    assert over > nees_bounds(2, runs)[1], f"overconfident NEES {over:.2f} should exceed the upper bound"


def test_nees_bounds_values():
    lo, hi = nees_bounds(2, 1)
    assert lo == pytest.approx(0.0506356, rel=1e-5) and hi == pytest.approx(7.3777589, rel=1e-5)
    lo50, hi50 = nees_bounds(2, 50)
    assert lo50 < 2.0 < hi50 and hi50 - lo50 < hi - lo
