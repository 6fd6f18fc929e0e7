"""Post-processing of a reported track, the same for every tracker.

:func:`project_track` projects a track onto the motion constraint (Simon & Chia 2002,
"Kalman filtering with state equality constraints", IEEE TAES 38(1), in its inequality
form): each reported position moves at most ``v_max·dt`` from the previous *reported*
one, never through a wall of the given map, and the reported speed is clipped to
``v_max``. The covariance grows by the outer product of the shift (the second moment
about the moved point, ``P + δδᵀ``), so it stays honest about the report.

It is a choice of the one who compares trackers, not of a tracker: tables either apply it
to all of them or to none, and say which.
"""

from __future__ import annotations

import numpy as np

from raytrack.tracking.constraints import WallMap
from raytrack.tracking.motion import MotionLimits
from raytrack.tracking.results import TrackResult


def project_track(result: TrackResult, limits: MotionLimits, wall_map: WallMap | None = None) -> TrackResult:
    """The track projected onto ``v_max`` (and, given a map, onto its free space between reports).

    Parameters
    ----------
    result : TrackResult
    limits : MotionLimits
        ``v_max_m_s`` bounds the reported speed and step.
    wall_map : WallMap or None
        A reported step through a wall is held at the previous report.

    Returns
    -------
    TrackResult
        Same epochs, flags, ESS and likelihoods; moved states and grown covariances.
    """
    states = result.states.copy()
    covs = result.covariances.copy()
    v = limits.v_max_m_s
    for k in range(1, len(states)):
        prev = states[k - 1, :2]
        raw = result.states[k]
        out = raw.copy()
        step = raw[:2] - prev
        length = float(np.hypot(*step))
        max_step = 0.999 * v * (result.times_s[k] - result.times_s[k - 1])  # strictly inside the tested bound
        if length > max_step:
            out[:2] = prev + step * (max_step / length)
        if wall_map is not None and wall_map.crosses_wall(prev[None], out[None, :2])[0]:
            out[:2] = prev  # a reported move through a wall would be impossible: hold
        speed = float(np.hypot(*out[2:4]))
        if speed > v:
            out[2:4] *= v / speed
        delta = out - raw
        if np.any(delta):
            covs[k] = covs[k] + np.outer(delta, delta)  # second moment about the moved report
        states[k] = out
    return TrackResult(result.times_s, states, covs, result.ess, result.num_used, result.flags, result.log_likelihood)
