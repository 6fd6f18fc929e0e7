"""TOA/RSS measurement models, the LOS hook and least-squares fixes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import log_ndtr
from scipy.stats import norm

from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.tracking.measurement import MeasurementModel, position_fix
from raytrack.tracking.noise import (
    RssModel,
    ToaModel,
    exp_gaussian_logpdf,
    gaussian_logpdf,
    log_ndtr_fast,
    mixture_logpdf,
)

ANCHORS = np.array([[0.0, 0.0, 2.5], [10.0, 0.0, 2.5], [10.0, 8.0, 2.5], [0.0, 8.0, 2.5]])


def test_log_ndtr_fast_matches_scipy_in_both_tails():
    x = np.linspace(-60.0, 40.0, 20001)
    err = np.abs(log_ndtr_fast(x) - log_ndtr(x))
    assert err.max() < 2e-7, f"max abs error {err.max():.2e} at x = {x[err.argmax()]:.3f}"


def test_exp_gaussian_is_the_convolution_density():
    sigma, mean = 1.0, 2.5
    total = quad(lambda r: np.exp(exp_gaussian_logpdf(np.array([r]), sigma, mean))[0], -15, 80)[0]
    assert total == pytest.approx(1.0, abs=1e-7)
    # numeric convolution of N(0, σ²) with Exp(mean) at a few points
    for r in (-2.0, 0.0, 1.0, 6.0):
        conv = quad(lambda b: norm.pdf(r - b, scale=sigma) * np.exp(-b / mean) / mean, 0, 80)[0]
        got = np.exp(exp_gaussian_logpdf(np.array([r]), sigma, mean))[0]
        assert got == pytest.approx(conv, rel=1e-6), f"r = {r}: {got} vs {conv}"
    # far tails stay finite
    assert np.all(np.isfinite(exp_gaussian_logpdf(np.array([-50.0, 500.0]), sigma, mean)))


def test_mixture_limits():
    r = np.linspace(-5e-9, 5e-9, 11)
    np.testing.assert_allclose(mixture_logpdf(r, 1e-9, 1.0, 3e-9, "exponential"), gaussian_logpdf(r, 1e-9))
    np.testing.assert_allclose(mixture_logpdf(r, 1e-9, 0.0, 3e-9, "exponential"), exp_gaussian_logpdf(r, 1e-9, 3e-9))
    np.testing.assert_allclose(
        mixture_logpdf(r, 1e-9, 0.0, 3e-9, "gaussian"), gaussian_logpdf(r - 3e-9, np.hypot(1e-9, 3e-9))
    )
    # robustness: far NLOS excess delays cost linearly (slope −1/mean), not quadratically (−r/σ²)
    f = mixture_logpdf(np.array([100e-9, 110e-9]), 1e-9, 0.9, 3e-9, "exponential")
    slope = (f[1] - f[0]) / 10e-9
    assert slope == pytest.approx(-1 / 3e-9, rel=1e-6), f"tail slope {slope:.4g} 1/s"


def test_ranges_jacobians_vs_finite_differences():
    model = MeasurementModel(ANCHORS, 1.2, ToaModel(), RssModel(ref_dbm=-40.0, exponent=2.3))
    p = np.array([3.0, 5.0])
    h = 1e-6
    for fn, jac in ((model.toa_s, model.toa_jacobian), (model.rss_dbm, model.rss_jacobian)):
        fd = np.stack([(fn((p + h * e)[None])[0] - fn((p - h * e)[None])[0]) / (2 * h) for e in np.eye(2)], axis=1)
        np.testing.assert_allclose(jac(p), fd, rtol=1e-6, atol=1e-12 * np.abs(fd).max())
    d = model.ranges_m(p[None])[0]
    np.testing.assert_allclose(d[0], np.sqrt(9 + 25 + 1.3**2))


def test_log_likelihood_ignores_missing_and_sums_anchors():
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=1e-9, p_los=1.0))
    xy = np.array([[4.0, 4.0], [6.0, 2.0]])
    toa = model.toa_s(np.array([[5.0, 3.0]]))[0]
    full = model.log_likelihood(xy, toa)
    toa_missing = toa.copy()
    toa_missing[2] = np.nan
    part = model.log_likelihood(xy, toa_missing)
    r = toa[2] - model.toa_s(xy)[:, 2]
    np.testing.assert_allclose(full - part, gaussian_logpdf(r, 1e-9), rtol=1e-10)
    np.testing.assert_array_equal(model.log_likelihood(xy, np.full(4, np.nan)), [0.0, 0.0])


def test_rss_likelihood_used_only_with_rss_model():
    xy = np.array([[4.0, 4.0]])
    toa = np.full(4, np.nan)
    rss = np.array([-50.0, -55.0, np.nan, -60.0])
    with_rss = MeasurementModel(ANCHORS, 1.0, ToaModel(), RssModel(p_los=1.0)).log_likelihood(xy, toa, rss)
    without = MeasurementModel(ANCHORS, 1.0, ToaModel()).log_likelihood(xy, toa, rss)
    assert without[0] == 0.0 and np.isfinite(with_rss[0]) and with_rss[0] < 0


def test_position_fix_noise_free_and_covariance():
    model = MeasurementModel(ANCHORS, 1.2, ToaModel(sigma_s=1e-9))
    truth = np.array([3.3, 5.1])
    fix = position_fix(model.toa_s(truth[None])[0], model)
    assert fix is not None and fix.num_anchors == 4
    np.testing.assert_allclose(fix.xy_m, truth, atol=1e-8)
    J = model.toa_jacobian(truth) * C
    np.testing.assert_allclose(fix.covariance_m2, model.toa.sigma_m**2 * np.linalg.inv(J.T @ J), rtol=1e-8)
    two = model.toa_s(truth[None])[0]
    two[:2] = np.nan
    assert position_fix(two, model) is None, "two anchors cannot fix a 2D position"


def test_a_fix_that_needs_a_toa_far_earlier_than_light_is_no_fix():
    # three nearly collinear anchors (a corridor): one NLOS-biased range sends least squares km away
    anchors = np.array([[0.0, 0.0, 2.5], [10.0, 0.0, 2.5], [20.0, 0.3, 2.5]])
    model = MeasurementModel(anchors, 1.2, ToaModel(sigma_s=1e-9))
    toa = model.toa_s(np.array([[5.0, 1.0]]))[0]
    assert position_fix(toa + np.array([0.0, 3.0, 0.0]) / C, model) is None
    assert position_fix(toa + np.array([0.0, 5.0, 1.0]) / C, model) is None
    # a bias the geometry absorbs (the mirror-side solution) is still a fix, within the ranges
    fix = position_fix(toa + np.array([2.0, 0.0, 0.0]) / C, model)
    assert fix is not None and np.all(model.ranges_m(fix.xy_m[None])[0] < C * toa + 3.0)


def test_models_validate_parameters():
    with pytest.raises(InputError):
        ToaModel(sigma_s=0.0)
    with pytest.raises(InputError):
        ToaModel(p_los=1.5)
    with pytest.raises(InputError):
        RssModel(sigma_db=-1.0)
    with pytest.raises(InputError):
        MeasurementModel(np.zeros((3, 2)))


class _OffsetDensity:
    """A ToaLikelihood N(r; 2 ns · anchor, σ²) — and a LosPrior that must go unused for TOA."""

    def log_pdf(self, xy, residual_s, anchors):
        assert residual_s.shape == (len(xy), len(anchors))
        return gaussian_logpdf(residual_s - 2e-9 * np.asarray(anchors)[None, :], 0.7e-9)

    def los_and_bias(self, xy):
        raise AssertionError("the TOA density replaces the LOS/NLOS mixture")


def test_toa_density_replaces_the_mixture_and_skips_missing():
    density = _OffsetDensity()
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=1e-9), toa_likelihood=density, los_prior=density)
    xy = np.array([[4.0, 4.0], [6.0, 2.0], [1.0, 7.0]])
    toa = model.toa_s(np.array([[5.0, 3.0]]))[0] + 2e-9 * np.arange(4)
    toa[1] = np.nan
    used = np.array([0, 2, 3])
    r = toa[used] - model.toa_s(xy)[:, used]
    expect = gaussian_logpdf(r - 2e-9 * used[None, :], 0.7e-9).sum(axis=1)
    np.testing.assert_allclose(model.log_likelihood(xy, toa), expect, rtol=1e-12)
    # the density's maximum is where the residuals equal its offsets: at the truth
    assert np.argmax(model.log_likelihood(np.array([[5.0, 3.0], [5.2, 3.0], [4.8, 3.1]]), toa)) == 0


def test_mixture_and_ndtr_accept_scalars():
    r = 1.5e-9
    np.testing.assert_allclose(mixture_logpdf(np.float64(r), 1e-9, 0.9, 3e-9, "exponential"),
                               mixture_logpdf(np.array([r]), 1e-9, 0.9, 3e-9, "exponential")[0])
    assert log_ndtr_fast(0.0) == pytest.approx(np.log(0.5), abs=2e-7)
