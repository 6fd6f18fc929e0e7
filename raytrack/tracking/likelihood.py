"""The likelihood seam: what a map, a learner or a plain mixture tells the filters about one epoch.

Three typed protocols, owned here by the consumer (the trackers) and implemented by the
providers:

* :class:`ToaLikelihood` — the density of the TOA residual ``r = τ̂ − d(x)/c`` for each
  hypothesis and measured anchor (``log_pdf(xy (n, 2), residual_s (n, K), anchors (K,)) ->
  (n, K)``). A proper density over ``r`` for every ``x``. Implemented by
  :class:`MixtureLikelihood` (the default LOS/NLOS mixture, optionally with a map's LOS
  prior), :class:`~raytrack.tracking.tracedmap.TracedBiasMap` (the traced first-arrival
  density) and the learned per-epoch likelihood (``raytrack.learning``).
* :class:`LosPrior` — per hypothesis and anchor, the probability that the link is LOS
  and the mean NLOS bias (``los_and_bias(xy) -> (mean_bias_s, p_los)``), used by the
  mixture and by the RSS term. Implemented by
  :class:`~raytrack.tracking.los.FloorPlanLos` and the traced map.
* :class:`DetectionPrior` — per hypothesis and anchor, the probability that the receiver
  reports a first arrival at all (``detection_probability(xy) -> (n, M)``), so a missing
  TOA is evidence (the traced map predicts it).
* :class:`MultipathTerm` — the log-likelihood of one epoch's measured multipath
  components per hypothesis (``epoch_log_likelihood(xy, components, anchors) -> (n,)``),
  which stands in for the first-path TOA term of the anchors whose CIRs it scores.
  Implemented by :class:`~raytrack.tracking.mpc_likelihood.MultipathLikelihood` (the
  map's virtual anchors).

Robustness to a map that is not the world lives in three small models with online
estimates (:mod:`~raytrack.tracking.adaptation` updates them): a uniform outlier component
mixed into every TOA density, a dropout probability for missing TOAs, and the scale of the
timing noise (:class:`NoiseScaleModel`, for densities that are a
:class:`ScalableToaLikelihood`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numba import njit

from raytrack.errors import InputError
from raytrack.tracking.noise import ToaModel, mixture_logpdf

if TYPE_CHECKING:
    from raytrack.channel.mpc import MultipathComponents


class ToaLikelihood(Protocol):
    """Density of TOA residuals per hypothesis: ``log p(r | x)``, ``(n, K)``."""

    def log_pdf(self, xy: np.ndarray, residual_s: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        """``xy (n, 2)``, ``residual_s (n, K)`` seconds, ``anchors (K,)`` anchor indices → ``(n, K)`` 1/s (log)."""
        ...


@runtime_checkable
class ScalableToaLikelihood(ToaLikelihood, Protocol):
    """A TOA density whose timing noise can be rescaled: the same physics with ``σ → scale · σ``."""

    def at_noise_scale(self, scale: float) -> ToaLikelihood:
        """The density with its timing-noise σ multiplied by ``scale`` (> 0); 1 gives itself."""
        ...


class LosPrior(Protocol):
    """Per-hypothesis LOS probability and mean NLOS bias of every anchor."""

    def los_and_bias(self, xy: np.ndarray) -> tuple[np.ndarray | float, np.ndarray]:
        """``xy (n, 2)`` → ``(mean_bias_s (n, M) or a float, p_los (n, M))``."""
        ...


class DetectionPrior(Protocol):
    """Per-hypothesis probability that each anchor's first arrival is detected at all."""

    def detection_probability(self, xy: np.ndarray) -> np.ndarray:
        """``xy (n, 2)`` → ``(n, M)`` in [0, 1]."""
        ...


class MultipathTerm(Protocol):
    """Log-likelihood of one epoch's multipath components per hypothesis: ``log p(Z | x)``, ``(n,)``.

    The term covers everything about the CIRs it is given, the direct path included
    (its delay, and its absence as evidence): a filter drops the first-path TOA of those
    anchors for that epoch rather than count the direct path twice.
    """

    def epoch_log_likelihood(self, xy: np.ndarray, components: "MultipathComponents",
                             anchors: np.ndarray, band_share: np.ndarray | None = None) -> np.ndarray:
        """``xy (n, 2)``, one epoch's ``components`` (``cir_index`` 0..C−1), ``anchors (C,)`` the anchor of
        each CIR → ``(n,)`` log-likelihoods (a CIR without components still counts).

        ``band_share`` is the filter's prior share of each receiver bandwidth of its first-path
        density (:attr:`~raytrack.tracking.particle.ParticleFilter.band_share`; None without
        bandwidth hypotheses). A term built for one bandwidth ignores it."""
        ...


@dataclass(frozen=True, eq=False)
class MixtureLikelihood:
    """The LOS/NLOS mixture of :class:`ToaModel`, with per-hypothesis weights from a :class:`LosPrior`.

    ``p(r | x) = p_los N(r − o; 0, σ²) + (1 − p_los) f_NLOS(r − o)`` (seed eq. 16), where
    ``p_los`` and the NLOS mean come from ``prior`` when given (else the model's
    constants) and ``o`` is a known detector offset.

    Parameters
    ----------
    toa : ToaModel
    prior : LosPrior or None
    offset_s : float
    """

    toa: ToaModel
    prior: LosPrior | None = None
    offset_s: float = 0.0

    def log_pdf(self, xy: np.ndarray, residual_s: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        r = np.asarray(residual_s, dtype=np.float64)
        if self.offset_s:
            r = r - self.offset_s
        if self.prior is None:
            p, b = self.toa.p_los, self.toa.nlos_bias_mean_s
        else:
            idx = np.asarray(anchors, dtype=np.int64)
            b_all, p_all = self.prior.los_and_bias(xy)
            p = np.asarray(p_all, dtype=np.float64)[:, idx]
            b = b_all if np.ndim(b_all) == 0 else np.asarray(b_all, dtype=np.float64)[:, idx]
        return mixture_logpdf(r, self.toa.sigma_s, p, b, self.toa.nlos_shape)

    def at_noise_scale(self, scale: float) -> "MixtureLikelihood":
        """The mixture with ``σ`` scaled (the NLOS part keeps its mean bias)."""
        return self if scale == 1.0 else replace(self, toa=replace(self.toa, sigma_s=self.toa.sigma_s * float(scale)))


def _check_adaptive(what: str, low: float, initial: float, high: float, forgetting: float) -> None:
    """The bounds of an online-estimated probability: ``0 < low <= initial <= high < 1``, step in [0, 1]."""
    if not 0.0 < low <= initial <= high < 1.0:
        raise InputError(f"{what} need 0 < minimum <= initial <= maximum < 1, got {low}, {initial}, {high}")
    if not 0.0 <= forgetting <= 1.0:
        raise InputError(f"{what}: forgetting must be in [0, 1], got {forgetting}")


@dataclass(frozen=True, slots=True)
class OutlierModel:
    """A piecewise-uniform outlier component mixed into every TOA density, with an adaptive weight per anchor.

    ``p(r | x) = (1 − ε_m) p_map(r | x) + ε_m u(r)``: a receiver reports a value that no
    hypothesis explains (a false alarm, a person or cabinet the map lacks, a wrong wall, a
    receiver other than the map's) with probability ``ε_m``. ``u`` is uniform over
    ``[0, high_s]`` (late: anything in the search window) with mass ``1 − early_fraction``
    and over ``[low_s, 0)`` (early: noise lobes before the first path, rarer) with mass
    ``early_fraction``. A hypothesis that light cannot reconcile with a TOA is then unlikely
    in proportion to how rare early outliers are, not impossible — one early report does
    not rule out every hypothesis. ``ε_m`` is estimated online per anchor
    (:func:`~raytrack.tracking.adaptation.adapt_state`).

    Parameters
    ----------
    low_s, high_s : float
        Support of ``u`` in residual seconds about the direct delay. Below ``low_s``
        only a correct detection can explain a TOA, and the speed of light then rules
        a hypothesis out.
    early_fraction : float
        Share of the outliers that come early (before the direct delay).
    initial_weight : float
        ``ε`` before any data.
    min_weight, max_weight : float
        Bounds on the adapted ``ε`` (a floor keeps every hypothesis recoverable).
    forgetting : float
        Step size ``α`` of the online update (an exponential window of about ``1/α``
        epochs).
    """

    low_s: float = -10e-9
    high_s: float = 150e-9
    early_fraction: float = 0.01
    initial_weight: float = 0.05
    min_weight: float = 0.005
    max_weight: float = 0.6
    forgetting: float = 0.05

    def __post_init__(self) -> None:
        if not (np.isfinite(self.low_s) and np.isfinite(self.high_s) and self.low_s < 0.0 < self.high_s):
            raise InputError(f"outlier window must be finite with low_s < 0 < high_s, got [{self.low_s}, {self.high_s}]")
        if not 0.0 < self.early_fraction < 1.0:
            raise InputError(f"early_fraction must be in (0, 1), got {self.early_fraction}")
        _check_adaptive("outlier weights", self.min_weight, self.initial_weight, self.max_weight, self.forgetting)

    @property
    def log_density(self) -> float:
        """``log u`` of a late outlier, ``r ∈ [0, high_s]`` (1/s)."""
        return float(np.log1p(-self.early_fraction) - np.log(self.high_s))

    @property
    def log_density_early(self) -> float:
        """``log u`` of an early outlier, ``r ∈ [low_s, 0)`` (1/s)."""
        return float(np.log(self.early_fraction) - np.log(-self.low_s))

    def log_pdf(self, residual_s: np.ndarray) -> np.ndarray:
        """``log u(r)``: piecewise constant on ``[low_s, 0)`` and ``[0, high_s]``, −inf outside."""
        r = np.asarray(residual_s, dtype=np.float64)
        out = np.where(r >= 0.0, self.log_density, self.log_density_early)
        out[(r < self.low_s) | (r > self.high_s) | np.isnan(r)] = -np.inf
        return out

    def mix(self, log_pdf: np.ndarray, residual_s: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``log[(1 − ε) p(r) + ε U(r)]`` and ``P(outlier | r)``, both ``(n, K)``.

        Parameters
        ----------
        log_pdf : (n, K) float64
            ``log p(r | x)`` of the map's density.
        residual_s : (n, K) float64
        weight : (K,) float64
            ``ε`` per column.
        """
        eps = np.asarray(weight, dtype=np.float64).reshape(-1)
        lp = np.ascontiguousarray(log_pdf, dtype=np.float64)
        ll, resp = np.empty(lp.shape), np.empty(lp.shape)
        _mix(lp, np.ascontiguousarray(residual_s, dtype=np.float64), np.log(eps), np.log1p(-eps), self.low_s,
             self.high_s, self.log_density_early, self.log_density, ll, resp)
        return ll, resp


@njit(cache=True, nogil=True)
def _mix(lp, r, log_eps, log_keep, low, high, log_early, log_late, ll, resp):  # pragma: no cover - compiled
    """:meth:`OutlierModel.mix` element by element: one pass, no ``(n, K)`` temporaries (at
    10 k particles × 6 anchors the numpy form's ``logaddexp`` and masks cost 1.3 ms a step).
    The responsibility is ``e / (1 + e)`` or ``1 / (1 + e)`` of the smaller part's ``e``: no
    second ``exp``, and the adaptation averages it without one."""
    n, K = lp.shape
    for i in range(n):
        for k in range(K):
            x = r[i, k]
            a = log_keep[k] + lp[i, k]
            if x >= low and x <= high:  # False for NaN
                b = log_eps[k] + (log_late if x >= 0.0 else log_early)
                top = max(a, b)
                if top == -np.inf:
                    ll[i, k] = -np.inf
                    resp[i, k] = 0.0  # both parts impossible: no outlier evidence
                else:
                    e = np.exp(min(a, b) - top)
                    ll[i, k] = top + np.log1p(e)
                    resp[i, k] = (1.0 if b >= a else e) / (1.0 + e)
            else:
                ll[i, k] = a
                resp[i, k] = 0.0


@dataclass(frozen=True, slots=True)
class MissedDetectionModel:
    """Missing TOAs as evidence: ``P(reported | x) = (1 − q_m) · P_d(x)``.

    ``P_d`` is the map's detection probability (:class:`DetectionPrior`), clipped to
    ``[min_detection, max_detection]`` so a map that is wrong about a link costs a bounded
    amount; ``q_m`` is the anchor's dropout rate (lost packets, a person in the way, an
    anchor that did not answer), estimated online
    (:func:`~raytrack.tracking.adaptation.adapt_state`). A missing TOA where the map
    predicts a strong LOS arrival lowers that hypothesis; behind three walls it says
    nothing.

    Parameters
    ----------
    min_detection, max_detection : float
    initial_dropout, min_dropout, max_dropout : float
    forgetting : float
        Step size of the online dropout estimate.
    """

    min_detection: float = 0.1
    max_detection: float = 0.98
    initial_dropout: float = 0.1
    min_dropout: float = 0.01
    max_dropout: float = 0.9
    forgetting: float = 0.05

    def __post_init__(self) -> None:
        if not 0.0 < self.min_detection <= self.max_detection < 1.0:
            raise InputError(f"need 0 < min_detection <= max_detection < 1, got {self.min_detection}, "
                             f"{self.max_detection}")
        _check_adaptive("dropout rates", self.min_dropout, self.initial_dropout, self.max_dropout, self.forgetting)

    def report_terms(self, p_detect: np.ndarray, dropout: np.ndarray, reported: np.ndarray,
                     missing: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The links' report evidence with ``P(reported | x) = (1 − q) · clip(P_d)``.

        Parameters
        ----------
        p_detect : (n, M) float64 — the map's detection probabilities
        dropout : (M,) float64 — ``q`` per anchor
        reported, missing : (K,), (J,) int — anchors with and without a TOA

        Returns
        -------
        log_reported : (n,) float64 — ``Σ_k log P(reported_k | x)``
        log_missing : (n,) float64 — ``Σ_j log P(missing_j | x)``
        dropout_resp : (n, J) float64 — ``P(dropout_j | x, missing) = q_j / P(missing_j | x)``
        """
        p = np.ascontiguousarray(p_detect, dtype=np.float64)
        q = np.asarray(dropout, dtype=np.float64).reshape(-1)
        n = len(p)
        out = np.empty(n), np.empty(n), np.empty((n, len(missing)))
        _report_terms(p, q, self.min_detection, self.max_detection, np.asarray(reported, dtype=np.int64),
                      np.asarray(missing, dtype=np.int64), *out)
        return out


@njit(cache=True, nogil=True)
def _report_terms(p, q, lo, hi, reported, missing, log_reported, log_missing, resp):  # pragma: no cover
    """:meth:`MissedDetectionModel.report_terms` in one pass (numpy's clip, product, logs and
    row sums cost 0.6 ms a step at 10 k hypotheses × 6 anchors)."""
    for i in range(len(p)):
        s = 0.0
        for k in reported:
            s += np.log((1.0 - q[k]) * min(max(p[i, k], lo), hi))
        log_reported[i] = s
        s = 0.0
        for j in range(len(missing)):
            m = missing[j]
            report = (1.0 - q[m]) * min(max(p[i, m], lo), hi)
            s += np.log1p(-report)
            resp[i, j] = q[m] / (1.0 - report)
        log_missing[i] = s


@dataclass(frozen=True, slots=True)
class NoiseScaleModel:
    """The timing noise's scale as a discrete parameter, chosen online by windowed maximum likelihood.

    A receiver other than the one the map assumes (another bandwidth, noise figure or
    clock) makes every link noisier or quieter than the nominal σ; a density too narrow
    makes the filter overconfident and brittle, one too wide wastes the map. The scale
    takes values ``ratio ** level`` (``level`` in ``[min_level, max_level]``) and moves one
    level at a time: each epoch the filter scores the current level and its two
    neighbours by the predictive likelihood ``p(z_k | z_1:k−1, level)`` of a subsample of
    its prior particles (the same particles for all three, so the comparison is
    low-variance), keeps an exponentially weighted mean of each (step ``forgetting``),
    and moves to a neighbour that scores higher once ``dwell`` epochs have passed since the
    last move (fewer after moves in a row the same way: ``min_dwell``) — recursive maximum
    likelihood of a static parameter over a window of about ``1/forgetting`` epochs (Kantas
    et al. 2015, "On particle methods for parameter estimation in state-space models",
    Statistical Science 30(3), §4), on a grid.

    Parameters
    ----------
    ratio : float
        Scale between neighbouring levels (> 1).
    min_level, max_level : int
        Bounds of the level (``min_level <= 0 <= max_level``). The default floor, 2^(−3) of
        the nominal σ, lets a line-of-sight track reach its receiver's own spread: on the
        shoebox the level settled at −10 and 95 % coverage came down from 1.00 to 0.96–0.97
        with the RMSE unchanged, where a floor of −8 held it at the bound; no track of the
        office or the L corridor went below −8 either way.
    forgetting : float
        Step of the scores' moving average, in (0, 1].
    dwell : int
        Epochs at a level before the next move (>= 1).
    min_dwell : int
        Each move in a row the same way halves the dwell before the next one that way, down
        to this (>= 1; a shorter ``dwell`` stays as it is; a move back waits the whole dwell).
        A run of moves one way says the window's best level is further off, as in the step-size
        rule of Rprop (Riedmiller & Braun 1993); the margin still has to be met on an average
        that restarts at every move, so a short dwell moves only on a clear lead. With one
        level per 20 epochs a shoebox track took 180 epochs to come down from the nominal σ
        to its receiver's, and its 95 % coverage was 0.99 meanwhile.
    subsample : int
        Prior particles scored per level (>= 1).
    margin : float
        A neighbour must beat the level in force by this much (nats per epoch, in the moving
        average) to take over (>= 0). Where the data tell the levels apart (a line-of-sight
        track at a receiver other than assumed) a neighbour leads by 0.05–0.3; between ghost
        hypotheses of a corridor corner with one or two anchors in sight it led by
        0.01–0.05, and moving on that noise narrowed a wrong track until it was confident.
    """

    ratio: float = 2.0**0.25
    min_level: int = -12
    max_level: int = 8
    forgetting: float = 0.05
    dwell: int = 20
    min_dwell: int = 3
    subsample: int = 512
    margin: float = 0.05

    def __post_init__(self) -> None:
        if not (np.isfinite(self.margin) and self.margin >= 0.0):
            raise InputError(f"noise-scale margin must be finite and >= 0, got {self.margin}")
        if not (np.isfinite(self.ratio) and self.ratio > 1.0):
            raise InputError(f"noise-scale ratio must be finite and > 1, got {self.ratio}")
        if not int(self.min_level) <= 0 <= int(self.max_level):
            raise InputError(f"noise-scale levels need min_level <= 0 <= max_level, got {self.min_level}, "
                             f"{self.max_level}")
        if not 0.0 < self.forgetting <= 1.0:
            raise InputError(f"noise-scale forgetting must be in (0, 1], got {self.forgetting}")
        if int(self.dwell) < 1 or int(self.subsample) < 1:
            raise InputError(f"noise-scale dwell and subsample must be >= 1, got {self.dwell}, {self.subsample}")
        if int(self.min_dwell) < 1:
            raise InputError(f"noise-scale min_dwell must be >= 1, got {self.min_dwell}")

    def dwell_after(self, run: int) -> int:
        """Epochs before a move that continues ``|run|`` moves in a row the same way."""
        dwell = int(self.dwell)
        return max(min(int(self.min_dwell), dwell), -(-dwell // 2 ** abs(int(run))))

    def scale(self, level: int) -> float:
        """``ratio ** level``."""
        return float(self.ratio ** int(level))
