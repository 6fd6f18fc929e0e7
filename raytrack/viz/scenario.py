"""Record a whole simulation run (``raytrack simulate --rrd``) through the viz functions.

The static scene (building, floor plan, anchors) and every style (colours, radii,
labels of truth and estimates) are logged once; each epoch gets the truth, every
tracker's estimate and ellipse, the newest segment of its trail (the blueprint shows the
last :data:`~raytrack.viz.blueprint.TRAIL_STEPS` of them: pass
``default_blueprint(trails=result.runs)``), a particle cloud (a strided subset of
at most ``max_particles``, coloured by weight: the full clouds are most of a file), the
traced paths of each anchor to the target and its power-delay profile (cleared when the
link has no path, so no stale chart stays on screen). The error/ESS/NEES series go as
one column each at the end (``send_columns``), not one message per epoch. With a ``pf-mpc`` run
the virtual anchors (static), those visible from its estimate and the paths behind its
associated components are logged too (:mod:`raytrack.viz.multipath`).
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from raytrack.viz.channel import log_cir
from raytrack.viz.multipath import log_multipath_epoch, log_virtual_anchors
from raytrack.viz.recording import entity_path
from raytrack.viz.scene import log_anchors, log_building, log_floor_plan, log_paths
from raytrack.viz.tracking import (
    log_estimate,
    log_estimate_style,
    log_particles,
    log_trail_segment,
    log_truth,
    log_truth_style,
    send_series,
    set_epoch,
)

MAX_PARTICLES = 500
"""Particles drawn per cloud and epoch by default (a strided subset; None: all)."""


def _multipath_view(recording: rr.RecordingStream, result):  # noqa: ANN202 - (term, epochs)
    """pf-mpc's term and epochs, rebuilt as the filter had them, with its virtual anchors logged (static)."""
    from raytrack.simulation.mpcfilter import epoch_mode, first_path_mode, mpc_term
    from raytrack.simulation.scenario import vertical_mirrors_m
    from raytrack.tracking.multipath import split_epochs

    meas = result.measurements
    mode = first_path_mode(len(meas.anchor_ids))
    term = mpc_term(result.building, result.floor_plan, meas.anchors_m, result.config.radio, first_path=mode,
                    vertical_mirrors_m=vertical_mirrors_m(result.building))
    epochs = split_epochs(meas.components, meas.num_epochs, len(meas.anchor_ids), first_paths=epoch_mode(mode))
    log_virtual_anchors(recording, term.virtual, list(meas.anchor_ids))
    return term, epochs


def record_scenario(recording: rr.RecordingStream, result, *, paths_every: int = 1,
                    max_particles: int | None = MAX_PARTICLES, progress=None) -> None:
    """Log a :class:`~raytrack.simulation.scenario.ScenarioResult`.

    Parameters
    ----------
    recording : rerun.RecordingStream
    result : ScenarioResult
    paths_every : int
        Log traced paths and CIRs every this many epochs (they dominate the file size).
    max_particles : int or None
        Particles logged per cloud and epoch (every ``N // max_particles``-th, with its
        weight); None logs the whole cloud.
    progress : callable, optional
        ``progress(fraction)`` per epoch.
    """
    b, meas, truth = result.building, result.measurements, result.truth
    log_building(recording, b)
    log_floor_plan(recording, result.floor_plan)
    log_anchors(recording, list(meas.anchor_ids), meas.anchors_m)
    h = b.tracking_height_m
    # Per-anchor path rows of each epoch, found once (paths are sorted by receiver).
    splits = [np.searchsorted(p.rx_index, np.arange(meas.num_epochs + 1)) for p in meas.paths]
    T = meas.num_epochs
    series: dict[str, np.ndarray] = {}

    def scalar(key: str, k: int, value: float) -> None:
        series.setdefault(key, np.full(T, np.nan))[k] = value

    log_truth_style(recording)
    for name in result.runs:
        log_estimate_style(recording, name)
    multipath = _multipath_view(recording, result) if "pf-mpc" in result.runs else None
    for k in range(T):
        set_epoch(recording, k, float(meas.time_s[k]))
        log_truth(recording, truth.position_m[k], styled=False)
        for name, run in result.runs.items():
            r = run.result
            pos = np.array([r.states[k, 0], r.states[k, 1], h])
            log_estimate(recording, name, pos, r.covariances[k, :2, :2], styled=False)
            if k > 0:
                log_trail_segment(recording, name, np.array([r.states[k - 1, 0], r.states[k - 1, 1], h]), pos)
            if run.particles_xy is not None:
                xy, lw = run.particles_xy[k], run.particle_log_weights[k]
                if max_particles is not None and len(xy) > max_particles:
                    stride = -(-len(xy) // max_particles)  # ceil: at most max_particles
                    xy, lw = xy[::stride], lw[::stride]
                log_particles(recording, name, xy, lw, h)
            e = r.states[k, :2] - truth.position_m[k, :2]
            scalar(f"error/{name}", k, float(np.hypot(*e)))
            scalar(f"ess/{name}", k, float(r.ess[k]))
            try:
                scalar(f"nees/{name}", k, float(e @ np.linalg.solve(r.covariances[k, :2, :2], e)))
            except np.linalg.LinAlgError:
                pass
        if multipath is not None and k % paths_every == 0:
            term, epochs = multipath
            log_multipath_epoch(recording, term, result.runs["pf-mpc"].result.states[k, :2], epochs[k],
                                list(meas.anchor_ids), h)
        if k % paths_every == 0:
            for m, anchor in enumerate(meas.anchor_ids):
                sub = meas.paths[m].select(np.arange(splits[m][k], splits[m][k + 1]))
                log_paths(recording, sub, anchor)
                if len(sub):
                    log_cir(recording, anchor, sub.delay_s, 10 * np.log10(np.maximum(sub.power, 1e-30)))
                else:  # a link that lost its paths shows no chart, not the last one it had
                    recording.log(entity_path("plots", "cir", anchor), rr.Clear(recursive=False))
        if progress is not None:
            progress((k + 1) / T)
    steps = np.arange(T)
    for key, values in series.items():
        send_series(recording, f"plots/{key}", meas.time_s, values, steps=steps)
