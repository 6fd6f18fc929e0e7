"""The constrained particle filter (seed eqs. 37–41)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pytest

from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.tracking.constraints import ConstraintSet, Penalty
from raytrack.tracking.kalman import kf_predict, kf_update
from raytrack.tracking.measurement import MeasurementModel
from raytrack.tracking.noise import ToaModel, gaussian_logpdf
from raytrack.tracking.motion import MotionLimits, cv_process_noise, cv_transition
from raytrack.tracking.particle import ParticleFilter, ParticleFilterConfig
from raytrack.tracking.particle_motion import move_particles
from raytrack.tracking.particle_weights import measurement_log_weights
from raytrack.tracking.proposal import sample_free_space
from raytrack.tracking.summaries import dominant_mode
from raytrack.tracking.runner import run_filter
from tests.tracking_walls import SegmentWalls, one_wall

ANCHORS = np.array([[0.0, 0.0, 2.5], [12.0, 0.0, 2.5], [12.0, 9.0, 2.5], [0.0, 9.0, 2.5]])
OFF = ConstraintSet(*(Penalty("off"),) * 1, delay_ordering=Penalty("off"), path_loss=Penalty("off"),
                    speed=Penalty("off"), acceleration=Penalty("off"), walls=Penalty("off"))


@dataclass(frozen=True, slots=True)
class PositionLikelihood:
    """Linear-Gaussian test likelihood, given per epoch: a direct position measurement z = [x, y].

    The two 'TOA' slots only mark the epoch as measured; column 0 carries the whole density.
    """

    z: np.ndarray
    sigma_pos_m: float = 0.5

    def log_pdf(self, xy, residual_s, anchors):
        out = np.zeros(residual_s.shape)
        out[:, 0] = gaussian_logpdf(xy[:, 0] - self.z[0], self.sigma_pos_m) + gaussian_logpdf(
            xy[:, 1] - self.z[1], self.sigma_pos_m)
        return out


def test_pf_mean_converges_to_kf_on_linear_gaussian_model(rng):
    """CV motion + direct position measurement: the exact posterior is the KF's.

    R = 8 independent filters of N = 20k particles. Their spread measures the PF's Monte
    Carlo standard error SE = κ sqrt(P_kf / N) (κ pooled over all steps and components);
    at the last step the replicate-averaged PF mean must lie within 3 SE/√R of the KF
    mean and every single filter within 3 SE; variances within 5 %.
    """
    n, reps, steps, dt, q, sp = 20_000, 8, 15, 0.2, 0.8, 0.5
    model = MeasurementModel(np.zeros((2, 3)), 0.0)
    config = ParticleFilterConfig(num_particles=n, accel_psd_m2_s3=q, limits=None, constraints=OFF,
                                  roughening=0.0, estimator="mean")
    x0, P0 = np.array([1.0, -1.0, 0.5, 0.2]), np.diag([1.0, 1.0, 0.25, 0.25])
    H, R = np.hstack([np.eye(2), np.zeros((2, 2))]), sp**2 * np.eye(2)
    F, Q = cv_transition(dt), cv_process_noise(dt, q)
    truth, x, P, zs, kf = x0.copy(), x0, P0, [], []
    for _ in range(steps):
        truth = F @ truth + rng.multivariate_normal(np.zeros(4), Q)
        zs.append(truth[:2] + sp * rng.standard_normal(2))
        x, P = kf_predict(x, P, F, Q)
        upd = kf_update(x, P, zs[-1], R=R, H=H)
        x, P = upd.x, upd.P
        kf.append((x, P))
    means = np.empty((reps, steps, 4))
    vars_ = np.empty((reps, steps, 4))
    for r in range(reps):
        pf = ParticleFilter(model, config, np.random.default_rng([r, 1]))
        pf.initialise(np.random.default_rng([r, 2]).multivariate_normal(x0, P0, size=n), time_s=0.0)
        for k, z in enumerate(zs):
            res = pf.step((k + 1) * dt, z, likelihood=PositionLikelihood(z, sp))
            means[r, k], vars_[r, k] = res.state, np.diag(res.covariance)
    kx = np.array([a for a, _ in kf])
    kv = np.array([np.diag(b) for _, b in kf])
    unit = np.sqrt(kv / n)  # sqrt(P/N): the SE of an ideal i.i.d. sample mean
    kappa = float(np.sqrt(np.mean((means - means.mean(axis=0)) ** 2 / unit**2) * reps / (reps - 1)))
    assert 1.0 <= kappa < 10.0, f"PF Monte Carlo inflation κ = {kappa:.2f}"
    se = kappa * unit[-1]
    gap_avg = np.abs(means[:, -1].mean(axis=0) - kx[-1]) / (se / np.sqrt(reps))
    gap_each = np.abs(means[:, -1] - kx[-1]) / se
    assert gap_avg.max() < 3.0, f"replicate-mean gap {np.round(gap_avg, 2)} SE/√R (κ = {kappa:.2f})"
    assert gap_each.max() < 3.0, f"single-filter gaps up to {gap_each.max():.2f} SE (κ = {kappa:.2f})"
    rel = np.abs(vars_.mean(axis=0) / kv - 1.0)
    assert rel.max() < 0.05, f"PF variance off the KF's by up to {rel.max():.1%}"


def test_every_wall_crossing_move_gets_minus_inf(rng):
    walls = one_wall(x_m=0.0, half_length_m=5.0)
    n = 4000
    states = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-6, 6, n), rng.normal(0, 1.5, (n, 2))])
    states = states[(np.abs(states[:, 0]) > 1e-3) & (np.hypot(states[:, 2], states[:, 3]) < 3.0)]  # valid states
    config = ParticleFilterConfig(num_particles=len(states), accel_psd_m2_s3=2.0, limits=MotionLimits(3.0, 10.0))
    new, lw = move_particles(states, 0.3, config, rng, walls)
    # independent check: the move changes side of x = 0 with the crossing point on the wall
    a, b = states[:, :2], new[:, :2]
    side_change = np.sign(a[:, 0]) != np.sign(b[:, 0])
    s = a[:, 0] / (a[:, 0] - b[:, 0])
    y_cross = a[:, 1] + s * (b[:, 1] - a[:, 1])
    crossing = side_change & (np.abs(y_cross) <= 5.0)
    assert crossing.sum() > 100, "the test must exercise many crossings"
    np.testing.assert_array_equal(np.isneginf(lw), crossing)
    assert np.all(np.isfinite(lw[~crossing]))

    bounce = ParticleFilterConfig(num_particles=len(states), accel_psd_m2_s3=2.0, limits=MotionLimits(3.0, 10.0),
                                  wall_policy="reflect")
    new2, lw2 = move_particles(states, 0.3, bounce, np.random.default_rng(7), walls)
    blocked = walls.crosses_wall(states[:, :2], move_particles(states, 0.3, config, np.random.default_rng(7), walls)[0][:, :2])
    np.testing.assert_array_equal(new2[blocked, :2], states[blocked, :2])
    np.testing.assert_array_equal(new2[blocked, 2:], -states[blocked, 2:])
    assert np.all(np.isfinite(lw2)), "reflected particles keep a finite weight"
    assert not walls.crosses_wall(states[:, :2], new2[:, :2]).any()


def test_speed_of_light_hard_and_soft():
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=1e-9, p_los=1.0))
    states = np.column_stack([np.linspace(1, 11, 41), np.full(41, 4.5), np.zeros((41, 2))])
    toa = model.toa_s(np.array([[3.0, 4.5]]))[0]
    hard = ConstraintSet(speed_of_light=Penalty("hard"), sol_slack_sigma=1.0)
    soft = ConstraintSet(speed_of_light=Penalty("soft", 2.0), sol_slack_sigma=1.0)
    off = ConstraintSet(speed_of_light=Penalty("off"))
    base = measurement_log_weights(model, off, states, toa)
    d = model.ranges_m(states[:, :2])
    violation = d - C * toa[None, :] - model.toa.sigma_m
    bad = np.any(violation > 0, axis=1)
    assert 0 < bad.sum() < len(states)
    lw_hard = measurement_log_weights(model, hard, states, toa)
    np.testing.assert_array_equal(np.isneginf(lw_hard), bad)
    np.testing.assert_allclose(lw_hard[~bad], base[~bad])
    lw_soft = measurement_log_weights(model, soft, states, toa)
    np.testing.assert_allclose(lw_soft - base, -2.0 * np.sum(np.maximum(violation, 0) ** 2, axis=1), rtol=1e-12)


def test_weight_collapse_recovers_visibly(rng, caplog):
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=1e-9))
    pf = ParticleFilter(model, ParticleFilterConfig(num_particles=2000), rng)
    toa = model.toa_s(np.array([[5.0, 4.0]]))[0]
    pf.step(0.0, toa)
    impossible = np.full(4, 1e-12)  # 0.3 mm flight times: every hypothesis outruns light
    with caplog.at_level(logging.WARNING, logger="raytrack.tracking.particle"):
        with pytest.warns(RuntimeWarning, match="ruled out"):
            res = pf.step(0.1, impossible)
    assert res.recovered and (res.flags & 2)
    assert "re-initialised" in caplog.text
    assert np.all(np.isfinite(res.state)) and np.all(np.isfinite(res.covariance)) and np.isfinite(res.ess)
    res2 = pf.step(0.2, toa)
    assert not res2.recovered and np.linalg.norm(res2.state[:2] - [5.0, 4.0]) < 1.0


def test_initialisation_only_in_free_space(rng):
    walls = SegmentWalls(np.zeros((0, 2, 2)), [[0.0, 0.0], [6.0, 9.0]])  # free space: the open box
    model = MeasurementModel(ANCHORS, 1.0, ToaModel())
    pf = ParticleFilter(model, ParticleFilterConfig(num_particles=3000, bounds_xy=((-5, -5), (15, 15))), rng,
                        wall_map=walls)
    pf.step(0.0, np.full(4, np.nan))
    assert walls.contains(pf.particles[:, :2]).all()
    xy, log_q = sample_free_space(rng, 500, walls, np.array([[-5, -5], [15, 15]]), np.array([3.0, 3.0]), 1.0, 0.3)
    assert walls.contains(xy).all() and np.all(np.isfinite(log_q))


def test_pf_tracks_with_walls_and_never_crosses(rng):
    walls = SegmentWalls([[[6.0, -1.0], [6.0, 6.0]]], [[-1.0, -1.0], [13.0, 10.0]])
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=1e-9))
    T, dt = 60, 0.1
    t = np.arange(T) * dt
    xy = np.column_stack([2.0 + 0.5 * t, 7.5 + 0.2 * np.sin(t)])  # walks above the wall's end
    toa = model.toa_s(xy) + 1e-9 * rng.standard_normal((T, 4))
    toa[rng.random(toa.shape) < 0.05] += 5e-9  # some NLOS excess delays
    pf = ParticleFilter(model, ParticleFilterConfig(num_particles=3000), rng, wall_map=walls)
    res = run_filter(pf, t, toa)
    err = np.linalg.norm(res.positions_m - xy, axis=1)
    assert np.sqrt(np.mean(err[5:] ** 2)) < 0.3, f"RMSE {np.sqrt(np.mean(err[5:] ** 2)):.3f} m"
    assert np.all(np.isfinite(res.states)) and np.all(res.ess >= 1.0)


def test_dominant_mode_picks_heavier_cluster(rng):
    a = rng.normal([0.0, 0.0], 0.2, (600, 2))
    b = rng.normal([5.0, 1.0], 0.2, (400, 2))
    xy = np.vstack([a, b])
    w = np.full(1000, 1e-3)
    centre, share = dominant_mode(xy, w, 1.0)
    np.testing.assert_allclose(centre, [0.0, 0.0], atol=0.05)
    assert share == pytest.approx(0.6, abs=0.01)
    model = MeasurementModel(ANCHORS, 1.0, ToaModel())
    pf = ParticleFilter(model, ParticleFilterConfig(num_particles=1000), rng)
    pf.initialise(np.column_stack([xy, np.zeros((1000, 2))]), 0.0)
    state, cov, split = pf._estimate(pf.weights)
    assert split and np.linalg.norm(state[:2]) < 0.1, f"auto estimate {state[:2]} should sit on the heavy mode"
    assert cov[0, 0] > 5.0, "the reported spread includes the other mode"
