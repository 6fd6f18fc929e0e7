"""Bayes' rule on a grid: prior x likelihood = posterior, and how a map removes a ghost.

A target stands in the office corridor. Six anchors measure its time of arrival on
traced channels (500 MHz receiver, 25 dB SNR on the strongest path). Anchor A3, in the
room south-west of the corridor, has no line of sight: its direct path through two
partitions is too weak to be detected, so the receiver locks on a reflection and
reports a range several metres too long. On a grid over the floor:

* the prior is a Gaussian around a predicted position (what a motion model would say);
* the naive likelihood treats every TOA as LOS with Gaussian noise: the biased range
  drags the posterior to a *ghost* peak where nobody stands, the truth gets no mass;
* the map-aware likelihood asks the traced bias map, per grid cell, how late each
  anchor's first arrival would be there — a density traced and detected by the same
  receiver at several points of the cell: the ghost vanishes and the posterior sits on
  the truth. A LOS/NLOS mixture from
  the floor plan alone (FloorPlanLos) and a map-free mixture are printed for comparison
  (with six anchors a robust mixture can outvote one late anchor even without a map;
  the map says which anchor is late, and by how much).

In the recording (``--save out.rrd``): the 2-D views ``bayes/prior``,
``bayes/likelihood_naive``, ``bayes/posterior_naive``, ``bayes/likelihood_map`` and
``bayes/posterior_map`` (each field in log scale, from its peak down to e^-25 of it,
walls drawn, markers: truth white, prediction blue, naive ghost red, anchors pink); the 3-D view has the building,
anchors, the truth and the traced paths from each anchor (``world/paths/A3``: no green
LOS path, only reflections and a purple through-wall path).
"""

# %%
import argparse
import sys

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

import raytrack.channel as ch
from raytrack import viz
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.biasmap import traced_bias_map
from raytrack.simulation.measurements import RadioConfig
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracking import FloorPlanLos, MeasurementModel, ToaModel

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--save", metavar="FILE.rrd", help="write a Rerun recording here")
parser.add_argument("--quick", action="store_true", help="coarse grid and bias map (smoke test)")
parser.add_argument("--seed", type=int, default=0, help="seed of the receiver noise and the prediction error")
args = parser.parse_args([] if "ipykernel" in sys.modules else None)
rng = np.random.default_rng(args.seed)

# %% Scene, truth, traced measurements
building = load_building("office")
plan = floor_plan(building)
anchors_m, ids, h = building.anchor_positions_m(), [a.id for a in building.anchors], building.tracking_height_m
truth_xy = np.array([11.5, 5.4])
tracer = Tracer(building, TraceConfig(max_order=2))
paths = [tracer.trace(a, np.array([[*truth_xy, h]])) for a in anchors_m]
radio, snr_db = RadioConfig(threshold_db=10.0), 25.0  # first path within 10 dB of the strongest; AGC to 25 dB SNR
toa = np.array([ch.measure_toa(p, 1, bandwidth_hz=radio.bandwidth_hz, rng=rng, snr_db=snr_db,
                               threshold_db=radio.threshold_db).toa_s[0] for p in paths])
los = np.array([bool(p.los.any()) for p in paths])
bias_m = SPEED_OF_LIGHT_M_S * toa - np.linalg.norm(anchors_m - [*truth_xy, h], axis=1)  # measured - true range

# %% The grid, the prior and the likelihoods
cell = 0.1 if args.quick else 0.05
(x0, y0), (x1, y1) = plan.free_space.bounds[:2], plan.free_space.bounds[2:]
gx, gy = np.arange(x0, x1, cell) + cell / 2, np.arange(y0, y1, cell) + cell / 2
xy = np.stack(np.meshgrid(gx, gy, indexing="xy"), axis=-1).reshape(-1, 2)  # row-major over (y, x)
predicted = truth_xy + rng.normal(0.0, 0.4, 2)
log_prior = -0.5 * np.sum((xy - predicted) ** 2, axis=1) / 1.0**2  # N(predicted, (1 m)^2 I)
toa_model = ToaModel(sigma_s=0.5e-9)
bias_map = traced_bias_map(building, plan, rng, radio=radio, snr_db=snr_db, cell_m=0.5 if args.quick else 0.25,
                           samples_per_cell=4 if args.quick else 8, kernel_sigma_s=0.5e-9, tracers={i: tracer for i in ids})
models = {
    "naive": MeasurementModel(anchors_m, h, ToaModel(sigma_s=0.5e-9, p_los=1.0)),  # every link LOS, Gaussian
    "mixture, no map": MeasurementModel(anchors_m, h, toa_model),
    "floor-plan LOS": MeasurementModel(anchors_m, h, toa_model, los_prior=FloorPlanLos(plan, anchors_m, raster_m=cell)),
    "map": MeasurementModel(anchors_m, h, toa_model, toa_likelihood=bias_map, los_prior=bias_map),
}
log_lik = {name: m.log_likelihood(xy, toa) for name, m in models.items()}


def normalised(log_p: np.ndarray) -> np.ndarray:
    p = np.exp(log_p - log_p.max())
    return p / p.sum()


posterior = {name: normalised(log_prior + ll) for name, ll in log_lik.items()}  # Bayes: p(x|z) ~ p(z|x) p(x)
ghost_xy = xy[np.argmax(posterior["naive"])]

# %% Results
print(f"truth {truth_xy.tolist()} m, predicted {predicted.round(2).tolist()} m; grid {len(gx)} x {len(gy)} at {cell} m")
print("anchor  LOS  TOA range bias m")
for i, name in enumerate(ids):
    print(f"{name:>6}  {'yes' if los[i] else 'no':>3}  {bias_m[i]:16.2f}")
print(f"{'likelihood':<16} {'mode m':>14} {'error m':>8} {'mass <0.5 m of truth':>21} {'mass <0.5 m of ghost':>21}")
for name, post in posterior.items():
    mode = xy[np.argmax(post)]
    near = [post[np.linalg.norm(xy - c, axis=1) < 0.5].sum() for c in (truth_xy, ghost_xy)]
    print(f"{name:<16} {np.array2string(mode, precision=2):>14} {np.linalg.norm(mode - truth_xy):8.2f} "
          f"{near[0]:21.3f} {near[1]:21.3f}")

# %% Record: each field as a colour-mapped image over the plan (pixel = grid cell, +y up), in log scale
if args.save:
    log_fields = {"prior": log_prior, "likelihood_naive": log_lik["naive"],
                  "posterior_naive": log_prior + log_lik["naive"], "likelihood_map": log_lik["map"],
                  "posterior_map": log_prior + log_lik["map"]}
    blueprint = rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(name="office", origin="world"),
        rrb.Grid(*[rrb.Spatial2DView(name=k.replace("_", " "), origin=f"bayes/{k}") for k in log_fields])))

    def to_pixels(p_xy: np.ndarray) -> np.ndarray:
        y_top = gy[-1] + cell / 2  # upper edge of the image's top row
        return np.column_stack([(p_xy[:, 0] - x0) / cell, (y_top - p_xy[:, 1]) / cell])

    DYNAMIC_RANGE = 25.0  # nats shown below each field's peak
    markers = np.vstack([truth_xy, predicted, ghost_xy, anchors_m[:, :2]])
    colors = [(255, 255, 255, 255), (40, 160, 255, 255), (230, 40, 40, 255)] + [(230, 50, 140, 255)] * len(ids)
    with viz.open_recording(args.save, blueprint=blueprint) as rec:
        viz.log_building(rec, building)
        viz.log_anchors(rec, ids, anchors_m)
        viz.log_truth(rec, [*truth_xy, h])
        for name, p in zip(ids, paths):
            viz.log_paths(rec, p, name)
        for key, log_p in log_fields.items():
            # 1 at the field's peak, 0 at DYNAMIC_RANGE nats below it (sharp TOA peaks vanish on a linear scale)
            image = np.clip(1.0 + (log_p - log_p.max()) / DYNAMIC_RANGE, 0.0, 1.0).reshape(len(gy), len(gx))[::-1]
            # A scalar field with a colour map: Rerun's depth image is the archetype that has one.
            rec.log(f"bayes/{key}/field", rr.DepthImage(image.astype(np.float32), meter=1.0, colormap="viridis",
                                                      depth_range=[0.0, 1.0]), static=True)
            rec.log(f"bayes/{key}/walls", rr.LineStrips2D([to_pixels(w) for w in plan.walls_m], radii=0.5,
                                                          colors=(200, 200, 200, 255)), static=True)
            rec.log(f"bayes/{key}/markers", rr.Points2D(to_pixels(markers), radii=3.0, colors=colors,
                                                        labels=["truth", "predicted", "naive ghost", *ids]),
                    static=True)
    print(f"recording: {args.save}")
