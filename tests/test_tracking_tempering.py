"""The likelihood's power from the innovations' whiteness: full weight for a model that fits, less for persistent errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from raytrack.errors import InputError
from raytrack.tracking import ParticleFilter, ParticleFilterConfig
from raytrack.tracking.likelihood import OutlierModel
from raytrack.tracking.measurement import MeasurementModel
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.tempering import (
    EvidencePowerModel,
    InnovationMemory,
    evidence_power,
    normalised_innovations,
    remember,
    remember_gain,
)

ANCHORS = np.array([[0.0, 0.0, 2.0], [12.0, 0.0, 2.0], [12.0, 10.0, 2.0], [0.0, 10.0, 2.0], [6.0, -1.0, 2.5]])
SIGMA_S = 0.5e-9


def _ar1(rng: np.random.Generator, rho: float, steps: int, width: int) -> np.ndarray:
    """``(steps, width)`` unit-variance AR(1) series."""
    out = np.empty((steps, width))
    out[0] = rng.standard_normal(width)
    for k in range(1, steps):
        out[k] = rho * out[k - 1] + np.sqrt(1 - rho**2) * rng.standard_normal(width)
    return out


@pytest.mark.parametrize("rho", [0.0, 0.5])
def test_the_correlation_and_the_power_follow_an_ar1_stream(rho):
    model = EvidencePowerModel(forgetting=0.01)
    memory = InnovationMemory.start(4)
    u = _ar1(np.random.default_rng(0), rho, 3000, 4)
    u[::7, 1] = np.nan  # a link missing now and then breaks its pairs, not the estimate
    for row in u:
        memory = remember(model, memory, row)
    assert memory.correlation() == pytest.approx(rho, abs=0.07)
    want = (1 - rho) / (1 + rho)  # a long memory (gain 0): the AR(1) mean's variance inflation
    assert evidence_power(model, memory) == pytest.approx(want, abs=0.08)
    # a filter that forgets each epoch (gain 1) accumulates nothing: no discount
    forgetful = memory
    for _ in range(2000):
        forgetful = remember_gain(model, forgetful, 1.0, 0.0)
    assert forgetful.gain == pytest.approx(1.0, abs=1e-6)
    assert evidence_power(model, forgetful) == pytest.approx(1.0, abs=1e-6)


def test_innovations_are_normalised_by_the_prior_spread_and_the_noise():
    pred = np.array([[1.0, 2.0], [3.0, 2.0]]) * 1e-9  # anchor 0: spread 1 ns; anchor 1: none
    u = normalised_innovations(pred, np.array([4.0e-9, np.nan]), 1e-9, clip=10.0)
    assert u[0] == pytest.approx(2.0 / np.sqrt(2.0))
    assert np.isnan(u[1])
    assert normalised_innovations(pred, np.array([100e-9, 2e-9]), 1e-9, clip=4.0)[0] == 4.0  # clipped


def _track(bias_rho: float, evidence: EvidencePowerModel | None, seed: int, steps: int = 220):
    """A circular walk whose links carry an AR(1) bias of 1 ns (correlation ``bias_rho`` per epoch)
    on top of white noise of ``SIGMA_S``, filtered assuming white noise of σ = ``SIGMA_S`` + 1 ns
    in quadrature: the model's spread per epoch is right, its independence over epochs is not."""
    sigma = np.hypot(SIGMA_S, 1e-9)
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=sigma, p_los=1.0), outlier=OutlierModel(),
                             evidence=evidence)
    pf = ParticleFilter(model, ParticleFilterConfig(num_particles=1500, accel_psd_m2_s3=0.5, limits=None),
                        np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    bias = 1e-9 * _ar1(rng, bias_rho, steps, len(ANCHORS))
    nees, powers = [], []
    for k in range(steps):
        phase = 0.03 * k
        x = np.array([6.0 + 3.0 * np.cos(phase), 5.0 + 3.0 * np.sin(phase)])
        toa = model.toa_s(x[None])[0] + bias[k] + SIGMA_S * rng.standard_normal(len(ANCHORS))
        res = pf.step(0.1 * (k + 1), toa)
        e = res.state[:2] - x
        nees.append(float(e @ np.linalg.solve(res.covariance[:2, :2], e)))
        if evidence is not None:
            powers.append(evidence_power(evidence, pf.adaptive_state.innovations))
    return np.mean(np.array(nees[40:]) <= chi2.ppf(0.95, 2)), np.array(powers)


def test_persistent_link_errors_are_discounted_and_the_ellipse_stays_honest():
    """Errors that persist for tens of epochs: counting each epoch in full makes the ellipse too
    small; the power from the innovations' correlation brings the coverage back up (four walks)."""
    full, tempered, powers = [], [], []
    for seed in (1, 2, 3, 4):
        full.append(_track(0.98, None, seed)[0])
        cov, p = _track(0.98, EvidencePowerModel(), seed)
        tempered.append(cov)
        powers.append(np.median(p[60:]))
    assert np.mean(full) < 0.88, f"coverage {np.mean(full):.2f} without the power: the stream should defeat it"
    assert np.mean(tempered) > np.mean(full) + 0.08, f"coverage {np.mean(tempered):.2f} with the power, " \
        f"{np.mean(full):.2f} without"
    assert max(powers) < 0.7


def test_a_model_that_fits_keeps_its_full_weight():
    """White link errors, as the model assumes: the innovations are white and the power stays near 1."""
    _, powers = _track(0.0, EvidencePowerModel(), seed=6)
    assert np.median(powers[60:]) > 0.85


def test_bad_settings_are_refused():
    for kwargs in ({"forgetting": 0.0}, {"min_power": 0.0}, {"min_power": 1.5}, {"clip": 0.0}, {"subsample": 0}):
        with pytest.raises(InputError):
            EvidencePowerModel(**kwargs)
