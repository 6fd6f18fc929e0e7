"""A random walk that keeps its bounds exactly: |v| ≤ v_max, |Δv/Δt| ≤ a_max, no wall crossed.

The walker cruises at a preferred speed along a heading that wanders (a Brownian
heading); each step draws candidate accelerations that steer towards the preferred
velocity along the heading or, increasingly, along other headings (to turn away from a
wall), plus Gaussian noise, clipped to a_max; it takes the first candidate whose step crosses no wall and after which it could still stop in
time: the straight braking run

    s(v) = |v|² / (2 a_max) + |v| Δt                                          (1)

from the new position along the new heading crosses no wall and ends in free space, at
least ``clearance_m`` from its boundary. The last candidate is always to brake at a_max; by
eq. (1) its step stays on the braking run checked one step earlier (s(v) − s(v') ≥ |v'| Δt
for |v'| ≤ |v|), so a step always exists and the bounds hold at every step, not just on
average. Semi-implicit Euler, ``p_k = p_{k-1} + v_k Δt``, and the reported velocity is
``v_k``: the sampled positions move at exactly the reported speeds.
"""

from __future__ import annotations

import numpy as np
import shapely

from raytrack.geometry.floorplan import free_space_points
from raytrack.simulation.trajectory import TruthTrajectory

CANDIDATES = 16
"""Random accelerations tried per step before braking."""


def bounded_walk(plan, rng: np.random.Generator, *, rate_hz: float, seconds: float, height_m: float,
                 speed_m_s: float, v_max_m_s: float, a_max_m_s2: float, clearance_m: float = 0.3,
                 turn_rad_per_sqrt_s: float = 0.5, response_s: float = 1.0) -> TruthTrajectory:
    """A random walk through the free space of ``plan`` within v_max and a_max (module doc).

    Parameters
    ----------
    plan : FloorPlan
    rng : numpy.random.Generator
    rate_hz, seconds : float
        ``round(seconds × rate_hz)`` epochs, ``Δt = 1 / rate_hz``.
    height_m : float
        z of every position.
    speed_m_s : float
        Preferred cruising speed (≤ v_max).
    v_max_m_s, a_max_m_s2 : float
    clearance_m : float
        Least distance to the free-space boundary (the walls) at the end of every braking
        run, twice that at the start.
    turn_rad_per_sqrt_s : float
        Diffusion of the preferred heading.
    response_s : float
        Time constant of the steering towards the preferred velocity.

    Returns
    -------
    TruthTrajectory
        Named ``"random-walk"``.
    """
    dt = 1.0 / rate_hz
    T = int(round(seconds * rate_hz))
    # a hair inside the bounds, so the rounding of v + a Δt never takes |v| or |Δv/Δt| past them
    a_max, v_max = a_max_m_s2 * (1.0 - 1e-9), v_max_m_s * (1.0 - 1e-9)
    pos = np.zeros((T, 2))
    vel = np.zeros((T, 2))
    walkable = _eroded(plan, clearance_m)
    pos[0] = free_space_points(plan, 1, rng, clearance_m=2.0 * clearance_m)[0]
    heading = rng.uniform(-np.pi, np.pi)
    spread = np.linspace(0.0, np.pi, CANDIDATES)  # first candidate keeps the heading, the last may turn back
    for k in range(1, T):
        p, v = pos[k - 1], vel[k - 1]
        heading += rng.normal(0.0, turn_rad_per_sqrt_s * np.sqrt(dt))
        turns = heading + spread * rng.uniform(-1.0, 1.0, CANDIDATES)
        target = speed_m_s * np.column_stack([np.cos(turns), np.sin(turns)])
        acc = (target - v) / response_s + rng.normal(0.0, a_max_m_s2 / 4.0, (CANDIDATES, 2))
        speed = np.linalg.norm(v)
        brake = -v / speed * min(a_max, speed / dt) if speed > 0 else np.zeros(2)
        acc = np.vstack([_clip(acc, a_max), brake])
        v_new = _clip(v + acc * dt, v_max)  # projection onto the ball: |Δv| only shrinks
        p_new = p + v_new * dt
        sp = np.linalg.norm(v_new, axis=1)
        run = (sp**2 / (2.0 * a_max_m_s2) + sp * dt)[:, None]  # eq. (1)
        with np.errstate(invalid="ignore", divide="ignore"):
            stop = p_new + np.where(sp[:, None] > 0, v_new / sp[:, None], 0.0) * run
        # p, p_new and stop are collinear (the step and the braking run share the heading v_new)
        ok = ~plan.crosses_wall(np.broadcast_to(p, stop.shape), stop) & shapely.contains_xy(
            walkable, stop[:, 0], stop[:, 1])
        ok[-1] = True  # braking stays on the run checked one step ago
        i = int(np.argmax(ok))
        pos[k], vel[k] = p_new[i], v_new[i]
        if i < CANDIDATES:
            heading = turns[i]  # the walker turned away from a wall: keep the new heading
    xyz = np.column_stack([pos, np.full(T, float(height_m))])
    return TruthTrajectory(time_s=np.arange(T) / rate_hz, position_m=xyz,
                           velocity_m_s=np.column_stack([vel, np.zeros(T)]), name="random-walk")


def _clip(vectors: np.ndarray, bound: float) -> np.ndarray:
    """Scale each row of ``(n, 2)`` down to norm ``bound`` where it is longer."""
    norm = np.linalg.norm(vectors, axis=1, keepdims=True)
    return vectors * np.minimum(1.0, bound / np.maximum(norm, 1e-300))


def _eroded(plan, clearance_m: float):
    """Free space at least ``clearance_m`` from its boundary (the walls), prepared for point tests."""
    geom = shapely.buffer(plan.free_space, -clearance_m)
    shapely.prepare(geom)
    return geom
