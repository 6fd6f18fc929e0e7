"""The learned likelihood: a normalised density over range bias that recovers a known model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import trapezoid

pytest.importorskip("sklearn")

from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.learning.features import CIR_FEATURES, SampleSet
from raytrack.learning.likelihood import EpochLikelihood, fit_likelihood
from raytrack.tracking.measurement import MeasurementModel, ToaModel

OFFSET_S, SIGMA_S = 0.1e-9, 0.6e-9
EXCESS_S = {True: 2e-9, False: 6e-9}  # NLOS mean excess for rise time > 0 / <= 0


def synthetic_links(rng: np.random.Generator, n: int = 1500, m: int = 4) -> SampleSet:
    """Links whose bias follows eq. (1) exactly: LOS N(μ₀, σ²); NLOS μ₀ + N(0, σ²) + Exp(mean by feature)."""
    los = rng.random((n, m)) < 0.5
    cir = rng.normal(0.0, 1.0, (n, m, len(CIR_FEATURES)))
    cir[..., 0] += np.where(los, 3.0, -3.0)  # first-path power separates the classes
    rise = cir[..., 2]
    excess = rng.exponential(np.where(rise > 0, EXCESS_S[True], EXCESS_S[False]))
    bias = OFFSET_S + rng.normal(0.0, SIGMA_S, (n, m)) + np.where(los, 0.0, excess)
    dist = rng.uniform(2.0, 20.0, (n, m))
    return SampleSet("synthetic", np.arange(n, dtype=float), rng.uniform(0, 10, (n, 2)), np.zeros((m, 3)),
                     dist / C + bias, rng.normal(-80, 5, (n, m)), cir, los, dist)


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(7)
    return fit_likelihood(synthetic_links(rng), sigma_floor_s=0.1e-9), rng


def test_density_integrates_to_one(fitted):
    lik, rng = fitted
    test = synthetic_links(rng, n=20)
    feats = test.link_features().reshape(-1, 9)[:12]
    b = np.linspace(-20 * lik.sigma_s, 200e-9, 40001)
    total = trapezoid(np.exp(lik.log_density(b, feats)), b, axis=1)
    np.testing.assert_allclose(total, 1.0, atol=2e-3, err_msg=f"∫ p(b|f) db = {total}")
    los, nlos = lik.class_log_densities(b, feats)
    np.testing.assert_allclose(trapezoid(np.exp(los), b, axis=1), 1.0, atol=2e-3)
    np.testing.assert_allclose(trapezoid(np.exp(nlos), b, axis=1), 1.0, atol=2e-3)


def test_recovers_the_generating_model(fitted):
    lik, rng = fitted
    assert abs(lik.offset_s - OFFSET_S) < 0.1e-9, f"μ₀ {lik.offset_s:.3g} s vs {OFFSET_S}"
    assert abs(lik.sigma_s / SIGMA_S - 1) < 0.1, f"σ {lik.sigma_s:.3g} s vs {SIGMA_S}"
    test = synthetic_links(rng, n=400)
    feats, los = test.link_features().reshape(-1, 9), test.los.reshape(-1)
    acc = np.mean((lik.p_los(feats) > 0.5) == los)
    assert acc > 0.97, f"LOS classification accuracy {acc:.3f} (classes are 6σ apart in one feature)"
    rise = feats[:, 4]
    for positive, mean in EXCESS_S.items():
        sel = ~los & ((rise > 0) == positive)
        got = float(np.mean(lik.excess_mean(feats[sel])))
        assert abs(got / mean - 1) < 0.25, f"NLOS excess mean {got:.3g} s vs {mean:.3g} s (rise > 0: {positive})"


def test_epoch_likelihood_in_the_measurement_model(fitted):
    lik, rng = fitted
    test = synthetic_links(rng, n=1)
    epoch = lik.epoch_likelihood(test.link_features()[0])
    xy = rng.uniform(0, 10, (7, 2))
    bias, p = epoch.los_and_bias(xy)
    assert bias.shape == p.shape == (7, 4)
    np.testing.assert_allclose(p, np.broadcast_to(lik.p_los(test.link_features()[0]), (7, 4)))
    # given per epoch, the log-likelihood of a hypothesis is eq. (1) at its residual; the
    # model's own (default) density is not used and the model is not changed
    anchors = np.array([[0, 0, 2.0], [10, 0, 2.0], [10, 10, 2.0], [0, 10, 2.0]])
    model = MeasurementModel(anchors, 1.0, ToaModel(sigma_s=lik.sigma_s))
    toa = model.toa_s(np.array([[4.0, 5.0]]))[0] + np.array([0.0, 1e-9, 3e-9, 0.2e-9])
    ll = model.log_likelihood(xy, toa, likelihood=epoch)
    resid = toa[None, :] - model.toa_s(xy)
    want = sum(lik.log_density(resid[:, m], test.link_features()[0][m : m + 1])[0] for m in range(4))
    np.testing.assert_allclose(ll, want, rtol=1e-6, atol=1e-6)
    assert model.toa_likelihood is None
    assert not np.allclose(model.log_likelihood(xy, toa), ll)


def test_map_prior_fusion_is_bayes_in_odds():
    class Prior:
        def los_and_bias(self, xy):
            n = len(xy)
            return np.zeros((n, 2)), np.tile([0.9, 0.2], (n, 1))

    xy = np.zeros((3, 2))
    # an uninformative classifier (its output equals the training rate) leaves the map prior unchanged
    flat = EpochLikelihood(np.array([0.3, 0.3]), np.full(2, 1e-9), 0.0, 1e-9, Prior(), prior_los_rate=0.3)
    np.testing.assert_allclose(flat.los_and_bias(xy)[1], np.tile([0.9, 0.2], (3, 1)), rtol=1e-9)
    # odds multiply: 0.9/0.1 × (0.8/0.2) / 1 = 36 → p = 36/37
    sure = EpochLikelihood(np.array([0.8, 0.8]), np.full(2, 1e-9), 0.0, 1e-9, Prior(), prior_los_rate=0.5)
    p = sure.los_and_bias(xy)[1]
    np.testing.assert_allclose(p[0], [36 / 37, (0.25 * 4) / (1 + 0.25 * 4)], rtol=1e-9)
