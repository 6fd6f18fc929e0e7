"""Physics-informed trackers: motion, measurements, constraints, filters, bounds, metrics.

Stages, each in its own module:

* :mod:`~raytrack.tracking.motion` — constant-velocity model (seed eq. 13) and motion bounds.
* :mod:`~raytrack.tracking.noise` — TOA/RSS noise models (eqs. 9, 16) and their densities.
* :mod:`~raytrack.tracking.likelihood` — the likelihood seam: ``ToaLikelihood``,
  ``LosPrior``, ``DetectionPrior``; the default mixture; outlier and missed-detection models.
* :mod:`~raytrack.tracking.measurement` — the measurement model (eq. 36), one epoch's
  log-likelihood and least-squares position fixes.
* :mod:`~raytrack.tracking.adaptation` — online EM of the outlier weights and dropout rates.
* :mod:`~raytrack.tracking.los` — map-aware line of sight (a ``LosPrior``).
* :mod:`~raytrack.tracking.tracedmap` — the traced first-arrival density (all three protocols).
* :mod:`~raytrack.tracking.constraints` — speed of light, multipath ordering, path loss,
  speed/acceleration, Snell reflection and wall constraints (eqs. 17–28); the ``WallMap``
  protocol.
* :mod:`~raytrack.tracking.kalman` — KF, EKF, UKF (eqs. 29–36); ``kf_predict`` /
  ``kf_update`` take FilterPy's argument order (``update(x, P, z, R, H)``).
* :mod:`~raytrack.tracking.interop` — Stone Soup's state order ``[x, vx, y, vy]`` and back.
* :mod:`~raytrack.tracking.particle` — constrained particle filter (eqs. 37–41).
* :mod:`~raytrack.tracking.particle_weights` — its measurement log-weights (eq. 40).
* :mod:`~raytrack.tracking.particle_motion` — its move: CV propagation and the walls (eqs. 13, 21–22, 25).
* :mod:`~raytrack.tracking.resampling` — systematic, stratified, residual, multinomial.
* :mod:`~raytrack.tracking.bounds` — static CRLB and posterior CRLB.
* :mod:`~raytrack.tracking.metrics` — accuracy, plausibility and calibration metrics.
* :mod:`~raytrack.tracking.results` — ``StepResult``, ``TrackResult``.
* :mod:`~raytrack.tracking.runner` — the tracker factory ``make_tracker``, batch ``run_filter``.
* :mod:`~raytrack.tracking.postprocess` — ``project_track``, the same for every tracker.
* :mod:`~raytrack.tracking.csvio` — the CSV files of ``raytrack track``.
"""

from __future__ import annotations

from raytrack.tracking.bounds import PosteriorBound, crlb_rmse_m, posterior_crlb, rss_fim, toa_fim
from raytrack.tracking.constraints import ConstraintSet, OpenSpace, Penalty, WallMap
from raytrack.tracking.kalman import (
    ExtendedKalmanFilter,
    KalmanConfig,
    KalmanFilter,
    UnscentedKalmanFilter,
    ekf_update,
    kf_predict,
    kf_update,
    ukf_predict,
    ukf_update,
)
from raytrack.tracking.interop import (
    covariance_from_stonesoup_order,
    covariance_to_stonesoup_order,
    from_stonesoup_order,
    to_stonesoup_order,
)
from raytrack.tracking.los import FloorPlanLos
from raytrack.tracking.likelihood import (
    DetectionPrior,
    LosPrior,
    MissedDetectionModel,
    MixtureLikelihood,
    OutlierModel,
    ToaLikelihood,
)
from raytrack.tracking.measurement import AdaptiveState, MeasurementModel, PositionFix, epoch_log_likelihood, position_fix
from raytrack.tracking.noise import RssModel, ToaModel
from raytrack.tracking.metrics import TrackMetrics, nees, nees_bounds, track_metrics
from raytrack.tracking.motion import PEDESTRIAN, PRESETS, VEHICLE, MotionLimits, MotionPreset, cv_process_noise, cv_transition
from raytrack.tracking.particle import ParticleFilter, ParticleFilterConfig
from raytrack.tracking.resampling import (
    effective_sample_size,
    multinomial_resample,
    residual_resample,
    stratified_resample,
    systematic_resample,
)
from raytrack.tracking.postprocess import project_track
from raytrack.tracking.results import StepResult, TrackResult
from raytrack.tracking.runner import make_tracker, run_filter
from raytrack.tracking.tracedmap import TracedBiasMap

__all__ = [
    "PEDESTRIAN",
    "PRESETS",
    "VEHICLE",
    "AdaptiveState",
    "DetectionPrior",
    "LosPrior",
    "MissedDetectionModel",
    "MixtureLikelihood",
    "MotionPreset",
    "OutlierModel",
    "ToaLikelihood",
    "TracedBiasMap",
    "epoch_log_likelihood",
    "project_track",
    "ConstraintSet",
    "ExtendedKalmanFilter",
    "FloorPlanLos",
    "KalmanConfig",
    "KalmanFilter",
    "MeasurementModel",
    "MotionLimits",
    "OpenSpace",
    "ParticleFilter",
    "ParticleFilterConfig",
    "Penalty",
    "PositionFix",
    "PosteriorBound",
    "RssModel",
    "StepResult",
    "ToaModel",
    "TrackMetrics",
    "TrackResult",
    "UnscentedKalmanFilter",
    "WallMap",
    "covariance_from_stonesoup_order",
    "covariance_to_stonesoup_order",
    "crlb_rmse_m",
    "cv_process_noise",
    "cv_transition",
    "effective_sample_size",
    "ekf_update",
    "from_stonesoup_order",
    "kf_predict",
    "kf_update",
    "make_tracker",
    "multinomial_resample",
    "nees",
    "nees_bounds",
    "position_fix",
    "posterior_crlb",
    "residual_resample",
    "rss_fim",
    "run_filter",
    "stratified_resample",
    "systematic_resample",
    "to_stonesoup_order",
    "toa_fim",
    "track_metrics",
    "ukf_predict",
    "ukf_update",
]
