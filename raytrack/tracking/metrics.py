"""Track quality: accuracy, physical plausibility and uncertainty calibration.

Accuracy: RMSE, median, p90/p95 and maximum horizontal error. Plausibility: the largest
step-to-step jump, the share of steps whose implied speed exceeds ``v_max`` and how often
the estimated path crosses a wall. Calibration: NEES (Bar-Shalom, Li & Kirubarajan 2001,
§5.4) and the share of true positions inside the 95 % error ellipse.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.special import chdtri

from raytrack.errors import InputError
from raytrack.tracking.constraints import WallMap


def position_errors_m(est_xy: np.ndarray, true_xy: np.ndarray) -> np.ndarray:
    """``(T,)`` horizontal distances between ``(T, 2)`` estimates and truth."""
    est = np.asarray(est_xy, dtype=np.float64)[:, :2]
    true = np.asarray(true_xy, dtype=np.float64)[:, :2]
    if est.shape != true.shape:
        raise InputError(f"estimates {est.shape} and truth {true.shape} must have the same shape")
    return np.linalg.norm(est - true, axis=1)


def step_jumps_m(est_xy: np.ndarray) -> np.ndarray:
    """``(T-1,)`` distances between consecutive estimates."""
    return np.linalg.norm(np.diff(np.asarray(est_xy, dtype=np.float64)[:, :2], axis=0), axis=1)


def implied_speeds_m_s(est_xy: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """``(T-1,)`` speeds implied by consecutive estimates."""
    return step_jumps_m(est_xy) / np.diff(np.asarray(times_s, dtype=np.float64))


def path_wall_crossings(est_xy: np.ndarray, wall_map: WallMap) -> int:
    """Number of consecutive-estimate segments that cross a wall (``WallMap.crosses_wall``)."""
    xy = np.asarray(est_xy, dtype=np.float64)[:, :2]
    if len(xy) < 2:
        return 0
    return int(np.count_nonzero(wall_map.crosses_wall(xy[:-1], xy[1:])))


def nees(errors: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared ``eᵀ P⁻¹ e`` per step.

    Parameters
    ----------
    errors : (T, d) float64
        Estimate minus truth.
    covariances : (T, d, d) float64

    Returns
    -------
    (T,) float64; inf where a covariance is not positive definite.
    """
    e = np.asarray(errors, dtype=np.float64)
    P = np.asarray(covariances, dtype=np.float64)
    out = np.full(len(e), np.inf)
    for k in range(len(e)):  # T small solves
        try:
            out[k] = float(e[k] @ cho_solve(cho_factor(P[k]), e[k]))
        except np.linalg.LinAlgError:
            pass
    return out


def nees_bounds(dof: int, num_runs: int = 1, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided χ² acceptance interval of the NEES averaged over ``num_runs`` independent runs.

    ``num_runs · mean NEES ~ χ²(num_runs · dof)`` for a consistent filter.
    """
    alpha = 1.0 - confidence
    n = num_runs * dof
    # chdtri(k, q) is χ²_k's upper quantile: scipy.special's, without scipy.stats' import cost
    return float(chdtri(n, 1 - alpha / 2) / num_runs), float(chdtri(n, alpha / 2) / num_runs)


def ellipse_coverage(errors_xy: np.ndarray, covariances_xy: np.ndarray, probability: float = 0.95) -> float:
    """Share of steps whose true position lies inside the ``probability`` error ellipse."""
    return float(np.mean(nees(errors_xy, covariances_xy) <= -2.0 * np.log1p(-probability)))  # χ²₂ quantile


@dataclass(frozen=True, slots=True)
class TrackMetrics:
    """Summary of one track against the truth (metres, seconds).

    ``nees_mean`` and ``coverage_95`` are NaN without covariances; ``wall_crossings`` is
    −1 without a wall map; ``frac_over_speed`` is NaN without ``v_max``.
    """

    num_steps: int
    rmse_m: float
    median_m: float
    p90_m: float
    p95_m: float
    max_m: float
    max_jump_m: float
    frac_over_speed: float
    wall_crossings: int
    nees_mean: float
    coverage_95: float

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


def track_metrics(
    est_xy: np.ndarray,
    true_xy: np.ndarray,
    times_s: np.ndarray,
    *,
    v_max_m_s: float | None = None,
    wall_map: WallMap | None = None,
    covariances: np.ndarray | None = None,
) -> TrackMetrics:
    """All metrics of a track.

    Parameters
    ----------
    est_xy, true_xy : (T, 2) float64
        (``(T, 4)`` states are accepted; the position part is used.)
    times_s : (T,) float64
    v_max_m_s : float, optional
    wall_map : WallMap, optional
    covariances : (T, 2, 2) or (T, 4, 4) float64, optional
        Only the position block is used.
    """
    err = position_errors_m(est_xy, true_xy)
    if len(err) == 0:
        raise InputError("cannot score an empty track")
    jumps = step_jumps_m(est_xy)
    over = float("nan")
    if v_max_m_s is not None:
        over = float(np.mean(implied_speeds_m_s(est_xy, times_s) > v_max_m_s)) if len(jumps) else 0.0
    nees_mean = coverage = float("nan")
    if covariances is not None:
        P = np.asarray(covariances, dtype=np.float64)[:, :2, :2]
        e = np.asarray(est_xy, dtype=np.float64)[:, :2] - np.asarray(true_xy, dtype=np.float64)[:, :2]
        nees_mean = float(np.mean(nees(e, P)))
        coverage = ellipse_coverage(e, P)
    return TrackMetrics(
        num_steps=len(err),
        rmse_m=float(np.sqrt(np.mean(err**2))),
        median_m=float(np.median(err)),
        p90_m=float(np.percentile(err, 90)),
        p95_m=float(np.percentile(err, 95)),
        max_m=float(err.max()),
        max_jump_m=float(jumps.max()) if len(jumps) else 0.0,
        frac_over_speed=over,
        wall_crossings=-1 if wall_map is None else path_wall_crossings(est_xy, wall_map),
        nees_mean=nees_mean,
        coverage_95=coverage,
    )
