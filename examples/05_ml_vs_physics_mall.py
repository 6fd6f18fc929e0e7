"""Pure ML vs physics-informed tracking in the shopping mall.

A shopper walks a circle on the concourse (1.2 m/s, 10 Hz). Eight anchors measure TOA
on traced channels with a UWB link budget (so NLOS bias and missed detections come from
the building's physics). Two trackers see the same measurements:

* **pure ML**: k-nearest-neighbour fingerprinting. A training set of TOA vectors is
  traced at random points of the free space (missing TOA filled with a constant); each
  epoch's TOA vector is matched to its k nearest fingerprints and their positions are
  averaged. It knows no physics, no walls and no time: consecutive fixes can teleport.
* **physics-informed**: the map-aware particle filter of ``raytrack simulate``
  (constant-velocity motion with speed/acceleration bounds, moves through walls rejected,
  the traced LOS/bias maps as likelihood with the walls' delay chosen online, the adaptive
  outlier weight and noise scale, missed detections as evidence), built by the same
  function ``simulate`` uses.

Printed: RMSE, p95, the largest step-to-step jump, the share of steps faster than
v_max and how often the estimated track crosses a wall.

In the recording (``--save out.rrd``): ``world/estimates/knn`` and ``world/estimates/pf``
with their trails (and the PF's 95 % ellipse), ``world/particles/pf``, ``world/truth``,
the training points ``world/fingerprints`` and ``plots/error/{knn,pf}`` over time; the
floor-plan view shows the same in 2-D.
"""

# %%
import argparse
import sys

import numpy as np
import rerun as rr
from scipy.spatial import cKDTree

from raytrack import viz
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.measurements import RadioConfig, simulate_measurements
from raytrack.simulation.scenario import ScenarioConfig, scenario_bias_map, scenario_tracker
from raytrack.simulation.trajectory import circle, largest_circle
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracking import MotionLimits, track_metrics

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--save", metavar="FILE.rrd", help="write a Rerun recording here")
parser.add_argument("--quick", action="store_true", help="short walk, small training set (smoke test)")
parser.add_argument("--seed", type=int, default=0, help="seed of every random draw")
args = parser.parse_args([] if "ipykernel" in sys.modules else None)
rng = np.random.default_rng(args.seed)
seconds, num_train, num_particles, bias_cell_m = (4.0, 400, 1000, 2.0) if args.quick else (30.0, 2000, 4000, 0.5)

# %% The mall, a circle on the concourse, traced measurements
building = load_building("mall")
plan = floor_plan(building)
h, limits, radio = building.tracking_height_m, MotionLimits(v_max_m_s=2.0, a_max_m_s2=3.0), RadioConfig(max_order=2)
centre, radius = largest_circle(plan)
truth = circle(centre, min(radius, 6.0), speed_m_s=1.2, rate_hz=10.0, seconds=seconds, height_m=h)
tracers = {a.id: Tracer(building, TraceConfig(max_order=radio.max_order)) for a in building.anchors}
meas = simulate_measurements(building, truth.time_s, truth.position_m, rng, radio=radio, tracers=tracers)
print(f"mall: {meas.num_epochs} epochs, circle r = {min(radius, 6.0):.1f} m around {centre.round(1).tolist()}, "
      f"{100 * np.mean(~meas.los):.0f} % of links NLOS, {100 * np.mean(np.isnan(meas.toa_s)):.0f} % undetected")

# %% Pure ML: k-NN fingerprinting on TOA vectors of traced training points
(x0, y0, x1, y1) = plan.free_space.bounds
cand = rng.uniform([x0, y0], [x1, y1], size=(4 * num_train, 2))
train_xy = cand[plan.contains(cand) & (plan.distance_to_wall(cand) > 0.1)][:num_train]
train = simulate_measurements(building, np.arange(len(train_xy), dtype=float),
                              np.column_stack([train_xy, np.full(len(train_xy), h)]), rng, radio=radio, tracers=tracers)
fill_m = 1.5 * SPEED_OF_LIGHT_M_S * np.nanmax(train.toa_s)  # "no signal" as a far range: no physics, just a number
features = np.nan_to_num(SPEED_OF_LIGHT_M_S * train.toa_s, nan=fill_m)
k = 5
dist, idx = cKDTree(features).query(np.nan_to_num(SPEED_OF_LIGHT_M_S * meas.toa_s, nan=fill_m), k=k)
w = 1.0 / np.maximum(dist, 1e-6)
knn_xy = np.einsum("tk,tkd->td", w / w.sum(axis=1, keepdims=True), train_xy[idx])

# %% Physics: the map-aware particle filter, as `raytrack simulate` runs "pf"
cfg = ScenarioConfig(seconds=seconds, particles=num_particles, limits=limits, radio=radio, bias_map_cell_m=bias_cell_m)
bias_map = scenario_bias_map(building, plan, cfg, rng, tracers)
pf = scenario_tracker("pf", cfg, meas.anchors_m, h, plan, bias_map, rng)
steps, clouds = [], []
for t in range(meas.num_epochs):
    steps.append(pf.step(float(meas.time_s[t]), meas.toa_s[t]))
    if args.save:  # the cloud after each epoch, for the recording
        clouds.append((pf.particles[:, :2].copy(), pf.log_weights.copy()))
pf_states = np.array([s.state for s in steps])
pf_cov = np.array([s.covariance for s in steps])

# %% Metrics
tracks = {"knn": (knn_xy, None), "pf": (pf_states[:, :2], pf_cov)}
print(f"training set: {len(train_xy)} traced points, k = {k}; particle filter: {num_particles} particles")
print(f"{'tracker':<8} {'RMSE m':>7} {'p95 m':>7} {'max m':>7} {'max jump m':>10} {'> v_max':>8} {'wall x':>6}")
for name, (xy, cov) in tracks.items():
    m = track_metrics(xy, truth.state, truth.time_s, v_max_m_s=limits.v_max_m_s, wall_map=plan, covariances=cov)
    print(f"{name:<8} {m.rmse_m:7.2f} {m.p95_m:7.2f} {m.max_m:7.2f} {m.max_jump_m:10.2f} "
          f"{100 * m.frac_over_speed:7.1f}% {m.wall_crossings:6d}")
print(f"particle filter re-initialisations (every hypothesis ruled out): {sum(s.recovered for s in steps)}")

# %% Record
if args.save:
    with viz.open_recording(args.save, blueprint=viz.default_blueprint(list(meas.anchor_ids))) as rec:
        viz.log_building(rec, building)
        viz.log_floor_plan(rec, plan)
        viz.log_anchors(rec, list(meas.anchor_ids), meas.anchors_m)
        rec.log("world/fingerprints", rr.Points3D(np.column_stack([train_xy, np.full(len(train_xy), h)]), radii=0.04,
                                                  colors=(120, 120, 120, 255)), static=True)
        for t in range(meas.num_epochs):
            viz.set_epoch(rec, t, float(truth.time_s[t]))
            viz.log_truth(rec, truth.position_m[t])
            lo = max(0, t - 50)
            for name, (xy, cov) in tracks.items():
                trail = np.column_stack([xy[lo:t + 1], np.full(t + 1 - lo, h)])
                viz.log_estimate(rec, name, [*xy[t], h], None if cov is None else cov[t, :2, :2], trail)
                viz.log_scalars(rec, {f"error/{name}": np.linalg.norm(xy[t] - truth.position_m[t, :2])})
            viz.log_particles(rec, "pf", clouds[t][0], clouds[t][1], h)
            viz.log_scalars(rec, {"ess/pf": steps[t].ess})
    print(f"recording: {args.save}")
