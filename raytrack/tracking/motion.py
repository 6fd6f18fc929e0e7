"""Constant-velocity motion (seed eq. 13) and the physical bounds on it (eqs. 21–22).

The state is ``x = [x, y, vx, vy]`` (m, m/s) in the horizontal plane; the target moves
at a fixed height. Between epochs the velocity is driven by white acceleration noise of
power spectral density ``q`` (m²/s³), the continuous white-noise-acceleration model of
Bar-Shalom, Li & Kirubarajan (2001), §6.2.2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raytrack.errors import InputError

STATE_DIM = 4
"""Length of the state vector ``[x, y, vx, vy]``."""


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """Physical bounds on the target's motion (seed eqs. 21–22).

    Parameters
    ----------
    v_max_m_s : float
        Largest speed the target can have.
    a_max_m_s2 : float
        Largest acceleration magnitude the target can have.
    """

    v_max_m_s: float = 2.0
    a_max_m_s2: float = 3.0

    def __post_init__(self) -> None:
        if not (self.v_max_m_s > 0 and np.isfinite(self.v_max_m_s)):
            raise InputError(f"v_max_m_s must be a finite number > 0, got {self.v_max_m_s}")
        if not (self.a_max_m_s2 > 0 and np.isfinite(self.a_max_m_s2)):
            raise InputError(f"a_max_m_s2 must be a finite number > 0, got {self.a_max_m_s2}")


PEDESTRIAN = MotionLimits(v_max_m_s=2.0, a_max_m_s2=3.0)
"""A walking person (seed presets)."""

VEHICLE = MotionLimits(v_max_m_s=40.0, a_max_m_s2=10.0)
"""A road vehicle or a fast robot (seed presets)."""


@dataclass(frozen=True, slots=True)
class MotionPreset:
    """A target class: its motion bounds and the CV process-noise density the trackers assume."""

    limits: MotionLimits
    accel_psd_m2_s3: float


PRESETS = {
    "pedestrian": MotionPreset(PEDESTRIAN, 1.5),
    "vehicle": MotionPreset(VEHICLE, 4.0),
}
"""Named presets of ``raytrack track --preset`` and :func:`~raytrack.tracking.runner.make_tracker`."""


def _check_dt(dt_s: float) -> float:
    dt = float(dt_s)
    if not (dt > 0 and np.isfinite(dt)):
        raise InputError(f"time step must be finite and > 0 s, got {dt_s}")
    return dt


def cv_transition(dt_s: float) -> np.ndarray:
    """Constant-velocity transition matrix (seed eq. 13).

    Parameters
    ----------
    dt_s : float
        Time step, > 0.

    Returns
    -------
    F : (4, 4) float64
        ``x_k = F x_{k-1}`` for ``x = [x, y, vx, vy]``.
    """
    dt = _check_dt(dt_s)
    F = np.eye(STATE_DIM)
    F[0, 2] = F[1, 3] = dt  # position integrates velocity
    return F


def cv_process_noise(dt_s: float, accel_psd_m2_s3: float) -> np.ndarray:
    """Process-noise covariance of the constant-velocity model (seed eq. 13).

    Parameters
    ----------
    dt_s : float
        Time step, > 0.
    accel_psd_m2_s3 : float
        Power spectral density ``q`` of the white acceleration noise, per axis.

    Returns
    -------
    Q : (4, 4) float64
        ``q [[dt³/3 I, dt²/2 I], [dt²/2 I, dt I]]``, positive definite for ``q > 0``.
    """
    dt = _check_dt(dt_s)
    q = float(accel_psd_m2_s3)
    if not (q >= 0 and np.isfinite(q)):
        raise InputError(f"accel_psd_m2_s3 must be finite and >= 0, got {accel_psd_m2_s3}")
    block = q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    return np.kron(block, np.eye(2))


def clip_norm(vectors: np.ndarray, max_norm: float) -> np.ndarray:
    """Scale each row of ``vectors`` ``(n, 2)`` down to a norm of at most ``max_norm``."""
    x, y = _clip_xy(vectors[:, 0], vectors[:, 1], max_norm)
    return np.column_stack([x, y])


def propagate_particles(
    states: np.ndarray,
    dt_s: float,
    accel_psd_m2_s3: float,
    rng: np.random.Generator,
    limits: MotionLimits | None = None,
    jitter_sigma: np.ndarray | None = None,
) -> np.ndarray:
    """Draw each particle's next state from the CV model, respecting the motion bounds.

    The noise is drawn exactly from ``N(0, Q)`` (eq. 13), factored as a velocity
    increment ``w_v ~ N(0, q dt)`` and an independent position part
    ``w_p − (dt/2) w_v ~ N(0, q dt³/12)``. With ``limits`` the velocity change is clipped
    to ``a_max·dt`` (eq. 22) and the speed to ``v_max`` (eq. 21); the position then
    integrates the mean of the old and the clipped new velocity, so that without
    clipping the draw is exactly ``F x + w``.

    Parameters
    ----------
    states : (n, 4) float64
    dt_s : float
    accel_psd_m2_s3 : float
    rng : numpy.random.Generator
    limits : MotionLimits or None
        None: no clipping (a pure linear-Gaussian model).
    jitter_sigma : (4,) float64, optional
        Extra independent Gaussian spread per state component (roughening), added to
        the position part and to the velocity increment before clipping.

    Returns
    -------
    (n, 4) float64
    """
    dt = _check_dt(dt_s)
    q = float(accel_psd_m2_s3)
    states = np.asarray(states, dtype=np.float64)
    sd = np.array([np.sqrt(q * dt**3 / 12.0)] * 2 + [np.sqrt(q * dt)] * 2)
    if jitter_sigma is not None:
        sd = np.sqrt(sd**2 + np.square(np.asarray(jitter_sigma, dtype=np.float64)))
    # rows, not columns: each is contiguous, which makes the elementwise work below cheap
    px, py, dvx, dvy = rng.standard_normal((STATE_DIM, len(states))) * sd[:, None]
    vx0, vy0 = states[:, 2], states[:, 3]
    if limits is not None:
        dvx, dvy = _clip_xy(dvx, dvy, limits.a_max_m_s2 * dt)  # eq. 22: |Δv| <= a_max dt
    vx, vy = vx0 + dvx, vy0 + dvy
    if limits is not None:
        vx, vy = _clip_xy(vx, vy, limits.v_max_m_s)  # eq. 21: |v| <= v_max
    out = np.empty_like(states)
    out[:, 0] = states[:, 0] + 0.5 * dt * (vx0 + vx) + px
    out[:, 1] = states[:, 1] + 0.5 * dt * (vy0 + vy) + py
    out[:, 2] = vx
    out[:, 3] = vy
    return out


def _clip_xy(x: np.ndarray, y: np.ndarray, max_norm: float) -> tuple[np.ndarray, np.ndarray]:
    scale = max_norm / np.maximum(np.sqrt(x * x + y * y), 1e-300)
    np.minimum(scale, 1.0, out=scale)
    return x * scale, y * scale
