"""The particle filter's move (seed eqs. 13, 21–22, 25): every particle propagated with the CV
physics under the motion bounds, and the wall constraint as a rejection or a bounce.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from raytrack.tracking import constraints as C
from raytrack.tracking.motion import propagate_particles

if TYPE_CHECKING:  # the config is the filter's: an annotation only, no import cycle
    from raytrack.tracking.particle import ParticleFilterConfig


def move_particles(
    states: np.ndarray,
    dt_s: float,
    config: ParticleFilterConfig,
    rng: np.random.Generator,
    wall_map: C.WallMap,
    jitter_sigma: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Propagate with the CV physics (eqs. 13, 21–22) and apply the wall constraint (eq. 25).

    Parameters
    ----------
    states : (n, 4) float64
    dt_s : float
    config : ParticleFilterConfig
        ``accel_psd_m2_s3``, ``limits``, ``wall_policy`` and ``constraints`` are used.
    rng : numpy.random.Generator
    wall_map : WallMap
    jitter_sigma : (4,) float64, optional
        Roughening spread added to the propagation noise.

    Returns
    -------
    new_states : (n, 4) float64
        With ``wall_policy="reflect"`` a move through a wall is replaced by a bounce: the
        particle keeps its old position with its velocity reversed.
    log_weights : (n,) float64
        The walls penalty (``"reject"``) plus, without ``clip_motion``, the speed and
        acceleration penalties (bounced particles are exempt from the acceleration
        bound: a collision).
    """
    cs, lim = config.constraints, config.limits
    new = propagate_particles(states, dt_s, config.accel_psd_m2_s3, rng, lim if config.clip_motion else None,
                              jitter_sigma)
    blocked = C.wall_violation(wall_map, states[:, :2], new[:, :2]) > 0
    bounced = np.zeros(len(new), dtype=bool)
    lw = np.zeros(len(new))
    if config.wall_policy == "reflect":
        bounced = blocked
        new[bounced, :2] = states[bounced, :2]
        new[bounced, 2:] = -states[bounced, 2:]
    else:
        lw += cs.walls.log_weight(blocked.astype(np.float64))
    if lim is not None and not config.clip_motion:
        if cs.speed.mode != "off":
            lw += cs.speed.log_weight(C.speed_violation_m_s(new, lim.v_max_m_s))  # eq. 21
        if cs.acceleration.mode != "off":
            acc = C.acceleration_violation_m_s2(states, new, dt_s, lim.a_max_m_s2)  # eq. 22
            lw += cs.acceleration.log_weight(np.where(bounced, 0.0, acc))
    return new, lw


