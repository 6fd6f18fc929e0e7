"""Online estimates of the robust likelihood's weights: outlier weight and dropout rate per anchor.

Both are mixture weights of a latent per-link label (inlier/outlier; dropout or not), so
each is estimated by online EM (Cappé & Moulines 2009, "On-line expectation–maximization
algorithm for latent data models", JRSS-B 71(3)): the E-step is the label's posterior
probability averaged over the filter's posterior particles,

    γ_m = Σ_i w_i P(outlier | x_i, τ̂_m)                                         (1)

and the M-step a stochastic-approximation step towards it,

    ε_m ← (1 − α) ε_m + α γ_m,   clipped to [ε_min, ε_max]                        (2)

— an exponentially weighted window of about ``1/α`` epochs, so a weight follows a world
that changes (a door opens, a crowd gathers) while one epoch cannot swing it.

The timing noise's scale is a continuous parameter with no latent label per link; it is
chosen on a grid of levels by windowed maximum likelihood (:func:`adapt_noise_level`,
:class:`~raytrack.tracking.likelihood.NoiseScaleModel`); so is the walls' delay hypothesis
(:func:`adapt_wall_index`, :mod:`raytrack.tracking.walldelay`). The likelihood's power follows
the innovations' whiteness (:func:`adapt_evidence_power`, :mod:`raytrack.tracking.tempering`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.tracking.measurement import AdaptiveState, EpochTerms, MeasurementModel
from raytrack.tracking.tempering import normalised_innovations, remember


def posterior_share(resp: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Eq. (1): ``(K,)`` posterior means of per-hypothesis label probabilities ``resp (n, K)``."""
    return np.asarray(weights, dtype=np.float64) @ resp


def adapt_state(model: MeasurementModel, state: AdaptiveState, terms: EpochTerms, weights: np.ndarray) -> AdaptiveState:
    """Eq. (2) for every anchor with evidence this epoch; the others keep their weights.

    Parameters
    ----------
    model : MeasurementModel
        Its ``outlier`` and ``missed`` models give the step sizes and bounds.
    state : AdaptiveState
    terms : EpochTerms
        This epoch's per-link responsibilities (:func:`~raytrack.tracking.measurement.epoch_log_likelihood`).
    weights : (n,) float64
        Normalised posterior weights of the hypotheses ``terms`` was computed for.
    """
    eps, q = state.outlier_weight, state.dropout
    if model.outlier is not None and terms.outlier_resp is not None and len(terms.toa_anchors):
        o = model.outlier
        k = terms.toa_anchors
        eps = eps.copy()
        eps[k] = np.clip((1 - o.forgetting) * eps[k] + o.forgetting * posterior_share(terms.outlier_resp, weights),
                         o.min_weight, o.max_weight)
    if model.missed is not None:
        m = model.missed
        q = q.copy()
        if len(terms.toa_anchors):  # a reported TOA: certainly not dropped
            q[terms.toa_anchors] = np.maximum((1 - m.forgetting) * q[terms.toa_anchors], m.min_dropout)
        if terms.dropout_resp is not None and len(terms.missed_anchors):
            j = terms.missed_anchors
            q[j] = np.clip((1 - m.forgetting) * q[j] + m.forgetting * posterior_share(terms.dropout_resp, weights),
                           m.min_dropout, m.max_dropout)
    return replace(state, outlier_weight=eps, dropout=q)


def adapt_noise_level(model: MeasurementModel, state: AdaptiveState, level_log_likelihood: np.ndarray) -> AdaptiveState:
    """One epoch of :class:`~raytrack.tracking.likelihood.NoiseScaleModel`'s windowed maximum likelihood.

    Parameters
    ----------
    model : MeasurementModel
        Its ``noise`` model (None: ``state`` is returned as is).
    state : AdaptiveState
    level_log_likelihood : (3,) float64
        This epoch's predictive log-likelihood at ``noise_level − 1``, ``noise_level`` and
        ``noise_level + 1`` (−inf beyond the bounds; NaN: no evidence this epoch).
    """
    noise = model.noise
    if noise is None:
        return state
    run = state.noise_run
    down, up = noise.dwell_after(min(run, 0)), noise.dwell_after(max(run, 0))
    moved = _windowed_step(state.noise_level, state.noise_scores, state.noise_dwell, level_log_likelihood,
                           noise.forgetting, (down, up), noise.margin)
    if moved is None:
        return state
    level, scores, dwell = moved
    step = level - state.noise_level
    if step:
        run = run + step if run * step > 0 else step
    return replace(state, noise_level=level, noise_scores=scores, noise_dwell=dwell, noise_run=run)


def adapt_wall_index(model: MeasurementModel, state: AdaptiveState, index_log_likelihood: np.ndarray) -> AdaptiveState:
    """One epoch of :class:`~raytrack.tracking.walldelay.WallDelayModel`: the same windowed maximum likelihood
    on the wall-delay hypothesis (``index_log_likelihood`` at ``wall_index − 1``, itself, ``+ 1``)."""
    wall = model.wall
    if wall is None:
        return state
    moved = _windowed_step(state.wall_index, state.wall_scores, state.wall_dwell, index_log_likelihood,
                           wall.forgetting, (wall.dwell, wall.dwell), wall.margin)
    if moved is None:
        return state
    index, scores, dwell = moved
    return replace(state, wall_index=index, wall_scores=scores, wall_dwell=dwell)


def _windowed_step(level: int, scores: np.ndarray, dwell: int, log_likelihood: np.ndarray, forgetting: float,
                   dwell_needed: tuple[int, int], margin: float = 0.0) -> tuple[int, np.ndarray, int] | None:
    """Average the neighbours' scores; move to one that beats the current by more than ``margin``
    (nats per epoch of the average) once ``dwell_needed`` (down, up) epochs have passed. None: no
    evidence this epoch."""
    ll = np.asarray(log_likelihood, dtype=np.float64).reshape(3)
    if not np.isfinite(ll[1]):
        return None
    a = forgetting
    new = (1 - a) * scores + a * ll  # −inf stays −inf: a bound is never crossed
    dwell = dwell + 1
    best = int(np.argmax(new))
    if best != 1 and dwell >= dwell_needed[best // 2] and new[best] > new[1] + margin:  # best 0: down, 2: up
        # a neighbour explains the window better: move, and score the new neighbours afresh
        return level + best - 1, np.zeros(3), 0
    return level, new, dwell


def adapt_evidence_power(model: MeasurementModel, state: AdaptiveState, prior_xy: np.ndarray,
                         toa_s: np.ndarray, ranges: np.ndarray | None = None) -> AdaptiveState:
    """Eq. (2) of :mod:`~raytrack.tracking.tempering` for this epoch, remembered for the next power.

    Parameters
    ----------
    model : MeasurementModel
        Its ``evidence`` model (None: ``state`` is returned as is) and LOS prior: the expected
        bias ``(1 − P_los) · mean NLOS bias`` (without one, the mixture's constants).
    state : AdaptiveState
    prior_xy : (n, 2) float64
        Equally weighted draws from this epoch's prior.
    toa_s : (M,) float64
        NaN = missing.
    ranges : (n, M) float64, optional
        Precomputed :meth:`~raytrack.tracking.measurement.MeasurementModel.ranges_m` of ``prior_xy``.
    """
    if model.evidence is None or state.innovations is None:
        return state
    flight = (model.ranges_m(prior_xy) if ranges is None else ranges) / SPEED_OF_LIGHT_M_S
    if model.los_prior is not None:
        mean, p_los = model.los_prior.los_and_bias(prior_xy)
        bias = (1.0 - np.asarray(p_los, dtype=np.float64)) * np.asarray(mean, dtype=np.float64)
    else:
        bias = np.full(flight.shape, (1.0 - model.toa.p_los) * model.toa.nlos_bias_mean_s)
    sigma = model.toa.sigma_s * model.noise_scale(state.noise_level)
    u = normalised_innovations(flight + bias, toa_s, sigma, model.evidence.clip)
    return replace(state, innovations=remember(model.evidence, state.innovations, u))
