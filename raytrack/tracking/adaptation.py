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
"""

from __future__ import annotations

import numpy as np

from raytrack.tracking.measurement import AdaptiveState, EpochTerms, MeasurementModel


def posterior_share(log_resp: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Eq. (1): ``(K,)`` posterior means of per-hypothesis label probabilities ``exp(log_resp) (n, K)``."""
    return np.asarray(weights, dtype=np.float64) @ np.exp(log_resp)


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
    if model.outlier is not None and terms.outlier_log_resp is not None and len(terms.toa_anchors):
        o = model.outlier
        k = terms.toa_anchors
        eps = eps.copy()
        eps[k] = np.clip((1 - o.forgetting) * eps[k] + o.forgetting * posterior_share(terms.outlier_log_resp, weights),
                         o.min_weight, o.max_weight)
    if model.missed is not None:
        m = model.missed
        q = q.copy()
        if len(terms.toa_anchors):  # a reported TOA: certainly not dropped
            q[terms.toa_anchors] = np.maximum((1 - m.forgetting) * q[terms.toa_anchors], m.min_dropout)
        if terms.dropout_log_resp is not None and len(terms.missed_anchors):
            j = terms.missed_anchors
            q[j] = np.clip((1 - m.forgetting) * q[j] + m.forgetting * posterior_share(terms.dropout_log_resp, weights),
                           m.min_dropout, m.max_dropout)
    return AdaptiveState(eps, q)
