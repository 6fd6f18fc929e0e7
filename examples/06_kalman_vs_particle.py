"""Extended Kalman filter vs particle filter on the office tour.

``raytrack.simulation.scenario.run_scenario`` runs the whole pipeline of
``raytrack simulate``: the map's default walk through the office (corridor and rooms,
10 Hz), TOA of six anchors traced through the building with a UWB link budget, and the
trackers:

* ``ekf``: a robust extended Kalman filter (TOA Jacobian, innovation gating of
  outliers), one Gaussian, no map;
* ``pf``: the map-aware particle filter (traced LOS/bias map, moves through walls and
  beyond v_max/a_max rejected), a cloud of hypotheses.

Printed: the metrics table (RMSE, p95, max error, largest jump, share of steps above
v_max, wall crossings, 95 % ellipse coverage, NEES, milliseconds per step), how often the
EKF gated a measurement, the PF's effective sample size, and where the two disagree most.

In the recording (``--save out.rrd``), on the ``step``/``time`` timelines:
``world/estimates/{ekf,pf}`` with trails and 95 % ellipses (the EKF's from its
covariance, the PF's from its particle spread), ``world/particles/pf`` (colour and size
by weight), ``world/truth``, the traced paths of each anchor and ``plots/error``,
``plots/ess``, ``plots/nees`` per tracker.
"""

# %%
import argparse
import sys

import numpy as np
from scipy.stats import chi2

from raytrack import viz
from raytrack.io import load_building
from raytrack.simulation.report import format_table
from raytrack.simulation.scenario import ScenarioConfig, run_scenario
from raytrack.tracking.runner import FLAG_GATED
from raytrack.viz.scenario import record_scenario

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--save", metavar="FILE.rrd", help="write a Rerun recording here")
parser.add_argument("--quick", action="store_true", help="a short walk, few particles (smoke test)")
parser.add_argument("--seed", type=int, default=0, help="seed of every random draw (split per stage)")
args = parser.parse_args([] if "ipykernel" in sys.modules else None)

# %% One scenario, two trackers on the same measurements
building = load_building("office")
config = ScenarioConfig(seconds=3.0 if args.quick else 25.0, filters=("pf", "ekf"),
                        particles=500 if args.quick else 4000, bias_map_cell_m=1.0 if args.quick else 0.5,
                        seed=args.seed)
result = run_scenario(building, config, keep_particles=bool(args.save))
meas, truth = result.measurements, result.truth

# %% Results
print(f"office: {meas.num_epochs} epochs of the {truth.name!r} walk, {len(meas.anchor_ids)} anchors, "
      f"{100 * np.mean(~meas.los):.0f} % of links NLOS, {100 * np.mean(np.isnan(meas.toa_s)):.0f} % undetected")
print(format_table(result.table()))
ekf, pf = result.runs["ekf"].result, result.runs["pf"].result
gated = 100 * np.mean((ekf.flags & FLAG_GATED) != 0)
print(f"EKF: a measurement was gated as an outlier in {gated:.0f} % of epochs; PF: median ESS "
      f"{np.median(pf.ess):.0f} of {config.particles} particles, {int(pf.recovered.sum())} re-initialisations")
gap = np.linalg.norm(ekf.positions_m - pf.positions_m, axis=1)
k = int(np.argmax(gap))
err = {name: np.linalg.norm(r.positions_m[k] - truth.position_m[k, :2]) for name, r in (("ekf", ekf), ("pf", pf))}
los_there = ", ".join(a for a, los in zip(meas.anchor_ids, meas.los[k]) if los) or "none"
print(f"largest EKF-PF disagreement: {gap[k]:.2f} m at t = {truth.time_s[k]:.1f} s "
      f"(errors: EKF {err['ekf']:.2f} m, PF {err['pf']:.2f} m; LOS anchors there: {los_there})")
# The ellipse x' P^-1 x <= chi2_95(2 dof) has area pi chi2 sqrt(det P).
area = {name: np.pi * chi2.ppf(0.95, 2) * np.sqrt(np.linalg.det(r.covariances[:, :2, :2])) for name, r in
        (("ekf", ekf), ("pf", pf))}
print(f"median 95 % ellipse area: EKF {np.median(area['ekf']):.3f} m^2, PF {np.median(area['pf']):.3f} m^2")

# %% Record: the same entity tree as `raytrack simulate --rrd`
if args.save:
    layout = viz.default_blueprint(list(meas.anchor_ids), trails=list(result.runs))
    with viz.open_recording(args.save, blueprint=layout) as rec:
        record_scenario(rec, result, paths_every=5)
    print(f"recording: {args.save}")
