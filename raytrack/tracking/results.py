"""What a tracker reports: the per-epoch :class:`StepResult` and the stacked :class:`TrackResult`.

Kept apart from the filters and the runner so that both import it and neither imports
the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raytrack.errors import InputError

FLAG_UPDATED = 1
"""At least one measurement was used this epoch."""
FLAG_RECOVERED = 2
"""The particle weights collapsed and the filter re-initialised (see the log)."""
FLAG_MULTIMODAL = 4
"""The posterior looked multimodal; the state is the dominant mode."""
FLAG_INITIALISED = 8
"""The filter (re)started from this epoch's measurements."""
FLAG_GATED = 16
"""At least one measurement was rejected as an outlier by the innovation gate."""


@dataclass(frozen=True, slots=True)
class StepResult:
    """One epoch of a tracker's output.

    Attributes
    ----------
    time_s : float
    state : (4,) float64
        ``[x, y, vx, vy]`` estimate (m, m/s).
    covariance : (4, 4) float64
        Its error covariance (for a particle filter, the spread about ``state``).
    ess : float
        Effective sample size before resampling; NaN for Kalman filters.
    num_used : int
        Scalar measurements used.
    recovered, multimodal, initialised : bool
    num_gated : int
        Measurements rejected by the innovation gate.
    log_likelihood : float
        ``log p(z_k | z_1:k−1)``, the epoch's predictive log-likelihood: the particle
        filter's log weight normaliser (a density over TOA in seconds), a Kalman filter's
        ``log N(y; 0, S)`` of its innovation (over its own units: ranges in m, RSS in
        dB). NaN where nothing was used. Summed over a track it compares models of one
        kind on the same data.
    nis : float
        Kalman filters: the normalised innovation squared ``yᵀ S⁻¹ y`` of the
        measurements used (χ² with their count as degrees of freedom when the filter is
        consistent); NaN otherwise.
    """

    time_s: float
    state: np.ndarray
    covariance: np.ndarray
    ess: float = float("nan")
    num_used: int = 0
    recovered: bool = False
    multimodal: bool = False
    initialised: bool = False
    num_gated: int = 0
    log_likelihood: float = float("nan")
    nis: float = float("nan")

    @property
    def flags(self) -> int:
        """Bitmask of the ``FLAG_*`` constants."""
        return (
            FLAG_UPDATED * (self.num_used > 0)
            | FLAG_RECOVERED * self.recovered
            | FLAG_MULTIMODAL * self.multimodal
            | FLAG_INITIALISED * self.initialised
            | FLAG_GATED * (self.num_gated > 0)
        )


@dataclass(frozen=True, slots=True)
class TrackResult:
    """A whole track.

    Attributes
    ----------
    times_s : (T,) float64
    states : (T, 4) float64
    covariances : (T, 4, 4) float64
    ess : (T,) float64
        NaN for Kalman filters.
    num_used : (T,) int64
    flags : (T,) int64
        Bitmask of the ``FLAG_*`` constants per epoch.
    log_likelihood : (T,) float64
        Per-epoch predictive log-likelihood (NaN where not computed).
    """

    times_s: np.ndarray
    states: np.ndarray
    covariances: np.ndarray
    ess: np.ndarray
    num_used: np.ndarray
    flags: np.ndarray
    log_likelihood: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = len(self.times_s)
        if self.log_likelihood is None:
            object.__setattr__(self, "log_likelihood", np.full(t, np.nan))
        shapes = {"log_likelihood": (t,), "states": (t, 4), "covariances": (t, 4, 4), "ess": (t,), "num_used": (t,), "flags": (t,)}
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise InputError(f"TrackResult.{name} must be {shape}, got {np.shape(getattr(self, name))}")

    def __len__(self) -> int:
        return len(self.times_s)

    @property
    def positions_m(self) -> np.ndarray:
        """``(T, 2)`` estimated positions."""
        return self.states[:, :2]

    @property
    def recovered(self) -> np.ndarray:
        """``(T,) bool``: epochs where the filter recovered from a weight collapse."""
        return (self.flags & FLAG_RECOVERED) != 0

    @property
    def multimodal(self) -> np.ndarray:
        """``(T,) bool``: epochs reported as the dominant mode of a multimodal posterior."""
        return (self.flags & FLAG_MULTIMODAL) != 0

    @classmethod
    def from_steps(cls, steps: list[StepResult]) -> TrackResult:
        """Stack streaming results."""
        return cls(
            times_s=np.array([s.time_s for s in steps], dtype=np.float64),
            states=np.array([s.state for s in steps], dtype=np.float64).reshape(-1, 4),
            covariances=np.array([s.covariance for s in steps], dtype=np.float64).reshape(-1, 4, 4),
            ess=np.array([s.ess for s in steps], dtype=np.float64),
            num_used=np.array([s.num_used for s in steps], dtype=np.int64),
            flags=np.array([s.flags for s in steps], dtype=np.int64),
            log_likelihood=np.array([s.log_likelihood for s in steps], dtype=np.float64),
        )
