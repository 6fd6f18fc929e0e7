"""The likelihood seam: proper densities, adaptive outlier weights, missed detections as evidence."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.errors import InputError
from raytrack.tracking import ParticleFilter, ParticleFilterConfig
from raytrack.tracking.adaptation import adapt_state
from raytrack.tracking.likelihood import MissedDetectionModel, MixtureLikelihood, OutlierModel
from raytrack.tracking.measurement import MeasurementModel, epoch_log_likelihood
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.tracedmap import tabulate_traced_map

ANCHORS = np.array([[0.0, 0.0, 2.0], [10.0, 0.0, 2.0], [10.0, 10.0, 2.0], [0.0, 10.0, 2.0]])
R_GRID = np.linspace(-60e-9, 260e-9, 160_001)  # residuals, 2 ps steps


def _integral(log_pdf_of_r) -> float:
    return float(np.trapezoid(np.exp(log_pdf_of_r(R_GRID)), R_GRID))


class _Prior:
    def los_and_bias(self, xy):
        n = len(xy)
        return np.tile([1e-9, 4e-9, 0.5e-9, 2e-9], (n, 1)), np.tile([0.9, 0.1, 0.5, 0.99], (n, 1))


def _traced_map(rng):
    bias = rng.exponential(2e-9, (2, 6, 5))  # 2 anchors, a 3 × 2 raster, 5 samples per cell
    bias[:, 5, :] = np.nan  # one cell without detections: the fallback alone
    bias[0, 4, 2:] = np.nan
    return tabulate_traced_map(np.zeros(2), 1.0, bias, np.zeros((2, 3, 2), bool), np.full((2, 3, 2), 5), 0.5e-9, 0.03)


@pytest.mark.parametrize("case", ["mixture", "mixture+prior", "gaussian shape", "traced", "robust"])
def test_each_likelihood_is_a_proper_density_over_toa(case, rng):
    xy = np.array([[0.5, 0.5], [2.5, 1.5], [2.5, 0.5], [-3.0, 4.0]])  # known, unknown, partly known, off the raster
    anchors = np.arange(4) if case != "traced" else np.array([0, 1])
    if case == "mixture":
        density = MixtureLikelihood(ToaModel(sigma_s=0.5e-9))
    elif case == "mixture+prior":
        density = MixtureLikelihood(ToaModel(sigma_s=0.7e-9), _Prior(), offset_s=0.2e-9)
    elif case == "gaussian shape":
        density = MixtureLikelihood(ToaModel(sigma_s=0.7e-9, nlos_shape="gaussian"), _Prior())
    elif case == "traced":
        density = _traced_map(rng)
    for i in range(len(xy)):
        for k in range(len(anchors)):
            def f(r, i=i, k=k):
                if case == "robust":  # (1 − ε) p + ε U over the default mixture
                    base = MixtureLikelihood(ToaModel(sigma_s=0.5e-9)).log_pdf(None, r[:, None], anchors[k : k + 1])
                    return OutlierModel().mix(base, r[:, None], np.array([0.2]))[0][:, 0]
                return density.log_pdf(np.repeat(xy[i : i + 1], len(r), 0), r[:, None], anchors[k : k + 1])[:, 0]

            got = _integral(f)
            assert abs(got - 1.0) < 1e-3, f"{case}: ∫ p(r | x={xy[i]}) dr = {got:.6f} for anchor {anchors[k]}"


def test_outlier_weight_converges_to_the_stream_rate(rng):
    """LOS TOAs of which 20 % are replaced by uniform junk: the online EM weight settles near 0.2."""
    rate, steps = 0.2, 600
    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=0.5e-9, p_los=1.0),
                             outlier=OutlierModel(initial_weight=0.05, forgetting=0.02))
    pf = ParticleFilter(model, ParticleFilterConfig(num_particles=2000), np.random.default_rng(4))
    xy = np.array([5.0, 5.0])
    tail = []
    for k in range(steps):
        xy = xy + np.array([0.05 * np.cos(0.02 * k), 0.05 * np.sin(0.02 * k)])
        toa = model.toa_s(xy[None])[0] + 0.5e-9 * rng.standard_normal(4)
        junk = rng.random(4) < rate
        toa[junk] = model.toa_s(xy[None])[0][junk] + rng.uniform(0.0, 100e-9, junk.sum())
        pf.step(0.1 * (k + 1), toa)
        if k >= steps // 2:
            tail.append(pf.adaptive_state.outlier_weight.copy())
    got = np.mean(tail, axis=0)
    assert np.all(np.abs(got - rate) < 0.07), f"adapted outlier weights {np.round(got, 3)} for a true rate {rate}"
    assert abs(got.mean() - rate) < 0.04, f"mean adapted outlier weight {got.mean():.3f} for a true rate {rate}"
    # and without outliers it falls towards its floor
    clean = ParticleFilter(model, ParticleFilterConfig(num_particles=2000), np.random.default_rng(5))
    for k in range(200):
        clean.step(0.1 * (k + 1), model.toa_s(xy[None])[0] + 0.5e-9 * rng.standard_normal(4))
    assert np.all(clean.adaptive_state.outlier_weight < 0.03), clean.adaptive_state.outlier_weight


class _Detection:
    """Anchor 0 is certainly detected west of x = 5 and rarely east of it; others always."""

    def detection_probability(self, xy):
        p = np.full((len(xy), 4), 0.98)
        p[:, 0] = np.where(xy[:, 0] < 5.0, 0.98, 0.1)
        return p


def test_a_missing_toa_is_evidence_where_the_map_predicts_a_detection():
    # two hypotheses mirror-symmetric about x = 5: anchors 1–3's TOAs cannot tell them apart
    anchors = np.array([[5.0, 0.0, 1.0], [5.0, 10.0, 1.0], [0.0, 5.0, 1.0], [10.0, 5.0, 1.0]])
    west, east = np.array([[3.0, 5.0]]), np.array([[7.0, 5.0]])
    base = MeasurementModel(anchors, 1.0, ToaModel(sigma_s=0.5e-9))
    toa = 0.5 * (base.toa_s(west)[0] + base.toa_s(east)[0])
    toa[0] = np.nan  # anchor 0 reported nothing
    aware = MeasurementModel(anchors, 1.0, ToaModel(sigma_s=0.5e-9), detection=_Detection(),
                             missed=MissedDetectionModel())
    xy = np.vstack([west, east])
    blind = base.log_likelihood(xy, toa)
    seen = aware.log_likelihood(xy, toa)
    np.testing.assert_allclose(blind[0], blind[1], rtol=1e-9)
    assert seen[1] - seen[0] > 1.5, f"a miss where the map predicts a detection: log-lik east − west {seen[1] - seen[0]:.2f}"
    # with the TOA present the detection term favours the hypothesis that predicts it
    toa_all = base.toa_s(west)[0]
    toa_all[[1, 2, 3]] = toa[[1, 2, 3]]
    assert np.diff(aware.log_likelihood(xy, toa_all) - base.log_likelihood(xy, toa_all))[0] < -1.5
    with pytest.raises(InputError):
        MeasurementModel(anchors, 1.0, detection=_Detection())


def test_dropout_rate_adapts_to_random_losses():
    model = MeasurementModel(ANCHORS, 1.0, detection=_Detection(), missed=MissedDetectionModel(forgetting=0.05))
    state = model.initial_state()
    w = np.full(50, 1 / 50)
    xy = np.column_stack([np.full(50, 2.0), np.linspace(1, 9, 50)])  # all west: detection predicted
    rng = np.random.default_rng(2)
    for _ in range(300):
        toa = model.toa_s(xy[:1])[0]
        toa[rng.random(4) < 0.4] = np.nan  # 40 % of the reports lost
        terms = epoch_log_likelihood(model, xy, toa, state=state)
        state = adapt_state(model, state, terms, w)
    assert np.all(np.abs(state.dropout - 0.4) < 0.12), f"dropout estimates {np.round(state.dropout, 2)} for 0.4"


def test_speed_of_light_binds_the_inlier_part_only_with_an_outlier_model():
    from raytrack.tracking import ConstraintSet
    from raytrack.tracking.particle_weights import measurement_log_weights

    model = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=0.5e-9))
    robust = MeasurementModel(ANCHORS, 1.0, ToaModel(sigma_s=0.5e-9), outlier=OutlierModel())
    states = np.array([[5.0, 5.0, 0.0, 0.0], [9.0, 9.0, 0.0, 0.0]])
    toa = model.toa_s(np.array([[5.0, 5.0]]))[0]
    toa[2] -= 2.5e-9  # anchor 2 reports 0.75 m sooner than light (and the 4σ slack) allow at (5, 5)
    cs = ConstraintSet()
    plain = measurement_log_weights(model, cs, states, toa)
    assert np.all(plain == -np.inf), plain  # without an outlier model: impossible everywhere it binds
    lw = measurement_log_weights(robust, cs, states, toa)
    assert np.isfinite(lw[0]), lw
    eps = OutlierModel().initial_weight
    others = epoch_log_likelihood(robust, states[:1, :2], np.where(np.arange(4) == 2, np.nan, toa)).total[0]
    np.testing.assert_allclose(lw[0], others + np.log(eps) + OutlierModel().log_density_early, rtol=1e-9)
    toa[2] -= 10e-9  # earlier than any noise lobe before the first path: no outlier explains it either
    assert measurement_log_weights(robust, cs, states[:1], toa)[0] == -np.inf
