"""The timing noise's scale, chosen online: it follows the receiver, keeps the spread honest, stays proper."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from raytrack.errors import InputError
from raytrack.tracking import ParticleFilter, ParticleFilterConfig
from raytrack.tracking.adaptation import adapt_noise_level
from raytrack.tracking.likelihood import MixtureLikelihood, NoiseScaleModel, OutlierModel
from raytrack.tracking.measurement import MeasurementModel
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.tracedmap import SCALED_TABLES, tabulate_traced_map

ANCHORS = np.array([[0.0, 0.0, 2.0], [12.0, 0.0, 2.0], [12.0, 10.0, 2.0], [0.0, 10.0, 2.0], [6.0, -1.0, 2.5]])
NOMINAL_S = 0.5e-9


def _track(true_sigma_s: float, noise: NoiseScaleModel | None, steps: int, seed: int):
    """A walk measured with ``true_sigma_s`` of Gaussian timing noise, filtered assuming ``NOMINAL_S``."""
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=NOMINAL_S, p_los=1.0), outlier=OutlierModel(), noise=noise)
    pf = ParticleFilter(model, ParticleFilterConfig(num_particles=1500, accel_psd_m2_s3=0.5, limits=None),
                        np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    levels, nees = [], []
    for k in range(steps):
        phase = 0.3 * 0.1 * k  # a 3 m circle at 0.9 m/s inside the anchors
        x = np.array([6.0 + 3.0 * np.cos(phase), 5.0 + 3.0 * np.sin(phase)])
        toa = model.toa_s(x[None])[0] + true_sigma_s * rng.standard_normal(len(ANCHORS))
        res = pf.step(0.1 * (k + 1), toa)
        levels.append(pf.adaptive_state.noise_level)
        e = res.state[:2] - x
        nees.append(float(e @ np.linalg.solve(res.covariance[:2, :2], e)))
    return np.array(levels), np.array(nees)


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_the_noise_level_follows_the_receivers_timing_noise(factor):
    noise = NoiseScaleModel()
    levels, _ = _track(factor * NOMINAL_S, noise, 300, seed=3)
    expected = np.log(factor) / np.log(noise.ratio)  # ±4 levels
    got = levels[150:].mean()
    assert abs(got - expected) <= 1.0, f"noise level {got:.2f} for a receiver {factor} × nominal (expected {expected})"


def test_a_sharp_line_of_sight_receiver_narrows_past_a_quarter_of_sigma_within_150_epochs():
    """A receiver 7× quieter than assumed (as a line-of-sight first path at high SNR is): the level
    goes below −8 (0.25 σ), where the floor used to stop it, and gets there in 150 epochs, where
    one level per 20 epochs allows 7 levels."""
    levels, _ = _track(NOMINAL_S / 7, NoiseScaleModel(), 150, seed=4)
    assert levels.min() <= -9, f"lowest noise level {levels.min()} for a receiver 1/7 × nominal"


def test_a_noisier_receiver_keeps_the_95_percent_ellipse_honest():
    """σ twice the assumed: without the adaptation the ellipse is far too small; with it, calibrated.

    This needs the speed-of-light slack to scale with the noise level too: at the nominal
    slack the early side of the noisier density is cut off and the spread is too narrow.
    """
    bound = chi2.ppf(0.95, 2)
    _, fixed = _track(2 * NOMINAL_S, None, 300, seed=5)
    _, adapted = _track(2 * NOMINAL_S, NoiseScaleModel(), 300, seed=5)
    cov_fixed, cov_adapted = np.mean(fixed[120:] <= bound), np.mean(adapted[120:] <= bound)
    assert cov_fixed < 0.85, f"coverage with the nominal σ {cov_fixed:.2f}: the test scenario lost its point"
    assert 0.88 <= cov_adapted <= 0.995, f"95 % coverage with the adapted noise level {cov_adapted:.2f}"


def test_scaled_densities_are_proper_and_cached(rng):
    r = np.linspace(-60e-9, 260e-9, 160_001)
    bias = rng.exponential(2e-9, (2, 6, 5))
    bias[:, 5, :] = np.nan
    traced = tabulate_traced_map(np.zeros(2), 1.0, bias, np.zeros((2, 3, 2), bool), np.full((2, 3, 2), 5), 0.5e-9, 0.03)
    mixture = MixtureLikelihood(ToaModel(sigma_s=0.5e-9))
    xy = np.array([[0.5, 0.5], [2.5, 1.5]])
    for density in (traced, mixture):
        assert density.at_noise_scale(1.0) is density
        for scale in (0.5, 2.0):
            scaled = density.at_noise_scale(scale)
            for i in range(len(xy)):
                got = np.trapezoid(np.exp(scaled.log_pdf(np.repeat(xy[i:i + 1], len(r), 0), r[:, None], np.array([1]))[:, 0]), r)
                assert abs(got - 1.0) < 1e-3, f"{type(density).__name__} at scale {scale}: ∫ p dr = {got:.6f}"
    assert traced.at_noise_scale(2.0).fallback.sigma_s == pytest.approx(1e-9)
    assert traced.at_noise_scale(2.0) is traced.at_noise_scale(2.0)  # re-tabulated once
    for k in range(SCALED_TABLES + 3):
        traced.at_noise_scale(1.1 + 0.1 * k)
    assert len(traced._scaled) == SCALED_TABLES


def test_the_level_moves_one_step_after_the_dwell_and_never_past_its_bounds():
    noise = NoiseScaleModel(min_level=-1, max_level=1, dwell=3, forgetting=0.5)
    model = MeasurementModel(ANCHORS, 1.0, noise=noise)
    state = model.initial_state()
    up = np.array([-5.0, -4.0, -3.0])  # the level above explains every epoch best
    for k in range(2):
        state = adapt_noise_level(model, state, up)
        assert state.noise_level == 0, "moved before the dwell"
    state = adapt_noise_level(model, state, up)
    assert state.noise_level == 1 and state.noise_dwell == 0
    for _ in range(10):  # beyond max_level the score is −inf: it stays
        state = adapt_noise_level(model, state, np.array([-5.0, -4.0, -np.inf]))
    assert state.noise_level == 1
    assert adapt_noise_level(model, state, np.array([-1.0, np.nan, -1.0])) is state  # no evidence: no change


def test_moves_in_a_row_the_same_way_shorten_the_dwell_and_a_reversal_waits_the_whole_of_it():
    noise = NoiseScaleModel(dwell=8, min_dwell=2, forgetting=0.5)
    model = MeasurementModel(ANCHORS, 1.0, noise=noise)
    state = model.initial_state()
    down = np.array([-3.0, -4.0, -5.0])  # the level below explains every epoch best
    moved_at = []
    for k in range(1, 19):
        before = state.noise_level
        state = adapt_noise_level(model, state, down)
        if state.noise_level != before:
            moved_at.append(k)
    assert moved_at == [8, 12, 14, 16, 18], f"moves at epochs {moved_at}"
    assert state.noise_run == -5
    up = down[::-1].copy()
    for k in range(1, 9):  # the other way: the whole dwell again
        state = adapt_noise_level(model, state, up)
        assert state.noise_level == (-5 if k < 8 else -4), f"epoch {k} of the reversal: level {state.noise_level}"
    assert state.noise_run == 1


def test_a_neighbour_must_lead_by_the_margin_to_take_over():
    """Scores a hair apart (the noise of telling ghost hypotheses apart) leave the level where it is."""
    noise = NoiseScaleModel(dwell=1, forgetting=1.0, margin=0.05)
    model = MeasurementModel(ANCHORS, 1.0, noise=noise)
    state = model.initial_state()
    assert adapt_noise_level(model, state, np.array([-3.96, -4.0, -4.2])).noise_level == 0  # leads by 0.04
    assert adapt_noise_level(model, state, np.array([-3.94, -4.0, -4.2])).noise_level == -1  # by 0.06
    plain = MeasurementModel(ANCHORS, 1.0, noise=NoiseScaleModel(dwell=1, forgetting=1.0, margin=0.0))
    assert adapt_noise_level(plain, plain.initial_state(), np.array([-3.99, -4.0, -4.2])).noise_level == -1


def test_bad_noise_settings_are_refused():
    for kwargs in ({"ratio": 1.0}, {"min_level": 1}, {"max_level": -1}, {"forgetting": 0.0}, {"dwell": 0},
                   {"subsample": 0}, {"margin": -0.1}, {"margin": float("nan")}, {"min_dwell": 0}):
        with pytest.raises(InputError):
            NoiseScaleModel(**kwargs)

    class Fixed:
        def log_pdf(self, xy, residual_s, anchors):
            return np.zeros(np.shape(residual_s))

    with pytest.raises(InputError, match="at_noise_scale"):
        MeasurementModel(ANCHORS, 1.0, toa_likelihood=Fixed(), noise=NoiseScaleModel())
