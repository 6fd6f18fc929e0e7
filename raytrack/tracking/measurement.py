"""The measurement model of the trackers: anchors, noise models and the likelihood seam (seed eqs. 9, 16, 36).

Ranges are 3D: the target moves in the plane ``z = height_m``, anchors are 3D points.
:class:`MeasurementModel` holds what weighs a hypothesis, each part through a typed
protocol of :mod:`~raytrack.tracking.likelihood`:

* ``toa_likelihood`` — the density of the TOA residual (default: the LOS/NLOS mixture of
  ``toa``, with ``los_prior``'s per-hypothesis LOS probabilities when given);
* ``los_prior`` — per-hypothesis LOS probability and NLOS bias (also weighs RSS);
* ``detection`` with ``missed`` — missing TOAs as evidence;
* ``outlier`` — a uniform outlier component with adaptive weights;
* ``noise`` — the timing noise's scale, chosen online (the density must be a
  :class:`~raytrack.tracking.likelihood.ScalableToaLikelihood`);
* ``wall`` — the traced map's wall-delay hypothesis, chosen online
  (:mod:`~raytrack.tracking.walldelay`);
* ``band`` — the receiver's bandwidth, a discrete state of each hypothesis
  (:mod:`~raytrack.tracking.receiverband`).

:func:`epoch_log_likelihood` evaluates one epoch for many hypotheses and also returns the
per-link responsibilities the online adaptation (:mod:`~raytrack.tracking.adaptation`)
needs. It is :func:`epoch_links` (ranges, residuals, the missed-detection and RSS
evidence) followed by :func:`links_log_likelihood` (the density in force): scoring other
noise levels or wall-delay hypotheses on the same hypotheses repeats the second only. A
per-epoch ``likelihood`` (the learned one, whose density changes with each epoch's CIR
features) replaces ``toa_likelihood`` for that epoch only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numba import njit

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.tracking.likelihood import (
    DetectionPrior,
    LosPrior,
    MissedDetectionModel,
    MixtureLikelihood,
    NoiseScaleModel,
    OutlierModel,
    ScalableToaLikelihood,
    ToaLikelihood,
)
from raytrack.tracking.noise import RssModel, ToaModel, mixture_logpdf
from raytrack.tracking.receiverband import BandMaps, BandwidthModel
from raytrack.tracking.tempering import EvidencePowerModel, InnovationMemory
from raytrack.tracking.walldelay import WallDelayMaps, WallDelayModel

_TEN_OVER_LN10 = 10.0 / np.log(10.0)


def ranges_m(xy: np.ndarray, anchors_m: np.ndarray, height_m: float) -> np.ndarray:
    """3D ranges ``(n, M)`` from targets at ``(x, y, height_m)`` (``xy`` is ``(n, 2)``) to anchors ``(M, 3)``."""
    xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
    a = np.ascontiguousarray(anchors_m, dtype=np.float64)
    out = np.empty((len(xy), len(a)))
    _ranges(xy, a, float(height_m), out)  # one pass: numpy's (n, M) temporaries cost 3x the arithmetic
    return out


@njit(cache=True, nogil=True)
def _ranges(xy, a, h, out):  # pragma: no cover - compiled
    for i in range(xy.shape[0]):
        x, y = xy[i, 0], xy[i, 1]
        for m in range(a.shape[0]):
            dx, dy, dz = x - a[m, 0], y - a[m, 1], h - a[m, 2]
            out[i, m] = np.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, nogil=True)
def _add_row_sums(out, a):  # pragma: no cover - compiled
    """``out += a.sum(axis=1)`` summed left to right (numpy's short-axis reduction costs 0.24 ms at 10 k × 6)."""
    for i in range(a.shape[0]):
        s = 0.0
        for k in range(a.shape[1]):
            s += a[i, k]
        out[i] += s


@dataclass(frozen=True, slots=True)
class AdaptiveState:
    """The online estimates of one track: outlier weight and dropout rate per anchor, the noise level.

    Attributes
    ----------
    outlier_weight : (M,) float64
        ``ε_m`` of :class:`~raytrack.tracking.likelihood.OutlierModel`.
    dropout : (M,) float64
        ``q_m`` of :class:`~raytrack.tracking.likelihood.MissedDetectionModel`.
    noise_level : int
        Level of :class:`~raytrack.tracking.likelihood.NoiseScaleModel` (0: the nominal σ).
    noise_scores : (3,) float64
        Moving averages of the predictive log-likelihood at ``noise_level − 1``, ``noise_level``
        and ``noise_level + 1``.
    noise_dwell : int
        Epochs since the level last moved.
    noise_run : int
        The level's last moves in a row the same way (+: up, −: down, 0: none yet).
    wall_index : int
        The wall-delay hypothesis in force (:mod:`raytrack.tracking.walldelay`).
    wall_scores : (3,) float64
        Moving averages of the predictive log-likelihood at ``wall_index − 1``, itself and ``+ 1``.
    wall_dwell : int
        Epochs since the hypothesis last moved.
    innovations : InnovationMemory or None
        What the likelihood's power needs of past epochs (:mod:`raytrack.tracking.tempering`).
    """

    outlier_weight: np.ndarray
    dropout: np.ndarray
    noise_level: int = 0
    noise_scores: np.ndarray = field(default_factory=lambda: np.zeros(3))
    noise_dwell: int = 0
    noise_run: int = 0
    wall_index: int = 0
    wall_scores: np.ndarray = field(default_factory=lambda: np.zeros(3))
    wall_dwell: int = 0
    innovations: InnovationMemory | None = None


@dataclass(frozen=True, slots=True)
class MeasurementModel:
    """Anchors, noise models and the likelihood seam: everything a tracker needs to weigh a hypothesis.

    Parameters
    ----------
    anchors_m : (M, 3) float64
    height_m : float
        Height of the target's antenna.
    toa : ToaModel
        LOS timing noise (the Kalman filters' σ) and the default mixture's constants.
    rss : RssModel or None
        None: RSS columns are ignored.
    toa_likelihood : ToaLikelihood or None
        The TOA residual density; None: :class:`~raytrack.tracking.likelihood.MixtureLikelihood`
        of ``toa`` and ``los_prior``.
    los_prior : LosPrior or None
        Per-hypothesis LOS probability and NLOS bias (map-aware); weighs the RSS term too.
    detection : DetectionPrior or None
        Per-hypothesis detection probability; with ``missed`` a missing TOA is evidence.
    missed : MissedDetectionModel or None
    outlier : OutlierModel or None
        A uniform outlier component mixed into the TOA density, adaptive per anchor.
    noise : NoiseScaleModel or None
        The timing noise's scale, chosen online; the TOA density must then be a
        :class:`~raytrack.tracking.likelihood.ScalableToaLikelihood`.
    wall : WallDelayModel or None
        The walls' delay hypothesis, chosen online; the TOA density must then be a
        :class:`~raytrack.tracking.walldelay.WallDelayMaps` (or a ``BandMaps`` of them).
    band : BandwidthModel or None
        The receiver's bandwidth as a discrete part of each particle's state; the TOA
        density must then be a :class:`~raytrack.tracking.receiverband.BandMaps`, and
        :func:`epoch_log_likelihood` takes each hypothesis's bandwidth (``bands``).
    evidence : EvidencePowerModel or None
        A power on each epoch's likelihood from the innovations' whiteness
        (:mod:`raytrack.tracking.tempering`); None: every epoch counts in full.
    """

    anchors_m: np.ndarray
    height_m: float = 1.0
    toa: ToaModel = ToaModel()
    rss: RssModel | None = None
    toa_likelihood: ToaLikelihood | None = None
    los_prior: LosPrior | None = None
    detection: DetectionPrior | None = None
    missed: MissedDetectionModel | None = None
    outlier: OutlierModel | None = None
    noise: NoiseScaleModel | None = None
    wall: WallDelayModel | None = None
    band: BandwidthModel | None = None
    evidence: EvidencePowerModel | None = None

    def __post_init__(self) -> None:
        a = np.asarray(self.anchors_m, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0 or not np.all(np.isfinite(a)):
            raise InputError(f"anchors_m must be (M >= 1, 3) finite, got shape {a.shape}")
        if not np.isfinite(self.height_m):
            raise InputError(f"height_m must be finite, got {self.height_m}")
        if (self.missed is None) != (self.detection is None):
            raise InputError("missed-detection evidence needs both a detection prior and a MissedDetectionModel")
        if self.noise is not None and not isinstance(self.toa_density, ScalableToaLikelihood):
            raise InputError(f"a noise-scale model needs a density with at_noise_scale; "
                             f"{type(self.toa_density).__name__} has none")
        if self.wall is not None and not isinstance(self.toa_density, (WallDelayMaps, BandMaps)):
            raise InputError(f"a wall-delay model needs WallDelayMaps as the density; got "
                             f"{type(self.toa_density).__name__}")
        if self.band is not None and not isinstance(self.toa_density, BandMaps):
            raise InputError(f"a bandwidth model needs BandMaps as the density; got "
                             f"{type(self.toa_density).__name__}")
        object.__setattr__(self, "anchors_m", a)

    @property
    def num_anchors(self) -> int:
        return len(self.anchors_m)

    @property
    def toa_density(self) -> ToaLikelihood:
        """The TOA residual density in force (``toa_likelihood`` or the default mixture)."""
        if self.toa_likelihood is not None:
            return self.toa_likelihood
        return MixtureLikelihood(self.toa, self.los_prior)

    @property
    def num_band_hypotheses(self) -> int:
        """Bandwidth hypotheses of the TOA density (1 without ``BandMaps``)."""
        return self.toa_density.num_hypotheses if isinstance(self.toa_density, BandMaps) else 1

    @property
    def num_wall_hypotheses(self) -> int:
        """Wall-delay hypotheses of the TOA density (1 without ``WallDelayMaps``)."""
        walls = self._wall_maps
        return 1 if walls is None else walls.num_hypotheses

    @property
    def _wall_maps(self) -> WallDelayMaps | None:
        """The density's wall-delay hypotheses (the stated bandwidth's with ``BandMaps``), or None."""
        density = self.toa_density
        walls = density.walls if isinstance(density, BandMaps) else density
        return walls if isinstance(walls, WallDelayMaps) else None

    def noise_scale(self, level: int) -> float:
        """The timing-noise scale at ``level`` of :class:`NoiseScaleModel` (1 without one)."""
        return 1.0 if self.noise is None else self.noise.scale(level)

    def density_at(self, level: int, state: AdaptiveState | None = None, band: int | None = None) -> ToaLikelihood:
        """The TOA density at noise level ``level`` (:class:`NoiseScaleModel`; level 0 or no model: as is),
        of the wall-delay hypothesis in force in ``state`` and of bandwidth ``band`` (None: where a
        track starts)."""
        density = self._in_force(self.toa_density, state, band)
        if self.noise is None or level == 0:
            return density
        # checked at construction: a runtime protocol test here cost 40 µs a call, eight calls a step
        return cast(ScalableToaLikelihood, density).at_noise_scale(self.noise_scale(level))

    def _in_force(self, maps: ToaLikelihood, state: AdaptiveState | None, band: int | None) -> ToaLikelihood:
        """``maps``' hypothesis in force: bandwidth ``band`` with a bandwidth model, the wall-delay choice
        of ``state`` with a wall-delay model, else each one's start."""
        if isinstance(maps, BandMaps):
            maps = maps.hypothesis(band if self.band is not None and band is not None else maps.start)
        if isinstance(maps, WallDelayMaps):
            maps = maps.hypothesis(state.wall_index if self.wall is not None and state is not None else maps.start)
        return maps

    def initial_state(self) -> AdaptiveState:
        """The adaptive weights before any data."""
        M = self.num_anchors
        eps = 0.0 if self.outlier is None else self.outlier.initial_weight
        q = 0.0 if self.missed is None else self.missed.initial_dropout
        walls = self._wall_maps
        memory = None if self.evidence is None else InnovationMemory.start(M)
        return AdaptiveState(np.full(M, eps), np.full(M, q), wall_index=0 if walls is None else int(walls.start),
                             innovations=memory)

    def ranges_m(self, xy: np.ndarray) -> np.ndarray:
        """``(n, M)`` 3D ranges from ``(n, 2)`` positions."""
        return ranges_m(xy, self.anchors_m, self.height_m)

    def toa_s(self, xy: np.ndarray) -> np.ndarray:
        """``(n, M)`` noise-free LOS flight times (eq. 16)."""
        return self.ranges_m(xy) / SPEED_OF_LIGHT_M_S

    def rss_dbm(self, xy: np.ndarray) -> np.ndarray:
        """``(n, M)`` noise-free LOS received power (eq. 9); requires ``rss``."""
        if self.rss is None:
            raise InputError("this measurement model has no RSS model")
        return self.rss.mean_dbm(self.ranges_m(xy))

    def toa_jacobian(self, xy: np.ndarray) -> np.ndarray:
        """``(M, 2)`` Jacobian ``∂τ_m/∂(x, y) = (p − a_m)_xy / (c d_m)`` (seed eq. 36) at one position."""
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        d = self.ranges_m(xy[None])[0]
        return (xy[None, :] - self.anchors_m[:, :2]) / (SPEED_OF_LIGHT_M_S * d[:, None])

    def rss_jacobian(self, xy: np.ndarray) -> np.ndarray:
        """``(M, 2)`` Jacobian ``∂P_m/∂(x, y) = −(10 n/ln 10)(p − a_m)_xy / d_m²`` of eq. 9."""
        if self.rss is None:
            raise InputError("this measurement model has no RSS model")
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        d = self.ranges_m(xy[None])[0]
        return -self.rss.exponent * _TEN_OVER_LN10 * (xy[None, :] - self.anchors_m[:, :2]) / (d * d)[:, None]

    def log_likelihood(
        self,
        xy: np.ndarray,
        toa_s: np.ndarray,
        rss_dbm: np.ndarray | None = None,
        ranges: np.ndarray | None = None,
        likelihood: ToaLikelihood | None = None,
        state: AdaptiveState | None = None,
    ) -> np.ndarray:
        """``log p(z | x)`` per hypothesis, summed over the anchors (NaN = missing): ``(n,)``.

        See :func:`epoch_log_likelihood` for the parameters.
        """
        return epoch_log_likelihood(self, xy, toa_s, rss_dbm, ranges, likelihood, state).total


@dataclass(frozen=True, slots=True)
class EpochTerms:
    """One epoch's log-likelihood for ``n`` hypotheses, with the per-link parts the adaptation uses.

    Attributes
    ----------
    total : (n,) float64
        ``log p(z | x_i)``.
    toa_anchors : (K,) int64
        Anchors with a TOA this epoch.
    outlier_resp : (n, K) float64 or None
        ``P(outlier | x_i, τ̂_k)`` (None without an outlier model).
    missed_anchors : (J,) int64
        Anchors without a TOA (only with missed-detection evidence; else empty).
    dropout_resp : (n, J) float64 or None
        ``P(dropout | x_i, missing)``.
    """

    total: np.ndarray
    toa_anchors: np.ndarray
    outlier_resp: np.ndarray | None
    missed_anchors: np.ndarray
    dropout_resp: np.ndarray | None


@dataclass(frozen=True, slots=True)
class EpochLinks:
    """One epoch's links for ``n`` hypotheses: what every TOA density in force shares.

    The filter scores the neighbouring noise levels and wall-delay hypotheses on the same
    draws; they differ only in the density (:func:`links_log_likelihood`).

    Attributes
    ----------
    xy : (n, 2) float64
    ranges_m : (n, M) float64
    toa_s : (M,) float64
        NaN = missing.
    measured : (K,) int64
        Anchors with a TOA.
    residual_s : (n, K) float64
        ``τ̂ − d(x)/c`` of eq. 16.
    evidence : (n,) float64
        The missed-detection and RSS log-likelihood (0 without them), at the state's dropout rates.
    missed : (J,) int64
        Anchors without a TOA (only with missed-detection evidence; else empty).
    dropout_resp : (n, J) float64 or None
        ``P(dropout | x_i, missing)``.
    """

    xy: np.ndarray
    ranges_m: np.ndarray
    toa_s: np.ndarray
    measured: np.ndarray
    residual_s: np.ndarray
    evidence: np.ndarray
    missed: np.ndarray
    dropout_resp: np.ndarray | None


def epoch_links(
    model: MeasurementModel,
    xy: np.ndarray,
    toa_s: np.ndarray,
    rss_dbm: np.ndarray | None = None,
    ranges: np.ndarray | None = None,
    state: AdaptiveState | None = None,
) -> EpochLinks:
    """The ranges, TOA residuals and density-free evidence of one epoch (see :func:`epoch_log_likelihood`)."""
    xy = np.atleast_2d(xy)
    n = len(xy)
    d = model.ranges_m(xy) if ranges is None else ranges
    state = model.initial_state() if state is None else state
    toa = np.asarray(toa_s, dtype=np.float64).reshape(-1)
    measured = np.flatnonzero(np.isfinite(toa))
    r = toa[measured] - d[:, measured] / SPEED_OF_LIGHT_M_S  # residual of eq. 16, seconds
    out = np.zeros(n)
    missed = np.zeros(0, dtype=np.int64)
    drop_resp = None
    if model.missed is not None and model.detection is not None:
        p_d = np.asarray(model.detection.detection_probability(xy), dtype=np.float64)
        missed = np.flatnonzero(~np.isfinite(toa))
        log_reported, log_missing, resp_missed = model.missed.report_terms(p_d, state.dropout, measured, missed)
        out += log_reported
        if len(missed):
            out += log_missing
            drop_resp = resp_missed
    if model.rss is not None and rss_dbm is not None:
        rss = np.asarray(rss_dbm, dtype=np.float64).reshape(-1)
        kr = np.flatnonzero(np.isfinite(rss))
        if len(kr):
            loss = model.rss.mean_dbm(d[:, kr]) - rss[kr]  # extra loss: a positive residual
            if model.los_prior is None:
                p: np.ndarray | float = model.rss.p_los
            else:
                p = np.asarray(model.los_prior.los_and_bias(xy)[1], dtype=np.float64)[:, kr]
            out += mixture_logpdf(loss, model.rss.sigma_db, p, model.rss.nlos_loss_mean_db, "exponential").sum(axis=1)
    return EpochLinks(xy, d, toa, measured, r, out, missed, drop_resp)


def epoch_log_likelihood(
    model: MeasurementModel,
    xy: np.ndarray,
    toa_s: np.ndarray,
    rss_dbm: np.ndarray | None = None,
    ranges: np.ndarray | None = None,
    likelihood: ToaLikelihood | None = None,
    state: AdaptiveState | None = None,
    inlier_log_weight: np.ndarray | None = None,
    bands: np.ndarray | None = None,
) -> EpochTerms:
    """``log p(z | x)`` of one epoch for every hypothesis.

    Parameters
    ----------
    model : MeasurementModel
    xy : (n, 2) float64
    toa_s : (M,) float64
        NaN = missing.
    rss_dbm : (M,) float64 or None
    ranges : (n, M) float64, optional
        Precomputed :meth:`MeasurementModel.ranges_m` of ``xy``.
    likelihood : ToaLikelihood, optional
        This epoch's TOA density instead of the model's (which is at ``state.noise_level``).
    state : AdaptiveState, optional
        Outlier weights, dropout rates and noise level; default ``model.initial_state()``.
    inlier_log_weight : (n, K) float64, optional
        Constraint log-weights of the measured links (columns as ``toa_anchors``) that
        bind a correct detection but not an outlier — the speed of light: with an
        outlier model a TOA earlier than light allows is a false alarm, not proof that
        the hypothesis is impossible.
    bands : (n,) int, optional
        Each hypothesis's bandwidth (with the model's ``band``): its TOA density is that
        bandwidth's. None: the stated one.

    Returns
    -------
    EpochTerms
    """
    state = model.initial_state() if state is None else state
    links = epoch_links(model, xy, toa_s, rss_dbm, ranges, state)
    return links_log_likelihood(model, links, likelihood, state, inlier_log_weight, bands)


def links_log_likelihood(
    model: MeasurementModel,
    links: EpochLinks,
    likelihood: ToaLikelihood | None,
    state: AdaptiveState,
    inlier_log_weight: np.ndarray | None = None,
    bands: np.ndarray | None = None,
) -> EpochTerms:
    """:func:`epoch_log_likelihood` of the links of :func:`epoch_links` (made at ``state``'s dropout rates)."""
    xy, r, measured = links.xy, links.residual_s, links.measured
    out = links.evidence.copy()
    resp = None
    if len(measured):
        if likelihood is not None:
            ll = np.asarray(likelihood.log_pdf(xy, r, measured), dtype=np.float64)
        else:
            ll = _per_band(bands, len(xy), len(measured), lambda b, i: model.density_at(
                state.noise_level, state, b).log_pdf(xy[i], r[i], measured))
        if inlier_log_weight is not None:
            ll = ll + inlier_log_weight
        if model.outlier is not None:  # (1 − ε) p(r | x) + ε U(r)
            ll, resp = model.outlier.mix(ll, r, state.outlier_weight[measured])
        _add_row_sums(out, np.ascontiguousarray(ll))
    return EpochTerms(out, measured, resp, links.missed, links.dropout_resp)


def _per_band(bands: np.ndarray | None, n: int, width: int, evaluate) -> np.ndarray:  # noqa: ANN001
    """``(n, width)`` float64: ``evaluate(band, rows)`` for the rows of each bandwidth in ``bands``
    (None: ``evaluate(None, every row)``)."""
    if bands is None:
        return np.asarray(evaluate(None, slice(None)), dtype=np.float64)
    out = np.empty((n, width))
    for b in np.flatnonzero(np.bincount(bands)):
        rows = np.flatnonzero(bands == b)
        out[rows] = evaluate(int(b), rows)
    return out


FIX_SLACK_SIGMAS = 5.0
"""Timing-noise σs of slack in :func:`position_fix`'s test of a fix against the ranges."""


@dataclass(frozen=True, slots=True)
class PositionFix:
    """A least-squares multilateration fix from one epoch of TOA.

    Attributes
    ----------
    xy_m : (2,) float64
    covariance_m2 : (2, 2) float64
        ``σ_r² (JᵀJ)⁻¹`` at the solution.
    num_anchors : int
    rms_residual_m : float
    """

    xy_m: np.ndarray
    covariance_m2: np.ndarray
    num_anchors: int
    rms_residual_m: float


def position_fix(
    toa_s: np.ndarray, model: MeasurementModel, initial_xy: np.ndarray | None = None, iterations: int = 10
) -> PositionFix | None:
    """Gauss–Newton least-squares position from one epoch of TOA (the KF's pseudo-measurement).

    Starts from the linearised (differenced-squares) solution unless ``initial_xy`` is
    given. Returns None with fewer than 3 anchors, a degenerate geometry, or a solution that
    needs some TOA to be far earlier than light allows: farther from an anchor than twice
    its range plus :data:`FIX_SLACK_SIGMAS` σ. A first arrival is never early; a fix a little
    beyond a range is the least-squares compromise of NLOS-biased ones (an office walk's
    first epoch is), but one at several times a range is no position. On the L corridor,
    three nearly collinear anchors and a 250 MHz receiver's biased TOAs gave a fix 2 km off,
    and an EKF that started there gated every later measurement.
    """
    toa = np.asarray(toa_s, dtype=np.float64).reshape(-1)
    ok = np.isfinite(toa)
    if ok.sum() < 3:
        return None
    a = model.anchors_m[ok]
    r = SPEED_OF_LIGHT_M_S * toa[ok]
    if initial_xy is None:
        # ||p − a_i||² = r_i², differenced against anchor 0, is linear in p (the height is known)
        rho2 = r**2 - (model.height_m - a[:, 2]) ** 2
        A = 2.0 * (a[1:, :2] - a[0, :2])
        b = rho2[0] - rho2[1:] + np.sum(a[1:, :2] ** 2, axis=1) - np.sum(a[0, :2] ** 2)
        xy, *_ = np.linalg.lstsq(A, b, rcond=None)
    else:
        xy = np.asarray(initial_xy, dtype=np.float64).reshape(2).copy()
    sub = MeasurementModel(a, model.height_m, model.toa)
    for _ in range(iterations):
        d = sub.ranges_m(xy[None])[0]
        J = (xy[None, :] - a[:, :2]) / d[:, None]
        JtJ = J.T @ J
        if not np.linalg.cond(JtJ) < 1e10:
            return None
        step = np.linalg.solve(JtJ, J.T @ (r - d))
        xy = xy + step
        if np.linalg.norm(step) < 1e-6:
            break
    d = sub.ranges_m(xy[None])[0]
    J = (xy[None, :] - a[:, :2]) / d[:, None]
    JtJ = J.T @ J
    if not (np.all(np.isfinite(xy)) and np.linalg.cond(JtJ) < 1e10):
        return None
    if np.any(d > 2.0 * r + FIX_SLACK_SIGMAS * model.toa.sigma_m):
        return None
    cov = model.toa.sigma_m**2 * np.linalg.solve(JtJ, np.eye(2))  # σ_r² (JᵀJ)⁻¹
    return PositionFix(xy, 0.5 * (cov + cov.T), int(ok.sum()), float(np.sqrt(np.mean((r - d) ** 2))))
