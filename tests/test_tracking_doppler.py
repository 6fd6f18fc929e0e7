"""Doppler measurement model: eq. (1) against the channel's per-path shift and finite differences of the range,
and a velocity the TOA cannot see, recovered by weighting particles with it."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.channel.doppler import doppler_hz
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.io import load_building
from raytrack.tracing import TraceConfig, Tracer
from raytrack.tracking.doppler import DopplerModel, doppler_log_likelihood, predicted_doppler_hz

F_HZ = 6.5e9
ANCHORS = np.array([[1.0, 1.0, 2.5], [9.0, 1.0, 2.5], [9.0, 7.0, 2.5], [1.0, 7.0, 2.5]])
HEIGHT_M = 1.2
TRUTH = np.array([4.0, 3.0, 0.9, -0.6])


@pytest.fixture
def rng():
    return np.random.default_rng(2026)


def test_prediction_is_the_direct_paths_shift_from_the_tracer():
    """The shoebox's traced LOS paths, anchor as transmitter: the channel's shift equals eq. (1)."""
    building = load_building("shoebox")
    tracer = Tracer(building, TraceConfig(max_order=1))
    states = np.array([TRUTH, [7.5, 5.0, -1.3, 0.2], [2.0, 6.0, 0.0, 1.1]])
    pos = np.column_stack([states[:, :2], np.full(3, HEIGHT_M)])
    vel = np.column_stack([states[:, 2:], np.zeros(3)])
    predicted = predicted_doppler_hz(states, ANCHORS, HEIGHT_M, F_HZ)
    for m, anchor in enumerate(ANCHORS):
        paths = tracer.trace(anchor, pos, frequency_hz=F_HZ)
        shift = doppler_hz(paths, np.zeros(3), vel)
        np.testing.assert_allclose(shift[paths.los], predicted[paths.rx_index[paths.los], m], rtol=1e-12)


def test_prediction_is_minus_the_range_rate_over_lambda():
    states = np.array([TRUTH, [6.0, 2.0, -0.4, 1.5]])
    dt = 1e-5
    moved = states[:, :2] + states[:, 2:] * dt
    back = states[:, :2] - states[:, 2:] * dt

    def ranges(xy):
        return np.linalg.norm(np.column_stack([xy, np.full(len(xy), HEIGHT_M)])[:, None, :] - ANCHORS[None], axis=2)

    rate = (ranges(moved) - ranges(back)) / (2 * dt)
    np.testing.assert_allclose(predicted_doppler_hz(states, ANCHORS, HEIGHT_M, F_HZ),
                               -rate * F_HZ / SPEED_OF_LIGHT_M_S, rtol=1e-7)


def _measured(rng, sigma_hz: float) -> np.ndarray:
    return predicted_doppler_hz(TRUTH[None], ANCHORS, HEIGHT_M, F_HZ)[0] + rng.normal(0, sigma_hz, len(ANCHORS))


def _velocity_particles(rng, n: int) -> np.ndarray:
    """The right position, velocities uniform over a 2 m/s disc: what TOA alone leaves open."""
    speed, heading = 2.0 * np.sqrt(rng.random(n)), rng.uniform(-np.pi, np.pi, n)
    return np.column_stack([np.broadcast_to(TRUTH[:2], (n, 2)), speed * np.cos(heading), speed * np.sin(heading)])


def _posterior(log_w: np.ndarray, particles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    mean = w @ particles[:, 2:]
    spread = np.sqrt(w @ np.sum((particles[:, 2:] - mean) ** 2, axis=1))
    return mean, spread


def test_doppler_weighting_resolves_the_velocity(rng):
    model = DopplerModel(frequency_hz=F_HZ, sigma_hz=2.0)  # 2 Hz ≈ 0.09 m/s of radial speed at 6.5 GHz
    particles = _velocity_particles(rng, 20_000)
    prior_mean, prior_spread = _posterior(np.zeros(len(particles)), particles)
    assert np.linalg.norm(prior_mean - TRUTH[2:]) > 0.9 and prior_spread > 1.0
    ll = doppler_log_likelihood(particles, _measured(rng, model.sigma_hz), ANCHORS, HEIGHT_M, model)
    assert ll.shape == (len(particles),)
    mean, spread = _posterior(ll, particles)
    error = np.linalg.norm(mean - TRUTH[2:])
    # 2 Hz per anchor is 0.09 m/s along its direction: the posterior is a tenth of the prior, around the truth
    assert spread < 0.15 and error < 3 * spread, f"velocity error {error:.3f} m/s, spread {spread:.3f} m/s"


def test_one_anchor_fixes_only_the_radial_component(rng):
    model = DopplerModel(frequency_hz=F_HZ, sigma_hz=2.0)
    particles = _velocity_particles(rng, 20_000)
    z = np.full(len(ANCHORS), np.nan)
    z[0] = _measured(rng, model.sigma_hz)[0]
    w = np.exp(doppler_log_likelihood(particles, z, ANCHORS, HEIGHT_M, model))
    w /= w.sum()
    toward = ANCHORS[0, :2] - TRUTH[:2]
    toward /= np.linalg.norm(toward)
    across = np.array([-toward[1], toward[0]])
    radial_sd = np.sqrt(w @ (particles[:, 2:] @ toward - TRUTH[2:] @ toward) ** 2)
    across_sd = np.sqrt(w @ (particles[:, 2:] @ across - w @ (particles[:, 2:] @ across)) ** 2)
    assert radial_sd < 0.15 and across_sd > 0.7, f"radial sd {radial_sd:.3f}, across sd {across_sd:.3f} m/s"


def test_the_robust_form_survives_an_outlier(rng):
    """An anchor measuring a reflection's shift: the robust posterior is the one of the other three anchors."""
    z = _measured(rng, 2.0)
    z[1] += 60.0
    particles = _velocity_particles(rng, 20_000)
    gaussian = DopplerModel(frequency_hz=F_HZ, sigma_hz=2.0)
    robust = DopplerModel(frequency_hz=F_HZ, sigma_hz=2.0, outlier_probability=0.05, outlier_range_hz=150.0)
    without = z.copy()
    without[1] = np.nan
    mean_3, spread_3 = _posterior(doppler_log_likelihood(particles, without, ANCHORS, HEIGHT_M, gaussian), particles)
    mean_g, _ = _posterior(doppler_log_likelihood(particles, z, ANCHORS, HEIGHT_M, gaussian), particles)
    mean_r, _ = _posterior(doppler_log_likelihood(particles, z, ANCHORS, HEIGHT_M, robust), particles)
    off_r, off_g = np.linalg.norm(mean_r - mean_3), np.linalg.norm(mean_g - mean_3)
    assert off_r < spread_3 < off_g / 3, (
        f"robust mean {off_r:.3f} m/s from the three good anchors' (spread {spread_3:.3f}), Gaussian {off_g:.3f}")


def test_densities_are_normalised_over_the_measurement():
    """Each anchor's density integrates to 1 over z (Gaussian and robust)."""
    state = TRUTH[None]
    grid = np.linspace(-400.0, 400.0, 160_001)
    for model in (DopplerModel(F_HZ, 3.0), DopplerModel(F_HZ, 3.0, 0.1, 150.0)):
        z = np.full((len(grid), len(ANCHORS)), np.nan)
        z[:, 2] = grid
        p = np.exp([doppler_log_likelihood(state, zi, ANCHORS, HEIGHT_M, model)[0] for zi in z[::100]])
        area = np.trapezoid(p, grid[::100])
        assert area == pytest.approx(1.0, abs=2e-3), f"{model}: integral {area:.5f}"


def test_no_measurement_adds_nothing_and_bad_input_is_refused():
    model = DopplerModel(F_HZ, 2.0)
    particles = np.array([TRUTH, [5.0, 5.0, 0.0, 0.0]])
    np.testing.assert_array_equal(doppler_log_likelihood(particles, np.full(4, np.nan), ANCHORS, HEIGHT_M, model),
                                  np.zeros(2))
    with pytest.raises(InputError, match=r"states must be \(n, 4\)"):
        predicted_doppler_hz(np.zeros((3, 3)), ANCHORS, HEIGHT_M, F_HZ)
    with pytest.raises(InputError, match=r"doppler_hz must be \(4,\)"):
        doppler_log_likelihood(particles, np.zeros(3), ANCHORS, HEIGHT_M, model)
    with pytest.raises(InputError, match="finite or NaN"):
        doppler_log_likelihood(particles, np.array([np.inf, 0, 0, 0]), ANCHORS, HEIGHT_M, model)
    with pytest.raises(InputError, match="anchors_m"):
        predicted_doppler_hz(particles, ANCHORS[:, :2], HEIGHT_M, F_HZ)
    with pytest.raises(InputError, match="sigma_hz"):
        DopplerModel(F_HZ, 0.0)
    with pytest.raises(InputError, match="outlier_probability"):
        DopplerModel(F_HZ, 1.0, outlier_probability=1.0)
