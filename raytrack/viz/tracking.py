"""Tracking results over time: truth, estimates with their uncertainty, particles, scalars.

Every epoch starts with :func:`set_epoch`, which sets both timelines: ``step`` (a
sequence, one per epoch) and ``time`` (a duration in seconds). Each call below then logs
at that time. Whole series known in advance go in one message with :func:`send_series`.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping

import numpy as np
import rerun as rr

from raytrack.errors import InputError
from raytrack.viz.recording import entity_path

CHI2_95_2DOF = 5.991464547107979
"""95 % quantile of the χ² distribution with 2 degrees of freedom (−2 ln 0.05)."""

TRUTH_COLOR = (255, 255, 255, 255)
ESTIMATOR_COLORS: dict[str, tuple[int, int, int, int]] = {
    "pf": (255, 120, 40, 255),
    "ekf": (40, 160, 255, 255),
    "ukf": (150, 90, 255, 255),
    "kf": (40, 200, 200, 255),
    "ls": (200, 200, 60, 255),
}
"""Colour per estimator name; others get a stable colour from their name."""

WEIGHT_RADIUS_M = (0.02, 0.08)
"""Radius of a particle of (near-)zero weight and of the heaviest particle."""

# Weight colormap (dark blue → teal → yellow), as piecewise-linear RGB control points.
_WEIGHT_STOPS = np.array([0.0, 0.5, 1.0])
_WEIGHT_RGB = np.array([[40, 30, 120], [30, 160, 150], [250, 230, 40]], dtype=np.float64)


def set_epoch(recording: rr.RecordingStream, step: int, time_s: float) -> None:
    """Set the ``step`` (sequence) and ``time`` (duration, seconds) timelines."""
    if not np.isfinite(time_s):
        raise InputError(f"epoch {step}: time_s must be finite, got {time_s}")
    recording.set_time("step", sequence=int(step))
    recording.set_time("time", duration=float(time_s))


def estimator_color(name: str) -> tuple[int, int, int, int]:
    """RGBA of an estimator (:data:`ESTIMATOR_COLORS`, else derived from the name's CRC)."""
    if name in ESTIMATOR_COLORS:
        return ESTIMATOR_COLORS[name]
    h = zlib.crc32(name.encode())
    return (80 + h % 176, 80 + (h >> 8) % 176, 80 + (h >> 16) % 176, 255)


def _point(position_m: np.ndarray, what: str) -> np.ndarray:
    p = np.asarray(position_m, dtype=np.float64).reshape(-1)
    if p.shape == (2,):
        p = np.append(p, 0.0)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"{what}: position_m must be 3 finite numbers, got {position_m!r}")
    return p


def log_truth_style(recording: rr.RecordingStream) -> None:
    """Log the truth's colour and radius once, as static data (positions then go alone)."""
    recording.log("world/truth", rr.Points3D.from_fields(colors=TRUTH_COLOR, radii=0.1), static=True)
    recording.log("floorplan/truth", rr.Points2D.from_fields(colors=TRUTH_COLOR, radii=0.12), static=True)


def log_truth(recording: rr.RecordingStream, position_m: np.ndarray, *, styled: bool = True) -> None:
    """Log the true position: ``world/truth`` and ``floorplan/truth``.

    Parameters
    ----------
    position_m : (3,) float64
    styled : bool
        Also log colour and radius; False after :func:`log_truth_style` (a recording then
        holds the style once instead of once per epoch).
    """
    p = _point(position_m, "truth")
    if styled:
        recording.log("world/truth", rr.Points3D(p[None], colors=TRUTH_COLOR, radii=0.1))
        recording.log("floorplan/truth", rr.Points2D(p[None, :2], colors=TRUTH_COLOR, radii=0.12))
    else:
        recording.log("world/truth", rr.Points3D.from_fields(positions=p[None]))
        recording.log("floorplan/truth", rr.Points2D.from_fields(positions=p[None, :2]))


def ellipse_xy(mean_xy: np.ndarray, covariance_xy: np.ndarray, *, chi2: float = CHI2_95_2DOF,
               num_points: int = 65) -> np.ndarray:
    """``(num_points, 2)`` closed outline of the confidence ellipse
    ``(x − μ)ᵀ Σ⁻¹ (x − μ) = chi2`` (95 % for 2-D Gaussian at the default).

    With Σ = V Λ Vᵀ the outline is x = μ + V √(chi2 Λ) [cos t, sin t]ᵀ. A slightly
    indefinite Σ (rounding) is clipped to its positive part.

    Raises
    ------
    InputError
        Σ is not a finite symmetric 2×2 matrix.
    """
    cov = np.asarray(covariance_xy, dtype=np.float64)
    if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
        shown = cov.tolist() if cov.size < 10 else cov.shape
        raise InputError(f"covariance_xy must be a finite (2, 2) matrix, got {shown}")
    if not np.allclose(cov, cov.T, rtol=1e-6, atol=1e-12 * max(np.abs(cov).max(), 1.0)):
        raise InputError(f"covariance_xy must be symmetric, got {cov.tolist()}")
    lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
    t = np.linspace(0.0, 2.0 * np.pi, num_points)
    unit = np.stack([np.cos(t), np.sin(t)], axis=1)
    # x = μ + V √(χ² Λ) u  — the χ² level set of the Gaussian's Mahalanobis distance.
    return np.asarray(mean_xy, dtype=np.float64)[:2] + (unit * np.sqrt(chi2 * np.clip(lam, 0.0, None))) @ vec.T


def estimate_entities(name: str) -> tuple[str, str]:
    """``(world, floorplan)`` entity paths of estimator ``name``'s point (``/trail``, ``/ellipse`` below)."""
    return entity_path("world", "estimates", name), entity_path("floorplan", "estimates", name)


def log_estimate_style(recording: rr.RecordingStream, name: str) -> None:
    """Log an estimator's colour, radii and label once, as static data, for its point, trail and ellipse.

    After this, :func:`log_estimate` with ``styled=False`` and :func:`log_trail_segment`
    log geometry only: a recording then carries each style once, not once per epoch.
    """
    color = estimator_color(name)
    world, plan = estimate_entities(name)
    recording.log(world, rr.Points3D.from_fields(colors=color, radii=0.1, labels=[name]), static=True)
    recording.log(plan, rr.Points2D.from_fields(colors=color, radii=0.12, labels=[name]), static=True)
    for suffix, r3, r2 in (("trail", 0.02, 0.03), ("ellipse", 0.015, 0.025)):
        recording.log(f"{world}/{suffix}", rr.LineStrips3D.from_fields(colors=color, radii=r3), static=True)
        recording.log(f"{plan}/{suffix}", rr.LineStrips2D.from_fields(colors=color, radii=r2), static=True)


def _strips(recording: rr.RecordingStream, entity: str, strip: np.ndarray, styled: bool, name: str,
            radius_3d: float, radius_2d: float) -> None:
    world, plan = estimate_entities(name)
    if styled:
        color = estimator_color(name)
        recording.log(f"{world}/{entity}", rr.LineStrips3D([strip], colors=color, radii=radius_3d))
        recording.log(f"{plan}/{entity}", rr.LineStrips2D([strip[:, :2]], colors=color, radii=radius_2d))
    else:
        recording.log(f"{world}/{entity}", rr.LineStrips3D.from_fields(strips=[strip]))
        recording.log(f"{plan}/{entity}", rr.LineStrips2D.from_fields(strips=[strip[:, :2]]))


def log_estimate(recording: rr.RecordingStream, name: str, position_m: np.ndarray,
                 covariance_xy: np.ndarray | None = None, trail_m: np.ndarray | None = None, *,
                 styled: bool = True) -> None:
    """Log an estimator's position, trail and 95 % ellipse, in 3-D and on the floor plan.

    Entities ``world/estimates/{name}`` (point), ``.../trail`` and ``.../ellipse`` (line
    strips, the ellipse at the estimate's height), and the same under
    ``floorplan/estimates/{name}``.

    Parameters
    ----------
    recording : rerun.RecordingStream
    name : str
        Estimator name (``pf``, ``ekf``, ...).
    position_m : (3,) float64
    covariance_xy : (2, 2) float64, optional
        Horizontal position covariance, m²; no ellipse when None.
    trail_m : (n, 3) float64, optional
        Past estimates, oldest first (typically ending at ``position_m``), logged as one
        strip; no trail when None. A long run logs :func:`log_trail_segment` per epoch
        instead, shown over a time window by the blueprint (``default_blueprint(trails=...)``).
    styled : bool
        Also log colours, radii and the label; False after :func:`log_estimate_style`.
    """
    p = _point(position_m, f"estimate {name!r}")
    world, plan = estimate_entities(name)
    if styled:
        color = estimator_color(name)
        recording.log(world, rr.Points3D(p[None], colors=color, radii=0.1, labels=[name]))
        recording.log(plan, rr.Points2D(p[None, :2], colors=color, radii=0.12, labels=[name]))
    else:
        recording.log(world, rr.Points3D.from_fields(positions=p[None]))
        recording.log(plan, rr.Points2D.from_fields(positions=p[None, :2]))
    if trail_m is not None:
        trail = np.asarray(trail_m, dtype=np.float64)
        if trail.size == 0:
            trail = np.zeros((0, 3))
        if trail.ndim != 2 or trail.shape[1] not in (2, 3):
            raise InputError(f"estimate {name!r}: trail_m must be (n, 3), got shape {trail.shape}")
        if trail.shape[1] == 2:
            trail = np.column_stack([trail, np.full(len(trail), p[2])])
        trail = trail[np.all(np.isfinite(trail), axis=1)]  # epochs without an estimate leave no vertex
        _strips(recording, "trail", trail, styled, name, 0.02, 0.03)
    if covariance_xy is not None:
        ring = ellipse_xy(p[:2], covariance_xy)
        _strips(recording, "ellipse", np.column_stack([ring, np.full(len(ring), p[2])]), styled, name, 0.015, 0.025)


def log_trail_segment(recording: rr.RecordingStream, name: str, from_m: np.ndarray, to_m: np.ndarray) -> None:
    """Log the newest piece of an estimator's trail, ``from_m → to_m`` (3-D), at the current epoch.

    One two-point strip per epoch at ``world/estimates/{name}/trail`` (and the floor
    plan's): the viewer draws the trail as the segments inside the view's time window
    (:func:`~raytrack.viz.blueprint.default_blueprint` sets it per trail entity), so a run
    of T epochs logs T segments rather than T growing trails. Nothing is logged when either
    end is not finite (an epoch without an estimate leaves a gap).
    """
    a = np.asarray(from_m, dtype=np.float64).reshape(-1)
    b = np.asarray(to_m, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or b.shape != (3,):
        raise InputError(f"trail {name!r}: from_m and to_m must be 3 numbers each, got {a.shape} and {b.shape}")
    if np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
        world, plan = estimate_entities(name)
        recording.log(f"{world}/trail", rr.LineStrips3D.from_fields(strips=[np.stack([a, b])]))
        recording.log(f"{plan}/trail", rr.LineStrips2D.from_fields(strips=[np.stack([a[:2], b[:2]])]))


def normalized_weights(log_weights: np.ndarray) -> np.ndarray:
    """``(n,)`` weights summing to 1 from unnormalised log-weights, without overflow.

    w_i = exp(ℓ_i − max ℓ) / Σ_j exp(ℓ_j − max ℓ) (log-sum-exp). NaN counts as −inf.
    All −inf (every particle ruled out) gives uniform weights, not NaN; +inf entries
    share all the weight.
    """
    lw = np.asarray(log_weights, dtype=np.float64).reshape(-1)
    if len(lw) == 0:
        return lw.copy()
    lw = np.where(np.isnan(lw), -np.inf, lw)
    top = lw.max()
    if top == np.inf:
        w = (lw == np.inf).astype(np.float64)
    elif top == -np.inf:
        w = np.ones_like(lw)
    else:
        w = np.exp(lw - top)
    return w / w.sum()


def weight_style(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(n, 4) uint8`` colours and ``(n,) float32`` radii for normalised weights.

    Both scale with w / max w, so the heaviest particle is yellow and largest whatever N is.
    """
    w = np.asarray(weights, dtype=np.float64)
    s = w / w.max() if len(w) and w.max() > 0 else np.zeros_like(w)
    rgb = np.stack([np.interp(s, _WEIGHT_STOPS, _WEIGHT_RGB[:, c]) for c in range(3)], axis=1)
    colors = np.column_stack([rgb, np.full(len(w), 255.0)]).round().astype(np.uint8)
    radii = (WEIGHT_RADIUS_M[0] + (WEIGHT_RADIUS_M[1] - WEIGHT_RADIUS_M[0]) * np.sqrt(s)).astype(np.float32)
    return colors, radii


def log_particles(recording: rr.RecordingStream, name: str, positions_xy: np.ndarray, log_weights: np.ndarray,
                  height_m: float, *, floorplan: bool = False) -> None:
    """Log a particle cloud, coloured and sized by normalised weight: ``world/particles/{name}``
    (and ``floorplan/particles/{name}`` when ``floorplan``).

    Parameters
    ----------
    recording : rerun.RecordingStream
    name : str
    positions_xy : (n, 2) float64
        Particle positions (extra state columns beyond x, y are ignored).
    log_weights : (n,) float64
        Unnormalised log-weights (see :func:`normalized_weights`).
    height_m : float
        z at which the cloud is drawn.
    floorplan : bool
        Also log the 2-D cloud (doubles the data).
    """
    xy = np.asarray(positions_xy, dtype=np.float64)
    if xy.size == 0:
        xy = np.zeros((0, 2))
    lw = np.asarray(log_weights, dtype=np.float64).reshape(-1)
    if xy.ndim != 2 or xy.shape[1] < 2 or len(lw) != len(xy):
        raise InputError(f"particles {name!r}: positions_xy must be (n, 2) with n log-weights, "
                         f"got {xy.shape} and {lw.shape}")
    colors, radii = weight_style(normalized_weights(lw))
    xyz = np.column_stack([xy[:, :2], np.full(len(xy), float(height_m))]).astype(np.float32)
    recording.log(entity_path("world", "particles", name), rr.Points3D(xyz, colors=colors, radii=radii))
    if floorplan:
        recording.log(entity_path("floorplan", "particles", name), rr.Points2D(xyz[:, :2], colors=colors, radii=radii))


def log_scalars(recording: rr.RecordingStream, name_to_value: Mapping[str, float]) -> None:
    """Log one scalar per name at ``plots/{name}`` (``name`` may have parts: ``error/pf``).

    Non-finite values are skipped (the plot bridges the gap) rather than logged as NaN.
    """
    for name, value in name_to_value.items():
        v = float(value)
        if np.isfinite(v):
            recording.log(f"plots/{name}", rr.Scalars(v))


def send_series(recording: rr.RecordingStream, entity: str, times_s: np.ndarray, values: np.ndarray,
                steps: np.ndarray | None = None) -> None:
    """Send a whole time series in one message on the ``time`` (and, given ``steps``, ``step``) timeline.

    Parameters
    ----------
    entity : str
        Entity path, e.g. ``plots/error/pf``.
    times_s : (n,) float64
    values : (n,) float64
        Non-finite values are dropped with their times (the plot bridges the gap).
    steps : (n,) int, optional
        The ``step`` sequence of each value.
    """
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(t) != len(v) or not np.all(np.isfinite(t)) or (steps is not None and len(steps) != len(t)):
        raise InputError(f"{entity}: times_s must be finite and as long as values (and steps), got {len(t)} and "
                         f"{len(v)}")
    keep = np.isfinite(v)
    indexes = [rr.TimeColumn("time", duration=t[keep])]
    if steps is not None:
        indexes.insert(0, rr.TimeColumn("step", sequence=np.asarray(steps, dtype=np.int64).reshape(-1)[keep]))
    recording.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=v[keep]))
