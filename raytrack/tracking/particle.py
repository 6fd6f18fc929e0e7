"""A constrained bootstrap particle filter (seed eqs. 37–41), in log-weights.

Per epoch: propagate every particle with the CV physics (speed and acceleration bounds,
eqs. 21–22), reject (−inf) or reflect the moves that cross a wall (eq. 25), add the
log-likelihood of the TOA/RSS (a LOS/NLOS mixture, optionally map-aware) and the
constraint log-weights (eq. 40 = likelihood × constraints), estimate, then resample when
the effective sample size drops below ``ess_threshold · N`` and roughen. The move is
:func:`~raytrack.tracking.particle_motion.move_particles`, the measurement log-weights
:func:`~raytrack.tracking.particle_weights.measurement_terms`; both are importable from
here too.

The measurement model's outlier weights and dropout rates (the robust likelihood,
:mod:`~raytrack.tracking.likelihood`) are re-estimated after each epoch from the posterior
particles, and its noise level from the predictive likelihood of a subsample of the prior
particles at the current level and its neighbours (:mod:`~raytrack.tracking.adaptation`). The reported estimate is a point in free
space: the weighted mean, or the dominant cluster's mean for a multimodal posterior, moved
to the nearest particle if it fell inside a wall. Post-processing of the reported track
(projection onto the motion bounds) is not the filter's: see
:func:`~raytrack.tracking.postprocess.project_track`, applied alike to every tracker.

If every hypothesis is impossible (all log-weights −inf/NaN), the filter logs a warning,
re-initialises around its last estimate in free space, flags the step ``recovered`` and
carries on; it never reports NaN.

Multipath: a filter built with a :class:`~raytrack.tracking.likelihood.MultipathTerm`
takes an epoch's multipath components (``step(..., components=MultipathEpoch)``). The
epoch's ``first_paths`` says who weighs each CIR's direct path: ``"replaced"`` — the term,
in place of that anchor's first-path TOA; ``"kept"`` — the TOA density as without
components, the term adding only the later arrivals. Without components a step is what it
always was.

Doppler: with ``config.doppler`` a step takes each anchor's shift (``doppler_hz=``, NaN =
none) and adds its log-likelihood (:mod:`~raytrack.tracking.doppler`) to the log-weights;
the CV model's velocity increments let it correct the velocities. Without shifts a step
is what it always was.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Literal

import numpy as np

from raytrack.errors import InputError
from raytrack.threads import worker_pool
from raytrack.tracking import constraints as C
from raytrack.tracking.adaptation import adapt_evidence_power, adapt_noise_level, adapt_state, adapt_wall_index
from raytrack.tracking.doppler import DopplerModel, doppler_log_likelihood, epoch_shifts_hz, sample_velocities
from raytrack.tracking.likelihood import MultipathTerm, ToaLikelihood
from raytrack.tracking.measurement import (
    AdaptiveState,
    EpochTerms,
    MeasurementModel,
    epoch_links,
    position_fix,
)
from raytrack.tracking.receiverband import BandMaps, band_share
from raytrack.tracking.motion import PEDESTRIAN, STATE_DIM, MotionLimits, clip_norm
# the measurement terms and the move have modules of their own; imported from here as before too
from raytrack.tracking.particle_motion import move_particles
from raytrack.tracking.particle_weights import (
    links_measurement_terms,
    measurement_log_weights,
    measurement_terms,
    noise_level_log_likelihood,
)
from raytrack.tracking.proposal import sample_free_space
from raytrack.tracking.resampling import effective_sample_size, get_resampler, normalise_log_weights
from raytrack.tracking.results import StepResult
from raytrack.tracking.summaries import dominant_mode, position_spread_m2, weighted_moments
from raytrack.tracking.tempering import evidence_power, remember_gain

if TYPE_CHECKING:
    from raytrack.tracking.multipath import MultipathEpoch

__all__ = [
    "Estimator",
    "ParticleFilter",
    "ParticleFilterConfig",
    "WallPolicy",
    "links_measurement_terms",
    "measurement_log_weights",
    "measurement_terms",
    "move_particles",
    "noise_level_log_likelihood",
]

logger = logging.getLogger(__name__)

WallPolicy = Literal["reject", "reflect"]
Estimator = Literal["auto", "mean", "mode"]


@dataclass(frozen=True, slots=True)
class ParticleFilterConfig:
    """Settings of :class:`ParticleFilter`.

    Parameters
    ----------
    num_particles : int
    accel_psd_m2_s3 : float
        CV process-noise density ``q`` (eq. 13).
    limits : MotionLimits or None
        Speed/acceleration bounds; None: pure linear-Gaussian motion, no motion checks.
    constraints : ConstraintSet
    wall_policy : {"reject", "reflect"}
        A move through a wall gets the ``constraints.walls`` penalty (−inf when hard), or
        the particle bounces: it stays at its last free position with its velocity
        reversed (the WallMap protocol exposes no wall normals for a specular bounce).
    resampler : {"systematic", "stratified", "residual", "multinomial"}
    ess_threshold : float
        Resample when ``ESS < ess_threshold · N``.
    roughening : float
        Gordon, Salmond & Smith (1993) roughening constant K: after resampling each
        state component gets ``N(0, (K E_j N^{-1/4})²)`` jitter (``E_j`` its range over the
        particles); 0 disables. The jitter is added to the next propagation's noise, so
        one wall test (and the motion bounds) covers both.
    clip_motion : bool
        True: the propagation clips speed and acceleration to ``limits`` (a projection
        onto the physical set; the speed and acceleration penalties are then no-ops and
        skipped). False: particles move freely and ``constraints.speed`` /
        ``constraints.acceleration`` weigh them (eqs. 21–22 as log-weights).
    estimator : {"auto", "mean", "mode"}
        "auto": the weighted mean, or the dominant mode when the posterior is multimodal.
    mode_bandwidth_m : float
        Cluster scale for the mode search and the multimodality test.
    init_uniform_fraction : float
        Share of initial (and recovery) particles drawn uniformly over the search box
        rather than around the first position fix.
    init_box_margin_m : float
        Search box = anchors' bounding box grown by this, unless ``bounds_xy`` is given
        or the wall map knows its bounds (:func:`~raytrack.tracking.constraints.wall_map_bounds`).
    bounds_xy : ((x_min, y_min), (x_max, y_max)) or None
    recovery_radius_m : float
        Spread of the re-initialisation around the last estimate.
    doppler : DopplerModel or None
        Weighs the per-anchor Doppler shifts given to :meth:`ParticleFilter.step`
        (``doppler_hz=``); None: the filter takes none.
    """

    num_particles: int = 5000
    accel_psd_m2_s3: float = 0.5
    limits: MotionLimits | None = PEDESTRIAN
    constraints: C.ConstraintSet = field(default_factory=C.ConstraintSet)
    wall_policy: WallPolicy = "reject"
    resampler: str = "systematic"
    ess_threshold: float = 0.5
    roughening: float = 0.05
    clip_motion: bool = True
    estimator: Estimator = "auto"
    mode_bandwidth_m: float = 1.0
    init_uniform_fraction: float = 0.2
    init_box_margin_m: float = 5.0
    bounds_xy: tuple[tuple[float, float], tuple[float, float]] | None = None
    recovery_radius_m: float = 3.0
    doppler: DopplerModel | None = None

    def __post_init__(self) -> None:
        if int(self.num_particles) < 1:
            raise InputError(f"num_particles must be >= 1, got {self.num_particles}")
        get_resampler(self.resampler)
        if self.wall_policy not in ("reject", "reflect"):
            raise InputError(f"wall_policy must be 'reject' or 'reflect', got {self.wall_policy!r}")
        if self.estimator not in ("auto", "mean", "mode"):
            raise InputError(f"estimator must be 'auto', 'mean' or 'mode', got {self.estimator!r}")
        if not (0.0 <= self.ess_threshold <= 1.0):
            raise InputError(f"ess_threshold must be in [0, 1], got {self.ess_threshold}")
        if not (0.0 <= self.init_uniform_fraction <= 1.0):
            raise InputError(f"init_uniform_fraction must be in [0, 1], got {self.init_uniform_fraction}")
        for name in ("roughening", "mode_bandwidth_m", "recovery_radius_m", "init_box_margin_m"):
            if not getattr(self, name) >= 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")


# --- the filter --------------------------------------------------------------------------


class ParticleFilter:
    """Constrained particle filter with the streaming ``step`` API.

    Parameters
    ----------
    model : MeasurementModel
    config : ParticleFilterConfig
    rng : numpy.random.Generator
    wall_map : WallMap or None
        None: open space.
    multipath : MultipathTerm or None
        Scores the multipath components given to :meth:`step` (built once per map and
        anchors). The term owns the missed-detection evidence of the anchors it scores, so
        ``model`` must have none (``missed=None``).
    """

    def __init__(
        self,
        model: MeasurementModel,
        config: ParticleFilterConfig | None = None,
        rng: np.random.Generator | None = None,
        wall_map: C.WallMap | None = None,
        multipath: MultipathTerm | None = None,
    ) -> None:
        if rng is None:
            raise InputError("ParticleFilter needs rng (a numpy.random.Generator)")
        if multipath is not None and model.missed is not None:
            raise InputError("a particle filter with a multipath term needs a measurement model without "
                             "missed-detection evidence (missed=None): the term's direct path is that evidence, "
                             "and the TOAs it replaces would count as missed")
        self.multipath = multipath
        self.model = model
        self.config = config or ParticleFilterConfig()
        self.rng = rng
        self.wall_map: C.WallMap = C.OpenSpace() if wall_map is None else wall_map
        self._resample = get_resampler(self.config.resampler)
        self.particles: np.ndarray | None = None
        self.log_weights: np.ndarray | None = None
        self.time_s: float | None = None
        self.estimate: np.ndarray | None = None
        self._jitter: np.ndarray | None = None
        self._adaptive: AdaptiveState = model.initial_state()
        self._bands: np.ndarray | None = None  # each particle's receiver bandwidth, with a bandwidth model

    @property
    def band_share(self) -> np.ndarray | None:
        """Posterior share of each receiver bandwidth of the traced map (None without a bandwidth model)."""
        if self._bands is None:
            return None
        return band_share(self._bands, self.weights, self.model.num_band_hypotheses)

    @property
    def bands(self) -> np.ndarray | None:
        """``(N,)`` each particle's receiver bandwidth (an index of the map's; None without a bandwidth model)."""
        return None if self._bands is None else self._bands.copy()

    def draw_bands(self, n: int) -> np.ndarray | None:
        """Fresh particles' bandwidths from the model's prior (None without a bandwidth model)."""
        band = self.model.band
        if band is None:
            return None
        density = self.model.toa_density
        assert isinstance(density, BandMaps)  # checked by the measurement model
        return band.draw(self.rng, n, density.num_hypotheses, density.start)

    @property
    def adaptive_state(self) -> AdaptiveState:
        """The robust likelihood's current outlier weights and dropout rates (read-only)."""
        return self._adaptive

    # -- helpers --------------------------------------------------------------------------

    @property
    def weights(self) -> np.ndarray:
        """``(N,)`` normalised weights of the current particles."""
        assert self.log_weights is not None
        return normalise_log_weights(self.log_weights)[0]

    def search_box(self) -> np.ndarray:
        """``(2, 2)`` box of the uniform initialisation."""
        if self.config.bounds_xy is not None:
            return np.asarray(self.config.bounds_xy, dtype=np.float64)
        bounds = C.wall_map_bounds(self.wall_map)
        if bounds is not None:
            return bounds
        a = self.model.anchors_m[:, :2]
        m = self.config.init_box_margin_m
        return np.array([a.min(axis=0) - m, a.max(axis=0) + m])

    def _velocity_prior_sigma(self) -> float:
        """Standard deviation (m/s) per component of a fresh particle's velocity."""
        return 1.0 if self.config.limits is None else self.config.limits.v_max_m_s / 3.0

    def _random_velocities(self, n: int) -> np.ndarray:
        v = self._velocity_prior_sigma() * self.rng.standard_normal((n, 2))
        return v if self.config.limits is None else clip_norm(v, self.config.limits.v_max_m_s)

    def _spawn(self, centre: np.ndarray | None, sigma_m: float,
               doppler: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        n = int(self.config.num_particles)
        xy, log_q = sample_free_space(
            self.rng, n, self.wall_map, self.search_box(), centre, sigma_m, self.config.init_uniform_fraction
        )
        if doppler is None:
            return np.hstack([xy, self._random_velocities(n)]), -log_q  # importance weight prior/proposal
        assert self.config.doppler is not None  # velocities the shifts propose, weighed back to the prior
        lim = self.config.limits
        v, log_w = sample_velocities(self.rng, xy, doppler, self.model.anchors_m, self.model.height_m,
                                     self.config.doppler, self._velocity_prior_sigma(),
                                     None if lim is None else lim.v_max_m_s)
        return np.hstack([xy, v]), log_w - log_q

    def initialise(self, particles: np.ndarray, time_s: float, log_weights: np.ndarray | None = None,
                   bands: np.ndarray | None = None) -> None:
        """Start from a given particle set (a known prior) instead of the first epoch's measurements.

        Parameters
        ----------
        particles : (N, 4) float64
        time_s : float
            Time of the prior; the next :meth:`step` must be later.
        log_weights : (N,) float64, optional
            Default uniform.
        bands : (N,) int, optional
            The particles' receiver bandwidths (with a bandwidth model); default drawn from its prior.
        """
        states = np.array(particles, dtype=np.float64).reshape(-1, STATE_DIM)
        lw = np.zeros(len(states)) if log_weights is None else np.asarray(log_weights, dtype=np.float64).reshape(-1)
        if len(lw) != len(states) or not np.isfinite(lw).any() or not np.all(np.isfinite(states)):
            raise InputError("initialise: particles must be finite (N, 4) with N log-weights, not all -inf")
        if bands is not None:
            if self.model.band is None:
                raise InputError("initialise: bands given, but the measurement model has no bandwidth hypotheses")
            b = np.asarray(bands, dtype=np.int64).reshape(-1)
            if len(b) != len(states) or b.min(initial=0) < 0 or b.max(initial=0) >= self.model.num_band_hypotheses:
                raise InputError(f"initialise: bands must be N = {len(states)} indices below "
                                 f"{self.model.num_band_hypotheses}")
        self.particles, self.log_weights = states, lw - normalise_log_weights(lw)[1]
        # drawn only when not given: a prior's bands must not move the filter's random stream
        self._bands = self.draw_bands(len(states)) if bands is None else b.copy()
        self.time_s = float(time_s)
        self._jitter = None
        self.estimate = self.weights @ states

    def _roughening_sigma(self) -> np.ndarray | None:
        """``(4,)`` jitter of Gordon et al.'s roughening for the current (resampled) particles."""
        K = self.config.roughening
        assert self.particles is not None
        n = len(self.particles)
        if K <= 0 or n < 2:
            return None
        spread = np.array([c.max() - c.min() for c in self.particles.T])  # per column: faster than axis=0
        return K * spread * n ** (-1.0 / STATE_DIM)

    def _multipath_log_weights(self, states: np.ndarray, components: MultipathEpoch | None,
                               prior_weights: np.ndarray | None) -> np.ndarray | float:
        """The multipath term of this epoch's components (0 without), given the bandwidths' prior share
        (``states``' normalised prior weights; None: equal)."""
        if components is None:
            return 0.0
        assert self.multipath is not None
        share = None
        if self._bands is not None:
            w = np.full(len(self._bands), 1.0 / len(self._bands)) if prior_weights is None else prior_weights
            share = band_share(self._bands, w, self.model.num_band_hypotheses)
        return self.multipath.epoch_log_likelihood(states[:, :2], components.components, components.anchors, share)

    def _doppler_log_weights(self, states: np.ndarray, doppler_hz: np.ndarray | None) -> np.ndarray | float:
        """The Doppler term of this epoch's shifts (0 without any)."""
        if doppler_hz is None:
            return 0.0
        assert self.config.doppler is not None
        return doppler_log_likelihood(states, doppler_hz, self.model.anchors_m, self.model.height_m, self.config.doppler)

    def _recover(self, time_s: float, toa: np.ndarray, rss: np.ndarray | None, arrivals: np.ndarray | None,
                 likelihood: ToaLikelihood | None, components: MultipathEpoch | None,
                 doppler: np.ndarray | None) -> EpochTerms | None:
        # around the last estimate (the epoch may be the outlier), else this epoch's fix, else
        # anywhere; the uniform share of the proposal covers a track that was truly lost
        fix = None if self.estimate is not None else position_fix(toa, self.model)
        centre = self.estimate[:2] if self.estimate is not None else (None if fix is None else fix.xy_m)
        where = "free space" if centre is None else f"({centre[0]:.2f}, {centre[1]:.2f}) m"
        msg = (
            f"particle filter: every one of the {self.config.num_particles} hypotheses was ruled out at "
            f"t = {time_s:.3f} s (likelihood and constraints); re-initialised around {where}"
        )
        warnings.warn(msg, RuntimeWarning, stacklevel=3)
        logger.warning(msg)
        states, lw0 = self._spawn(centre, self.config.recovery_radius_m, doppler)
        self._bands = self.draw_bands(len(states))
        lw_meas, terms = measurement_terms(self.model, self.config.constraints, states, toa, rss, arrivals,
                                           likelihood, self._adaptive, self._bands)
        prior = normalise_log_weights(lw0)[0] if np.isfinite(lw0).any() else None
        lw = lw0 + lw_meas + self._multipath_log_weights(states, components, prior)
        lw = lw + self._doppler_log_weights(states, doppler)
        if not np.isfinite(lw).any():  # the epoch itself is inconsistent: keep the spread prior
            lw = np.where(np.isfinite(lw0), lw0, 0.0)
            terms = None
        self.particles, self.log_weights = states, lw
        self._jitter = None
        return terms

    # -- the step -------------------------------------------------------------------------

    def step(
        self,
        time_s: float,
        toa_s: np.ndarray,
        rss_dbm: np.ndarray | None = None,
        arrivals_s: np.ndarray | None = None,
        likelihood: ToaLikelihood | None = None,
        components: MultipathEpoch | None = None,
        doppler_hz: np.ndarray | None = None,
    ) -> StepResult:
        """Advance to ``time_s`` and use one epoch of measurements.

        Parameters
        ----------
        time_s : float
            Strictly after the previous step.
        toa_s : (M,) float64
            First-arrival one-way flight times, NaN = missing.
        rss_dbm : (M,) float64 or None
        arrivals_s : (M, K) float64 or None
            Later (reflected) arrivals per anchor for the ordering constraint (eq. 19).
        likelihood : ToaLikelihood, optional
            This epoch's TOA density (e.g. a learned one from this epoch's CIR features)
            instead of the model's; the model itself is never changed.
        components : MultipathEpoch, optional
            This epoch's multipath components, scored by the filter's multipath term in
            place of the first-path TOA of their anchors (``toa_s`` of those is ignored).
        doppler_hz : (M,) float64, optional
            Each anchor's measured Doppler shift in Hz (positive when approaching), NaN =
            none; weighed by ``config.doppler``.
        """
        toa = np.asarray(toa_s, dtype=np.float64).reshape(-1)
        rss = None if rss_dbm is None else np.asarray(rss_dbm, dtype=np.float64).reshape(-1)
        if len(toa) != self.model.num_anchors:
            raise InputError(f"toa_s has {len(toa)} entries for {self.model.num_anchors} anchors")
        if self.time_s is not None and not time_s > self.time_s:
            raise InputError(f"time must increase: got {time_s} s after {self.time_s} s")
        arrivals = None if arrivals_s is None else np.asarray(arrivals_s, dtype=np.float64).reshape(len(toa), -1)
        if components is not None:
            if self.multipath is None:
                raise InputError("step got multipath components but the filter has no multipath term")
            toa = components.without_first_paths(toa)  # the term covers their direct paths
        doppler = epoch_shifts_hz(doppler_hz, self.model.num_anchors, self.config.doppler)
        num_toa = int(np.isfinite(toa).sum() + (0 if rss is None or self.model.rss is None else np.isfinite(rss).sum()))
        num_used = num_toa + (0 if components is None else components.components.num_cirs)

        initialised = self.particles is None
        if initialised:
            fix = position_fix(toa, self.model)
            sigma = 1.0 if fix is None else max(1.0, 3.0 * float(np.sqrt(np.trace(fix.covariance_m2))))
            states, lw = self._spawn(None if fix is None else fix.xy_m, sigma, doppler)
            self._bands = self.draw_bands(len(states))
        else:
            assert self.particles is not None and self.log_weights is not None and self.time_s is not None
            states, lw_move = move_particles(
                self.particles, time_s - self.time_s, self.config, self.rng, self.wall_map, self._jitter
            )
            self._jitter = None
            lw = self.log_weights + lw_move
            if self._bands is not None:
                assert self.model.band is not None
                self._bands = self.model.band.jump(self.rng, self._bands, self.model.num_band_hypotheses)
        lw[np.isnan(lw)] = -np.inf
        w_prior, log_prior_norm = normalise_log_weights(lw) if np.isfinite(lw).any() else (None, -np.inf)
        level_ll = wall_ll = None
        terms = innovated = discounted = pick = links = None
        if num_used or self.model.missed is not None or components is not None:
            # the multipath term needs only the prior: its compiled kernels run while the first paths are scored
            pending = None if components is None else worker_pool("raytrack-multipath", 1).submit(
                self._multipath_log_weights, states, components, w_prior)
            lw_meas, terms = measurement_terms(self.model, self.config.constraints, states, toa, rss, arrivals,
                                               likelihood, self._adaptive, self._bands)
            adaptive = [m for m in (self.model.noise, self.model.wall) if m is not None]
            if adaptive and likelihood is None and num_toa and w_prior is not None:
                # the levels are scored on the TOA part: the multipath term has no noise level
                pick = self._resample(w_prior, self.rng, min(max(m.subsample for m in adaptive), len(lw)))
                bands = None if self._bands is None else self._bands[pick]
                drawn = states[pick]
                links = epoch_links(self.model, drawn[:, :2], toa, rss, None, self._adaptive)  # both scorings'
                if self.model.noise is not None:
                    level_ll = noise_level_log_likelihood(self.model, self.config.constraints, drawn, toa, rss,
                                                          arrivals, self._adaptive, lw_meas[pick], bands=bands,
                                                          links=links)
                if self.model.wall is not None:
                    wall_ll = noise_level_log_likelihood(self.model, self.config.constraints, drawn, toa, rss,
                                                         arrivals, self._adaptive, lw_meas[pick], "wall_index", bands,
                                                         links)
            power = 1.0
            if self.model.evidence is not None and self._adaptive.innovations is not None and num_toa \
                    and w_prior is not None:
                power = evidence_power(self.model.evidence, self._adaptive.innovations)  # from epochs before this
                if pick is None:  # equally weighted prior draws: the levels' own when they were scored
                    pick = self._resample(w_prior, self.rng, min(self.model.evidence.subsample, len(lw)))
                # the levels' draws when they were scored: their ranges are computed
                innovated = adapt_evidence_power(self.model, self._adaptive, states[pick, :2], toa,
                                                 None if links is None else links.ranges_m)
                if power < 1.0:
                    discounted = (1.0 - power) * lw_meas  # what the power held back: the likelihood below has it
            lw = lw + power * lw_meas + (0.0 if pending is None else pending.result())
            lw[np.isnan(lw)] = -np.inf
        if doppler is not None:
            lw = lw + self._doppler_log_weights(states, doppler)
            num_used += int(np.isfinite(doppler).sum())
        self.particles, self.log_weights = states, lw

        recovered = not np.isfinite(lw).any()
        if recovered:
            terms = self._recover(time_s, toa, rss, arrivals, likelihood, components, doppler)
        assert self.particles is not None and self.log_weights is not None
        w, log_norm = normalise_log_weights(self.log_weights)
        # log p(z_k | z_1:k−1) ≈ log Σ_i w̄_i p(z_k | x_i): posterior over prior normaliser, at full power
        if discounted is not None and not recovered:
            log_norm_full = normalise_log_weights(np.where(np.isfinite(lw), lw + discounted, -np.inf))[1]
        else:
            log_norm_full = log_norm
        log_lik = float(log_norm_full - log_prior_norm) if not recovered and terms is not None else float("nan")
        self.log_weights = self.log_weights - log_norm
        if terms is not None:
            self._adaptive = adapt_state(self.model, self._adaptive, terms, w)
        if innovated is not None and not recovered and innovated.innovations is not None:
            assert self.model.evidence is not None and w_prior is not None
            memory = remember_gain(self.model.evidence, innovated.innovations, position_spread_m2(states, w_prior),
                                   position_spread_m2(self.particles, w))
            self._adaptive = replace(self._adaptive, innovations=memory)
        if level_ll is not None and not recovered:
            self._adaptive = adapt_noise_level(self.model, self._adaptive, level_ll)
        if wall_ll is not None and not recovered:
            self._adaptive = adapt_wall_index(self.model, self._adaptive, wall_ll)

        state, cov, multimodal = self._estimate(w)
        ess = effective_sample_size(w)
        if ess < self.config.ess_threshold * len(w):
            idx = self._resample(w, self.rng, len(w))
            self.particles = self.particles[idx]
            if self._bands is not None:
                self._bands = self._bands[idx]
            self.log_weights = np.full(len(idx), -np.log(len(idx)))
            self._jitter = self._roughening_sigma()  # applied with the next propagation
        self.time_s = float(time_s)
        self.estimate = state
        return StepResult(
            self.time_s, state, cov, ess=ess, num_used=num_used, recovered=recovered,
            multimodal=multimodal, initialised=initialised, log_likelihood=log_lik,
        )

    def _estimate(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """A point in free space, its spread and whether the posterior was split (see :meth:`_summary`)."""
        state, cov, split = self._summary(w)
        if not self.wall_map.contains(state[None, :2])[0]:
            # the mean of a cloud wrapped around a wall's end can lie inside it: report the
            # nearest hypothesis instead (every particle is in free space)
            xy = self.particles[:, :2]
            near = int(np.argmin((xy[:, 0] - state[0]) ** 2 + (xy[:, 1] - state[1]) ** 2 + np.where(w > 0, 0.0, np.inf)))
            state = np.r_[xy[near], state[2:]]
            _, cov = weighted_moments(self.particles, w, about=state)
        return state, cov, split

    def _summary(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Weighted mean and spread, or the dominant mode's mean when the posterior is split."""
        assert self.particles is not None
        mean, cov = weighted_moments(self.particles, w)
        if self.config.estimator == "mean":
            return mean, cov, False
        xy = self.particles[:, :2]
        bw = self.config.mode_bandwidth_m
        if self.config.estimator == "auto" and cov[0, 0] + cov[1, 1] < bw**2:
            return mean, cov, False  # all the mass within about a bandwidth: one mode
        centre, share = dominant_mode(xy, w, bw)
        split = share < 0.9 and float(np.linalg.norm(centre - mean[:2])) > bw
        if self.config.estimator == "auto" and not split:
            return mean, cov, False
        ws = w * ((xy[:, 0] - centre[0]) ** 2 + (xy[:, 1] - centre[1]) ** 2 <= (1.5 * bw) ** 2)
        if not ws.sum() > 0:
            return mean, cov, False
        state = ws @ self.particles / ws.sum()
        # report the spread about the reported state over all particles: honest when split
        _, cov = weighted_moments(self.particles, w, about=state)
        return state, cov, split
