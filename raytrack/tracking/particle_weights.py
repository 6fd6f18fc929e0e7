"""The measurement side of the particle filter's log-weights (seed eq. 40): each hypothesis's
log-likelihood of one epoch plus the measurement constraints' log-weights (speed of light,
delay ordering, path loss), and the predictive likelihood that scores the neighbours of the
noise level and of the wall-delay hypothesis.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from raytrack.tracking import constraints as C
from raytrack.tracking.likelihood import ToaLikelihood
from raytrack.tracking.measurement import (
    AdaptiveState,
    EpochLinks,
    EpochTerms,
    MeasurementModel,
    epoch_links,
    links_log_likelihood,
)


def measurement_log_weights(
    model: MeasurementModel,
    constraints: C.ConstraintSet,
    states: np.ndarray,
    toa_s: np.ndarray,
    rss_dbm: np.ndarray | None = None,
    arrivals_s: np.ndarray | None = None,
    likelihood: ToaLikelihood | None = None,
    state: AdaptiveState | None = None,
    bands: np.ndarray | None = None,
) -> np.ndarray:
    """Log-likelihood plus measurement-constraint log-weights of each hypothesis (eq. 40): ``(n,)``, possibly −inf.

    See :func:`measurement_terms`, which also returns the per-link parts.
    """
    return measurement_terms(model, constraints, states, toa_s, rss_dbm, arrivals_s, likelihood, state, bands)[0]


def measurement_terms(
    model: MeasurementModel,
    constraints: C.ConstraintSet,
    states: np.ndarray,
    toa_s: np.ndarray,
    rss_dbm: np.ndarray | None = None,
    arrivals_s: np.ndarray | None = None,
    likelihood: ToaLikelihood | None = None,
    state: AdaptiveState | None = None,
    bands: np.ndarray | None = None,
) -> tuple[np.ndarray, EpochTerms]:
    """Eq. 40 for every hypothesis, and the epoch's per-link likelihood parts.

    Parameters
    ----------
    model : MeasurementModel
    constraints : ConstraintSet
        Speed of light (eqs. 17–18), delay ordering (eq. 19), path loss (eq. 20).
    states : (n, 4) float64
    toa_s : (M,) float64
        NaN = missing.
    rss_dbm : (M,) float64 or None
    arrivals_s : (M, K) float64 or None
        Later arrivals per anchor (ordering constraint).
    likelihood : ToaLikelihood, optional
        This epoch's TOA density instead of the model's.
    state : AdaptiveState, optional
        The robust likelihood's current weights.
    bands : (n,) int, optional
        Each hypothesis's receiver bandwidth (:mod:`raytrack.tracking.receiverband`).

    Returns
    -------
    log_weights : (n,) float64, possibly −inf
    terms : EpochTerms
    """
    state = model.initial_state() if state is None else state
    links = epoch_links(model, states[:, :2], toa_s, rss_dbm, None, state)
    return links_measurement_terms(model, constraints, links, rss_dbm, arrivals_s, likelihood, state, bands)


def links_measurement_terms(
    model: MeasurementModel,
    constraints: C.ConstraintSet,
    links: EpochLinks,
    rss_dbm: np.ndarray | None,
    arrivals_s: np.ndarray | None,
    likelihood: ToaLikelihood | None,
    state: AdaptiveState,
    bands: np.ndarray | None = None,
) -> tuple[np.ndarray, EpochTerms]:
    """:func:`measurement_terms` of the links of :func:`~raytrack.tracking.measurement.epoch_links`
    (made at ``state``'s dropout rates; the density and the slacks follow ``state``'s noise level)."""
    cs = constraints
    d, toa, measured = links.ranges_m, links.toa_s, links.measured
    # the slack is in units of the timing noise in force: a noisier receiver's early lobes are further out
    scale = 1.0 if likelihood is not None else model.noise_scale(state.noise_level)
    slack = cs.sol_slack_sigma * model.toa.sigma_m * scale
    v_sol = None
    if cs.speed_of_light.mode != "off" and len(measured):
        v_sol = C.sol_violation_m(d[:, measured], toa[measured], slack)  # eqs. 17–18
    # with an outlier model the speed of light binds the inlier part of each link only
    robust_sol = cs.speed_of_light.log_weight(v_sol) if v_sol is not None and model.outlier is not None else None
    terms = links_log_likelihood(model, links, likelihood, state, robust_sol, bands)
    lw = terms.total.copy()
    if v_sol is not None and robust_sol is None:
        lw += cs.speed_of_light.total(v_sol, axes=(1,))
    if arrivals_s is not None and cs.delay_ordering.mode != "off":
        lw += cs.delay_ordering.total(C.delay_ordering_violation_m(d, arrivals_s, slack), axes=(1, 2))  # eq. 19
    if rss_dbm is not None and model.rss is not None and cs.path_loss.mode != "off":
        rss = np.asarray(rss_dbm, dtype=np.float64)
        if np.isfinite(rss).any():
            pl_slack = cs.path_loss_slack_sigma * model.rss.sigma_db
            lw += cs.path_loss.total(C.path_loss_violation_db(rss, model.rss.mean_dbm(d), pl_slack), axes=(1,))
    return lw, terms


def noise_level_log_likelihood(
    model: MeasurementModel,
    constraints: C.ConstraintSet,
    states: np.ndarray,
    toa_s: np.ndarray,
    rss_dbm: np.ndarray | None,
    arrivals_s: np.ndarray | None,
    state: AdaptiveState,
    current: np.ndarray,
    field: str = "noise_level",
    bands: np.ndarray | None = None,
    links: EpochLinks | None = None,
) -> np.ndarray:
    """``(3,)`` predictive log-likelihood ``log mean_i p(z | x_i, level)`` at the noise level − 1, itself and + 1.

    ``states`` are equally weighted draws from the prior and ``current`` their
    :func:`measurement_log_weights` at ``state``'s own level (the filter has them already);
    the same draws score the neighbours. −inf beyond the model's bounds. ``field="wall_index"``
    scores the wall-delay hypotheses instead (:mod:`raytrack.tracking.walldelay`). ``bands``: the
    draws' bandwidths (:func:`measurement_terms`). ``links``: the draws'
    :func:`~raytrack.tracking.measurement.epoch_links` at ``state`` if the caller has them.
    """
    if field == "noise_level":
        assert model.noise is not None
        lo, hi = model.noise.min_level, model.noise.max_level
    else:
        assert model.wall is not None and field == "wall_index"
        lo, hi = 0, model.num_wall_hypotheses - 1
    at = int(getattr(state, field))
    out = np.full(3, -np.inf)
    if links is None:  # the same for every level
        links = epoch_links(model, states[:, :2], toa_s, rss_dbm, None, state)
    for j, level in enumerate(range(at - 1, at + 2)):
        if lo <= level <= hi:
            lw = current if j == 1 else links_measurement_terms(model, constraints, links, rss_dbm, arrivals_s, None,
                                                                replace(state, **{field: level}), bands)[0]
            top = float(np.max(lw))
            if np.isfinite(top):
                out[j] = top + float(np.log(np.mean(np.exp(lw - top))))
    return out
