"""Recording raytrack scenes and runs to Rerun (``.rrd``) for offline inspection.

A leaf: nothing in raytrack's core imports it, and no algorithm logs. The simulation
hands its data to these functions, each of which takes an explicit
:class:`rerun.RecordingStream` (never Rerun's global recording)::

    from raytrack import viz

    with viz.open_recording("run.rrd") as rec:        # complete even if the run fails
        viz.log_building(rec, building)
        viz.log_anchors(rec, ids, positions_m)
        for k, t in enumerate(times_s):
            viz.set_epoch(rec, k, t)
            viz.log_truth(rec, truth_m[k])
            viz.log_particles(rec, "pf", particles_xy, log_weights, height_m=1.0)
            viz.log_scalars(rec, {"error/pf": err, "ess/pf": ess})

Open it with ``raytrack view run.rrd``; ``raytrack view run.rrd --stats`` summarises
it without a viewer.

Entity tree
-----------
Timelines: ``step`` (sequence, one per epoch) and ``time`` (duration, seconds).
Static entities are logged once; the others at each epoch::

    world                                ViewCoordinates  right-handed, z up (static)
    world/building/{material}            Mesh3D           faces of one material, in its colour (static)
    world/building/normals               Arrows3D         surface normals at centroids (optional, static)
    world/anchors                        Points3D         anchors, labelled with their ids (static)
    world/paths/{anchor}                 LineStrips3D     traced paths: LOS green, 1st order yellow,
                                                          2nd orange, 3rd+ red, through walls purple
                                                          dashed, via an edge cyan; thicker = stronger
    world/truth                          Points3D         true position
    world/estimates/{name}               Points3D         estimate of filter `name` (pf, ekf, ...)
    world/estimates/{name}/trail         LineStrips3D     past estimates
    world/estimates/{name}/ellipse       LineStrips3D     95 % horizontal confidence ellipse
    world/particles/{name}               Points3D         particles; colour and size by weight
    floorplan/walls                      LineStrips2D     wall segments of the plan cut (static)
    floorplan/free_space                 LineStrips2D     outline of the walkable area (static)
    floorplan/anchors                    Points2D         anchors (static)
    floorplan/truth                      Points2D         true position
    floorplan/estimates/{name}           Points2D         estimate, with /trail and /ellipse as in world
    floorplan/particles/{name}           Points2D         particles (optional)
    plots/error/{name}                   Scalars          position error, m
    plots/ess/{name}                     Scalars          effective sample size
    plots/nees/{name}                    Scalars          normalised estimation error squared
    plots/cir/{anchor}                   BarChart         CIR: x delay in ns, bar dB above a floor

Coordinates are world metres everywhere, ``floorplan`` included (each
``floorplan/{layer}`` carries a static y-mirror so Rerun's y-down 2-D view shows +y up).
Names with spaces or slashes are escaped as single path parts.
"""

from raytrack.viz.blueprint import default_blueprint
from raytrack.viz.channel import cir_bars, log_cir
from raytrack.viz.inspect import blueprint_time_ranges, blueprint_views, component_rows, summarize_rrd
from raytrack.viz.recording import entity_path, log_frames, open_recording
from raytrack.viz.scene import log_anchors, log_building, log_floor_plan, log_paths, material_color
from raytrack.viz.tracking import (
    ellipse_xy,
    log_estimate,
    log_estimate_style,
    log_particles,
    log_scalars,
    log_trail_segment,
    log_truth,
    log_truth_style,
    normalized_weights,
    send_series,
    set_epoch,
)

__all__ = [
    "open_recording", "log_frames", "entity_path", "default_blueprint",
    "log_building", "log_floor_plan", "log_anchors", "log_paths", "material_color",
    "set_epoch", "log_truth", "log_truth_style", "log_estimate", "log_estimate_style", "log_trail_segment",
    "log_particles", "log_scalars", "send_series",
    "ellipse_xy", "normalized_weights",
    "log_cir", "cir_bars",
    "summarize_rrd", "blueprint_views", "blueprint_time_ranges", "component_rows",
]
